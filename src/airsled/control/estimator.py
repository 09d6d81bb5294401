"""The state estimator of the controllers: a Kalman filter on the rig model (docs/control.md).

On the ``realistic`` model the host does not see the sled's state. It sees a position that is
the mean of the newest ``pair_average × host_average`` ADC samples of an IR sensor that
refreshes every ``sensor_period`` (paper §4.1), so it is *late* (by about 35 ms on the default
rig) and noisy (5-15 mm, growing with the distance as V(d) = k/d + V0 flattens), and a velocity
that is the difference of two such positions over one step: late and about 0.15 m/s noisy. The
filter fuses that position with the model's prediction given the actions sent.

Model (state s = (x, v), one step dt, the action ``applied`` during the step known)::

    predict   s⁻ = f(s, applied)                       the profile's mean step (eq. 10-11,
                                                       thrust curve, wires' push, padded ends)
              P⁻ = F P Fᵀ + q Γ Γᵀ,  F = [[1, dt], [0, 1]],  Γ = (dt²/2, dt)
    measure   z = x - lag · v + accel_coef · a + bias + e,   e ~ N(0, R(x, v))
              R = sensor_var · (x + offset)⁴ + speed_var · v² + position_var
    update    the Kalman gain K = P⁻ Hᵀ / (H P⁻ Hᵀ + R),  H = (1, -lag)

``q`` is the variance of the acceleration the model does not predict: the thrust noise of the
applied motor value (paper §3.3), the wires' variance in their zones (paper §4.1), and a floor
:data:`ACCEL_STD_FLOOR` for the model's own error. The measurement model is not derived by
hand from the sensor chain's timing: :func:`fit_measurement` runs the profile's own chain on a
simulated trajectory and fits ``lag``, ``accel_coef`` and ``bias`` by least squares and the
three variance terms by non-negative least squares on the squared residuals, so it follows any
profile (an identified one included). The position noise's std grows as (x + offset)² because
the sensor's slope k/d² falls with the distance d; the speed term is the sensor's refresh
jitter (a sample's age varies with the 38 ms period against the 50 ms step).

On the ``ideal`` model the measurement is the true state and the estimate is the measurement.
With ``velocity_estimate = "true"`` the measured velocity is a second, exact channel.

Why not filterpy (the maintained Kalman library)? Its filters are Python objects whose
``predict`` is the linear F x + B u; here the prediction is the model's nonlinear mean step (the
thrust curve, the wires, the ends), and the filter runs inside compiled control loops: PID and
LQR are tuned on thousands of simulated control tests, 400 filter steps each. So the filter is
the two-state textbook recursion, written as numba kernels; the test suite checks its gain
against the steady state of scipy's ``solve_discrete_are`` (the filter's Riccati equation).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from airsled.experiments.value_grid import mean_accel, mean_step
from airsled.jit import kernel
from airsled.params import RigProfile
from airsled.rig import kernels

__all__ = [
    "ACCEL_STD_FLOOR",
    "ESTIMATE_SIZE",
    "FIT_SEED",
    "FIT_STEPS",
    "VARIANCE_FLOOR",
    "MeasurementModel",
    "filter_step",
    "fit_measurement",
    "measurement_model",
    "reset_estimate",
]

# m/s^2, project choice: the model's error the filter allows for; 0.05 keeps the true model's
# score and halves the cost of a 3 % thrust/gravity error against 0.02 (docs/control.md)
ACCEL_STD_FLOOR = 0.05
FIT_STEPS = 6000  # steps of the simulated trajectory the measurement model is fitted on (5 min)
FIT_SEED = 1_000_000  # its noise stream: apart from the control tests' seeds (0, 1, ...)
FIT_HOLD = 40  # steps each goal of the fit's trajectory is held (2 s)
FIT_EXPLORE = 0.25  # share of its steps with a random action
FIT_KP, FIT_KD = 40.0, 25.0  # its PD law, action indices per m and per m/s
VARIANCE_FLOOR = 1e-10  # m^2: keeps the innovation variance positive on a noise-free chain

# Slots of the estimate vector
EST_X, EST_V, EST_PXX, EST_PXV, EST_PVV = 0, 1, 2, 3, 4
ESTIMATE_SIZE = 5


class MeasurementModel(NamedTuple):
    """How the measured state relates to the model's true state (numba-friendly).

    ``exact = 1``: the measurement is the state (the ideal model). Otherwise the measured
    position is z = x - lag·v + accel_coef·a + bias with variance
    sensor_var·(x + offset)⁴ + speed_var·v² + position_var; ``velocity_measured = 1`` when the
    measured velocity is the true one (``velocity_estimate = "true"``) with variance
    ``velocity_var``. ``accel_var_floor`` is :data:`ACCEL_STD_FLOOR` squared (or another floor).
    """

    exact: int
    lag: float  # s
    accel_coef: float  # s^2
    bias: float  # m
    sensor_var: float  # m^2 per m^4 of (x + offset)^4
    speed_var: float  # s^2 (m^2 per (m/s)^2)
    position_var: float  # m^2
    offset: float  # m, the sensor offset of the profile
    velocity_measured: int
    velocity_var: float  # (m/s)^2
    accel_var_floor: float  # (m/s^2)^2


@kernel
def _fit_run(p, state, rng, goals, explore, random_actions, hover, xs, vs, accs, zs, zvs):
    """The fit's trajectory: a PD law (in action indices) on the true state toward
    goals[k // FIT_HOLD], or random_actions[k] where explore[k]."""
    applied = 0
    for k in range(xs.shape[0]):
        x, v = state[kernels.X], state[kernels.V]
        if explore[k]:
            action = random_actions[k]
        else:
            u = round(hover + FIT_KP * (goals[k // FIT_HOLD] - x) - FIT_KD * v)
            action = int(min(max(u, 0), p.n_actions - 1))
        # the acceleration of the step simulated: the pending action under latency
        now = applied if (p.realistic == 1 and p.latency_steps == 1) else action
        accs[k] = mean_accel(p, x, now)
        zs[k], zvs[k] = kernels.step(state, p, action, rng)
        applied = action
        xs[k], vs[k] = state[kernels.X], state[kernels.V]


def fit_measurement(
    profile: RigProfile,
    steps: int = FIT_STEPS,
    seed: int = FIT_SEED,
    accel_std_floor: float = ACCEL_STD_FLOOR,
) -> MeasurementModel:
    """Fit the measurement model of ``profile``'s sensor chain on a simulated trajectory.

    The profile's realistic model is run for ``steps`` steps under a PD law on its true state
    toward targets redrawn every :data:`FIT_HOLD` steps, with a random action in
    :data:`FIT_EXPLORE` of the steps (so the fit sees the speeds and accelerations of control).
    The position residual z - x is regressed on (v, a, 1), the squared residuals on
    ((x + offset)⁴, v², 1) with non-negative weights.
    """
    from scipy.optimize import nnls

    if profile.model != "realistic":
        return measurement_model(profile, accel_std_floor)
    rng = np.random.default_rng(seed)
    p = profile.kernel_params()
    state = kernels.new_state()
    kernels.place(state, p, profile.target, 0.0)
    hover = float(
        np.argmin([abs(profile.thrust(m) - profile.gravity) for m in profile.motor_values])
    )
    xs, vs, accs, zs, zvs = (np.empty(steps) for _ in range(5))
    goals = rng.uniform(0.15, profile.track_length - 0.15, size=steps // FIT_HOLD + 1)
    explore = rng.random(steps) < FIT_EXPLORE
    random_actions = rng.integers(0, profile.n_actions, size=steps)
    _fit_run(p, state, rng, goals, explore, random_actions, hover, xs, vs, accs, zs, zvs)
    design = np.column_stack([vs, accs, np.ones(steps)])
    coef, *_ = np.linalg.lstsq(design, zs - xs, rcond=None)
    resid = zs - xs - design @ coef
    noise_design = np.column_stack([(xs + profile.sensor_offset) ** 4, vs**2, np.ones(steps)])
    variances, _ = nnls(noise_design, resid**2)
    velocity_measured = int(profile.velocity_estimate == "true")
    velocity_var = float(np.mean((zvs - vs) ** 2)) if velocity_measured else 0.0
    return MeasurementModel(
        exact=0,
        lag=float(-coef[0]),
        accel_coef=float(coef[1]),
        bias=float(coef[2]),
        sensor_var=float(variances[0]),
        speed_var=float(variances[1]),
        position_var=float(variances[2]),
        offset=float(profile.sensor_offset),
        velocity_measured=velocity_measured,
        velocity_var=velocity_var,
        accel_var_floor=float(accel_std_floor) ** 2,
    )


def measurement_model(
    profile: RigProfile, accel_std_floor: float = ACCEL_STD_FLOOR
) -> MeasurementModel:
    """The measurement model of ``profile``: exact on the ideal model, else fitted
    (:func:`fit_measurement`)."""
    if profile.model == "realistic":
        return fit_measurement(profile, accel_std_floor=accel_std_floor)
    return MeasurementModel(
        exact=1, lag=0.0, accel_coef=0.0, bias=0.0, sensor_var=0.0, speed_var=0.0,
        position_var=0.0, offset=float(profile.sensor_offset), velocity_measured=1,
        velocity_var=0.0, accel_var_floor=float(accel_std_floor) ** 2,
    )  # fmt: skip


# --------------------------------------------------------------------------------------
# Compiled filter
# --------------------------------------------------------------------------------------
@kernel
def position_variance(m, x, v):
    """R(x, v): the variance of the measured position about its mean (m^2)."""
    d = x + m.offset
    return m.sensor_var * d * d * d * d + m.speed_var * v * v + m.position_var + VARIANCE_FLOOR


@kernel
def accel_variance(p, m, x, applied):
    """q: the variance of the acceleration the mean step does not predict ((m/s^2)^2)."""
    q = m.accel_var_floor
    if p.thrust_noise != 2 and kernels.motor_value(p, applied) > 0.0:
        n = max(1, int(round(p.dt * p.thrust_sample_rate)))
        s = p.thrust_noise_std / math.sqrt(n) / p.mass  # the mean of n samples (paper §3.3)
        q += s * s
    if p.realistic == 1:
        w = abs(kernels.wire_weight(p, x)) * p.wire_accel_std
        q += w * w
    return q


@kernel
def reset_estimate(p, m, est, z_x, z_v):
    """Start the estimate from one measurement: x from z, v from the measured velocity with the
    variance of a difference of two positions (2R/dt²)."""
    if m.exact == 1:
        est[EST_X], est[EST_V] = z_x, z_v
        est[EST_PXX] = est[EST_PXV] = est[EST_PVV] = 0.0
        return
    r = position_variance(m, z_x, z_v)
    est[EST_X] = z_x + m.lag * z_v - m.bias
    est[EST_V] = z_v
    est[EST_PXX] = r
    est[EST_PXV] = 0.0
    if m.velocity_measured == 1:
        est[EST_PVV] = m.velocity_var + VARIANCE_FLOOR
    else:
        est[EST_PVV] = 2.0 * r / (p.dt * p.dt)


@kernel
def filter_step(p, m, est, applied, z_x, z_v):
    """One predict (the step with ``applied``) and update (with the measurement at its end)."""
    if m.exact == 1:
        est[EST_X], est[EST_V] = z_x, z_v
        return
    x, v = est[EST_X], est[EST_V]
    a = mean_accel(p, x, applied)
    q = accel_variance(p, m, x, applied)
    x, v = mean_step(p, x, v, applied)
    h = p.dt
    pxx, pxv, pvv = est[EST_PXX], est[EST_PXV], est[EST_PVV]
    pxx, pxv, pvv = (
        pxx + 2.0 * h * pxv + h * h * pvv + 0.25 * q * h**4,
        pxv + h * pvv + 0.5 * q * h**3,
        pvv + q * h * h,
    )
    # position channel, H = (1, -lag)
    lag = m.lag
    phx = pxx - lag * pxv
    phv = pxv - lag * pvv
    s = phx - lag * phv + position_variance(m, x, v)
    kx, kv = phx / s, phv / s
    innovation = z_x - (x - lag * v + m.accel_coef * a + m.bias)
    x += kx * innovation
    v += kv * innovation
    pxx -= kx * kx * s
    pxv -= kx * kv * s
    pvv -= kv * kv * s
    if m.velocity_measured == 1:  # H = (0, 1)
        s = pvv + m.velocity_var + VARIANCE_FLOOR
        kx, kv = pxv / s, pvv / s
        innovation = z_v - v
        x += kx * innovation
        v += kv * innovation
        pxx -= kx * kx * s
        pxv -= kx * kv * s
        pvv -= kv * kv * s
    est[EST_X], est[EST_V] = x, v
    est[EST_PXX], est[EST_PXV], est[EST_PVV] = pxx, pxv, pvv
