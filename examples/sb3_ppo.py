"""Train Stable-Baselines3 PPO on ``airsled/AirSled-v0`` and compare returns before and after.

This is the ordinary episodic Gymnasium workflow (reset between episodes), not the paper's
pseudo-episodic scheme: it shows that the simulated rig is a standard Gymnasium environment
that off-the-shelf libraries can train on. SB3's PPO (a neural-network, batched PPO) is not the
paper's per-step linear PPO of §2.1.

Needs the ``sb3`` extra; install the CPU build of torch first so that pip does not fetch the
CUDA one::

    pip install torch==2.13.0
    pip install -e '.[sb3]'
    python examples/sb3_ppo.py            # 10 000 steps: 10-11 s on an idle core (2026-12-16)

The return is the sum of the 400 rewards of one episode, r = -(x' - 0.6)^2, as the paper counts
it (§3.3); higher is better and 0 would mean sitting on the target throughout. What it does,
measured with ``python examples/sb3_ppo.py --seed S`` (defaults: 10 000 steps, ideal model,
uniform starts, the track's ends bouncing as by default since the readings study, mean of 5
evaluation episodes) on the project's 2-core machine, 2026-12-18, while other jobs shared the
two cores (load average 12-15, so the training times are several times the idle machine's):

=====  ===============  ==============  ==============
seed   before training  after 10 000    training time
=====  ===============  ==============  ==============
0      -68.7 ± 28.4     -4.5 ± 3.2      201.6 s
1      -31.9 ± 6.5      -3.8 ± 2.4      255.5 s
2      -49.8 ± 3.9      -2.6 ± 1.7      295.2 s
=====  ===============  ==============  ==============

So 10 000 steps take every seed from between -69 and -32 to within 5 of the best return, 0. The
hyper-parameters that differ from SB3's defaults (rollout 512, γ 0.98, learning rate 2e-3)
were picked for short runs of a few thousand steps. This is ordinary episodic training (a reset
before every episode); ``examples/pseudo_episodic_sb3.py`` trains SB3 under the paper's scheme
instead, where nobody resets the sled.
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
