"""What one trial of ``airsled tune`` measures: a configuration trained on the trial's seeds.

A trial trains every (algorithm, variant) of the study's configuration on every search seed,
in lockstep: episode e of every run, then episode e + 1. After every ``report_every``-th test
episode the objective *so far* is reported (the curve up to that episode, or the control test of
the policy at that point) and the pruner may stop the trial. One number per variant comes out,
aggregated over the seeds (the median by default), then over the variants (their mean by
default).

Objectives (each per seed, then aggregated):

``max-avg``  the max avg. reward of Table 2: the largest value of the seed-aggregated curve of
             test returns (with the mean it is the paper's measure exactly)
``final``    the mean of the last :data:`airsled.metrics.FINAL_K` (5) test returns
``auc``      the mean of all test returns (the area under the learning curve per test)
``control``  the combined control-test reward (x0 = 0.2 m plus 1.0 m, paper §5) of the final
             greedy policy

No Optuna here: :func:`evaluate` takes a ``report(step, value) -> prune?`` callback.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from airsled.config import RunConfig
from airsled.experiments.control import control_test_policy
from airsled.experiments.runner import RunSpec, check_finite, grid, make_run
from airsled.metrics import FINAL_K

__all__ = [
    "OBJECTIVES",
    "AGGREGATES",
    "ACROSS",
    "Settings",
    "TrialResult",
    "Pruned",
    "Stopped",
    "Diverged",
    "evaluate",
    "variant_value",
]

OBJECTIVES = ("max-avg", "final", "control", "auc")
AGGREGATES: dict[str, Callable[..., Any]] = {"median": np.median, "mean": np.mean, "min": np.min}
ACROSS: dict[str, Callable[..., Any]] = {"mean": np.mean, "min": np.min, "median": np.median}
#: Test episodes between two reports to the pruner (every 5th test = every 20 episodes).
REPORT_EVERY = 5


class Pruned(Exception):
    """The pruner stopped the trial at ``step`` (a test-episode index)."""

    def __init__(self, step: int) -> None:
        super().__init__(f"pruned at test episode {step}")
        self.step = step


class Diverged(Pruned):
    """The learner's weights blew up (a kernel divided by zero or overflowed, or a return or a
    weight is not finite): the configuration is unusable, and the trial ends as pruned at
    ``step`` with the reason, never as complete."""

    def __init__(self, step: int, why: str) -> None:
        Exception.__init__(self, f"diverged at episode {step}: {why}")
        self.step = step


class Stopped(Exception):
    """The worker was asked to stop (Ctrl-C); the trial is incomplete."""


@dataclass(frozen=True)
class Settings:
    """How a trial is scored."""

    objective: str = "max-avg"
    aggregate: str = "median"  # over seeds
    across: str = "mean"  # over variants
    report_every: int = REPORT_EVERY

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("objective", self.objective, OBJECTIVES),
            ("aggregate", self.aggregate, tuple(AGGREGATES)),
            ("across", self.across, tuple(ACROSS)),
        ):
            if value not in allowed:
                raise ValueError(f"unknown {name} {value!r}; choose from {', '.join(allowed)}")
        if self.report_every < 1:
            raise ValueError(f"report_every must be >= 1, got {self.report_every}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "objective": self.objective,
            "aggregate": self.aggregate,
            "across": self.across,
            "report_every": self.report_every,
        }


@dataclass
class TrialResult:
    """A finished trial: its value, and each variant's value and per-seed values."""

    value: float
    variants: dict[str, float]
    seeds: dict[str, list[float]]
    steps: int  # agent-steps simulated


def per_seed(
    objective: str, returns: np.ndarray, control: np.ndarray | None = None
) -> np.ndarray | None:
    """Each seed's number for ``final``, ``auc`` and ``control`` (None for ``max-avg``, which
    aggregates the curve first)."""
    if objective == "final":
        k = max(1, min(FINAL_K, returns.shape[1]))
        return returns[:, -k:].mean(axis=1)
    if objective == "auc":
        return returns.mean(axis=1)
    if objective == "control":
        return control
    return None


def variant_value(
    objective: str,
    aggregate: str,
    returns: np.ndarray,
    control: np.ndarray | None = None,
) -> float:
    """One variant's score from its test returns, shape (n_seeds, n_tests so far), and (for
    ``control``) each seed's combined control-test reward."""
    agg = AGGREGATES[aggregate]
    if objective == "max-avg":
        return float(np.max(agg(returns, axis=0)))
    values = per_seed(objective, returns, control)
    return float(agg(values))


def _control(runs: list[Any], config: RunConfig) -> np.ndarray:
    order = config.agent.fourier_order
    return np.array([control_test_policy(r.learner, config.rig, order)["combined"] for r in runs])


def evaluate(
    config: RunConfig,
    settings: Settings,
    report: Callable[[int, float], bool] | None = None,
    stop: threading.Event | None = None,
    on_episode: Callable[[RunSpec, Any], None] | None = None,
) -> TrialResult:
    """Train ``config``'s grid on its seeds in lockstep and score it.

    ``report(step, value)`` is called after every ``settings.report_every``-th test episode
    but the last (``step`` = the test-episode index, ``value`` = the objective so far); when
    it returns True the trial raises :class:`Pruned`. ``stop`` set → :class:`Stopped`.
    ``on_episode(spec, record)`` sees every finished episode of every run (``--tensorboard``).
    """
    specs = grid(config)
    runs = {spec: make_run(config, spec) for spec in specs}
    by_variant: dict[tuple[str, str], list[RunSpec]] = {}
    for spec in specs:
        by_variant.setdefault((spec.algo, spec.variant), []).append(spec)
    scheme = config.scheme
    n_tests = len(scheme.test_episodes)
    last_test = scheme.test_episodes[-1]
    steps = 0

    def score(final: bool) -> tuple[float, dict[str, float], dict[str, list[float]]]:
        values: dict[str, float] = {}
        seeds: dict[str, list[float]] = {}
        for (algo, variant), vspecs in by_variant.items():
            vruns = [runs[s] for s in vspecs]
            returns = np.array([r.test_returns() for r in vruns])
            control = _control(vruns, config) if settings.objective == "control" else None
            key = f"{algo}/{variant}"
            values[key] = variant_value(settings.objective, settings.aggregate, returns, control)
            if final:
                ps = per_seed(settings.objective, returns, control)
                if ps is None:  # max-avg: each seed's own best test return
                    ps = returns.max(axis=1)
                seeds[key] = [float(v) for v in ps]
        total = float(ACROSS[settings.across](list(values.values())))
        return total, values, seeds

    for e in range(scheme.n_episodes):
        if stop is not None and stop.is_set():
            raise Stopped("stopped")
        for spec in specs:
            try:
                rec = runs[spec].run_episode()
            except (ZeroDivisionError, FloatingPointError, OverflowError) as exc:
                raise Diverged(e, f"{spec.label}: {type(exc).__name__}") from None
            if on_episode is not None:
                on_episode(spec, rec)
            # the weights too: with a huge α they overflow while the returns stay finite for a
            # while, and such a trial must never complete (nor be chosen as the best)
            why = check_finite(runs[spec], rec)
            if why:
                raise Diverged(e, f"{spec.label}: {why}")
            steps += rec.steps
        if scheme.episode_kind(e) != "test" or e == last_test:
            continue
        k = e // scheme.test_every
        if report is not None and (k + 1) % settings.report_every == 0 and k + 1 < n_tests:
            value, _, _ = score(final=False)
            if report(k, value):
                raise Pruned(k)
    value, values, seeds = score(final=True)
    return TrialResult(value, values, seeds, steps)
