"""Every ambiguous reading of the paper is a named option (docs/algorithms.md): the rule of each
option, that today's reading is unchanged, that the compiled and Python loops agree under every
option, that the options survive a config round trip, and that bad values exit 2 in one line."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from airsled.agents.a2c import a2c_update
from airsled.agents.policy import softmax_policy
from airsled.agents.ppo import ppo_update
from airsled.config import RunConfig, load_config, save_config
from airsled.features import fourier_basis, fourier_features, fourier_step_scale
from airsled.learners import make_learner
from airsled.params import (
    ALGORITHMS,
    VARIANTS,
    AgentParams,
    ParameterError,
    RigProfile,
    SchemeParams,
)
from airsled.rig import kernels
from airsled.scheme import Run, observation_box
from clitools import run_cli

L = 1.2
SHORT = SchemeParams(n_episodes=9, train_steps=60, explore_steps=40)
N_ACTIONS = 11
N_FEAT = 16


def _p(**kw):
    return RigProfile(**kw).kernel_params()


def _norms(order: int = 3) -> np.ndarray:
    n = order + 1
    c = np.array([(i // n, i % n) for i in range(n * n)], dtype=float)
    norm = np.sqrt((c**2).sum(axis=1))
    norm[0] = 1.0  # c = 0 keeps alpha
    return norm


# --------------------------------------------------------------------------------------
# [rig] track_ends
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("e", [0.25, 0.5, 1.0])
@pytest.mark.parametrize(
    "x, v", [(-0.01, -0.6), (-0.002, -0.05), (L + 0.01, 0.6), (L + 0.003, 0.02)]
)
def test_bounce_reverses_the_velocity_scaled_by_e_and_reflects_the_overshoot(e, x, v):
    """|v'| = e |v| before the speed limit (here far away), v' points back into the track, and
    the overshoot past the end comes back inside, scaled by e."""
    p = _p(track_ends="bounce", restitution=e, speed_limit=100.0)
    x2, v2 = kernels.bounce(p, x, v)
    assert abs(v2) == pytest.approx(e * abs(v), rel=1e-15)
    assert np.sign(v2) == -np.sign(v)
    assert 0.0 <= x2 <= L
    overshoot = -x if x < 0 else x - L
    assert min(x2, L - x2) == pytest.approx(e * overshoot, rel=1e-12)


def test_bounce_then_clamps_the_speed_to_the_limit():
    p = _p(track_ends="bounce", restitution=1.0, speed_limit=1.0)
    assert kernels.bounce(p, -0.01, -1.6) == (0.01, 1.0)
    assert kernels.bounce(p, 0.6, -1.3) == (0.6, -1.0)  # mid-track too: every step


@settings(max_examples=200, deadline=None)
@given(
    ends=st.sampled_from(["bounce", "clip"]),
    e=st.floats(0.01, 1.0),
    limit=st.floats(0.05, 3.0),
    x=st.floats(-0.2, L + 0.2),
    v=st.floats(-5.0, 5.0),
)
def test_bounce_and_clip_keep_x_inside_and_the_speed_limited(ends, e, limit, x, v):
    p = _p(track_ends=ends, restitution=e, speed_limit=limit)
    x2, v2 = kernels.track_ends(p, x, v)
    assert 0.0 <= x2 <= L
    assert abs(v2) <= limit


@pytest.mark.parametrize("x, v", [(-0.01, -0.4), (L + 0.02, 0.7), (0.5, 0.3), (0.0, -0.9)])
def test_clip_holds_x_at_the_end_and_keeps_the_velocity(x, v):
    p = _p(track_ends="clip", speed_limit=1.0)
    x2, v2 = kernels.clip_to_track(p, x, v)
    assert x2 == min(max(x, 0.0), L)
    assert v2 == v  # not zeroed (|v| <= 1 here)
    assert kernels.clip_to_track(p, L + 0.1, 1.7) == (L, 1.0)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-0.2, L + 0.2), v=st.floats(-5.0, 5.0))
def test_stop_is_todays_hold_in_track_with_no_speed_limit(x, v):
    p = _p(track_ends="stop")  # today's reading before the readings study
    assert kernels.track_ends(p, x, v) == kernels.hold_in_track(p, x, v)
    if 0.0 < x < L:
        assert kernels.track_ends(p, x, v) == (x, v)  # a speed beyond 1 m/s is kept


@pytest.mark.parametrize("model", ["ideal", "realistic"])
def test_a_step_into_the_bottom_end_bounces_back_inside(model):
    """Through rig.step: a sled falling into the bottom end comes back up at e times its speed
    at impact (motor 0: no thrust noise)."""
    e = {"ideal": "restitution", "realistic": "rig_restitution"}[model]  # each model's own e
    profile = RigProfile(
        model=model,
        track_ends="bounce",
        **{e: 0.5},
        latency_steps=0,
        wire_accel=0.0,
        wire_accel_std=0.0,
    )
    p = profile.kernel_params()
    state = kernels.new_state()
    kernels.place(state, p, 0.01, -0.8)
    kernels.step(state, p, 0, np.random.default_rng(0))
    v_free = -0.8 - profile.gravity * profile.dt
    assert state[kernels.V] == pytest.approx(-0.5 * v_free, rel=1e-12)
    assert 0.0 <= state[kernels.X] <= L


def test_clip_at_the_bottom_end_keeps_falling_speed_up_to_the_limit():
    """clip keeps the velocity: resting on the bottom end with the motor off, the state's v keeps
    growing into the end (by G dt a step) until the speed limit holds it."""
    profile = RigProfile(track_ends="clip", speed_limit=0.1)
    p = profile.kernel_params()
    state = kernels.new_state()
    kernels.place(state, p, 0.0, 0.0)
    rng = np.random.default_rng(0)
    kernels.step(state, p, 0, rng)
    assert (state[kernels.X], state[kernels.V]) == (0.0, -profile.gravity * profile.dt)
    for _ in range(10):
        kernels.step(state, p, 0, rng)
    assert (state[kernels.X], state[kernels.V]) == (0.0, -0.1)


def test_the_virtual_rig_and_the_firmware_plant_honour_track_ends(virtual_rig_factory):
    """Both emulated devices run the shared rig model (rig_tick on profile.kernel_params()), so
    they take the profile's track_ends, restitution and speed limit."""
    from airsled.hardware.firmware_rig import _Plant
    from airsled.hardware.virtual_rig import rig_tick

    profile = RigProfile(model="realistic", track_ends="bounce", rig_restitution=0.3)
    assert profile.kernel_params().restitution == 0.3  # the rig's padded ends, not the ideal's
    vr = virtual_rig_factory(profile=profile)
    assert vr.p == profile.kernel_params()
    state = kernels.new_state()
    kernels.place(state, vr.p, 0.002, -0.6)
    rig_tick(state, vr.p, 0.0, 0.01, np.random.default_rng(0))
    assert state[kernels.V] > 0.0  # bounced (under stop it would be 0)

    plant = _Plant(profile, np.random.default_rng(0), 0.3, 0.05)
    assert plant.p == profile.kernel_params()
    vs = []
    for k in range(1, 200):
        plant.advance(0.01 * k)  # motor off: the sled falls and hits the bottom end
        vs.append(plant.state[kernels.V])
    assert max(vs[50:]) > 0.0 and min(vs) < -0.3
    stop = _Plant(
        RigProfile(model="realistic", track_ends="stop"), np.random.default_rng(0), 0.3, 0.05
    )
    for k in range(1, 200):
        stop.advance(0.01 * k)
    assert stop.state[kernels.V] == 0.0 and stop.state[kernels.X] == 0.0


@pytest.fixture
def virtual_rig_factory():
    from airsled.hardware.virtual_rig import VirtualRig

    started = []

    def make(**kw):
        rig = VirtualRig(speed=10.0, seed=0, **kw).start()
        started.append(rig)
        return rig

    yield make
    for rig in started:
        rig.stop()


def test_the_optimal_ceiling_follows_track_ends():
    from airsled.experiments import optimal

    p = _p(track_ends="bounce", restitution=0.5)
    x2, v2 = optimal._successor(p, 0.001, -0.5, 0)
    assert v2 > 0.0
    assert optimal.reachable_speed(RigProfile(track_ends="clip", speed_limit=0.8)) == 0.8


# --------------------------------------------------------------------------------------
# [rig] velocity_estimate
# --------------------------------------------------------------------------------------
def test_velocity_estimate_true_gives_the_true_velocity_on_realistic():
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    true_p = _p(model="realistic", velocity_estimate="true")
    diff_p = _p(model="realistic")
    a, b = kernels.new_state(), kernels.new_state()
    kernels.place(a, true_p, 0.4, 0.0)
    kernels.place(b, diff_p, 0.4, 0.0)
    for action in [10, 10, 10, 6, 4, 4, 3, 10, 0, 0]:
        xa, va = kernels.step(a, true_p, action, rng_a)
        xb, vb = kernels.step(b, diff_p, action, rng_b)
        assert va == a[kernels.V]  # the true velocity, exactly
        assert xa == xb and a[kernels.X] == b[kernels.X]  # nothing else changes
    assert vb != b[kernels.V]


def test_velocity_estimate_is_ignored_by_the_ideal_model():
    a, b = kernels.new_state(), kernels.new_state()
    p_true, p_diff = _p(velocity_estimate="true"), _p()
    kernels.place(a, p_true, 0.4, 0.1)
    kernels.place(b, p_diff, 0.4, 0.1)
    for action in [10, 3, 7]:
        assert kernels.step(a, p_true, action, np.random.default_rng(action)) == kernels.step(
            b, p_diff, action, np.random.default_rng(action)
        )


# --------------------------------------------------------------------------------------
# [agent] critic_step, step_scaling, ppo_epochs, feature_clip
# --------------------------------------------------------------------------------------
def _case(seed: int = 0):
    rng = np.random.default_rng(seed)
    theta = rng.normal(0, 0.3, (N_ACTIONS, N_FEAT))
    w = rng.normal(0, 0.5, N_FEAT)
    return theta, w


def _learner(agent: AgentParams, algo: str, variant: str, theta, w):
    low, high = observation_box(RigProfile())
    learner = make_learner(
        algo, variant, low=low, high=high, n_actions=N_ACTIONS, rng=np.random.default_rng(0),
        agent=agent,
    )  # fmt: skip
    learner.set_weights({"theta": theta, "w": w})
    return learner


def _train_step(agent: AgentParams, algo: str, seed: int = 0):
    """One base-algorithm training step of the learner from a fixed (S, A, S'); returns theta,
    w before and after."""
    theta, w = _case(seed)
    learner = _learner(agent, algo, "base", theta, w)
    reward = kernels.reward(RigProfile().kernel_params(), 0.81)
    learner.learn(np.array([0.8, 0.2]), 4, 1.0, reward, np.array([0.81, 0.18]), False)
    return theta, w, learner.state.theta, learner.state.w


def _offpac_step(agent: AgentParams):
    theta, w = _case(1)
    learner = _learner(agent, "a2c", "offpac", theta, w)
    reward = kernels.reward(RigProfile().kernel_params(), 0.915)
    learner.learn_explore(np.array([0.9, 0.3]), 2, 1.0 / 6.0, reward, np.array([0.915, 0.28]), 0)
    return theta, w, learner.state.theta, learner.state.w


def test_critic_step_resolves_the_critics_rates():
    rig = AgentParams(alpha=1e-3)
    k = rig.kernel_params("a2c", "er", "deterministic")
    assert (k.alpha_critic, k.alpha_op_critic, k.alpha_er_critic) == (
        k.alpha,
        k.alpha_op,
        k.alpha_er,
    )
    fixed = rig.replace(critic_step="fixed")
    k = fixed.kernel_params("ppo", "er", "deterministic")
    assert k.alpha == 1e-3 and k.alpha_critic == 0.01  # Table 1's 0.01 while α is α_rig
    assert k.alpha_op_critic == pytest.approx(3 * 0.01) and k.alpha_op == pytest.approx(3e-3)
    assert k.alpha_er_critic == pytest.approx(0.1 * 0.01) and k.alpha_er == pytest.approx(1e-4)
    assert AgentParams(critic_step="fixed", critic_alpha=0.02).kernel_params(
        "a2c", "base", "stochastic"
    ).alpha_critic == pytest.approx(0.02)


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_critic_step_fixed_changes_only_the_critics_step(algo):
    """With α = 1e-3: the actor's update is bit-identical; the critic's is 10x (0.01 / 1e-3)."""
    base = AgentParams(alpha=1e-3)
    t0, w0, t_a, w_a = _train_step(base, algo)
    _, _, t_f, w_f = _train_step(base.replace(critic_step="fixed"), algo)
    np.testing.assert_array_equal(t_a, t_f)
    assert np.abs(w_a - w0).max() > 0
    np.testing.assert_allclose(w_f - w0, 10.0 * (w_a - w0), rtol=1e-9)


def test_critic_step_fixed_sets_off_pacs_critic_rate_too():
    base = AgentParams(alpha=1e-3)
    t0, w0, t_a, w_a = _offpac_step(base)
    _, _, t_f, w_f = _offpac_step(base.replace(critic_step="fixed"))
    np.testing.assert_array_equal(t_a, t_f)
    np.testing.assert_allclose(w_f - w0, 10.0 * (w_a - w0), rtol=1e-9)


def test_fourier_step_scale_divides_each_feature_by_the_norm_of_c():
    grad = np.random.default_rng(0).normal(size=N_FEAT)
    out = np.empty(N_FEAT)
    fourier_step_scale(3, grad, out)
    np.testing.assert_allclose(out, grad / _norms(3), rtol=1e-15)
    assert out[0] == grad[0] and out[5] == grad[5] / math.sqrt(2.0)


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_step_scaling_fourier_divides_each_features_step_by_the_norm_of_c(algo):
    """Critic and actor (actor features one-hot(a) ⊗ φ share c_i): Δ_i = Δ_i(none) / ‖c_i‖.
    PPO with one pass, so that the passes cannot differ."""
    agent = AgentParams(ppo_epochs=1)
    t0, w0, t_n, w_n = _train_step(agent, algo)
    _, _, t_f, w_f = _train_step(agent.replace(step_scaling="fourier"), algo)
    norms = _norms(3)
    np.testing.assert_allclose(w_f - w0, (w_n - w0) / norms, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(t_f - t0, (t_n - t0) / norms[None, :], rtol=1e-9, atol=1e-18)
    assert not np.allclose(w_f, w_n)


def test_step_scaling_fourier_applies_to_off_pac():
    t0, w0, t_n, w_n = _offpac_step(AgentParams())
    _, _, t_f, w_f = _offpac_step(AgentParams(step_scaling="fourier"))
    norms = _norms(3)
    np.testing.assert_allclose(w_f - w0, (w_n - w0) / norms, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(t_f - t0, (t_n - t0) / norms[None, :], rtol=1e-9, atol=1e-18)


@pytest.mark.parametrize("reward", [1.0, -1.5])
def test_ppo_with_one_pass_takes_a2cs_actor_step(reward):
    """One pass: the ratio is 1, the clip cannot bind, and the actor step is A2C's."""
    assert AgentParams(ppo_epochs=1).ppo_epochs == 1
    theta, w = _case(4)
    rp = RigProfile().kernel_params()
    phi, phi_next, probs = np.empty(N_FEAT), np.empty(N_FEAT), np.empty(N_ACTIONS)
    fourier_features(rp, 3, 1, 0.3, -0.2, phi)
    fourier_features(rp, 3, 1, 0.29, -0.22, phi_next)
    softmax_policy(theta, phi, probs)
    t_ppo, w_ppo, t_a2c, w_a2c = theta.copy(), w.copy(), theta.copy(), w.copy()
    _, passes, clipped = ppo_update(
        t_ppo, w_ppo, phi, phi_next, reward, 3, probs.copy(), 1.0, 0.01, 1.0, 0.2, 1,
        np.empty(N_ACTIONS), 0.01, phi,
    )  # fmt: skip
    a2c_update(t_a2c, w_a2c, phi, phi_next, reward, 3, probs.copy(), 1.0, 0.01, 1.0, 0.01, phi)
    assert (passes, clipped) == (1, 0)
    np.testing.assert_allclose(t_ppo, t_a2c, rtol=1e-13, atol=1e-16)
    np.testing.assert_array_equal(w_ppo, w_a2c)


def test_ppo_with_one_pass_runs_like_a2c():
    a = Run("a2c", "base", "deterministic", 0, scheme=SHORT).run()
    b = Run("ppo", "base", "deterministic", 0, scheme=SHORT, agent=AgentParams(ppo_epochs=1)).run()
    assert sum(r.ppo_clips for r in b.records) == 0
    np.testing.assert_allclose(b.test_returns(), a.test_returns(), rtol=1e-9)


def test_feature_clip_none_takes_the_basis_of_the_unclipped_state():
    states = np.array([[0.6, 1.4], [1.25, 0.0], [0.3, -0.2]])
    clipped = fourier_basis(states)
    raw = fourier_basis(states, clip=False)
    np.testing.assert_allclose(clipped[0], fourier_basis(np.array([[0.6, 1.0]]))[0], rtol=1e-12)
    n = 4
    c = np.array([(i // n, i % n) for i in range(n * n)], dtype=float)
    s = np.column_stack([states[:, 0] / L, (states[:, 1] + 1.0) / 2.0])
    np.testing.assert_allclose(raw, np.cos(np.pi * s @ c.T), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(raw[2], clipped[2])  # inside the box nothing changes
    assert not np.allclose(raw[0], clipped[0])


# --------------------------------------------------------------------------------------
# Both loops agree under every option; options survive a config round trip
# --------------------------------------------------------------------------------------
OPTION_CASES = {
    "bounce": ({}, {"track_ends": "bounce", "restitution": 0.7}),
    "clip": ({}, {"track_ends": "clip", "speed_limit": 0.8}),
    "realistic-bounce-true-velocity": (
        {},
        {"model": "realistic", "track_ends": "bounce", "velocity_estimate": "true"},
    ),
    "critic-fixed": ({"critic_step": "fixed", "alpha": 1e-3}, {}),
    "fourier-steps": ({"step_scaling": "fourier", "replay_critic": True}, {}),
    "ppo-one-pass": ({"ppo_epochs": 1}, {}),
    "no-feature-clip": ({"feature_clip": "none"}, {"model": "realistic"}),
}


@pytest.mark.parametrize("case", sorted(OPTION_CASES))
@pytest.mark.parametrize("variant", VARIANTS)
def test_compiled_and_python_loops_are_bit_identical_under_every_option(case, variant):
    agent_kw, rig_kw = OPTION_CASES[case]
    algos = ("ppo",) if case == "ppo-one-pass" else ALGORITHMS
    for algo in algos:
        for selection in ("stochastic", "deterministic"):
            kw = dict(scheme=SHORT, agent=AgentParams(**agent_kw), profile=RigProfile(**rig_kw))
            a = Run(algo, variant, selection, 3, loop="compiled", **kw).run()
            b = Run(algo, variant, selection, 3, loop="python", **kw).run()
            assert [r.row() for r in a.records] == [r.row() for r in b.records]
            np.testing.assert_array_equal(a.state.theta, b.state.theta)
            np.testing.assert_array_equal(a.state.w, b.state.w)


def test_every_new_key_survives_a_config_round_trip(tmp_path):
    agent = AgentParams(
        critic_step="fixed",
        critic_alpha=0.02,
        step_scaling="fourier",
        ppo_epochs=1,
        feature_clip="none",
        episode_end="bootstrap",
        replay_critic=True,
        behaviour_ratio="mixture",
    )
    rig = RigProfile(
        track_ends="bounce", restitution=0.3, speed_limit=0.9, velocity_estimate="true"
    )
    config = RunConfig(
        agent=agent, rig=rig, scheme=SchemeParams(first_explore_half="high"), seeds=(0,)
    )
    path = tmp_path / "config.toml"
    save_config(config, path)
    assert load_config(path) == config
    text = path.read_text()
    for key in ("track_ends", "restitution", "speed_limit", "velocity_estimate", "critic_step",
                "critic_alpha", "step_scaling", "feature_clip"):  # fmt: skip
        assert key in text


@pytest.mark.parametrize(
    "cls, kw, message",
    [
        (RigProfile, {"track_ends": "wall"}, "track_ends must be one of stop, bounce, clip"),
        (RigProfile, {"restitution": 0.0}, "restitution must be in (0, 1]"),
        (RigProfile, {"restitution": 1.5}, "restitution must be in (0, 1]"),
        (RigProfile, {"speed_limit": -1.0}, "speed_limit must be in (0, 100] m/s"),
        (RigProfile, {"velocity_estimate": "kalman"}, "one of difference, true"),
        (AgentParams, {"critic_step": "slow"}, "critic_step must be one of alpha, fixed"),
        (AgentParams, {"critic_alpha": 0.0}, "critic_alpha must be in (0, 1000]"),
        (AgentParams, {"step_scaling": "adam"}, "step_scaling must be one of none, fourier"),
        (AgentParams, {"feature_clip": "wrap"}, "feature_clip must be one of clip, none"),
        (AgentParams, {"ppo_epochs": 0}, "ppo_epochs must be in [1, 1000] passes"),
    ],
)
def test_bad_values_name_the_key_and_the_allowed_values(cls, kw, message):
    with pytest.raises(ParameterError) as info:
        cls(**kw)
    assert message in str(info.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("[rig]\ntrack_ends = 'wall'\n", "[rig] track_ends must be one of stop, bounce, clip"),
        ("[rig]\nrestitution = 0.0\n", "[rig] restitution must be in (0, 1]"),
        ("[rig]\nrestitution = 1.5\n", "[rig] restitution must be in (0, 1]"),
        ("[rig]\nspeed_limit = -1.0\n", "[rig] speed_limit must be in (0, 100] m/s"),
        ("[agent]\ncritic_step = 'slow'\n", "[agent] critic_step must be one of alpha, fixed"),
        ("[agent]\nstep_scaling = 'adam'\n", "[agent] step_scaling must be one of none, fourier"),
    ],
)
def test_bad_reading_values_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, text, message):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "train", "--config", str(cfg), "--out", str(out))
    assert code == 2, err
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert not out.exists()
