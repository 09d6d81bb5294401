"""The optimal controller of the ideal model: the ceiling of the paper's control test (§5, Fig. 6).

A learned controller's control-test reward is reported as a ratio of this ceiling, so the
ceiling must be (a) the true optimum of the finite-horizon problem, checked against brute-force
enumeration of every action sequence, and (b) achievable, checked by running the policy on the
rig kernels and comparing with the DP's prediction.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from airsled.experiments import optimal
from airsled.params import RigProfile
from airsled.rig import kernels


def exact_step(p, x: float, v: float, action: int) -> tuple[float, float]:
    """The noise-free ideal step straight from the rig kernels (eq. 10-11, the profile's ends)."""
    a = kernels.mean_thrust(p, kernels.motor_value(p, action)) - p.gravity
    x2, v2 = kernels.kinematics(x, v, a, p.dt)
    return kernels.track_ends(p, x2, v2)


def brute_force_best(profile: RigProfile, x0: float, v0: float, horizon: int) -> float:
    """Best return over all n_actions ** horizon open-loop action sequences (exact dynamics).

    The dynamics are deterministic, so the best open-loop sequence is the optimal return.
    """
    p = profile.kernel_params()

    def best(x: float, v: float, steps_left: int) -> float:
        if steps_left == 0:
            return 0.0
        returns = []
        for a in range(p.n_actions):
            x2, v2 = exact_step(p, x, v, a)
            returns.append(kernels.reward(p, x2) + best(x2, v2, steps_left - 1))
        return max(returns)

    return best(x0, v0, horizon)


def lattice_profile() -> RigProfile:
    """A rig whose dynamics map grid nodes exactly onto grid nodes, so interpolation is exact.

    Three motor values 0, 50, 100 with tau = 50 / ln 2 give thrusts 0, a_max/2, 3 a_max/4;
    with a_max = 16 and G = 8 the net accelerations are -2u, 0, +u for u = 4 m/s^2. With
    dv = u dt = 0.2 m/s and dx = dv dt / 2 = 5 mm, a node (i dx, j dv) moves to
    ((i + 2j + k) dx, (j + k) dv) under acceleration k u: a node again (eq. 10-11). The ends
    stop the sled (``track_ends = "stop"``), which keeps a node on a node; a bounce would not.
    """
    return RigProfile(
        n_actions=3,
        thrust_a_max=16.0,
        thrust_tau=50.0 / math.log(2.0),
        gravity=8.0,
        track_ends="stop",
    )


LATTICE_GRID = {"nx": 241, "nv": 31, "v_range": 3.0}  # dx = 5 mm, dv = 0.2 m/s


@pytest.fixture(scope="module")
def ceiling_policy() -> optimal.OptimalPolicy:
    return optimal.solve()


@pytest.mark.parametrize(
    ("x0", "v0"), [(0.2, 0.0), (1.0, 0.0), (0.6, 0.0), (0.05, -0.4), (1.15, 0.6), (0.45, 0.8)]
)
def test_dp_is_exactly_the_brute_force_optimum_when_nodes_map_to_nodes(
    x0: float, v0: float
) -> None:
    profile = lattice_profile()
    horizon = 6
    policy = optimal.solve(profile, horizon=horizon, **LATTICE_GRID)
    assert policy.x_grid[1] - policy.x_grid[0] == pytest.approx(0.005)
    assert policy.v_grid[1] - policy.v_grid[0] == pytest.approx(0.2)
    best = brute_force_best(profile, x0, v0, horizon)
    assert policy.value(x0, v0) == pytest.approx(best, abs=1e-10)
    run = optimal.simulate(policy, x0=x0, v0=v0)
    assert run.total_reward == pytest.approx(best, abs=1e-10)


def interpolation_bound(policy: optimal.OptimalPolicy, dt: float) -> float:
    """How far below the optimum bilinear interpolation can put V_0 on a short horizon.

    Along one action sequence with m steps left the return is a sum of m terms -(x_k - x*)^2
    with x_k = x + k v dt + const, so J_xx = -2m and J_vv = -2 dt^2 (1^2 + ... + m^2). Bilinear
    interpolation of the max over sequences is at least that of the best sequence, which is at
    most (dx^2 |J_xx| + dv^2 |J_vv|) / 8 below it; the backups interpolate V with
    m = 1, ..., H-1 steps left, so the errors add.
    """
    dx = policy.x_grid[1] - policy.x_grid[0]
    dv = policy.v_grid[1] - policy.v_grid[0]
    bound = 0.0
    for m in range(1, policy.horizon):
        squares = sum(k * k for k in range(1, m + 1))
        bound += (dx**2 * 2 * m + dv**2 * 2 * dt**2 * squares) / 8
    return bound


@pytest.mark.parametrize(
    ("x0", "v0"), [(0.2, 0.0), (1.0, 0.0), (0.55, 0.1), (0.3, -0.5), (0.9, 0.3), (0.6, 0.0)]
)
def test_dp_matches_brute_force_within_the_interpolation_bound_on_the_default_rig(
    x0: float, v0: float
) -> None:
    profile = RigProfile()
    horizon = 3
    best = brute_force_best(profile, x0, v0, horizon)
    errors = []
    for n in (61, 121, optimal.DEFAULT_NX):
        policy = optimal.solve(profile, nx=n, nv=n, horizon=horizon)
        run = optimal.simulate(policy, x0=x0, v0=v0)
        # the policy's run is a feasible action sequence: never better than the optimum
        assert run.total_reward <= best + 1e-12
        errors.append(best - policy.value(x0, v0))
    assert 0.0 <= errors[-1] <= interpolation_bound(policy, profile.dt)
    assert errors[0] >= errors[1] >= errors[2]  # grid error: it shrinks as the grid refines
    assert run.total_reward == pytest.approx(best, abs=1e-8)  # and the policy finds the optimum


def test_lookahead_policy_reproduces_the_bellman_backup_at_nodes(
    ceiling_policy: optimal.OptimalPolicy,
) -> None:
    policy = ceiling_policy
    rng = np.random.default_rng(0)
    for _ in range(20):
        t = int(rng.integers(0, policy.horizon))
        ix, iv = int(rng.integers(0, len(policy.x_grid))), int(rng.integers(0, len(policy.v_grid)))
        q = policy.q_values(policy.x_grid[ix], policy.v_grid[iv], t)
        assert q.max() == pytest.approx(policy.values[t, ix, iv], abs=1e-12)
        assert policy.action(policy.x_grid[ix], policy.v_grid[iv], t) == int(np.argmax(q))


def test_verified_policy_achieves_the_value_it_predicts(
    ceiling_policy: optimal.OptimalPolicy,
) -> None:
    coarse = optimal.solve(nx=121, nv=121)
    for x0 in optimal.CONTROL_TEST_STARTS:
        gap = optimal.simulate(ceiling_policy, x0=x0).total_reward - ceiling_policy.value(x0)
        coarse_gap = optimal.simulate(coarse, x0=x0).total_reward - coarse.value(x0)
        assert abs(gap) <= 0.01 * abs(ceiling_policy.value(x0))
        assert abs(gap) < abs(coarse_gap) / 2  # the gap is grid error: it shrinks with the grid


def test_velocity_grid_holds_every_reachable_velocity(
    ceiling_policy: optimal.OptimalPolicy,
) -> None:
    profile = RigProfile()
    p = profile.kernel_params()
    bound = optimal.reachable_speed(profile)
    assert ceiling_policy.v_grid[-1] >= bound
    # the fastest runs: motor off from the top, full motor from the bottom
    for x, action in ((profile.track_length, 0), (0.0, profile.n_actions - 1)):
        v, fastest = 0.0, 0.0
        for _ in range(optimal.CONTROL_TEST_STEPS):
            x, v = exact_step(p, x, v, action)
            fastest = max(fastest, abs(v))
        assert fastest <= bound + 1e-12
    for x0 in optimal.CONTROL_TEST_STARTS:
        assert np.abs(optimal.simulate(ceiling_policy, x0=x0).v).max() <= bound


def hand_controller_return(x0: float, controller) -> float:
    profile = RigProfile()
    p = profile.kernel_params()
    x, v, total = x0, 0.0, 0.0
    for _ in range(optimal.CONTROL_TEST_STEPS):
        x, v = exact_step(p, x, v, controller(x, v))
        total += kernels.reward(p, x)
    return total


def test_ceiling_beats_hand_controllers_and_is_at_most_zero(
    ceiling_policy: optimal.OptimalPolicy,
) -> None:
    ceiling = optimal.control_test_ceiling(policy=ceiling_policy)
    assert ceiling["combined"] == pytest.approx(ceiling["reward_0.2"] + ceiling["reward_1.0"])
    assert ceiling["combined"] <= 0.0
    hover = 4  # motor 40: the closest thrust to G (docs/algorithms.md)

    def pd(x: float, v: float) -> int:
        return int(np.clip(round(hover - 20.0 * (x - 0.6) - 15.0 * v), 0, 10))

    for x0 in optimal.CONTROL_TEST_STARTS:
        for controller in (lambda x, v: hover, pd):
            assert ceiling[f"reward_{x0}"] > hand_controller_return(x0, controller)
        assert ceiling[f"settling_s_{x0}"] < math.inf
        assert abs(ceiling[f"gap_{x0}"]) < 0.02


def test_settling_time_is_when_x_enters_the_band_for_good() -> None:
    x = np.array([0.2, 0.5, 0.59, 0.70, 0.62, 0.61, 0.60])
    assert optimal.settling_time(x, target=0.6, dt=0.05) == pytest.approx(4 * 0.05)
    assert optimal.settling_time(np.full(5, 0.6), 0.6, 0.05) == 0.0
    assert optimal.settling_time(np.array([0.6, 0.6, 0.2]), 0.6, 0.05) == math.inf


def test_ratio_to_ceiling_is_one_for_the_optimum_and_grows_with_cost() -> None:
    assert optimal.ratio_to_ceiling(-5.0, -5.0) == 1.0
    assert optimal.ratio_to_ceiling(-11.35, -5.0) == pytest.approx(2.27)
    with pytest.raises(ValueError, match="negative"):
        optimal.ratio_to_ceiling(-1.0, 0.0)


def test_solve_plans_the_realistic_models_mean_plant_and_the_ceiling_stays_ideal() -> None:
    """On the realistic model the DP solves the plant's mean step (thrust, G, the wires' push,
    the padded ends); the ceiling of :func:`control_test_ceiling` is the ideal model's only."""
    realistic = RigProfile(model="realistic")
    policy = optimal.solve(realistic, nx=5, nv=5, horizon=2)
    assert policy.profile is realistic
    with pytest.raises(ValueError, match="ideal model's ceiling"):
        optimal.control_test_ceiling(realistic)
