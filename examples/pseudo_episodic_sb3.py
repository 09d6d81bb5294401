"""Stable-Baselines3 on a system nobody resets: the pseudo-episodic scheme on any Gymnasium env.

``PseudoEpisodic`` (airsled.pseudo_episodic) turns an env into one that is set up once: every
later ``reset()`` runs an exploration episode from where the system stands (paper §3.1)
instead of resetting it, and the real resets that a terminal state forces are counted as
interventions. SB3 trains through it unchanged; ``PseudoEpisodicCallback`` counts the
exploration steps on SB3's clock and, for SAC, TD3 and DQN, puts the exploration transitions
into the replay buffer with gradient steps of their own (the paper's experience replay,
§3.2). The deployed policy is then evaluated on a separate, ordinary instance of the env::

    pip install torch==2.13.0
    pip install -e '.[sb3]'
    python examples/pseudo_episodic_sb3.py                       # SAC on Pendulum-v1
    python examples/pseudo_episodic_sb3.py --algo ppo --env airsled/AirSled-v0 --steps 12000

The README's ten-line example is this script's core.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import gymnasium as gym
import torch
from stable_baselines3 import DQN, PPO, SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import airsled  # noqa: F401  (registers airsled/AirSled-v0)
from airsled.pseudo_episodic import PseudoEpisodic, end_zone_safety
from airsled.pseudo_episodic.sb3 import PseudoEpisodicCallback

ALGOS = {"sac": SAC, "ppo": PPO, "dqn": DQN}


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Pendulum-v1", help="any Gymnasium env id")
    parser.add_argument("--algo", choices=sorted(ALGOS), default="sac")
    parser.add_argument("--steps", type=int, default=6000, help="steps on the env, all told")
    parser.add_argument("--train-steps", type=int, default=200, help="training episode length")
    parser.add_argument("--explore-steps", type=int, default=100, help="exploration length")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    safety = end_zone_safety() if args.env == "airsled/AirSled-v0" else None  # paper §3.1
    env = PseudoEpisodic(gym.make(args.env), args.train_steps, args.explore_steps, safety=safety)
    model = ALGOS[args.algo]("MlpPolicy", env, seed=args.seed, device="cpu",
                             **({"learning_rate": 1e-3} if args.algo == "sac" else {}))  # fmt: skip
    tic = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=PseudoEpisodicCallback())
    seconds = time.perf_counter() - tic

    evaluation = Monitor(gym.make(args.env))  # an ordinary instance, from its standard starts
    evaluation.reset(seed=args.seed + 1000)
    mean, std = evaluate_policy(model, evaluation, n_eval_episodes=args.eval_episodes)
    print(
        f"{args.algo.upper()} on {args.env}: {env.total_steps} steps on the system "
        f"({env.exploration_steps} exploring), {env.interventions} interventions, "
        f"{seconds:.1f} s; deployed policy {mean:.1f} ± {std:.1f}"
    )
    return {
        "return": float(mean),
        "interventions": float(env.interventions),
        "exploration_steps": float(env.exploration_steps),
        "total_steps": float(env.total_steps),
    }


if __name__ == "__main__":
    main()
