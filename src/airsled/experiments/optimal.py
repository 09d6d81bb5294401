"""The optimal controller of the ``ideal`` rig model: the ceiling a learned policy is measured by.

The paper's control test (§5, Fig. 6) runs a greedy policy for 400 steps (20 s) from rest at
x = 0.2 m and x = 1.0 m and sums the rewards r = -(x' - x*)^2. For the noise-free ``ideal``
model that sum has a best possible value, and this module computes it by finite-horizon dynamic
programming, so that a report can state a learned controller's reward as a ratio of the optimal.

Problem (paper §3.3). State s = (x, v); 11 motor values; one step is eq. 10-11 with the *mean*
thrust a(m) of the profile's thrust curve, followed by the padded ends. The physics is not
copied here: every successor comes from :mod:`airsled.rig.kernels` (``motor_value``,
``mean_thrust``, ``kinematics``, ``track_ends``, ``reward``).

Bellman recursion (γ = 1, paper §2.1), over t = H-1, ..., 0 with V_H = 0::

    V_t(s) = max_a [ r(x'_a) + V_{t+1}(x'_a, v'_a) ],   (x'_a, v'_a) = f(s, a)

V_t lives on an (x, v) grid; V_{t+1} between nodes is the bilinear interpolation of its node
values; r is evaluated exactly at the continuous successor. ``values[t]`` is the best return of
the remaining H - t steps, so ``values[0]`` at a start state is the DP's prediction of the
control-test reward. The policy acts by one-step lookahead on ``values[t + 1]``.

Noise. The DP is deterministic and noise-free (the ``thrust_noise`` field is ignored). The
paper's thrust noise is the mean of 50 raw samples of std 0.005 N on a 0.17 kg sled, an
acceleration std of 0.005 / sqrt(50) / 0.17 ≈ 0.0042 m/s^2: per step 2e-4 m/s of velocity and
5e-6 m of position, far below one grid cell, so the expected value under the noise differs
from the noise-free one by less than the grid error (``benchmarks/bench_optimal.py`` measures
the noisy rollouts).

Velocity range (:func:`reachable_speed`). Under the default ends (``track_ends`` bounce, or
clip) every step clamps |v| to ``speed_limit`` (1 m/s, paper §3.3), which bounds the grid. Under
``stop`` the ends zero the velocity into them, so energy bounds every speed reachable from rest
by sqrt(2 a L), a the larger of G (falling) and a(m_max) - G (climbing): 1.12 m/s for the
default rig, wider than the state range [-1, 1] of paper §3.3, which a free fall from the top of
the track would leave. The grid spans the bound times :data:`SPEED_MARGIN`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import numba as nb
import numpy as np

from airsled.experiments.value_grid import (
    argmax,
    bilinear,
    cell,
    mean_accel,  # noqa: F401 (its home before value_grid; callers read it here)
    mean_step,
    q_values,
    successor_tables,
)
from airsled.jit import kernel
from airsled.params import RigKernelParams, RigProfile
from airsled.rig import kernels

__all__ = [
    "CONTROL_TEST_STARTS",
    "CONTROL_TEST_STEPS",
    "OptimalPolicy",
    "Trajectory",
    "control_test_ceiling",
    "ratio_to_ceiling",
    "reachable_speed",
    "settling_time",
    "simulate",
    "solve",
]

CONTROL_TEST_STARTS = (0.2, 1.0)  # m, paper §5 Fig. 6: ±0.4 m from the target, at rest
CONTROL_TEST_STEPS = 400  # steps, paper §5: 20 s at 20 Hz
SETTLING_BAND = 0.10  # fraction of the target, paper §5 Fig. 6: "positions of 10% error"
SPEED_MARGIN = 1.05  # velocity grid = this × the energy bound on reachable speeds
DEFAULT_NX = 241  # x nodes: 5 mm spacing on the 1.2 m track
DEFAULT_NV = 241  # v nodes: about 10 mm/s spacing on ±1.18 m/s


# --------------------------------------------------------------------------------------
# Compiled core: the grid (airsled.experiments.value_grid) and the Bellman backups
# --------------------------------------------------------------------------------------
_successor = mean_step  # its name before the realistic model's mean step (tests use it)


@kernel(parallel=True, nogil=False)
def _backward_induction(rewards, base, wx, wv, nv, values):
    """Fill values[t] = max_a [r + V_{t+1}] for t = H-1 ... 0; values[H] must hold V_H."""
    horizon = values.shape[0] - 1
    n_nodes, n_actions = rewards.shape
    for t in range(horizon - 1, -1, -1):
        nxt = values[t + 1]
        cur = values[t]
        for i in nb.prange(n_nodes):
            best = -np.inf
            for a in range(n_actions):
                q = rewards[i, a] + bilinear(nxt, nv, base[i, a], wx[i, a], wv[i, a])
                if q > best:
                    best = q
            cur[i] = best


@kernel
def _rollout(p, values, x_lo, dx, nx, v_lo, dv, nv, x0, v0, t0, xs, vs, actions, rewards):
    """Greedy one-step-lookahead rollout on the noise-free ideal dynamics."""
    q = np.empty(p.n_actions)
    x, v = x0, v0
    xs[0], vs[0] = x, v
    for k in range(actions.shape[0]):
        q_values(p, values[t0 + k + 1], x_lo, dx, nx, v_lo, dv, nv, x, v, q)
        a = argmax(q)
        x, v = mean_step(p, x, v, a)
        actions[k] = a
        rewards[k] = kernels.reward(p, x)
        xs[k + 1], vs[k + 1] = x, v


# --------------------------------------------------------------------------------------
# Python face
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class OptimalPolicy:
    """The DP solution: grids, the value table of every step, and the greedy lookahead policy.

    ``values[t, ix, iv]`` is the best return of the steps t, ..., horizon-1 from the node
    (x_grid[ix], v_grid[iv]); ``values[horizon] = 0``. The policy at step t is the argmax of
    r(x') + V_{t+1}(x', v') over the 11 actions, V_{t+1} bilinear between nodes.
    """

    profile: RigProfile
    x_grid: np.ndarray
    v_grid: np.ndarray
    values: np.ndarray  # (horizon + 1, nx, nv)
    solve_seconds: float = field(default=float("nan"), compare=False)

    @property
    def horizon(self) -> int:
        return self.values.shape[0] - 1

    @cached_property
    def kernel_params(self) -> RigKernelParams:
        return self.profile.kernel_params()

    def _grid_args(self) -> tuple[float, float, int, float, float, int]:
        nx, nv = self.x_grid.shape[0], self.v_grid.shape[0]
        dx = float(self.x_grid[1] - self.x_grid[0])
        dv = float(self.v_grid[1] - self.v_grid[0])
        return float(self.x_grid[0]), dx, nx, float(self.v_grid[0]), dv, nv

    def _flat(self, t: int) -> np.ndarray:
        if not 0 <= t <= self.horizon:
            raise ValueError(f"t must be in 0..{self.horizon}, got {t}")
        return self.values[t].reshape(-1)

    def value(self, x: float, v: float = 0.0, t: int = 0) -> float:
        """V_t(x, v): the DP's predicted best return of the remaining horizon - t steps."""
        x_lo, dx, nx, v_lo, dv, nv = self._grid_args()
        ix, wx = cell(float(x), x_lo, dx, nx)
        iv, wv = cell(float(v), v_lo, dv, nv)
        return float(bilinear(self._flat(t), nv, ix * nv + iv, wx, wv))

    def q_values(self, x: float, v: float, t: int = 0) -> np.ndarray:
        """r(x'_a) + V_{t+1}(x'_a, v'_a) for the 11 actions at step t (t < horizon)."""
        if not 0 <= t < self.horizon:
            raise ValueError(f"t must be in 0..{self.horizon - 1}, got {t}")
        q = np.empty(self.profile.n_actions)
        q_values(self.kernel_params, self._flat(t + 1), *self._grid_args(), float(x), float(v), q)
        return q

    def action(self, x: float, v: float, t: int = 0) -> int:
        """The greedy action index at step t (one-step lookahead; ties go to the lower motor)."""
        return int(argmax(self.q_values(x, v, t)))


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A rollout: x and v at steps 0 ... n (x[0] the start), and the n actions and rewards."""

    x: np.ndarray
    v: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray

    @property
    def total_reward(self) -> float:
        """Sum of the rewards: the control test's reward (paper §5)."""
        return float(self.rewards.sum())


def reachable_speed(profile: RigProfile) -> float:
    """The largest speed reachable from rest on the track (m/s), by energy.

    The net acceleration lies in [-G, a(m_max) - G] and the padded ends zero the velocity into
    them, so a speed of v needs a run of v^2 / (2|a|) <= L under the strongest |a|. Under
    ``track_ends`` bounce or clip the bound is ``speed_limit``.
    """
    if profile.track_ends != "stop":
        # bounce and clip clamp |v| to speed_limit every step (a bounce can pump energy)
        return float(profile.speed_limit)
    climb = profile.thrust(profile.motor_max) - profile.gravity
    strongest = max(profile.gravity, climb)
    if profile.model == "realistic":  # the wires push toward the centre (paper §4.1)
        strongest += profile.wire_accel
    return math.sqrt(2.0 * strongest * profile.track_length)


def solve(
    profile: RigProfile | None = None,
    nx: int = DEFAULT_NX,
    nv: int = DEFAULT_NV,
    horizon: int = CONTROL_TEST_STEPS,
    v_range: float | None = None,
) -> OptimalPolicy:
    """Finite-horizon value iteration over an (x, v) grid for the profile's noise-free mean step.

    On the ideal model this is the optimal controller whose control test is the ceiling. On the
    realistic model it solves the plant's mean motion (:func:`mean_step`: thrust, gravity, the
    wires' mean push, the padded ends), not its latency or sensor chain: the latency-aware
    controller of :mod:`airsled.control.planner` acts on it through a state estimator.

    ``v_range`` sets the velocity grid [-v_range, v_range] (m/s); by default it is
    :data:`SPEED_MARGIN` × :func:`reachable_speed`. Memory: (horizon + 1) · nx · nv float64,
    186 MB for the default 241 × 241 × 401.
    """
    profile = profile or RigProfile()
    if nx < 2 or nv < 2:
        raise ValueError(f"nx and nv must be >= 2, got nx={nx}, nv={nv}")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    v_range = SPEED_MARGIN * reachable_speed(profile) if v_range is None else float(v_range)
    if not v_range > 0:
        raise ValueError(f"v_range must be > 0, got {v_range}")
    p = profile.kernel_params()
    x_grid = np.linspace(0.0, profile.track_length, nx)
    v_grid = np.linspace(-v_range, v_range, nv)
    start = time.perf_counter()
    rewards, base, wx, wv = successor_tables(p, x_grid, v_grid)
    values = np.zeros((horizon + 1, nx * nv))
    _backward_induction(rewards, base, wx, wv, nv, values)
    seconds = time.perf_counter() - start
    return OptimalPolicy(profile, x_grid, v_grid, values.reshape(horizon + 1, nx, nv), seconds)


def simulate(
    policy: OptimalPolicy,
    profile: RigProfile | None = None,
    x0: float = CONTROL_TEST_STARTS[0],
    steps: int | None = None,
    v0: float = 0.0,
    t0: int = 0,
) -> Trajectory:
    """Run the greedy policy from (x0, v0) at step t0 on the profile's noise-free :func:`mean_step`.

    ``profile`` defaults to the one the policy was solved for; another one tests robustness.
    The run must end by the policy's horizon (t0 + steps <= horizon).
    """
    profile = profile or policy.profile
    steps = policy.horizon - t0 if steps is None else steps
    if steps < 0 or t0 < 0 or t0 + steps > policy.horizon:
        raise ValueError(f"need 0 <= t0 and t0 + steps <= horizon {policy.horizon}")
    if profile.n_actions != policy.profile.n_actions:
        raise ValueError("the profile must have the policy's number of actions")
    if not 0.0 <= x0 <= profile.track_length:
        raise ValueError(f"x0 must be on the track [0, {profile.track_length}], got {x0}")
    xs, vs = np.empty(steps + 1), np.empty(steps + 1)
    actions, rewards = np.empty(steps, dtype=np.int64), np.empty(steps)
    flat = policy.values.reshape(policy.horizon + 1, -1)
    _rollout(
        profile.kernel_params(), flat, *policy._grid_args(), float(x0), float(v0), int(t0),
        xs, vs, actions, rewards,
    )  # fmt: skip
    return Trajectory(xs, vs, actions, rewards)


def settling_time(x: np.ndarray, target: float, dt: float, band: float = SETTLING_BAND) -> float:
    """Seconds until x enters |x - x*| <= band · x* and stays to the end (paper §5, Fig. 6).

    ``x[k]`` is the position at time k · dt. Returns ``inf`` when the last sample is outside.
    """
    outside = np.flatnonzero(np.abs(np.asarray(x) - target) > band * target + 1e-12)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == len(x) - 1:
        return math.inf
    return (last + 1) * dt


def ratio_to_ceiling(reward: float, ceiling: float) -> float:
    """A control-test reward as a multiple of the optimal one: 1 is optimal, 2 twice the cost.

    Both are sums of negative rewards, so the ratio is >= 1 for any controller on the same
    model and starts.
    """
    if not ceiling < 0:
        raise ValueError(f"the ceiling must be negative, got {ceiling}")
    return reward / ceiling


def control_test_ceiling(
    profile: RigProfile | None = None,
    policy: OptimalPolicy | None = None,
    nx: int = DEFAULT_NX,
    nv: int = DEFAULT_NV,
) -> dict[str, float]:
    """The optimal control-test reward of the ideal model (paper §5, Fig. 6).

    Keys: ``reward_0.2`` and ``reward_1.0`` (simulated returns of the verified policy from rest),
    ``combined``, ``settling_s_0.2`` / ``settling_s_1.0`` (seconds into ±10 % of x*),
    ``predicted_*`` (the DP's V_0 at the start), ``gap_*`` (simulated − predicted, the grid's
    error), ``solve_seconds``, ``nx``, ``nv``, ``horizon``.
    """
    profile = profile or (policy.profile if policy is not None else RigProfile())
    if profile.model != "ideal":
        raise ValueError(
            "control_test_ceiling is the ideal model's ceiling; the realistic model's runs "
            "through its sensor chain: airsled.control.realistic_ceiling (docs/control.md)"
        )
    if policy is None:
        policy = solve(profile, nx=nx, nv=nv, horizon=CONTROL_TEST_STEPS)
    if policy.horizon < CONTROL_TEST_STEPS:
        raise ValueError(f"the policy's horizon must be >= {CONTROL_TEST_STEPS}")
    t0 = policy.horizon - CONTROL_TEST_STEPS
    out: dict[str, float] = {}
    for x0 in CONTROL_TEST_STARTS:
        run = simulate(policy, profile, x0=x0, steps=CONTROL_TEST_STEPS, t0=t0)
        predicted = policy.value(x0, 0.0, t0)
        out[f"reward_{x0}"] = run.total_reward
        out[f"predicted_{x0}"] = predicted
        out[f"gap_{x0}"] = run.total_reward - predicted
        out[f"settling_s_{x0}"] = settling_time(run.x, profile.target, profile.dt)
    out["combined"] = sum(out[f"reward_{x0}"] for x0 in CONTROL_TEST_STARTS)
    out["solve_seconds"] = policy.solve_seconds
    out["nx"], out["nv"] = policy.x_grid.shape[0], policy.v_grid.shape[0]
    out["horizon"] = CONTROL_TEST_STEPS
    return out
