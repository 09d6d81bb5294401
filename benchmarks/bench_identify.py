"""Accuracy, interval coverage and speed of ``airsled identify`` (docs/identify.md quotes it).

    python benchmarks/bench_identify.py                  # 20 seeds of each case, 10 episodes
    python benchmarks/bench_identify.py --seeds 5 --episodes 4 --case default

For each case (the realistic model under the default profile, and under the changed profiles
of tests/test_identify.py) and each seed: one learner (A2C, as ``airsled train --model
realistic --episodes N --steps --seeds S``) logs its steps; ``identify_profile`` fits them,
starting from the default profile (the fit is never told the case). Reported per value: the
RMS and the largest relative error over the seeds, how often the stated 95 % interval held the
truth, the largest error of the thrust curve a(m) over the action set, and the fit's wall and
CPU time (one call, the default 2000 one-step resamples).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from airsled.config import RunConfig, save_config
from airsled.experiments import rundir, steplog
from airsled.experiments.runner import execute
from airsled.identify import identify_profile
from airsled.params import RigProfile, SchemeParams

DEFAULT = RigProfile(model="realistic")
CASES = {
    "default": DEFAULT,
    "A": DEFAULT.replace(thrust_a_max=1.0, gravity=0.45, wire_accel=0.25, rig_restitution=0.7),
    "B": DEFAULT.replace(
        thrust_tau=30.0,
        gravity=0.6,
        wire_zone=0.15,
        wire_accel=0.1,
        rig_restitution=0.35,
        latency_steps=0,
    ),
}


def one(truth: RigProfile, seed: int, episodes: int, work: Path) -> dict:
    out = work / f"run-{seed}"
    config = RunConfig(seeds=(seed,), scheme=SchemeParams(n_episodes=episodes), rig=truth)
    out.mkdir()
    save_config(config, out / "config.toml")
    rundir.write_results(out, config, execute(config, out, steps=True), steps=True)
    table = steplog.read_steps(out)
    t0, c0 = time.perf_counter(), time.process_time()
    result = identify_profile(table, DEFAULT, short_data="hold")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    row = {"seed": seed, "wall_s": wall, "cpu_s": cpu}
    for e in result.estimates.values():
        true = float(getattr(truth, e.field))
        row[e.field] = {
            "value": e.value,
            "truth": true,
            "inside": bool(e.low <= true <= e.high),
            "held": e.held,
        }
    return row


def thrust_curve_error(row: dict, truth: RigProfile) -> float:
    """The largest relative error of the identified thrust curve a(m) over the action set."""
    motors = np.asarray(truth.motor_values[1:])
    a_max, tau = row["thrust_a_max"]["value"], row["thrust_tau"]["value"]
    fitted = a_max * (1 - np.exp(-motors / tau))
    true = truth.thrust_a_max * (1 - np.exp(-motors / truth.thrust_tau))
    return float(np.max(np.abs(fitted / true - 1)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--case", action="append", choices=sorted(CASES))
    parser.add_argument("--json", type=Path, help="also write the rows here")
    args = parser.parse_args()
    print(f"# {platform.node()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    everything = {}
    for name in args.case or list(CASES):
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for seed in range(args.seeds):
                rows.append(one(CASES[name], seed, args.episodes, Path(tmp)))
        everything[name] = rows
        print(f"\n## case {name}: {args.seeds} seeds x {args.episodes} episodes")
        print("| value | truth | RMS error | largest error | interval held the truth |")
        print("|---|---:|---:|---:|---:|")
        for field in [k for k in rows[0] if isinstance(rows[0][k], dict)]:
            vals = np.array([r[field]["value"] for r in rows])
            true = rows[0][field]["truth"]
            err = (vals - true) / abs(true) if true else vals - true
            unit = "%" if true else ""
            scale = 100 if true else 1
            inside = sum(r[field]["inside"] for r in rows)
            held = sum(r[field]["held"] for r in rows)
            note = f" ({held} held)" if held else ""
            print(
                f"| {field} | {true:g} | {scale * np.sqrt(np.mean(err**2)):.2f}{unit} | "
                f"{scale * np.max(np.abs(err)):.2f}{unit} | {inside}/{len(rows)}{note} |"
            )
        curve = [thrust_curve_error(r, CASES[name]) for r in rows]
        print(
            f"| a(m) over m = 10 ... 100 | | {100 * np.sqrt(np.mean(np.square(curve))):.2f}% | "
            f"{100 * np.max(curve):.2f}% | |"
        )
        wall = np.array([r["wall_s"] for r in rows])
        cpu = np.array([r["cpu_s"] for r in rows])
        print(
            f"\nidentify_profile: wall median {np.median(wall):.2f} s (max {wall.max():.2f}), "
            f"CPU median {np.median(cpu):.2f} s (max {cpu.max():.2f})"
        )
    if args.json:
        args.json.write_text(json.dumps(everything, indent=1))


if __name__ == "__main__":
    main()
