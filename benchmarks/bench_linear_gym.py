"""Speed of the paper's linear learners on Gymnasium envs: the env's raw step rate against the
env and a learner together (``airsled.learners.make_linear_learner``), one step at a time from
Python as any Gymnasium loop drives them. Figures go to docs/performance.md.

    python benchmarks/bench_linear_gym.py            # 20,000 steps per measure, best of 5
    python benchmarks/bench_linear_gym.py --quick    # 5,000 steps, best of 3

Target: env + learner at >= 50 % of the env's raw step rate on MountainCar-v0 and Acrobot-v1.
Each measure drives the same env through the same number of steps; the raw loop takes actions
from a seeded generator, the learner loop takes the learner's and updates it at every step
(``learn``; for the Off-PAC and ER variants also an exploration-step update through
``learn_explore`` at every step, as an exploration episode would add), with the step sizes
``airsled generalize`` gives them (``linear_params``: Table 1's scaled to the basis). The raw
and learner measures alternate within each repeat and each keeps its best, so that a load
that comes and goes on a shared machine weighs on both alike.

The last measure per env is the learner as the pseudo-episodic scheme runs it
(``airsled.pseudo_episodic.loop.train_learner`` on ``PseudoEpisodic(env, 200, 100)``, the ER
variant, as ``airsled generalize`` trains it): a training step acts and learns, an exploration
step draws the exploration policy's action and replays (``learn_explore``), and the wrapper's
own bookkeeping is in the figure too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import gymnasium as gym
import numpy as np

from airsled.learners import make_linear_learner
from airsled.studies.generalize.learners import linear_params

ENVS = ("MountainCar-v0", "Acrobot-v1")
LEARNERS = (("a2c", "base"), ("ppo", "offpac"), ("sarsa-lambda", "base"), ("a2c", "er"))
#: the scheme's episodes in the last measure (MountainCar-v0's 200 steps, exploration of half)
SCHEME_TRAIN, SCHEME_EXPLORE = 200, 100
SCHEME_LEARNERS = (("a2c", "er"),)


def raw_rate(env_id: str, steps: int, seed: int = 0) -> float:
    env = gym.make(env_id)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(env.action_space.n, size=steps).tolist()
    t = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t)


def learner_rate(env_id: str, algo: str, variant: str, steps: int, explore: bool) -> float:
    env = gym.make(env_id)
    learner = make_linear_learner(
        env.observation_space,
        env.action_space,
        algo,
        variant,
        params=linear_params(env.observation_space.shape[0]),
        rng=np.random.default_rng(0),
    )
    obs, _ = env.reset(seed=0)
    learner.start_episode("train")
    learner.learn(obs, *learner.act(obs), 0.0, obs, False)  # compile or load before the clock
    t = time.perf_counter()
    for _ in range(steps):
        a, weight = learner.act(obs)
        obs_next, r, terminated, truncated, _ = env.step(a)
        learner.learn(obs, a, weight, r, obs_next, terminated)
        if explore:
            learner.learn_explore(obs, a, 1.0 / env.action_space.n, r, obs_next, terminated)
        obs = obs_next
        if terminated or truncated:
            obs, _ = env.reset()
            learner.start_episode("train")
    return steps / (time.perf_counter() - t)


def scheme_rate(env_id: str, algo: str, variant: str, steps: int) -> float:
    from airsled.pseudo_episodic import PseudoEpisodic
    from airsled.pseudo_episodic.loop import train_learner

    env = PseudoEpisodic(gym.make(env_id), SCHEME_TRAIN, SCHEME_EXPLORE)
    learner = make_linear_learner(
        env.observation_space,
        env.action_space,
        algo,
        variant,
        params=linear_params(env.observation_space.shape[0]),
        rng=np.random.default_rng(0),
    )
    train_learner(learner, env, SCHEME_TRAIN + SCHEME_EXPLORE + 1, seed=0)  # compile or load
    start = env.total_steps
    t = time.perf_counter()
    train_learner(learner, env, start + steps)
    return (env.total_steps - start) / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    steps, repeats = (5_000, 3) if args.quick else (20_000, 5)
    res: dict[str, Any] = {
        "machine": f"{platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}, "
        f"gymnasium {gym.__version__}",
        "steps": steps,
        "envs": {},
    }
    print(f"machine: {res['machine']}; {steps:,} steps per measure, best of {repeats}")
    for env_id in ENVS:
        rates: dict[str, float] = {}
        for _ in range(repeats):
            rates["raw"] = max(rates.get("raw", 0.0), raw_rate(env_id, steps))
            for algo, variant in LEARNERS:
                key = f"{algo}/{variant}" + ("" if variant == "base" else " +explore")
                rate = learner_rate(env_id, algo, variant, steps, variant != "base")
                rates[key] = max(rates.get(key, 0.0), rate)
            for algo, variant in SCHEME_LEARNERS:
                key = f"{algo}/{variant} in the scheme"
                rate = scheme_rate(env_id, algo, variant, steps)
                rates[key] = max(rates.get(key, 0.0), rate)
        raw = rates.pop("raw")
        row: dict[str, Any] = {"raw_steps_per_s": raw}
        print(f"{env_id}: raw {raw:,.0f} steps/s")
        for key, rate in rates.items():
            row[key] = {"steps_per_s": rate, "share_of_raw": rate / raw}
            print(f"  + {key:<26} {rate:>10,.0f} steps/s  {100 * rate / raw:5.1f} % of raw")
        res["envs"][env_id] = row
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
