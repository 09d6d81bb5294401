"""One run of the generalisation study: a learner, a condition, a seed, a budget of steps.

The four conditions (docs/generalize.md), all at the same budget of steps on the env:

- ``oracle``: episodic training with a real reset before every episode (what only a simulator
  allows; every reset after the first is an intervention);
- ``reset-free``: one continuing episode, cut into training episodes by truncation only;
- ``scheme``: the pseudo-episodic scheme (paper §3.1), the learner ignoring the exploration
  transitions (the paper's base variants; for SB3, the exploration re-seeds the start only);
- ``scheme-updates``: the scheme with exploration updates (experience replay, paper §3.2; for
  SB3's off-policy algorithms the exploration transitions go into the replay buffer and carry
  gradient steps).

The measures follow EARL (Sharma et al. 2021): the deployed (greedy) policy evaluated every
``eval_every`` steps from the env's standard start distribution on a separate evaluation
instance, and the area under that curve; the continuing average reward over every step the
system took; the paper's in-place test episodes; interventions.

:func:`train_one` is a plain function of a :class:`RunSpec` that returns plain data, so that a
process pool or a Ray cluster runs it alike and gets the same numbers.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from airsled.studies.generalize.options import CONDITIONS

__all__ = [
    "CONDITIONS",
    "CONDITION_LABELS",
    "RunSpec",
    "area_under_curve",
    "make_training_env",
    "train_one",
]

CONDITION_LABELS = {
    "oracle": "oracle resets",
    "reset-free": "reset-free",
    "scheme": "pseudo-episodic",
    "scheme-updates": "pseudo-episodic + exploration updates",
}
#: the evaluation instance's starts: seed EVAL_SEED_BASE + 1000·seed + episode, the same for
#: every condition and checkpoint of a seed (common random numbers)
EVAL_SEED_BASE = 1_000_000


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, as plain values (it travels to worker processes)."""

    env_id: str
    learner: str
    condition: str
    seed: int
    budget: int
    eval_every: int
    eval_episodes: int
    train_steps: int
    explore_steps: int
    test_every: int
    safety: str | None
    hyper: tuple[tuple[str, Any], ...] = ()

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.env_id, self.learner, self.condition, self.seed)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hyper"] = dict(self.hyper)
        return d


def checkpoints(budget: int, every: int) -> list[int]:
    """The evaluation points 0, K, 2K, ..., and the budget itself."""
    points = list(range(0, budget, every))
    if points[-1] != budget:
        points.append(budget)
    return points


def area_under_curve(steps: list[int] | np.ndarray, values: list[float] | np.ndarray) -> float:
    """The trapezoid area under an evaluation curve over its steps, divided by the steps it
    spans: the deployed policy's mean return over training (EARL's deployed-policy AUC)."""
    x = np.asarray(steps, dtype=float)
    y = np.asarray(values, dtype=float)
    if x.size < 2 or x[-1] == x[0]:
        return float(y.mean()) if y.size else math.nan
    return float(np.trapezoid(y, x) / (x[-1] - x[0]))


def _make_env(env_id: str) -> Any:
    import gymnasium as gym

    import airsled.env  # noqa: F401  (registers airsled/AirSled-v0)

    return gym.make(env_id)


def _safety(name: str | None) -> Any:
    if name is None:
        return None
    if name == "end-zone":
        from airsled.pseudo_episodic import end_zone_safety

        return end_zone_safety()
    raise ValueError(f"unknown safety override {name!r}; the study knows 'end-zone'")


def make_training_env(spec: RunSpec) -> Any:
    """The training env of ``spec.condition`` (a PseudoEpisodic wrapper in every case)."""
    from airsled.pseudo_episodic import PseudoEpisodic
    from airsled.pseudo_episodic.baselines import OracleResets

    env = _make_env(spec.env_id)
    if spec.condition == "oracle":
        return OracleResets(env, spec.train_steps, test_every=spec.test_every)
    if spec.condition == "reset-free":
        return PseudoEpisodic(env, spec.train_steps, 0, test_every=spec.test_every)
    if spec.condition in ("scheme", "scheme-updates"):
        return PseudoEpisodic(
            env,
            spec.train_steps,
            spec.explore_steps,
            safety=_safety(spec.safety),
            test_every=spec.test_every,
        )
    raise ValueError(f"unknown condition {spec.condition!r}; choose from {', '.join(CONDITIONS)}")


class Evaluator:
    """The deployed policy on a separate instance of the env, from its standard starts, every
    ``eval_every`` steps on the training env (checkpoint k is taken at the first moment the
    training env has taken at least k·K steps)."""

    def __init__(self, spec: RunSpec) -> None:
        self.env = _make_env(spec.env_id)
        self.points = checkpoints(spec.budget, spec.eval_every)
        self.seeds = [EVAL_SEED_BASE + 1000 * spec.seed + j for j in range(spec.eval_episodes)]
        self.steps: list[int] = []  # the steps actually taken at each checkpoint
        self.returns: list[float] = []
        self.next = 0

    def due(self, steps: int) -> bool:
        return self.next < len(self.points) and steps >= self.points[self.next]

    def evaluate(self, act: Callable[[np.ndarray], Any], steps: int) -> None:
        """Evaluate every checkpoint that ``steps`` has passed with the greedy policy ``act``."""
        while self.due(steps):
            total = 0.0
            for s in self.seeds:
                obs, _ = self.env.reset(seed=s)
                done = False
                while not done:
                    obs, r, terminated, truncated, _ = self.env.step(act(obs))
                    total += float(r)
                    done = terminated or truncated
            self.steps.append(int(steps))
            self.returns.append(total / len(self.seeds))
            self.next += 1

    def finish(self, act: Callable[[np.ndarray], Any], steps: int) -> None:
        """Evaluate the checkpoints not yet reached (a run that ended short of its budget,
        e.g. on a rollout boundary) with the final policy."""
        while self.next < len(self.points):
            self.evaluate(act, max(steps, self.points[self.next]))


def _sb3_train(spec: RunSpec, env: Any, evaluator: Evaluator) -> dict[str, Any]:
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from airsled.pseudo_episodic.sb3 import PseudoEpisodicCallback
    from airsled.studies.generalize.learners import LEARNERS

    entry = LEARNERS[spec.learner]
    cls = getattr(sb3, entry.algorithm)
    hyper = copy.deepcopy(dict(spec.hyper))  # SB3 writes into policy_kwargs
    model = cls("MlpPolicy", env, seed=spec.seed, device="cpu", verbose=0, **hyper)

    def act(obs: np.ndarray) -> Any:
        action, _ = model.predict(obs, deterministic=True)
        return action

    class Evaluate(BaseCallback):
        def _on_training_start(self) -> None:
            evaluator.evaluate(act, env.total_steps)

        def _on_step(self) -> bool:
            if evaluator.due(env.total_steps):
                evaluator.evaluate(act, env.total_steps)
            return True

    scheme = PseudoEpisodicCallback(replay=spec.condition == "scheme-updates")
    model.learn(total_timesteps=spec.budget, callback=CallbackList([scheme, Evaluate()]))
    evaluator.finish(act, env.total_steps)
    return {
        "replayed_transitions": scheme.replayed_transitions,
        "exploration_gradient_steps": scheme.exploration_gradient_steps,
    }


def _linear_train(spec: RunSpec, env: Any, evaluator: Evaluator) -> dict[str, Any]:
    import importlib

    from airsled.params import AgentParams
    from airsled.pseudo_episodic.loop import train_learner
    from airsled.studies.generalize.learners import ALPHA_SCALING, LEARNERS, linear_params

    # the paper's learners on any env (the learners' own package; LEARNERS checks it is there)
    make_linear_learner = importlib.import_module("airsled.learners").make_linear_learner
    entry = LEARNERS[spec.learner]
    variant = entry.update_variant if spec.condition == "scheme-updates" else "base"
    learner = make_linear_learner(
        env.observation_space,
        env.action_space,
        entry.algorithm,
        variant,
        params=linear_params(
            int(np.prod(env.observation_space.shape)),
            dict(spec.hyper).get("alpha_scaling", ALPHA_SCALING),
        ),
        rng=np.random.default_rng(spec.seed),
    )

    def on_step(wrapped: Any) -> None:
        if evaluator.due(wrapped.total_steps):
            evaluator.evaluate(learner.greedy, wrapped.total_steps)

    evaluator.evaluate(learner.greedy, 0)
    train_learner(
        learner,
        env,
        spec.budget,
        seed=spec.seed,
        learn_from_exploration=spec.condition == "scheme-updates",
        episode_end=AgentParams().episode_end,  # the paper's reading, as its built-in runs
        on_step=on_step,
    )
    evaluator.finish(learner.greedy, env.total_steps)
    # a weight that went NaN or infinite still acts (the greedy action of NaN preferences is
    # the first), and its returns stay finite: the weights say whether the run diverged
    return {"weights_finite": all(bool(np.isfinite(w).all()) for w in learner.weights().values())}


def train_one(spec: RunSpec) -> dict[str, Any]:
    """Run ``spec``; its results as plain data (JSON-ready). Timing is under ``"timing"``,
    apart from the results, which depend on the spec only."""
    from airsled.studies.generalize.learners import LEARNERS

    wall0, cpu0 = time.perf_counter(), time.process_time()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    entry = LEARNERS[spec.learner]
    if entry.family == "sb3":
        import torch

        torch.set_num_threads(1)  # a small MLP runs fastest on one thread per process
    env = make_training_env(spec)
    evaluator = Evaluator(spec)
    if entry.family == "sb3":
        extra = _sb3_train(spec, env, evaluator)
    else:
        extra = _linear_train(spec, env, evaluator)
    stats = env.stats()
    tests = [e.ret for e in env.episodes if e.kind == "test"]
    steps = max(stats["total_steps"], 1)
    result = {
        **spec.to_dict(),
        "eval_steps": evaluator.points,
        "eval_steps_taken": evaluator.steps,
        "eval_returns": evaluator.returns,
        "auc": area_under_curve(evaluator.points, evaluator.returns),
        "final_eval": evaluator.returns[-1],
        "continuing_avg_reward": stats["total_reward"] / steps,
        "test_returns": tests,
        **stats,
        **extra,
    }
    env.close()
    evaluator.env.close()
    result["timing"] = {
        "wall_s": time.perf_counter() - wall0,
        "cpu_s": time.process_time() - cpu0,
    }
    return result
