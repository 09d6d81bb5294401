"""Instructions of K compiled runs, counted by callgrind (a speed check that load does not move).

    PYTHONHASHSEED=0 valgrind --tool=callgrind --cache-sim=no --instr-atstart=no \\
        python benchmarks/instructions_per_run.py 3 a2c base

Instrumentation is switched on only around the K runs (after the import and a warm run), so
the "Collected" count valgrind prints is the K runs' instructions. Figures: docs/performance.md.
"""

from __future__ import annotations

import os
import subprocess
import sys

from airsled.params import SchemeParams
from airsled.scheme import Run


def _instrument(state: str) -> None:
    cmd = ["callgrind_control", "-i", state, str(os.getpid())]
    subprocess.run(cmd, check=True, capture_output=True)


def main() -> None:
    k, algo, variant = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    Run(algo, variant, scheme=SchemeParams(n_episodes=3)).run()  # warm (compiled/cached code)
    _instrument("on")
    for seed in range(k):
        Run(algo, variant, seed=seed).run()
    _instrument("off")


if __name__ == "__main__":
    main()
