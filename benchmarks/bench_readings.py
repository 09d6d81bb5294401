"""Speed of ``airsled readings`` (docs/readings.md): the full study and ``--quick`` once compiled.
Figures go to docs/performance.md ("## Readings study").

    python benchmarks/bench_readings.py            # --quick, then the full study (one run each)
    python benchmarks/bench_readings.py --quick    # only --quick (CI smoke)

Each figure is the wall time of a fresh ``airsled readings`` process as a user sees it (Python
start-up and imports included), and its CPU time (user + system, all threads): on a machine
shared with other work the wall time grows, the CPU time much less. A first --quick run fills
the numba cache, so the timed runs are compiled ones. The per-stage times come from the run's
``readings.toml``. Targets: full study <= 10 min and --quick <= 60 s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path


def airsled_readings(out: Path, *flags: str) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of one ``airsled readings`` process."""
    cmd = [sys.executable, "-m", "airsled.cli", "readings", "--out", str(out), *flags]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="time --quick only")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    res: dict = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
        "load_average_at_start": os.getloadavg(),
        "command": "python benchmarks/bench_readings.py" + (" --quick" if args.quick else ""),
    }
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        airsled_readings(root / "warmup", "--quick")  # compiles the kernels if needed
        res["quick_wall_s"], res["quick_cpu_s"] = airsled_readings(root / "quick", "--quick")
        if not args.quick:
            res["full_wall_s"], res["full_cpu_s"] = airsled_readings(root / "full")
            marker = tomllib.loads((root / "full" / "readings.toml").read_text())
            res["full_variants"] = marker["variants"]
            res["full_stages_s"] = marker["timings_s"]
        res["load_average_at_end"] = os.getloadavg()
    print(f"machine: {res['machine']}; load average {res['load_average_at_start'][0]:.1f}")
    print(f"--quick, compiled:  {res['quick_wall_s']:.1f} s wall, {res['quick_cpu_s']:.1f} s CPU")
    if not args.quick:
        print(
            f"full study:         {res['full_wall_s']:.1f} s wall, {res['full_cpu_s']:.1f} s CPU "
            f"({len(res['full_variants'])} variants)"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
