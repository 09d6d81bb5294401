"""What the pseudo-episodic wrapper adds to Stable-Baselines3's own training time (Pendulum-v1).

SB3 trains the same number of steps twice per repeat, on ``gym.make("Pendulum-v1")`` and on
``PseudoEpisodic(gym.make("Pendulum-v1"), train_steps=200, explore_steps=100)``, with the same
seed, alternating which goes first. The wrapped run also takes its exploration episodes (half
as many steps again, on the env only: no learning without the callback), so the overhead
measured is the wrapper's bookkeeping *and* the exploration episodes' env steps. Times are the
process's CPU time (robust when other jobs share the cores) and wall time; the figure is the
median over repeats of wrapped / plain::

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


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=sorted(ALGOS), default="ppo")
    parser.add_argument("--steps", type=int, default=8192, help="SB3 training steps per run")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    train(args.algo, True, 256, 0)  # warm-up: imports, first allocations
    ratios_cpu, ratios_wall = [], []
    for rep in range(args.repeats):
        order = (False, True) if rep % 2 == 0 else (True, False)
        times = {w: train(args.algo, w, args.steps, rep) for w in order}
        (plain_cpu, plain_wall), (wrap_cpu, wrap_wall) = times[False], times[True]
        ratios_cpu.append(wrap_cpu / plain_cpu)
        ratios_wall.append(wrap_wall / plain_wall)
        print(
            f"repeat {rep}: plain {plain_cpu:6.2f} s CPU ({plain_wall:6.2f} s wall), "
            f"wrapped {wrap_cpu:6.2f} s CPU ({wrap_wall:6.2f} s wall)",
            flush=True,
        )
    cpu = statistics.median(ratios_cpu)
    wall = statistics.median(ratios_wall)
    print(
        f"{args.algo.upper()} on Pendulum-v1, {args.steps} steps, {args.repeats} repeats: the "
        f"wrapper adds {100 * (cpu - 1):+.1f} % CPU time ({100 * (wall - 1):+.1f} % wall), "
        "median of wrapped / plain"
    )
    return {"cpu_ratio": cpu, "wall_ratio": wall}


if __name__ == "__main__":
    main()
