"""Speed of ``airsled reproduce`` (docs/reproduction.md): the full command's wall time once
compiled, and the one-time numba compile cost. Figures go to docs/performance.md
("## Reproduction").

    python benchmarks/bench_reproduce.py              # compile cost + full runs (3 repeats)
    python benchmarks/bench_reproduce.py --repeats 1  # faster
    python benchmarks/bench_reproduce.py --quick      # only --quick runs (CI smoke)

Each figure is the wall time of a fresh ``airsled reproduce`` process, as a user sees it (Python
start-up and imports included); the per-stage times come from the run's ``reproduce.toml``.
The compile cost is a --quick run with an empty ``NUMBA_CACHE_DIR`` minus the same run with a
warm cache. Target: full run <= 60 s on 2 cores once compiled.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

CPU: list[float] = []  # CPU seconds (user + system) of each process, in order


def airsled_reproduce(out: Path, *flags: str, env: dict[str, str] | None = None) -> float:
    """Wall time of one ``airsled reproduce`` process (seconds); its CPU time goes to CPU."""
    cmd = [sys.executable, "-m", "airsled.cli", "reproduce", "--out", str(out), *flags]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of each kind")
    ap.add_argument("--quick", action="store_true", help="time --quick runs only")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    res: dict = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
        "command": "python benchmarks/bench_reproduce.py"
        + (" --quick" if args.quick else "")
        + (f" --repeats {args.repeats}" if args.repeats != 3 else ""),
    }
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        with tempfile.TemporaryDirectory() as cache:
            cold_env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            res["quick_cold_s"] = airsled_reproduce(root / "cold", "--quick", env=cold_env)
        airsled_reproduce(root / "warmup", "--quick")  # fills the package's own cache if needed
        quick = [airsled_reproduce(root / f"q{i}", "--quick") for i in range(args.repeats)]
        res["quick_s"] = quick
        res["compile_s"] = res["quick_cold_s"] - min(quick)
        if not args.quick:
            full = [airsled_reproduce(root / f"f{i}") for i in range(args.repeats)]
            res["full_s"] = full
            res["full_cpu_s"] = CPU[-args.repeats :]
            marker = tomllib.loads((root / f"f{args.repeats - 1}" / "reproduce.toml").read_text())
            res["full_stages_s"] = marker["timings_s"]
            res["full_wall_in_report_s"] = marker["wall_s"]
    print(f"machine: {res['machine']}")
    print(f"--quick, empty numba cache:  {res['quick_cold_s']:.1f} s")
    print(f"--quick, compiled:           {min(quick):.1f} s (best of {len(quick)})")
    print(f"one-time compile cost:       {res['compile_s']:.1f} s")
    if not args.quick:
        print(
            f"full reproduce, compiled:    {min(full):.1f} s best, "
            f"{statistics.median(full):.1f} s median of {len(full)}; CPU "
            f"{min(res['full_cpu_s']):.1f} s; load average {os.getloadavg()[0]:.1f}"
        )
        for stage, s in res["full_stages_s"].items():
            print(f"  {stage:<38} {s:>6.2f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
