"""Start-up time of the command line (issue #12): ``airsled --help``, a command's ``--help``,
``airsled params`` and a bad-input error, against a bare ``python -c "import typer"``.

    python benchmarks/bench_cli_startup.py              # 21 rounds, medians
    python benchmarks/bench_cli_startup.py --rounds 41 --json startup.json

Each round runs every case once, in a fresh interpreter, in an order shuffled per round, so that
the machine's load (other processes) falls on all of them alike; the figure that matters is
each case's median minus the baseline's median of the same run.

Targets: every airsled case <= 0.5 s, and within 0.15 s of the baseline. The minimal typer app
is a reference: what typer alone adds to the baseline for a command's --help.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import subprocess
import sys
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
ENTRY = "import sys; from airsled.cli import main; main(sys.argv[1:])"
# What typer itself costs to parse and to render a command's help (typer 0.29 imports pydantic
# to coerce every parameter, its own --help flag included, and rich's Markdown for the help):
# a two-command app, one option each, nothing else imported.
TINY = (
    "import sys, typer\n"
    "app = typer.Typer(add_completion=False)\n"
    "@app.command()\ndef a(x: int = 1) -> None:\n    'A.'\n"
    "@app.command()\ndef b(y: int = 1) -> None:\n    'B.'\n"
    "app(sys.argv[1:], standalone_mode=False)\n"
)
CASES: dict[str, list[str]] = {
    "python -c 'import typer' (baseline)": ["-c", "import typer"],
    "minimal typer app: a --help (reference)": ["-c", TINY, "a", "--help"],
    "airsled --help": ["-c", ENTRY, "--help"],
    "airsled train --help": ["-c", ENTRY, "train", "--help"],
    "airsled virtual-rig --help": ["-c", ENTRY, "virtual-rig", "--help"],
    "airsled calibrate thrust --help": ["-c", ENTRY, "calibrate", "thrust", "--help"],
    "airsled params": ["-c", ENTRY, "params"],
    "airsled train --episodes 0 (error)": ["-c", ENTRY, "train", "--out", "x", "--episodes", "0"],
    "airsled report missing (error)": ["-c", ENTRY, "report", "no-such-run"],
}
BASELINE = next(iter(CASES))
TARGET_S, MARGIN_S = 0.5, 0.15


def time_once(args: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], env=env, capture_output=True)
    wall = time.perf_counter() - start
    if proc.returncode not in (0, 2):
        raise SystemExit(f"{args} failed ({proc.returncode}): {proc.stderr.decode()[-500:]}")
    return wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--json", type=Path, default=None, help="write the medians here")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    args = parser.parse_args(argv)

    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    times: dict[str, list[float]] = {name: [] for name in CASES}
    for case in CASES.values():  # warm the file cache (and the .pyc files) once
        time_once(case, env)
    rng = random.Random(0)
    for _ in range(args.rounds):
        order = list(CASES)
        rng.shuffle(order)
        for name in order:
            times[name].append(time_once(CASES[name], env))

    medians = {name: statistics.median(t) for name, t in times.items()}
    base = medians[BASELINE]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{args.rounds} rounds, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
        f"load average {load:.1f}"
    )
    print(f"  {'case':<40} {'median':>8} {'p90':>8} {'- baseline':>11}")
    missed = []
    for name, t in times.items():
        p90 = statistics.quantiles(t, n=10)[-1] if len(t) > 1 else t[0]
        over = medians[name] - base
        print(f"  {name:<40} {medians[name]:7.3f}s {p90:7.3f}s {over:+10.3f}s")
        if name.startswith("airsled") and (medians[name] > TARGET_S or over > MARGIN_S):
            missed.append(name)
    print(
        f"  targets (<= {TARGET_S} s, <= baseline + {MARGIN_S} s): "
        + ("met" if not missed else f"MISSED {', '.join(missed)}")
    )
    if args.json:
        args.json.write_text(
            json.dumps({"medians_s": medians, "rounds": args.rounds, "load": load}, indent=1)
        )
    return 1 if (args.check and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
