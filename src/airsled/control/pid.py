"""PID on the model's state estimate, gains tuned on simulated control tests of the model.

The law (:func:`airsled.control.laws.pid_action`) acts on the estimate pushed through the
latency (the state when its action takes effect)::

    u = Kp e + Ki ∫e dt - Kd v,   e = x* - x,   ∫e dt clamped to ±I_max   (m/s^2)

and sends the motor value whose mean acceleration is nearest to u (the model's thrust curve,
less G, plus the wires' push: a feed-forward of the model's known forces). The derivative acts
on the estimated velocity, not on a difference of measured positions.

Tuning: a control engineer with a model tunes on simulations of it. The four numbers (Kp, Ki,
Kd, I_max) are found by scipy's differential evolution (gradient-free: the reward of 11 discrete
motor values is piecewise constant in the gains) over log-scaled bounds, maximising the mean
combined control-test reward (paper §5, Fig. 6) on the model itself over :data:`TUNE_SEEDS`,
noise streams apart from the seeds the controllers are measured on.
"""

from __future__ import annotations

import math
import time

import numpy as np

from airsled.control import laws
from airsled.control.controller import Controller, control_test
from airsled.control.estimator import ACCEL_STD_FLOOR, MeasurementModel, measurement_model
from airsled.params import RigProfile

__all__ = ["PID_BOUNDS", "TUNE_SEEDS", "pid_controller", "tune_pid", "tuning_score"]

TUNE_SEEDS = (1000, 1001, 1002)  # noise streams of the tuning runs (measured: seeds 0-29)
# log10 bounds of (Kp 1/s^2, Ki 1/s^3, Kd 1/s, I_max m s): wide enough for every model tried
PID_BOUNDS = ((-1.0, 2.0), (-3.0, 2.0), (-1.5, 1.5), (-3.0, 0.0))
DE_SEED = 0  # differential evolution's own random stream
DE_MAXITER = 25  # generations (project choice: the score stops improving by then, docs/control.md)
DE_POPSIZE = 8  # members per parameter


def pid_controller(
    profile: RigProfile, gains: tuple[float, float, float, float], measurement: MeasurementModel
) -> Controller:
    """A PID controller with the given (Kp, Ki, Kd, I_max) on ``profile``'s estimator."""
    return Controller("pid", profile, laws.LAW_PID, np.array(gains, dtype=float), measurement)


def tuning_score(
    controller: Controller, profile: RigProfile, seeds: tuple[int, ...] = TUNE_SEEDS
) -> float:
    """Mean combined control-test reward of ``controller`` on ``profile`` over ``seeds``."""
    return float(control_test(controller, profile, seeds).combined.mean())


def tune_pid(
    profile: RigProfile,
    *,
    measurement: MeasurementModel | None = None,
    accel_std_floor: float = ACCEL_STD_FLOOR,
    seeds: tuple[int, ...] = TUNE_SEEDS,
    maxiter: int = DE_MAXITER,
) -> Controller:
    """PID gains tuned on simulated control tests of the model ``profile`` (module docstring)."""
    from scipy.optimize import differential_evolution

    start = time.perf_counter()
    m = measurement if measurement is not None else measurement_model(profile, accel_std_floor)

    def cost(log_gains: np.ndarray) -> float:
        gains = tuple(10.0 ** np.asarray(log_gains))
        return -tuning_score(pid_controller(profile, gains, m), profile, seeds)

    res = differential_evolution(
        cost, PID_BOUNDS, maxiter=maxiter, popsize=DE_POPSIZE, seed=DE_SEED, polish=False,
        tol=1e-6,
    )  # fmt: skip
    gains = tuple(float(g) for g in 10.0**res.x)
    c = pid_controller(profile, gains, m)
    c.info.update(
        kp=gains[0], ki=gains[1], kd=gains[2], i_max=gains[3], tuning_score=-float(res.fun),
        evaluations=int(res.nfev), plan_seconds=time.perf_counter() - start,
        natural_frequency=math.sqrt(gains[0]),
    )  # fmt: skip
    return c
