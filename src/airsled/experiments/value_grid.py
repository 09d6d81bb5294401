"""The compiled grid of the dynamic programmes: the model's mean step, the (x, v) grid's cells
and bilinear reads, the one-step lookahead. Shared by the ideal model's optimal controller
(:mod:`airsled.experiments.optimal`, docs/optimal.md) and the latency-aware DP of
:mod:`airsled.control` (docs/control.md).

A value table is flat, node (ix, iv) at ix * nv + iv, on a uniform grid x_lo + ix dx,
v_lo + iv dv. The physics is not copied here: every successor comes from
:mod:`airsled.rig.kernels` (``motor_value``, ``mean_thrust``, ``kinematics``, ``track_ends``,
``reward``).
"""

from __future__ import annotations

import math

import numpy as np

from airsled.jit import kernel
from airsled.rig import kernels

__all__ = [
    "argmax",
    "bilinear",
    "cell",
    "mean_accel",
    "mean_step",
    "q_values",
    "successor_tables",
]


@kernel
def mean_accel(p, x, action):
    """The mean net acceleration of ``action`` at x (m/s^2): a(m) - G, plus on the realistic
    model the wires' mean push near the ends (paper §4.1; its variance is noise, not mean)."""
    a = kernels.mean_thrust(p, kernels.motor_value(p, action)) - p.gravity
    if p.realistic == 1:
        a += kernels.wire_weight(p, x) * p.wire_accel
    return a


@kernel
def mean_step(p, x, v, action):
    """Noise-free mean step: eq. 10-11 with :func:`mean_accel`, then the track's ends.

    On the ideal model this is the paper's simulator without its thrust noise; on the realistic
    model it is the plant's mean motion, without the latency and the sensor chain (which the
    controllers of :mod:`airsled.control` handle).
    """
    x2, v2 = kernels.kinematics(x, v, mean_accel(p, x, action), p.dt)
    return kernels.track_ends(p, x2, v2)


@kernel
def cell(z, lo, step, n):
    """Lower node index and weight of the upper node for z on a uniform grid (clamped)."""
    f = (z - lo) / step
    i = int(math.floor(f))
    if i < 0:
        return 0, 0.0
    if i > n - 2:
        return n - 2, 1.0
    return i, f - i


@kernel
def bilinear(table, nv, base, wx, wv):
    """Bilinear interpolation of a flat (ix * nv + iv) table in the cell whose corner is base."""
    return (1.0 - wx) * ((1.0 - wv) * table[base] + wv * table[base + 1]) + wx * (
        (1.0 - wv) * table[base + nv] + wv * table[base + nv + 1]
    )


@kernel
def q_values(p, table, x_lo, dx, nx, v_lo, dv, nv, x, v, out):
    """Q(s, a) = r(x'_a) + V(x'_a, v'_a) for every action, V bilinear in ``table``."""
    for a in range(p.n_actions):
        x2, v2 = mean_step(p, x, v, a)
        ix, wx = cell(x2, x_lo, dx, nx)
        iv, wv = cell(v2, v_lo, dv, nv)
        out[a] = kernels.reward(p, x2) + bilinear(table, nv, ix * nv + iv, wx, wv)


@kernel
def argmax(q):
    """First maximiser: ties go to the lower motor value."""
    best = 0
    for a in range(1, q.shape[0]):
        if q[a] > q[best]:
            best = a
    return best


@kernel
def successor_tables(p, x_grid, v_grid):
    """For every node and action: the exact reward and the interpolation cell of the successor.

    The dynamics do not depend on t, so the cells are computed once and every backup is only
    11 bilinear reads per node.
    """
    nx, nv = x_grid.shape[0], v_grid.shape[0]
    dx, dv = x_grid[1] - x_grid[0], v_grid[1] - v_grid[0]
    n_nodes = nx * nv
    rewards = np.empty((n_nodes, p.n_actions))
    base = np.empty((n_nodes, p.n_actions), dtype=np.int64)
    wx = np.empty((n_nodes, p.n_actions))
    wv = np.empty((n_nodes, p.n_actions))
    for ix in range(nx):
        for iv in range(nv):
            i = ix * nv + iv
            for a in range(p.n_actions):
                x2, v2 = mean_step(p, x_grid[ix], v_grid[iv], a)
                jx, fx = cell(x2, x_grid[0], dx, nx)
                jv, fv = cell(v2, v_grid[0], dv, nv)
                rewards[i, a] = kernels.reward(p, x2)
                base[i, a] = jx * nv + jv
                wx[i, a] = fx
                wv[i, a] = fv
    return rewards, base, wx, wv
