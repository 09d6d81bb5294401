"""LQR on the model linearised at the target, through the same estimator (docs/control.md).

At the target x* the model is a double integrator in the net acceleration u (thrust - G; the
wires push only near the ends, not at x* = 0.6 m), discretised exactly over one step dt
(eq. 10-11). Under one step of latency the pending acceleration is a third state::

    no latency:  s = (x - x*, v),       A = [[1, dt], [0, 1]],  B = (dt²/2, dt)
    latency:     s = (x - x*, v, u_p),  A = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 0]],  B = (0, 0, 1)

The cost is the reward's, Σ (x - x*)², plus ρ u² to keep the command inside what the
propeller can give (u in [-G, a(100) - G]). K = (R + BᵀPB)⁻¹ BᵀPA with P from scipy's
``solve_discrete_are`` (scipy is already a dependency; python-control's ``dlqr`` solves the
same equation through the same routine). u = -K s is sent as the motor value whose mean
acceleration is nearest (:func:`airsled.control.laws.nearest_action`). ρ is the one number a
control engineer tunes: scipy's bounded scalar search on log10 ρ maximises the mean combined
control-test reward on the model (as :mod:`airsled.control.pid` tunes its gains).
"""

from __future__ import annotations

import time

import numpy as np

from airsled.control import laws
from airsled.control.controller import Controller
from airsled.control.estimator import ACCEL_STD_FLOOR, MeasurementModel, measurement_model
from airsled.control.pid import TUNE_SEEDS, tuning_score
from airsled.params import RigProfile

__all__ = ["LOG_RHO_BOUNDS", "linearised_model", "lqr_gain", "lqr_controller", "plan_lqr"]

LOG_RHO_BOUNDS = (-6.0, 2.0)  # log10 of the input weight ρ (s^4: m^2 per (m/s^2)^2)


def linearised_model(profile: RigProfile) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the model at the target, with the pending acceleration as a state under
    latency (module docstring)."""
    h = profile.dt
    a2 = np.array([[1.0, h], [0.0, 1.0]])
    b2 = np.array([[0.5 * h * h], [h]])
    if profile.model == "realistic" and profile.latency_steps == 1:
        a = np.zeros((3, 3))
        a[:2, :2] = a2
        a[:2, 2:] = b2
        b = np.array([[0.0], [0.0], [1.0]])
        return a, b
    return a2, b2


def lqr_gain(profile: RigProfile, rho: float) -> np.ndarray:
    """K of the discrete LQR with Q = diag(1, 0, ...) and R = ρ (scipy's DARE)."""
    from scipy.linalg import solve_discrete_are

    a, b = linearised_model(profile)
    q = np.zeros((a.shape[0], a.shape[0]))
    q[0, 0] = 1.0
    r = np.array([[float(rho)]])
    p = solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a).ravel()


def lqr_controller(profile: RigProfile, rho: float, measurement: MeasurementModel) -> Controller:
    """The LQR controller of input weight ρ on ``profile``'s estimator."""
    k = lqr_gain(profile, rho)
    gains = np.zeros(3)
    gains[: k.size] = k
    c = Controller("lqr", profile, laws.LAW_LQR, gains, measurement)
    c.info.update(rho=float(rho), gain=k.tolist())
    return c


def plan_lqr(
    profile: RigProfile,
    *,
    measurement: MeasurementModel | None = None,
    accel_std_floor: float = ACCEL_STD_FLOOR,
    seeds: tuple[int, ...] = TUNE_SEEDS,
    rho: float | None = None,
) -> Controller:
    """LQR on the linearised model, ρ tuned on simulated control tests (unless given)."""
    from scipy.optimize import minimize_scalar

    start = time.perf_counter()
    m = measurement if measurement is not None else measurement_model(profile, accel_std_floor)
    if rho is None:
        res = minimize_scalar(
            lambda lr: -tuning_score(lqr_controller(profile, 10.0**lr, m), profile, seeds),
            bounds=LOG_RHO_BOUNDS,
            method="bounded",
            options={"xatol": 0.02},
        )
        rho = 10.0 ** float(res.x)
    c = lqr_controller(profile, rho, m)
    c.info["plan_seconds"] = time.perf_counter() - start
    return c
