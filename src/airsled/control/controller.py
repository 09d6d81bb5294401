"""A controller acting on what the rig measures, and the paper's control test on it.

:class:`Controller` is a state estimator on a model (:mod:`airsled.control.estimator`) and a
control law (:mod:`airsled.control.laws`), with its state: the estimate, the pending action,
the step count and the PID integral. It is stateful (``reset`` at an episode's start, then
``act`` once a step), picklable, and :meth:`Controller.fresh` gives a copy with its own state
that shares the plan. :func:`control_test` runs controllers on the paper's control test
(§5, Fig. 6) exactly as :func:`airsled.scheme.run_control_test` runs a learned policy: a
simulated rig placed at rest at x0 with the noise stream ``seed``, 400 steps, the summed reward
of the *measured* position.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airsled.control import laws
from airsled.control.estimator import MeasurementModel
from airsled.experiments.control import CONTROL_STARTS, CONTROL_STEPS
from airsled.params import RigKernelParams, RigProfile

__all__ = ["ControlTestResult", "Controller", "control_test", "control_run"]

NO_TABLE = np.zeros((1, 4))  # the value table of a law that has none
NO_GRID = (0.0, 1.0, 2, 0.0, 1.0, 2)


@dataclass(eq=False)
class Controller:
    """A control law on a model's state estimate; acts on measured observations.

    ``profile`` is the model the controller was planned on (not necessarily the rig it runs
    on). ``reset(obs, pending)`` starts an episode from the measured (x, v); ``pending`` is the
    action the rig holds (0, motor off, after a placement). ``act(obs)`` takes the measurement
    made after the previous action's step (the first call after ``reset`` takes the reset's)
    and returns the action index to send; :meth:`sent` records another action sent instead.
    """

    name: str
    profile: RigProfile
    law: int
    gains: np.ndarray
    measurement: MeasurementModel
    tables: np.ndarray = field(default_factory=lambda: NO_TABLE)
    grid: tuple[float, float, int, float, float, int] = NO_GRID
    info: dict[str, Any] = field(default_factory=dict)  # how it was planned / tuned
    state: np.ndarray = field(default_factory=lambda: np.zeros(laws.STATE_SIZE))

    def __post_init__(self) -> None:
        self.gains = np.ascontiguousarray(self.gains, dtype=np.float64)
        self.tables = np.ascontiguousarray(self.tables, dtype=np.float64)
        self.kernel_params: RigKernelParams = self.profile.kernel_params()

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        d.pop("kernel_params", None)
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        self.kernel_params = self.profile.kernel_params()

    def fresh(self) -> Controller:
        """A copy with its own state, sharing the plan (the value table is not copied)."""
        return dataclasses.replace(self, state=np.zeros(laws.STATE_SIZE), info=dict(self.info))

    @property
    def estimate(self) -> tuple[float, float]:
        """The estimated (x, v) now."""
        return float(self.state[0]), float(self.state[1])

    def reset(self, obs: Sequence[float], pending: int = 0) -> None:
        laws.controller_reset(
            self.kernel_params, self.measurement, self.state, float(obs[0]), float(obs[1]),
            int(pending),
        )  # fmt: skip

    def sent(self, action: int) -> None:
        """Record that ``action``, not the one :meth:`act` returned, was sent this step (a safety
        override, paper §3.1), so that the estimate predicts with what the rig applies."""
        slot = laws.PENDING if laws.has_latency(self.kernel_params) else laws.APPLIED
        self.state[slot] = int(action)

    def act(self, obs: Sequence[float]) -> int:
        return int(
            laws.controller_act(
                self.kernel_params, self.measurement, self.law, self.gains, self.tables,
                *self.grid, self.state, float(obs[0]), float(obs[1]),
            )
        )  # fmt: skip


def control_run(
    controller: Controller, profile: RigProfile, x0: float, seed: int, steps: int = CONTROL_STEPS
) -> tuple[float, np.ndarray, np.ndarray]:
    """One start of the control test: (summed reward, measured x after each step, actions).

    The rig is built as :func:`airsled.scheme.run_control_test` builds it. ``controller`` is
    reset on the rig's first measurement with the rig's pending action (0).
    """
    from airsled.rig.simulated import SimulatedRig

    if profile.n_actions != controller.profile.n_actions:
        raise ValueError("the rig and the controller's model must have the same actions")
    rig = SimulatedRig(profile, np.random.default_rng(seed), start_x=x0)
    c = controller
    c.reset(rig.observe(), pending=0)
    xs, actions = np.empty(steps), np.empty(steps, dtype=np.int64)
    total = laws.control_rollout(
        rig.kernel_params, rig.state, rig.rng, c.kernel_params, c.measurement, c.law, c.gains,
        c.tables, *c.grid, c.state, xs, actions,
    )  # fmt: skip
    return float(total), xs, actions


@dataclass(frozen=True)
class ControlTestResult:
    """The control test over noise seeds: combined reward per seed and its summary."""

    seeds: tuple[int, ...]
    rewards: dict[str, np.ndarray]  # "x0=0.2" -> reward per seed
    settling: dict[str, list[float | None]]
    combined: np.ndarray  # per seed

    @property
    def median(self) -> float:
        return float(np.median(self.combined))

    def median_ci(self) -> tuple[float, float]:
        """95 % bootstrap CI of the median over seeds (airsled.metrics.bootstrap_statistic)."""
        from airsled.metrics import bootstrap_statistic

        _, lo, hi = bootstrap_statistic(
            self.combined, np.median, batched=lambda b: np.median(b, axis=1)
        )
        return lo, hi

    def summary(self) -> dict[str, Any]:
        lo, hi = self.median_ci()
        return {
            "median": self.median,
            "ci": [lo, hi],
            "min": float(self.combined.min()),
            "max": float(self.combined.max()),
            "mean": float(self.combined.mean()),
            **{f"median_{k}": float(np.median(v)) for k, v in self.rewards.items()},
            "n_seeds": len(self.seeds),
        }


def control_test(
    controller_factory: Callable[[], Controller] | Controller,
    profile: RigProfile,
    seeds: Sequence[int],
    steps: int = CONTROL_STEPS,
) -> ControlTestResult:
    """The paper's control test (§5, Fig. 6) of a controller on the rig ``profile``, per seed.

    ``controller_factory()`` gives the controller of each run (a :class:`Controller` is taken
    as its own factory through :meth:`Controller.fresh`). Seed s drives the rig noise as the
    learners' control test's seed does (experiments/control.py uses seed 0).
    """
    from airsled.metrics import settling_time

    if isinstance(controller_factory, Controller):
        factory = controller_factory.fresh
    else:
        factory = controller_factory
    seeds = tuple(int(s) for s in seeds)
    rewards: dict[str, np.ndarray] = {}
    settling: dict[str, list[float | None]] = {}
    for x0 in CONTROL_STARTS:
        key = f"x0={x0:.1f}"
        rewards[key] = np.empty(len(seeds))
        settling[key] = []
        for i, seed in enumerate(seeds):
            total, xs, _ = control_run(factory(), profile, x0, seed, steps)
            rewards[key][i] = total
            settling[key].append(settling_time(xs, profile.target, profile.dt))
    combined = sum(rewards.values())
    return ControlTestResult(seeds, rewards, settling, np.asarray(combined, dtype=float))
