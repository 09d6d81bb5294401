"""Start-up time of the command line: ``airsled --help``, a command's ``--help``,
``airsled params`` and a bad-input error, against a bare ``python -c "import typer"``.

    python benchmarks/bench_cli_startup.py              # 21 rounds, medians
    python benchmarks/bench_cli_startup.py --rounds 41 --json startup.json

Each round runs every case once, in a fresh interpreter, in an order shuffled per round, so that
the machine's load (other processes) falls on all of them alike; the figure that matters is
each case's median minus the baseline's median of the same run. Both the wall-clock time and
the CPU time (user + system, which a loaded machine inflates far less) are reported.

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


def time_once(args: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall-clock, CPU) seconds of one run in a fresh interpreter. CPU time (user + system,
    from wait4) is what the start-up costs; the wall clock adds the waits of a loaded machine."""
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read() if proc.stderr else b""
    if proc.returncode not in (0, 2):
        raise SystemExit(f"{args} failed ({proc.returncode}): {err.decode()[-500:]}")
    return wall, usage.ru_utime + usage.ru_stime


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--json", type=Path, default=None, help="write the medians here")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    args = parser.parse_args(argv)

    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    walls: dict[str, list[float]] = {name: [] for name in CASES}
    cpus: dict[str, list[float]] = {name: [] for name in CASES}
    for case in CASES.values():  # warm the file cache (and the .pyc files) once
        time_once(case, env)
    rng = random.Random(0)
    for _ in range(args.rounds):
        order = list(CASES)
        rng.shuffle(order)
        for name in order:
            wall, cpu = time_once(CASES[name], env)
            walls[name].append(wall)
            cpus[name].append(cpu)

    wall_med = {name: statistics.median(t) for name, t in walls.items()}
    cpu_med = {name: statistics.median(t) for name, t in cpus.items()}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{args.rounds} rounds, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
        f"load average {load:.1f}; medians (s)"
    )
    print(f"  {'case':<40} {'wall':>7} {'- base':>7} {'CPU':>7} {'- base':>7}")
    missed = []
    for name in CASES:
        dw, dc = wall_med[name] - wall_med[BASELINE], cpu_med[name] - cpu_med[BASELINE]
        print(f"  {name:<40} {wall_med[name]:7.3f} {dw:+7.3f} {cpu_med[name]:7.3f} {dc:+7.3f}")
        if name.startswith("airsled") and (wall_med[name] > TARGET_S or dw > MARGIN_S):
            missed.append(name)
    print(
        f"  targets (wall <= {TARGET_S} s, <= baseline + {MARGIN_S} s): "
        + ("met" if not missed else f"MISSED {', '.join(missed)}")
    )
    medians = {"wall_s": wall_med, "cpu_s": cpu_med}
    if args.json:
        args.json.write_text(
            json.dumps({"medians_s": medians, "rounds": args.rounds, "load": load}, indent=1)
        )
    return 1 if (args.check and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
