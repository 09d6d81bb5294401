"""What the pseudo-episodic wrapper adds to Stable-Baselines3's own training time (Pendulum-v1).

SB3 trains the same number of steps twice per repeat, on ``gym.make("Pendulum-v1")`` and on
``PseudoEpisodic(gym.make("Pendulum-v1"), train_steps=200, explore_steps=100)``, with the same
seed, alternating which goes first. The wrapped run also takes its exploration episodes (half
as many steps again, on the env only: no learning without the callback), so the overhead
measured is the wrapper's bookkeeping *and* the exploration episodes' env steps. Times are the
process's CPU time (robust when other jobs share the cores) and wall time; the figure is the
median over repeats of wrapped / plain. On a loaded machine that ratio moves by several per cent
between repeats, so the script also measures the wrapper's own cost per step (best of three
tight loops) and divides it by SB3's CPU time per step::

    python benchmarks/bench_wrapper.py                      # PPO, 8192 steps, 5 repeats
    python benchmarks/bench_wrapper.py --algo sac --steps 1500

docs/performance.md quotes its output.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence

import gymnasium as gym
import torch
from stable_baselines3 import PPO, SAC

from airsled.pseudo_episodic import PseudoEpisodic

ALGOS = {"ppo": PPO, "sac": SAC}


def train(algo: str, wrapped: bool, steps: int, seed: int) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of ``learn(steps)``, construction excluded."""
    env = gym.make("Pendulum-v1")
    if wrapped:
        env = PseudoEpisodic(env, train_steps=200, explore_steps=100)
    model = ALGOS[algo]("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    cpu, wall = time.process_time(), time.perf_counter()
    model.learn(total_timesteps=steps)
    return time.process_time() - cpu, time.perf_counter() - wall


def step_costs(n: int = 20_000, repeats: int = 3) -> dict[str, float]:
    """CPU microseconds of one step (best of ``repeats``): the raw env, a training step through
    the wrapper, an exploration step (default policy, validation, recording)."""
    import numpy as np

    action = np.zeros(1, dtype=np.float32)
    best = {"raw": float("inf"), "train": float("inf"), "explore": float("inf")}
    for _ in range(repeats):
        raw = gym.make("Pendulum-v1")
        raw.reset(seed=0)
        t = time.process_time()
        for _ in range(n):
            raw.step(action)
        best["raw"] = min(best["raw"], (time.process_time() - t) / n * 1e6)
        env = PseudoEpisodic(gym.make("Pendulum-v1"), n + 1, n)
        env.reset(seed=0)
        t = time.process_time()
        for _ in range(n):
            env.step(action)
        best["train"] = min(best["train"], (time.process_time() - t) / n * 1e6)
        env = PseudoEpisodic(gym.make("Pendulum-v1"), 1, n)
        env.reset(seed=0)
        env.step(action)
        t = time.process_time()
        env.reset()  # one exploration episode of n steps
        best["explore"] = min(best["explore"], (time.process_time() - t) / n * 1e6)
    return best


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=sorted(ALGOS), default="ppo")
    parser.add_argument("--steps", type=int, default=8192, help="SB3 training steps per run")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    train(args.algo, True, 256, 0)  # warm-up: imports, first allocations
    ratios_cpu, ratios_wall, plain = [], [], []
    for rep in range(args.repeats):
        order = (False, True) if rep % 2 == 0 else (True, False)
        times = {w: train(args.algo, w, args.steps, rep) for w in order}
        (plain_cpu, plain_wall), (wrap_cpu, wrap_wall) = times[False], times[True]
        plain.append(plain_cpu)
        ratios_cpu.append(wrap_cpu / plain_cpu)
        ratios_wall.append(wrap_wall / plain_wall)
        print(
            f"repeat {rep}: plain {plain_cpu:6.2f} s CPU ({plain_wall:6.2f} s wall), "
            f"wrapped {wrap_cpu:6.2f} s CPU ({wrap_wall:6.2f} s wall)",
            flush=True,
        )
    cpu = statistics.median(ratios_cpu)
    wall = statistics.median(ratios_wall)
    costs = step_costs()
    per_sb3_step = 1e6 * statistics.median(plain) / args.steps
    added = (costs["train"] - costs["raw"]) + 0.5 * costs["explore"]  # 100 explore per 200
    print(
        f"per step, CPU: raw Pendulum-v1 {costs['raw']:.1f} us, through the wrapper "
        f"{costs['train']:.1f} us, an exploration step {costs['explore']:.1f} us; SB3 "
        f"{args.algo.upper()} {per_sb3_step:.0f} us a step: the wrapper's own share "
        f"{100 * added / per_sb3_step:.1f} %"
    )
    print(
        f"{args.algo.upper()} on Pendulum-v1, {args.steps} steps, {args.repeats} repeats: the "
        f"wrapper adds {100 * (cpu - 1):+.1f} % CPU time ({100 * (wall - 1):+.1f} % wall), "
        "median of wrapped / plain"
    )
    return {"cpu_ratio": cpu, "wall_ratio": wall, **costs}


if __name__ == "__main__":
    main()
