"""The compiled control laws and the controller step they share (docs/control.md).

A controller is a state estimator (:mod:`airsled.control.estimator`) and a control law acting
on its estimate. Every law acts on the state at the time its action *takes effect*: under one
step of latency (the realistic model) the action chosen now is applied during the next step,
after the pending one, so the laws see the estimate pushed one step through the model with the
pending action (the DP and PID) or the estimate and the pending action together (LQR's
augmented state). The three laws:

* ``LAW_DP``: one-step lookahead on the value table of :mod:`airsled.control.planner`;
* ``LAW_PID``: u = Kp e + Ki ∫e dt - Kd v (m/s^2), e = x* - x, the integral clamped;
* ``LAW_LQR``: u = -K (x - x*, v, u_pending) (m/s^2), K from the Riccati equation.

PID and LQR command a net acceleration; it becomes a motor value through the model's mean
thrust curve: the action whose mean acceleration at x (thrust - G + the wires' push) is nearest.
"""

from __future__ import annotations

import numpy as np

from airsled.control.estimator import ESTIMATE_SIZE, filter_step, reset_estimate
from airsled.experiments.value_grid import argmax, mean_accel, mean_step, q_values
from airsled.jit import kernel
from airsled.rig import kernels

LAW_DP, LAW_PID, LAW_LQR = 0, 1, 2
LAW_NAMES = ("dp", "pid", "lqr")

# Slots of the controller state vector (after the ESTIMATE_SIZE slots of the estimate)
APPLIED = ESTIMATE_SIZE  # the action the rig applies during the step now running
PENDING = ESTIMATE_SIZE + 1  # under latency: the action sent last, applied during the next step
STEP = ESTIMATE_SIZE + 2  # steps since reset
INTEGRAL = ESTIMATE_SIZE + 3  # PID: ∫(x* - x) dt (m s)
FRESH = ESTIMATE_SIZE + 4  # 1 until the first act after reset (its measurement is the reset's)
STATE_SIZE = ESTIMATE_SIZE + 5

# Slots of the gains vector
PID_KP, PID_KI, PID_KD, PID_IMAX = 0, 1, 2, 3
LQR_KX, LQR_KV, LQR_KU = 0, 1, 2


@kernel
def has_latency(p):
    """Whether an action takes effect one step late on this model."""
    return p.realistic == 1 and p.latency_steps == 1


@kernel
def nearest_action(p, x, accel):
    """The action whose mean net acceleration at x is nearest to ``accel`` (ties: lower)."""
    best, err = 0, np.inf
    for a in range(p.n_actions):
        e = abs(mean_accel(p, x, a) - accel)
        if e < err:
            best, err = a, e
    return best


@kernel
def dp_action(p, table, x_lo, dx, nx, v_lo, dv, nv, x, v):
    """argmax_a r(x'_a) + V(x'_a, v'_a), V bilinear in one row of the value table."""
    q = np.empty(p.n_actions)
    q_values(p, table, x_lo, dx, nx, v_lo, dv, nv, x, v, q)
    return argmax(q)


@kernel
def pid_action(p, gains, ctrl, x, v):
    """PID on the position error; the integral is clamped to ±gains[PID_IMAX] (anti-windup)."""
    e = p.target - x
    integral = ctrl[INTEGRAL] + e * p.dt
    limit = gains[PID_IMAX]
    integral = min(max(integral, -limit), limit)
    ctrl[INTEGRAL] = integral
    u = gains[PID_KP] * e + gains[PID_KI] * integral - gains[PID_KD] * v
    return nearest_action(p, x, u)


@kernel
def lqr_action(p, gains, x, v, pending, latent):
    """State feedback on (x - x*, v) and, under latency, the pending acceleration."""
    u = -gains[LQR_KX] * (x - p.target) - gains[LQR_KV] * v
    if latent:
        u -= gains[LQR_KU] * (mean_accel(p, p.target, pending))
    return nearest_action(p, x, u)


@kernel
def controller_reset(p, m, ctrl, z_x, z_v, pending):
    """Start from the measurement (z_x, z_v); ``pending`` is the action the rig holds."""
    reset_estimate(p, m, ctrl[:ESTIMATE_SIZE], z_x, z_v)
    ctrl[APPLIED] = pending
    ctrl[PENDING] = pending
    ctrl[STEP] = 0.0
    ctrl[INTEGRAL] = 0.0
    ctrl[FRESH] = 1.0


@kernel
def controller_act(p, m, law, gains, tables, x_lo, dx, nx, v_lo, dv, nv, ctrl, z_x, z_v):
    """One control step: filter the measurement taken after the last step, then act."""
    est = ctrl[:ESTIMATE_SIZE]
    if ctrl[FRESH] == 0.0:
        filter_step(p, m, est, int(ctrl[APPLIED]), z_x, z_v)
    ctrl[FRESH] = 0.0
    x, v = est[0], est[1]
    latent = has_latency(p)
    pending = int(ctrl[PENDING])
    yx, yv = x, v
    if latent:  # the state when the action chosen now takes effect
        yx, yv = mean_step(p, x, v, pending)
    t = int(ctrl[STEP])
    if law == LAW_DP:
        row = 0
        if tables.shape[0] > 1:  # time-indexed: the table of the step the action starts
            row = min(t + 1 + int(latent), tables.shape[0] - 1)
        a = dp_action(p, tables[row], x_lo, dx, nx, v_lo, dv, nv, yx, yv)
    elif law == LAW_PID:
        a = pid_action(p, gains, ctrl, yx, yv)
    else:
        a = lqr_action(p, gains, x, v, pending, latent)
    if latent:
        ctrl[APPLIED] = pending
        ctrl[PENDING] = a
    else:
        ctrl[APPLIED] = a
    ctrl[STEP] = t + 1
    return a


@kernel
def control_rollout(
    rp, rig_state, rng, p, m, law, gains, tables, x_lo, dx, nx, v_lo, dv, nv, ctrl, xs, actions
):
    """The control test's loop (as ``scheme.greedy_rollout``): act on the measurement, step
    the rig, reward the measured position (paper §3.1). ``xs[k]``: measured x after step k.
    The controller must be reset on the rig's measurement before the call."""
    z_x, z_v = rig_state[kernels.X_MEAS], rig_state[kernels.V_MEAS]
    total = 0.0
    for k in range(xs.shape[0]):
        a = controller_act(p, m, law, gains, tables, x_lo, dx, nx, v_lo, dv, nv, ctrl, z_x, z_v)
        z_x, z_v = kernels.step(rig_state, rp, a, rng)
        total += kernels.reward(rp, z_x)
        xs[k] = z_x
        actions[k] = a
    return total
