"""Train Stable-Baselines3 PPO on ``airsled/AirSled-v0`` and compare returns before and after.

This is the ordinary episodic Gymnasium workflow (reset between episodes), not the paper's
pseudo-episodic scheme: it shows that the simulated rig is a standard Gymnasium environment
that off-the-shelf libraries can train on. SB3's PPO (a neural-network, batched PPO) is not the
paper's per-step linear PPO of §2.1.

Needs the ``sb3`` extra; install the CPU build of torch first so that pip does not fetch the
CUDA one::

    pip install torch==2.13.0
    pip install -e '.[sb3]'
    python examples/sb3_ppo.py            # 10 000 steps, 10-11 s of training on one CPU core

The return is the sum of the 400 rewards of one episode, r = -(x' - 0.6)^2, as the paper counts
it (§3.3); higher is better and 0 would mean sitting on the target throughout. What it does,
measured with ``python examples/sb3_ppo.py --seed S`` (defaults: 10 000 steps, ideal model,
uniform starts, mean of 5 evaluation episodes) on the project's 2-core machine, 2026-12-16:

=====  ===============  ==============  ==============
seed   before training  after 10 000    training time
=====  ===============  ==============  ==============
0      -138.3 ± 4.0     -21.9 ± 5.0     9.7 s
1      -130.4 ± 8.3     -4.1 ± 2.6      11.2 s
2      -125.9 ± 6.0     -1.5 ± 2.0      10.0 s
=====  ===============  ==============  ==============

So 10 000 steps take every seed from about -130 to well above it, but not every seed to the
target: seed 0 needs more steps (``--seed 0 --timesteps 30000`` reached -3.4 ± 2.2; its 81 s
were measured while other jobs shared the two cores). The hyper-parameters that differ from
SB3's defaults (rollout 512, γ 0.98, learning rate 2e-3) were picked for short runs of a few
thousand steps. For comparison, SB3's γ 0.99 and learning rate 3e-4
(``--seed 0 --gamma 0.99 --learning-rate 3e-4 --timesteps 20000``) took seed 0 from -138.3 to
-6.5 ± 7.3 in 20 000 steps.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import gymnasium as gym
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from airsled.env import ENV_ID, register_envs


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=10_000, help="PPO training steps")
    parser.add_argument("--n-steps", type=int, default=512, help="rollout length per update")
    parser.add_argument("--batch-size", type=int, default=64, help="PPO minibatch size")
    parser.add_argument("--gamma", type=float, default=0.98, help="discount of SB3's PPO")
    parser.add_argument("--learning-rate", type=float, default=2e-3, help="Adam step size")
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation")
    parser.add_argument("--model", choices=("ideal", "realistic"), default="ideal")
    parser.add_argument(
        "--start",
        choices=("rest", "uniform"),
        default="uniform",
        help="reset state: uniform on the track (default) or rest at x = 0",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (a 64x64 MLP runs several times faster on one than on many)",
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    register_envs()
    env = gym.make(ENV_ID, model=args.model, start=args.start)
    eval_env = Monitor(gym.make(ENV_ID, model=args.model, start=args.start))
    eval_env.reset(seed=args.seed + 1000)  # evaluation draws its own start states

    agent = PPO(
        "MlpPolicy",
        env,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        gamma=args.gamma,
        learning_rate=args.learning_rate,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    before, before_std = evaluate_policy(
        agent, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True
    )
    print(f"before training: mean return {before:9.2f} ± {before_std:.2f} (400-step episodes)")

    tic = time.perf_counter()
    agent.learn(total_timesteps=args.timesteps)
    seconds = time.perf_counter() - tic

    after, after_std = evaluate_policy(
        agent, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True
    )
    print(
        f"after {args.timesteps} steps ({seconds:.1f} s): "
        f"mean return {after:9.2f} ± {after_std:.2f}"
    )
    env.close()
    eval_env.close()
    return {
        "before": float(before),
        "before_std": float(before_std),
        "after": float(after),
        "after_std": float(after_std),
        "train_seconds": seconds,
        "timesteps": float(args.timesteps),
    }


if __name__ == "__main__":
    main()
