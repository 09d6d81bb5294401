"""The compiled scheme's speed against an earlier revision, on the same machine at the same time.

    python benchmarks/bench_compare.py --base 72e7031          # this tree against that commit
    python benchmarks/bench_compare.py --base main --rounds 5

A change that must not slow the built-in variants (say, a new learner interface) is measured
here rather than against a figure taken on another day: the two trees take turns, round after
round, in fresh processes, so that whatever else the machine runs falls on both alike. Each
variant's figure is its best agent-steps per second over every round (a Run of 101 episodes,
seeds 0-2 per round, after one warm-up run that compiles). The ratio is this tree's over the
base's: >= 0.95 is "within 5 %". Figures go to docs/performance.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = [(a, v) for a in ("a2c", "a2c-lambda", "ppo") for v in ("base", "offpac", "er")]

# run in a fresh process with PYTHONPATH set to one tree's src/
_ONE_ROUND = r"""
import json, sys, time
from airsled.scheme import Run
out = {}
for algo, variant in json.loads(sys.argv[1]):
    Run(algo, variant).run()  # compile (or load the cache) and warm
    best = 0.0
    for seed in range(3):
        run = Run(algo, variant, seed=seed)
        t = time.perf_counter()
        run.run()
        best = max(best, sum(r.steps for r in run.records) / (time.perf_counter() - t))
    out[f"{algo}/{variant}"] = best
print(json.dumps(out))
"""


def one_round(src: Path) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", _ONE_ROUND, json.dumps(VARIANTS)],
        env=env,
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        sys.exit(f"bench_compare: a run in {src} failed:\n{proc.stderr.strip()}")
    return json.loads(proc.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the git revision to compare against")
    ap.add_argument("--rounds", type=int, default=4, help="turns each tree takes (default 4)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-compare-") as tmp:
        base = Path(tmp) / "base"
        done = subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            sys.exit(f"bench_compare: cannot check out {args.base!r}: {done.stderr.strip()}")
        try:
            trees = {"base": base / "src", "this": ROOT / "src"}
            best: dict[str, dict[str, float]] = {name: {} for name in trees}
            for r in range(args.rounds):
                for name, src in trees.items():
                    for key, value in one_round(src).items():
                        best[name][key] = max(best[name].get(key, 0.0), value)
                print(f"round {r + 1}/{args.rounds} done", file=sys.stderr)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)])
    print(f"{'variant':20s} {'base steps/s':>14s} {'this steps/s':>14s} {'ratio':>7s}")
    for key in best["base"]:
        b, t = best["base"][key], best["this"][key]
        print(f"{key:20s} {b:14,.0f} {t:14,.0f} {t / b:7.3f}")
    worst = min(best["this"][k] / best["base"][k] for k in best["base"])
    print(f"slowest ratio {worst:.3f} ({'within' if worst >= 0.95 else 'NOT within'} 5 %)")
    if args.json:
        Path(args.json).write_text(json.dumps({"base": args.base, **best}, indent=2))


if __name__ == "__main__":
    main()
