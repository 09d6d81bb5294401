"""Speed of the core: agent-steps per second, the paper's simulation grid,
and the one-time compile cost. Figures go to docs/performance.md.

    python benchmarks/bench_core.py            # full
    python benchmarks/bench_core.py --quick    # fewer repeats

Targets: base A2C >= 1,000,000 agent-steps/s on one core (compiled loop, default triangular
thrust noise); 3 algorithms x 3 variants x 10 seeds x 101 episodes <= 10 s on 2 cores once
compiled.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

from airsled.config import RunConfig
from airsled.experiments.runner import execute
from airsled.learners.registry import learner_entry, learner_names
from airsled.params import ALGORITHMS, VARIANTS
from airsled.scheme import Run


def steps_per_second(algo: str, variant: str, repeats: int) -> float:
    Run(algo, variant).run()  # warm
    best = 0.0
    for seed in range(repeats):
        run = Run(algo, variant, seed=seed)
        t = time.perf_counter()
        run.run()
        dt = time.perf_counter() - t
        best = max(best, sum(r.steps for r in run.records) / dt)
    return best


def python_loop_steps_per_second(algo: str, variant: str) -> float:
    """The Python-driven loop (one Python iteration per step, as a physical rig runs)."""
    Run(algo, variant, loop="python").run()
    run = Run(algo, variant, seed=1, loop="python")
    t = time.perf_counter()
    run.run()
    return sum(r.steps for r in run.records) / (time.perf_counter() - t)


def grid_seconds(jobs: int, repeats: int) -> float:
    config = RunConfig(algos=ALGORITHMS, variants=VARIANTS, seeds=tuple(range(10)))
    execute(config, None, jobs=jobs)  # warm
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        execute(config, None, jobs=jobs)
        best = min(best, time.perf_counter() - t)
    return best


def compile_seconds() -> float:
    """First run of every variant in a fresh process with an empty numba cache."""
    code = (
        "import time; t=time.perf_counter()\n"
        "from airsled.scheme import Run\n"
        "from airsled.params import ALGORITHMS, VARIANTS\n"
        "for a in ALGORITHMS:\n"
        "    for v in VARIANTS:\n"
        "        for s in ('stochastic', 'deterministic'):\n"
        "            Run(a, v, s, scheme=__import__('airsled').SchemeParams(n_episodes=2)).run()\n"
        "print(time.perf_counter()-t)\n"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    repeats = 2 if args.quick else 5
    res: dict = {
        "machine": f"{platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}"
    }
    res["compile_s"] = compile_seconds()
    res["steps_per_s"] = {
        f"{a}/{v}": steps_per_second(a, v, repeats) for a in ALGORITHMS for v in VARIANTS
    }
    res["other_learners_steps_per_s"] = {
        f"{a}/{v}": steps_per_second(a, v, repeats)
        for a in learner_names()
        if a not in ALGORITHMS
        for v in learner_entry(a).variants
    }
    res["python_loop_steps_per_s"] = {
        f"{a}/{v}": python_loop_steps_per_second(a, v) for a, v in (("a2c", "base"), ("ppo", "er"))
    }
    res["grid_s"] = {jobs: grid_seconds(jobs, repeats) for jobs in (1, 2)}
    print(f"machine: {res['machine']}")
    print(f"one-time compile (empty numba cache, all kernels): {res['compile_s']:.1f} s")
    print("agent-steps per second, one core, compiled loop (best of repeats):")
    for k, v in res["steps_per_s"].items():
        print(f"  {k:<18} {v:>12,.0f}")
    print("the registry's other learners, compiled loop:")
    for k, v in res["other_learners_steps_per_s"].items():
        print(f"  {k:<18} {v:>12,.0f}")
    print("agent-steps per second, Python-driven loop (the physical rig's):")
    for k, v in res["python_loop_steps_per_s"].items():
        print(f"  {k:<18} {v:>12,.0f}")
    for jobs, s in res["grid_s"].items():
        print(f"simulation grid 3x3x10x101, {jobs} thread(s): {s:.2f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
