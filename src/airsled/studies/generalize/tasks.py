"""The tasks of the generalisation study: each environment's schedule, budget and learners.

Every number here is a named field with its unit and the reason for its value. The budgets
were sized by pilot runs so that the learners learn within them (docs/generalize.md,
"Budgets"); the SB3 hyper-parameters start from rl-baselines3-zoo's tuned ones for the task
where it has them, with smaller networks so that the study fits its hour on two cores.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

__all__ = ["TASKS", "Task", "generic_task", "task_for"]

AIRSLED_ID = "airsled/AirSled-v0"


@dataclass(frozen=True)
class Task:
    """One environment of the study."""

    env_id: str
    #: steps of a training episode (the env's own episode length, so that oracle resets are
    #: the env's standard episodic task)
    train_steps: int
    #: steps of an exploration episode (half a training episode, as the paper's 200 of 400)
    explore_steps: int
    #: steps on the env per run, training and exploration together (the interaction budget)
    budget: int
    #: the deployed policy is evaluated every this many steps on the env (EARL's K)
    eval_every: int
    #: evaluation episodes from the env's standard start distribution at each checkpoint
    eval_episodes: int
    quick_budget: int
    quick_eval_every: int
    #: the safety override of exploration episodes: "end-zone" (the air sled's, paper §3.1)
    safety: str | None = None
    #: the learners of the full study on this task (those that fit and learn within budget)
    learners: tuple[str, ...] = ()
    #: the learners of --quick, where they differ: every family of learner that the task can
    #: take, so that CI runs the machinery of each (--quick checks machinery, not results)
    quick_learners: tuple[str, ...] = ()
    #: keyword arguments of each SB3 learner's constructor on this task
    sb3: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: every-k-th training episode is a test episode (paper §3.3: 2 = episodes 0, 4, 8, ...)
    test_every: int = 2
    #: CPU seconds of one run of each learner at ``budget``, evaluation included: the mean
    #: over the runs of the full study in docs/generalize/ (2026-12-25, the 2-core machine,
    #: both cores busy with the study; docs/performance.md, "The study's time"): what the
    #: estimate printed before a study starts is made of
    cpu_s: dict[str, float] = field(default_factory=dict)
    note: str = ""

    def replace(self, **changes: Any) -> Task:
        return replace(self, **changes)


_SMALL = {"net_arch": [64, 64]}
#: the paper's three linear learners (paper §2.1, eq. 1-9), where the spaces fit
LINEAR = ("linear-a2c", "linear-a2c-lambda", "linear-ppo")


def _linear_cpu(a2c: float, a2c_lambda: float, ppo: float) -> dict[str, float]:
    """The three linear learners' CPU seconds per run (A2C's mean holds most of the kernels'
    loading, since a process's first run loads them)."""
    return dict(zip(LINEAR, (a2c, a2c_lambda, ppo), strict=True))


TASKS: dict[str, Task] = {
    AIRSLED_ID: Task(
        AIRSLED_ID,
        train_steps=400,  # paper §3.3
        explore_steps=200,  # paper §3.1
        budget=10_000,
        eval_every=1_000,
        eval_episodes=2,  # one fixed start (rest at x = 0); thrust noise only
        quick_budget=800,
        quick_eval_every=400,
        safety="end-zone",
        quick_learners=("ppo", "dqn", *LINEAR),
        # the paper's task with the paper's learners, and SB3's two that take its spaces
        learners=(*LINEAR, "ppo", "dqn"),
        cpu_s={"ppo": 10.5, "dqn": 7.6, **_linear_cpu(3.0, 0.58, 0.67)},
        sb3={
            # examples/sb3_ppo.py's settings for short runs
            "ppo": {"n_steps": 512, "batch_size": 64, "gamma": 0.98, "learning_rate": 2e-3},
            "dqn": {
                "learning_rate": 1e-3,
                "buffer_size": 50_000,
                "learning_starts": 400,
                "batch_size": 64,
                "gamma": 0.98,
                "train_freq": 4,
                "target_update_interval": 400,
                "exploration_fraction": 0.3,
                "exploration_final_eps": 0.05,
                "policy_kwargs": _SMALL,
            },
        },
        note="the paper's task (paper §3.3): hold the sled at x* = 0.6 m from rest at x = 0",
    ),
    "Pendulum-v1": Task(
        "Pendulum-v1",
        train_steps=200,
        explore_steps=100,
        # the pilots' oracle went from -1351 to -152 by 3,600 steps and the scheme with
        # exploration updates to -234 by 3,000 (docs/generalize.md, "Budgets"): 5,000 steps
        # hold SAC's whole rise
        budget=5_000,
        eval_every=250,
        eval_episodes=4,
        quick_budget=400,
        quick_eval_every=200,
        learners=("sac",),
        cpu_s={"sac": 29.7},
        sb3={
            # zoo: SAC on Pendulum-v1 with learning rate 1e-3; smaller networks and batches
            "sac": {
                "learning_rate": 1e-3,
                "learning_starts": 200,
                "batch_size": 128,
                "policy_kwargs": _SMALL,
            },
        },
        note="swing up and hold; no terminal state, random start angle",
    ),
    "MountainCar-v0": Task(
        "MountainCar-v0",
        train_steps=200,
        explore_steps=100,
        budget=15_000,
        eval_every=1_500,
        eval_episodes=3,
        quick_budget=800,
        quick_eval_every=400,
        # DQN needs about 10^5 steps here (the zoo trains 1.2e5) and learned nothing at 15,000
        # or 30,000 in the pilots (docs/generalize.md, "Budgets"): at the grid's equal budget
        # the rule can say "not learned" of it, and that is measured, not assumed
        learners=(*LINEAR, "dqn"),
        cpu_s={"dqn": 10.6, **_linear_cpu(1.27, 0.30, 0.29)},
        quick_learners=LINEAR,
        sb3={
            # zoo: DQN on MountainCar-v0, with 64-unit layers
            "dqn": {
                "learning_rate": 4e-3,
                "buffer_size": 10_000,
                "learning_starts": 1_000,
                "batch_size": 128,
                "gamma": 0.98,
                "target_update_interval": 600,
                "train_freq": 16,
                "gradient_steps": 8,
                "exploration_fraction": 0.2,
                "exploration_final_eps": 0.07,
                "policy_kwargs": _SMALL,
            },
        },
        note="reach the flag: a terminal state, so every success is an intervention",
    ),
    "Acrobot-v1": Task(
        "Acrobot-v1",
        train_steps=500,
        explore_steps=250,
        budget=15_000,
        eval_every=1_500,
        eval_episodes=3,
        quick_budget=1_000,
        quick_eval_every=500,
        # DQN: as on MountainCar-v0, needs about 10^5 steps. No linear learner learned in the
        # pilots either (A2C, A2C(λ), PPO at 15,000 steps, A2C at 60,000): they are in the
        # grid all the same, so that "not learned" is measured, not assumed
        learners=(*LINEAR, "dqn"),
        quick_learners=LINEAR,
        cpu_s={"dqn": 18.9, **_linear_cpu(3.03, 2.09, 3.05)},
        sb3={
            # zoo: DQN on Acrobot-v1, with 64-unit layers
            "dqn": {
                "learning_rate": 6.3e-4,
                "buffer_size": 50_000,
                "learning_starts": 0,
                "batch_size": 128,
                "gamma": 0.99,
                "target_update_interval": 250,
                "train_freq": 4,
                "gradient_steps": 2,  # zoo: -1 (4 per 4 steps); half, to fit the hour
                "exploration_fraction": 0.12,
                "exploration_final_eps": 0.1,
                "policy_kwargs": _SMALL,
            },
        },
        note="swing the tip above the bar: a terminal state, so every success is an intervention",
    ),
}


def generic_task(env_id: str, max_episode_steps: int | None) -> Task:
    """Settings for an env the study does not know: episodes of the env's own length (200 when
    it has none), exploration of half that, a budget of 50 episodes, SB3's defaults."""
    train = int(max_episode_steps or 200)
    explore = max(train // 2, 1)
    budget = 50 * train
    return Task(
        env_id,
        train_steps=train,
        explore_steps=explore,
        budget=budget,
        eval_every=max(budget // 10, 1),
        eval_episodes=3,
        quick_budget=4 * train,
        quick_eval_every=2 * train,
        note="not one of the study's tasks: generic settings (docs/generalize.md)",
    )


def task_for(env_id: str, max_episode_steps: int | None = None) -> Task:
    """The study's settings for ``env_id`` (known tasks), or :func:`generic_task`."""
    return TASKS.get(env_id) or generic_task(env_id, max_episode_steps)
