"""The model the fit predicts with: the rig kernels' own physics, without their noise.

:func:`predict_windows` runs :mod:`airsled.rig.kernels`' eq. 10-11, thrust curve
(``mean_thrust``), wires (``wire_weight``) and end rule (``track_ends``) for many windows at
once, with the values being fitted in the kernel parameters. The sensor chain is its delay: the
measurement after a step is the mean of the positions the sled had ``delay - spread`` and
``delay + spread`` seconds before the step's end (a two-point quadrature of the readings the
chain averages, :func:`~airsled.identify.data.chain_delay`), each through eq. 10 from the start
of the step it fell in and the end rule, as the kernels' sensor sees the sled inside a step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airsled.identify.data import Structure
from airsled.jit import kernel
from airsled.params import RigKernelParams, RigProfile
from airsled.rig import kernels as rk

__all__ = [
    "GLOBALS",
    "Physics",
    "kernel_params",
    "predict_windows",
    "predict_windows_jac",
    "simulate",
]

STOP, BOUNCE, CLIP = 0, 1, 2  # params.TRACK_ENDS
#: the continuous values of Physics in the order of the sensitivities' first six columns (the
#: last two are the window's start x and v)
GLOBALS = ("thrust_a_max", "thrust_tau", "gravity", "wire_accel", "wire_zone", "restitution")
N_SENS = len(GLOBALS) + 2


@dataclass(frozen=True)
class Physics:
    """The values the fit estimates (units as in :class:`~airsled.params.RigProfile`).

    ``restitution`` is the end's e: the profile's ``rig_restitution`` on the realistic model,
    ``restitution`` on the ideal one. ``latency`` (steps) is the actuation latency.
    """

    thrust_a_max: float
    thrust_tau: float
    gravity: float
    wire_accel: float
    wire_zone: float
    restitution: float
    latency: int


def kernel_params(base: RigKernelParams, phys: Physics) -> RigKernelParams:
    """The base profile's kernel parameters with the fitted values put in."""
    return base._replace(
        thrust_a_max=float(phys.thrust_a_max),
        thrust_tau=float(phys.thrust_tau),
        gravity=float(phys.gravity),
        wire_accel=float(phys.wire_accel),
        wire_zone=float(phys.wire_zone),
        restitution=float(phys.restitution),
        latency_steps=int(phys.latency),
    )


def base_kernel_params(profile: RigProfile) -> RigKernelParams:
    return profile.kernel_params()


@kernel
def predict_windows(p, latency, x0, v0, actions, lead, back, h, seen, x_end, v_end):
    """Windows from (x0, v0) under ``actions`` (W, lead + K + 1; the first is the action before
    the window): the measurements after steps lead ... lead + K - 1 into ``seen`` (W, K), the
    state after step K - 1 into ``x_end``, ``v_end``. The measurement after step i is the mean
    over the nodes j of the position ``h[j]`` into step i - ``back[j]`` (the chain's delay),
    eq. 10 and the end rule."""
    n_windows, n_act = actions.shape
    n_steps = n_act - 1
    k = n_steps - lead
    xs = np.empty(n_steps)
    vs = np.empty(n_steps)
    acc = np.empty(n_steps)
    for w in range(n_windows):
        x = x0[w]
        v = v0[w]
        for t in range(n_steps):
            applied = actions[w, t + 1 - latency]
            a = rk.mean_thrust(p, rk.motor_value(p, applied)) - p.gravity
            if p.realistic == 1:
                a += p.wire_accel * rk.wire_weight(p, x)
            xs[t] = x
            vs[t] = v
            acc[t] = a
            x2, v2 = rk.kinematics(x, v, a, p.dt)
            x, v = rk.track_ends(p, x2, v2)
            if t == k - 1:
                x_end[w] = x
                v_end[w] = v
        for i in range(lead, n_steps):
            total = 0.0
            for j in range(back.size):
                r = i - back[j]
                xm, vm = rk.kinematics(xs[r], vs[r], acc[r], h[j])
                xm, vm = rk.track_ends(p, xm, vm)
                total += xm
            seen[w, i - lead] = total / back.size


@kernel
def _ends_sens(p, x, v, dx, dv):
    """``rk.track_ends`` and its derivatives: updates the sensitivities ``dx``, ``dv`` (of x
    and v to the values in GLOBALS order, then the start state) in place; returns (x, v)."""
    length = p.track_length
    e = p.restitution
    if p.track_ends == 0:  # stop: x held at the end, the velocity into it set to 0
        if x < 0.0 or x > length:
            dx[:] = 0.0
            if (x < 0.0 and v < 0.0) or (x > length and v > 0.0):
                dv[:] = 0.0
        return rk.hold_in_track(p, x, v)
    v_before_limit = v
    if p.track_ends == 1:  # bounce: reflected and scaled by e
        over = 0.0
        if x < 0.0:
            over = x
        elif x > length:
            over = x - length
        if over != 0.0:
            inside = (-e * x < length) if x < 0.0 else (length - e * over > 0.0)
            if inside:
                for j in range(dx.size):
                    dx[j] = -e * dx[j]
                dx[5] -= over
            else:
                dx[:] = 0.0
            if (x < 0.0 and v < 0.0) or (x > length and v > 0.0):
                for j in range(dv.size):
                    dv[j] = -e * dv[j]
                dv[5] -= v
                v_before_limit = -e * v
        x2, v2 = rk.bounce(p, x, v)
    else:  # clip: x held at the end, the velocity kept
        if x < 0.0 or x > length:
            dx[:] = 0.0
        x2, v2 = rk.clip_to_track(p, x, v)
    if abs(v_before_limit) > p.speed_limit:
        dv[:] = 0.0
    return x2, v2


@kernel
def predict_windows_jac(
    p, latency, x0, v0, actions, lead, back, h, seen, x_end, v_end, dseen, dx_end, dv_end
):
    """:func:`predict_windows` and the derivatives of its outputs (forward sensitivities, the
    chain rule through every step): ``dseen`` (W, K, 8), ``dx_end``, ``dv_end`` (W, 8) to the
    values in GLOBALS order and the window's start x and v."""
    n_windows, n_act = actions.shape
    n_steps = n_act - 1
    k = n_steps - lead
    ns = dseen.shape[2]
    xs = np.empty(n_steps)
    vs = np.empty(n_steps)
    acc = np.empty(n_steps)
    dxs = np.empty((n_steps, ns))
    dvs = np.empty((n_steps, ns))
    das = np.empty((n_steps, ns))
    dx = np.empty(ns)
    dv = np.empty(ns)
    da = np.empty(ns)
    dsum = np.empty(ns)
    length = p.track_length
    zone = p.wire_zone
    for w in range(n_windows):
        x = x0[w]
        v = v0[w]
        dx[:] = 0.0
        dv[:] = 0.0
        dx[6] = 1.0
        dv[7] = 1.0
        for t in range(n_steps):
            applied = actions[w, t + 1 - latency]
            m = rk.motor_value(p, applied)
            ex = np.exp(-m / p.thrust_tau)
            a = p.thrust_a_max * (1.0 - ex) - p.gravity
            da[:] = 0.0
            da[0] = 1.0 - ex
            da[1] = -p.thrust_a_max * ex * m / (p.thrust_tau * p.thrust_tau)
            da[2] = -1.0
            if p.realistic == 1:
                wgt = rk.wire_weight(p, x)
                a += p.wire_accel * wgt
                da[3] = wgt
                if x < zone:
                    da[4] = p.wire_accel * x / (zone * zone)
                    for j in range(ns):
                        da[j] -= p.wire_accel / zone * dx[j]
                elif x > length - zone:
                    da[4] = -p.wire_accel * (length - x) / (zone * zone)
                    for j in range(ns):
                        da[j] -= p.wire_accel / zone * dx[j]
            xs[t] = x
            vs[t] = v
            acc[t] = a
            dt = p.dt
            for j in range(ns):
                dxs[t, j] = dx[j]
                dvs[t, j] = dv[j]
                das[t, j] = da[j]
                dx[j] = dx[j] + dv[j] * dt + 0.5 * da[j] * dt * dt
                dv[j] = dv[j] + da[j] * dt
            x2, v2 = rk.kinematics(x, v, a, dt)
            x, v = _ends_sens(p, x2, v2, dx, dv)
            if t == k - 1:
                x_end[w] = x
                v_end[w] = v
                for j in range(ns):
                    dx_end[w, j] = dx[j]
                    dv_end[w, j] = dv[j]
        for i in range(lead, n_steps):
            total = 0.0
            dsum[:] = 0.0
            for q in range(back.size):
                r = i - back[q]
                hq = h[q]
                for j in range(ns):
                    dx[j] = dxs[r, j] + dvs[r, j] * hq + 0.5 * das[r, j] * hq * hq
                    dv[j] = dvs[r, j] + das[r, j] * hq
                xm, vm = rk.kinematics(xs[r], vs[r], acc[r], hq)
                xm, vm = _ends_sens(p, xm, vm, dx, dv)
                total += xm
                for j in range(ns):
                    dsum[j] += dx[j]
            seen[w, i - lead] = total / back.size
            for j in range(ns):
                dseen[w, i - lead, j] = dsum[j] / back.size


def simulate(
    phys: Physics,
    s: Structure,
    base: RigKernelParams,
    x0: np.ndarray,
    v0: np.ndarray,
    actions: np.ndarray,
    lead: int,
    derivatives: bool = False,
) -> tuple[np.ndarray, ...]:
    """Predicted measurements (W, K) and end states of windows starting at (``x0``, ``v0``);
    with ``derivatives``, also their sensitivities (see :func:`predict_windows_jac`)."""
    n = actions.shape[0]
    k = actions.shape[1] - 1 - lead
    ages = (
        np.array([s.delay - s.spread, s.delay + s.spread]) if s.spread > 0 else np.array([s.delay])
    )
    ages = np.maximum(ages, 0.0)
    back = np.floor(ages / s.dt + 1e-12).astype(np.int64)
    if back.max() > lead:
        raise ValueError(f"a delay of {ages.max()} s needs lead >= {back.max()} steps, got {lead}")
    h = (back + 1) * s.dt - ages
    seen = np.empty((n, k))
    x_end = np.empty(n)
    v_end = np.empty(n)
    latency = int(phys.latency) if s.realistic else 0
    args = (
        kernel_params(base, phys),
        latency,
        np.ascontiguousarray(x0, dtype=np.float64),
        np.ascontiguousarray(v0, dtype=np.float64),
        np.ascontiguousarray(actions, dtype=np.int64),
        lead,
        back,
        h,
        seen,
        x_end,
        v_end,
    )
    if not derivatives:
        predict_windows(*args)
        return seen, x_end, v_end
    dseen = np.empty((n, k, N_SENS))
    dx_end = np.empty((n, N_SENS))
    dv_end = np.empty((n, N_SENS))
    predict_windows_jac(*args, dseen, dx_end, dv_end)
    return seen, x_end, v_end, dseen, dx_end, dv_end
