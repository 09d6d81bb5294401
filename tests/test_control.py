"""Controllers planned on a rig model (docs/control.md): the latency-aware DP, PID and LQR.

What must hold: the DP that handles one step of latency by predicting through the pending
action is the optimum of the problem whose state includes that action (checked against every
action sequence); the Kalman estimator's gain is the Riccati equation's and it sees the state
better than the measurement does; each controller reaches near the optimum on the ideal model;
on the realistic model the estimator is what makes the plan work; the API the *plan* learner
uses (reset / act, fresh, pickle, control_test) behaves as documented.
"""

from __future__ import annotations

import itertools
import math
import pickle

import numpy as np
import pytest

from airsled.control import laws
from airsled.control.controller import Controller, control_run, control_test
from airsled.control.estimator import (
    ESTIMATE_SIZE,
    VARIANCE_FLOOR,
    MeasurementModel,
    filter_step,
    fit_measurement,
    measurement_model,
    reset_estimate,
)
from airsled.control.lqr import linearised_model, lqr_gain
from airsled.control.planner import plan_controller, plan_dp, realistic_ceiling
from airsled.experiments import optimal
from airsled.params import RigProfile
from airsled.rig import kernels
from airsled.rig.simulated import SimulatedRig

REALISTIC = RigProfile(model="realistic")
SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def realistic_dp() -> Controller:
    return plan_dp(REALISTIC)


@pytest.fixture(scope="module")
def ideal_dp() -> Controller:
    return plan_dp(RigProfile())


# --------------------------------------------------------------------------------------
# The latency-aware DP
# --------------------------------------------------------------------------------------
def lattice_with_latency() -> RigProfile:
    """test_optimal's lattice rig (nodes map onto nodes, so the DP is exact) on the realistic
    model with its one step of latency, no wires and no thrust noise."""
    return RigProfile(
        model="realistic",
        n_actions=3,
        thrust_a_max=16.0,
        thrust_tau=50.0 / math.log(2.0),
        gravity=8.0,
        track_ends="stop",
        thrust_noise="none",
        wire_accel=0.0,
        wire_accel_std=0.0,
    )


def best_with_latency(profile: RigProfile, x0: float, v0: float, horizon: int) -> float:
    """Best return of every action sequence when each action applies one step late (the
    first step applies the pending action 0): the optimum of the (x, v, pending) problem."""
    p = profile.kernel_params()
    best = -math.inf
    for seq in itertools.product(range(p.n_actions), repeat=horizon - 1):
        x, v, total = x0, v0, 0.0
        for a in (0, *seq):
            x, v = optimal.mean_step(p, x, v, a)
            total += kernels.reward(p, x)
        best = max(best, total)
    return best


def run_on_true_state(controller: Controller, profile: RigProfile, x0: float, steps: int):
    """Feed the controller the rig's true state (a perfect sensor); reward the true x."""
    rig = SimulatedRig(profile, np.random.default_rng(0), start_x=x0)
    controller.reset(rig.true_state(), pending=0)
    total = 0.0
    for _ in range(steps):
        rig.step(controller.act(rig.true_state()))
        total += kernels.reward(rig.kernel_params, rig.true_state()[0])
    return total


@pytest.mark.parametrize(("x0", "time_indexed"), [(0.2, True), (0.45, True), (0.6, False)])
def test_dp_through_the_pending_action_is_the_optimum_of_the_latency_problem(
    x0: float, time_indexed: bool
) -> None:
    profile = lattice_with_latency()
    horizon = 6
    exact = measurement_model(RigProfile())  # the estimate is the (true) state fed in
    c = plan_dp(profile, time_indexed=time_indexed, horizon=horizon, nx=241, nv=31,
                v_range=3.0, measurement=exact)  # fmt: skip
    got = run_on_true_state(c, profile, x0, horizon)
    assert got == pytest.approx(best_with_latency(profile, x0, 0.0, horizon), abs=1e-10)


def test_the_mean_step_of_the_realistic_model_adds_the_wires_push_near_the_ends() -> None:
    p, q = REALISTIC.kernel_params(), RigProfile().kernel_params()
    inside = 0.5 * REALISTIC.wire_zone
    assert optimal.mean_accel(p, inside, 5) - optimal.mean_accel(q, inside, 5) == pytest.approx(
        0.5 * REALISTIC.wire_accel
    )
    assert optimal.mean_accel(p, REALISTIC.target, 5) == optimal.mean_accel(q, 0.6, 5)


def test_the_stationary_plan_acts_as_the_time_indexed_one_on_the_control_test(
    ideal_dp: Controller,
) -> None:
    timed = plan_dp(RigProfile(), time_indexed=True)
    a = control_test(ideal_dp, RigProfile(), (0,)).combined[0]
    b = control_test(timed, RigProfile(), (0,)).combined[0]
    assert a == pytest.approx(b, abs=0.01)


# --------------------------------------------------------------------------------------
# The estimator
# --------------------------------------------------------------------------------------
def test_kalman_gain_converges_to_the_riccati_equations_steady_state() -> None:
    from scipy.linalg import solve_discrete_are

    profile = RigProfile(thrust_noise="none")
    p = profile.kernel_params()
    lag, r, q = 0.03, 2e-5, 0.05**2
    m = MeasurementModel(exact=0, lag=lag, accel_coef=0.0, bias=0.0, sensor_var=0.0,
                         speed_var=0.0, position_var=r, offset=0.2, velocity_measured=0,
                         velocity_var=0.0, accel_var_floor=q)  # fmt: skip
    est = np.zeros(ESTIMATE_SIZE)
    reset_estimate(p, m, est, 0.6, 0.0)
    for _ in range(300):
        filter_step(p, m, est, 4, 0.6, 0.0)
    h = profile.dt
    f = np.array([[1.0, h], [0.0, 1.0]])
    g = np.array([[0.5 * h * h], [h]])
    hm = np.array([[1.0, -lag]])
    r += VARIANCE_FLOOR  # the filter's floor on the innovation variance
    prior = solve_discrete_are(f.T, hm.T, q * g @ g.T, np.array([[r]]))
    posterior = prior - prior @ hm.T @ hm @ prior / (hm @ prior @ hm.T + r)
    got = np.array([[est[2], est[3]], [est[3], est[4]]])
    np.testing.assert_allclose(got, posterior, rtol=1e-9)


def test_fitted_measurement_model_reads_the_sensor_chains_lag_and_noise() -> None:
    m = fit_measurement(REALISTIC)
    # four ADC samples 0-30 ms old of a sensor that refreshes every 38 ms: about 15 + 19 ms
    assert 0.025 < m.lag < 0.05
    # the noise std at the target: ~0.005 V through a slope of k/d^2 = 0.76 V/m, averaged
    d = REALISTIC.target + REALISTIC.sensor_offset
    std = math.sqrt(m.sensor_var * d**4 + m.position_var)
    assert 0.002 < std < 0.008
    assert fit_measurement(REALISTIC) == m  # deterministic: its own fixed noise stream


def test_estimate_is_closer_to_the_true_state_than_the_measurement(
    realistic_dp: Controller,
) -> None:
    rig = SimulatedRig(REALISTIC, np.random.default_rng(3), start_x=0.2)
    c = realistic_dp.fresh()
    obs = rig.observe()
    c.reset(obs)
    err_est, err_meas = [], []
    for _ in range(200):
        a = c.act(obs)
        if c.state[laws.STEP] > 1:
            x, v = rig.true_state()
            err_est.append(np.subtract(c.estimate, (x, v)))
            err_meas.append(np.subtract(obs, (x, v)))
        obs = rig.step(a)
    rms_est = np.sqrt(np.mean(np.square(err_est), axis=0))
    rms_meas = np.sqrt(np.mean(np.square(err_meas), axis=0))
    assert rms_est[0] < 0.5 * rms_meas[0]  # the measured position is late
    assert rms_est[1] < 0.25 * rms_meas[1]  # the measured velocity is late and noisy


# --------------------------------------------------------------------------------------
# The controllers on the control test
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ideal_ceiling() -> float:
    return optimal.control_test_ceiling()["combined"]


def test_dp_on_the_ideal_model_scores_its_ceiling(ideal_dp: Controller, ideal_ceiling) -> None:
    res = control_test(ideal_dp, RigProfile(), SEEDS)
    assert np.all(np.abs(res.combined - ideal_ceiling) < 0.02)


@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_pid_and_lqr_tuned_on_the_ideal_model_come_within_3_percent_of_the_ceiling(
    kind: str, ideal_ceiling: float
) -> None:
    c = plan_controller(RigProfile(), kind)
    res = control_test(c, RigProfile(), SEEDS)
    assert np.all(res.combined / ideal_ceiling < 1.03)
    assert np.all(res.combined <= ideal_ceiling + 0.02)  # nothing beats the optimum


def test_the_estimator_makes_the_plan_work_on_the_realistic_model(
    realistic_dp: Controller,
) -> None:
    on_measurement = realistic_dp.fresh()  # the same plan fed the measurement as the state
    on_measurement.measurement = measurement_model(RigProfile())
    ideal_plan = plan_dp(RigProfile())  # no latency, no sensor chain
    kf = control_test(realistic_dp, REALISTIC, SEEDS).combined
    raw = control_test(on_measurement, REALISTIC, SEEDS).combined
    wrong = control_test(ideal_plan, REALISTIC, SEEDS).combined
    assert np.all(kf > -6.3)  # the realistic ceiling is -5.99 (docs/control.md)
    assert np.median(kf) > np.median(raw) + 3.0
    assert np.median(kf) > np.median(wrong) + 3.0


@pytest.mark.parametrize(
    "variant",
    [{"velocity_estimate": "true"}, {"latency_steps": 0}],
    ids=["true-velocity", "no-latency"],
)
def test_the_plan_follows_the_models_velocity_sensor_and_latency(variant: dict) -> None:
    """A perfect velocity channel is fused as a second measurement; without latency nothing is
    predicted through a pending action. Either way the plan on the true model works."""
    model = REALISTIC.replace(**variant)
    c = plan_dp(model)
    assert c.measurement.velocity_measured == int("velocity_estimate" in variant)
    assert np.all(control_test(c, model, SEEDS).combined > -6.3)


def test_realistic_ceiling_is_the_median_of_the_dp_on_the_true_realistic_model(
    realistic_dp: Controller,
) -> None:
    median, res = realistic_ceiling(controller=realistic_dp, seeds=SEEDS)
    assert median == np.median(res.combined)
    assert -6.3 < median < optimal.control_test_ceiling()["combined"]
    with pytest.raises(ValueError, match="ideal model's is"):
        realistic_ceiling(RigProfile())
    with pytest.raises(ValueError, match="realistic_ceiling"):
        optimal.control_test_ceiling(REALISTIC)


def test_lqr_with_latency_feeds_back_the_predicted_state() -> None:
    """The augmented (x, v, u_pending) LQR acts as the 2-state LQR on the state one step on."""
    rho = 0.05
    k3 = lqr_gain(REALISTIC, rho)
    k2 = lqr_gain(RigProfile(), rho)
    a2, b2 = linearised_model(RigProfile())
    np.testing.assert_allclose(k3, np.concatenate([k2 @ a2, k2 @ b2]), rtol=1e-6)


# --------------------------------------------------------------------------------------
# The API
# --------------------------------------------------------------------------------------
def test_python_loop_of_reset_and_act_equals_the_compiled_control_test(
    realistic_dp: Controller,
) -> None:
    total, xs, actions = control_run(realistic_dp.fresh(), REALISTIC, 1.0, seed=5)
    rig = SimulatedRig(REALISTIC, np.random.default_rng(5), start_x=1.0)
    c = realistic_dp.fresh()
    obs = rig.observe()
    c.reset(obs, pending=0)
    acc = 0.0
    for k in range(400):
        a = c.act(obs)
        assert a == actions[k]
        obs = rig.step(a)
        acc += kernels.reward(rig.kernel_params, obs[0])
    assert acc == total


def test_an_overridden_action_is_what_the_estimate_predicts_with(realistic_dp: Controller) -> None:
    """A safety override (paper §3.1) sends another action; told so, the controller's pending
    action (applied next step under latency) is the one sent."""
    c = realistic_dp.fresh()
    c.reset((0.6, 0.0), pending=0)
    c.act((0.6, 0.0))
    c.sent(10)
    assert c.state[laws.PENDING] == 10
    ideal = plan_dp(RigProfile(), nx=21, nv=21)
    ideal.reset((0.6, 0.0))
    ideal.act((0.6, 0.0))
    ideal.sent(0)
    assert ideal.state[laws.APPLIED] == 0


def test_controller_pickles_and_fresh_copies_share_the_plan(realistic_dp: Controller) -> None:
    c = realistic_dp.fresh()
    again = pickle.loads(pickle.dumps(c))
    assert again.info == c.info
    a = control_run(c, REALISTIC, 0.2, seed=7)[0]
    assert control_run(again, REALISTIC, 0.2, seed=7)[0] == a
    f = realistic_dp.fresh()
    assert np.shares_memory(f.tables, realistic_dp.tables)
    assert not np.shares_memory(f.state, realistic_dp.state)
    assert len(pickle.dumps(c)) < 2_000_000  # the stationary plan: one table


def test_plan_controller_refuses_an_unknown_kind() -> None:
    with pytest.raises(ValueError, match="dp, pid, lqr"):
        plan_controller(RigProfile(), "mpc")
