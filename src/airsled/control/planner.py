"""The latency-aware DP controller planned on a model, and the realistic model's ceiling.

A :class:`~airsled.params.RigProfile` (the default one, or one ``airsled identify`` fitted) is
a model; :func:`plan_controller` turns it into a :class:`~airsled.control.controller.Controller`
that acts on what the rig measures.

Latency (the realistic model: an action takes effect one step late). The state is then
(x, v, p), p the pending action, and the reward of the coming step depends on p alone::

    V_t(x, v, p) = r(f(x, v, p)) + max_a V_{t+1}(f(x, v, p), a)

With G_t(y) = max_a V_t(y, a) this is G_t(y) = max_p [r(f(y, p)) + G_{t+1}(f(y, p))]: the
Bellman recursion of the 2-D problem without latency (:func:`airsled.experiments.optimal.solve`
on the model's mean step). So the 3-D DP is solved *exactly* by the 2-D one, and its policy at
(x, v, p) is the 2-D lookahead at the predicted state f(x, v, p) one step later; the test
suite checks this against the brute-force best of every action sequence under latency. The
controller predicts from its Kalman estimate (:mod:`airsled.control.estimator`), not from the
late, noisy measurement: a one-step prediction from the measured state makes the DP worse
(docs/control.md).

Time. The control test has 400 steps; by default the controller looks ahead on one table, the
value with :data:`STATIONARY_STEPS_TO_GO` steps to go (the finite-horizon policy far from its
end), so it acts the same at every step of an episode of any length, its plan is 0.5 MB and it
solves in 120 backups instead of 399; ``time_indexed=True`` keeps every step's table of
the horizon (186 MB for 400 steps).
"""

from __future__ import annotations

import time
from typing import Any

import numba as nb
import numpy as np

from airsled.control import laws
from airsled.control.controller import Controller, ControlTestResult, control_test
from airsled.control.estimator import ACCEL_STD_FLOOR, MeasurementModel, measurement_model
from airsled.experiments import optimal
from airsled.experiments.value_grid import bilinear, successor_tables
from airsled.jit import kernel
from airsled.params import RigProfile

__all__ = [
    "CONTROLLER_KINDS",
    "REALISTIC_CEILING_SEEDS",
    "STATIONARY_STEPS_TO_GO",
    "plan_controller",
    "plan_dp",
    "realistic_ceiling",
    "value_table",
]

CONTROLLER_KINDS = ("dp", "pid", "lqr")
REALISTIC_CEILING_SEEDS = tuple(range(30))  # noise seeds of the realistic ceiling (docs/control.md)
# steps to go of the stationary plan's value: 6 s, over three times the optimum's settling time
# (1.7 s, docs/optimal.md); 80 to 399 give the same actions on the control test (docs/control.md)
STATIONARY_STEPS_TO_GO = 120


@kernel(parallel=True, nogil=False)
def _value_iteration(rewards, base, wx, wv, nv, steps, cur, nxt):
    """``steps`` Bellman backups from V = nxt (0); leaves V with ``steps`` steps to go in nxt."""
    n_nodes, n_actions = rewards.shape
    for _ in range(steps):
        for i in nb.prange(n_nodes):
            best = -np.inf
            for a in range(n_actions):
                q = rewards[i, a] + bilinear(nxt, nv, base[i, a], wx[i, a], wv[i, a])
                if q > best:
                    best = q
            cur[i] = best
        nxt[:] = cur


def value_table(
    profile: RigProfile,
    nx: int = optimal.DEFAULT_NX,
    nv: int = optimal.DEFAULT_NV,
    steps_to_go: int = optimal.CONTROL_TEST_STEPS - 1,
    v_range: float | None = None,
) -> tuple[np.ndarray, tuple[float, float, int, float, float, int]]:
    """The value V with ``steps_to_go`` steps left on the model's mean step, flat (1, nx·nv),
    and its grid (x_lo, dx, nx, v_lo, dv, nv); only two tables are held while it is solved.
    ``v_range`` as in :func:`airsled.experiments.optimal.solve`."""
    if nx < 2 or nv < 2 or steps_to_go < 0:
        raise ValueError(f"need nx, nv >= 2 and steps_to_go >= 0, got {nx}, {nv}, {steps_to_go}")
    if v_range is None:
        v_range = optimal.SPEED_MARGIN * optimal.reachable_speed(profile)
    x_grid = np.linspace(0.0, profile.track_length, nx)
    v_grid = np.linspace(-v_range, v_range, nv)
    rewards, base, wx, wv = successor_tables(profile.kernel_params(), x_grid, v_grid)
    cur, nxt = np.zeros(nx * nv), np.zeros(nx * nv)
    # one backup per call: the kernel holds the GIL (its parallel loop must not run in two
    # threads at once), and a plan made in a thread beside a rig's 20 Hz loop (the plan
    # variant, docs/model_based.md) must let that loop in between backups (10-30 ms each)
    for _ in range(steps_to_go):
        _value_iteration(rewards, base, wx, wv, nv, 1, cur, nxt)
    grid = (0.0, float(x_grid[1] - x_grid[0]), nx, -v_range, float(v_grid[1] - v_grid[0]), nv)
    return nxt.reshape(1, -1), grid


def plan_dp(
    profile: RigProfile,
    *,
    nx: int = optimal.DEFAULT_NX,
    nv: int = optimal.DEFAULT_NV,
    time_indexed: bool = False,
    horizon: int = optimal.CONTROL_TEST_STEPS,
    v_range: float | None = None,
    measurement: MeasurementModel | None = None,
    accel_std_floor: float = ACCEL_STD_FLOOR,
) -> Controller:
    """The latency-aware DP controller of ``profile`` (module docstring), with its estimator.

    ``horizon``: the steps of the episode the plan is for (the control test's 400); the
    stationary plan looks ahead on the value with min(horizon - 1,
    :data:`STATIONARY_STEPS_TO_GO`) steps to go, the time-indexed one on the value of the step
    its action starts. ``v_range`` as in
    :func:`airsled.experiments.optimal.solve`; ``measurement`` replaces the fitted estimator.
    """
    start = time.perf_counter()
    cpu = time.process_time()
    m = measurement if measurement is not None else measurement_model(profile, accel_std_floor)
    fitted = time.perf_counter()
    if time_indexed:
        policy = optimal.solve(profile, nx=nx, nv=nv, horizon=horizon, v_range=v_range)
        tables = policy.values.reshape(policy.horizon + 1, -1)
        grid = policy._grid_args()
    else:
        steps_to_go = min(horizon - 1, STATIONARY_STEPS_TO_GO)
        tables, grid = value_table(profile, nx, nv, steps_to_go, v_range)
    done = time.perf_counter()
    info = {
        "nx": nx,
        "nv": nv,
        "horizon": horizon,
        "time_indexed": time_indexed,
        "cpu_seconds": time.process_time() - cpu,
        "estimator_seconds": fitted - start,
        "solve_seconds": done - fitted,
        "plan_seconds": done - start,
    }
    return Controller("dp", profile, laws.LAW_DP, np.zeros(1), m, tables, grid, info)


def plan_controller(profile: RigProfile, kind: str = "dp", **options: Any) -> Controller:
    """A controller of ``kind`` (dp, pid or lqr) planned on the model ``profile``.

    dp: :func:`plan_dp`; pid: :func:`airsled.control.pid.tune_pid`; lqr:
    :func:`airsled.control.lqr.plan_lqr` (both tuned on simulated control tests of the model).
    ``options`` go to that function.
    """
    if kind == "dp":
        return plan_dp(profile, **options)
    if kind == "pid":
        from airsled.control.pid import tune_pid

        return tune_pid(profile, **options)
    if kind == "lqr":
        from airsled.control.lqr import plan_lqr

        return plan_lqr(profile, **options)
    raise ValueError(f"kind must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")


def realistic_ceiling(
    profile: RigProfile | None = None,
    seeds: tuple[int, ...] = REALISTIC_CEILING_SEEDS,
    controller: Controller | None = None,
) -> tuple[float, ControlTestResult]:
    """The realistic model's honest ceiling: (median combined reward, the control tests).

    The latency-aware DP planned on the realistic model's *true* mean dynamics, acting through
    its real sensor chain with the Kalman estimator, on the control test (paper §5, Fig. 6)
    over the noise ``seeds``. The ideal model's ceiling (-5.16, docs/optimal.md) has no latency,
    sensor or wires to contend with; a ratio to a ceiling on the realistic model uses this one.
    """
    profile = profile or RigProfile(model="realistic")
    if profile.model != "realistic":
        raise ValueError(
            "realistic_ceiling is the realistic model's ceiling; the ideal model's is "
            "airsled.experiments.optimal.control_test_ceiling"
        )
    controller = controller or plan_dp(profile)
    result = control_test(controller, profile, seeds)
    return result.median, result
