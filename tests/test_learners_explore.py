"""Exploration episodes (paper §3.1-3.2) against the paper's words: the exploration policy b
(random actions from the six lowest or six highest motor values, the safety zone at both ends)
and the exploration-episode updates, Off-PAC and experience replay, derived here with plain
numpy (the helpers are test_agents.py's: the paper's equations)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from airsled.agents.offpac import offpac_update
from airsled.agents.replay import replay_push
from airsled.learners import make_learner
from airsled.learners.explore import halves
from airsled.learners.kernels import new_memory
from airsled.params import AgentParams, RigProfile, SchemeParams
from airsled.rig.kernels import reward as rig_reward
from airsled.scheme import observation_box
from test_agents import (
    N_ACTIONS,
    RP,
    RTOL,
    S_NEXT,
    TRACK,
    S,
    grad_ln_pi,
    phi_of,
    pi_of,
    td_error,
    weights,
)

POLICY = halves.make(SchemeParams(), RigProfile())  # the exploration policy of §3.1


@pytest.fixture
def case():
    theta, w = weights()
    return theta, w, phi_of(*S), phi_of(*S_NEXT)


# --------------------------------------------------------------------------------------
# §3.2 Off-PAC with trace decays 0
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "behaviour_prob", [1.0 / 6.0, 1.0], ids=["b=1/6 random half", "b=1 forced safety action"]
)
def test_offpac_is_importance_weighted_one_step_actor_critic(case, behaviour_prob) -> None:
    """rho = pi(A|S) / b(A|S); Delta w = alpha_OP rho delta phi;
    Delta theta = alpha_OP rho delta grad ln pi(A|S)."""
    theta, w, phi, phi_next = case
    a, r, alpha_op = 4, -0.09, 0.03
    pi = pi_of(theta, phi)
    rho = pi[a] / behaviour_prob
    delta_expected = td_error(w, phi, phi_next, r)
    exp_w = w + alpha_op * rho * delta_expected * phi
    exp_theta = theta + alpha_op * rho * delta_expected * grad_ln_pi(theta, phi, a)
    delta, got_rho = offpac_update(
        theta, w, phi, phi_next, r, a, pi.copy(), behaviour_prob, alpha_op, 1.0, alpha_op, phi
    )
    assert got_rho == pytest.approx(rho, rel=RTOL)
    assert delta == pytest.approx(delta_expected, rel=RTOL)
    np.testing.assert_allclose(w, exp_w, rtol=RTOL)
    np.testing.assert_allclose(theta, exp_theta, rtol=RTOL)


def learner_with(algo, variant, theta, w, agent=None, seed=0, stored=()):
    """The learner of the scheme (the air sled's state box, 11 actions) holding theta and w,
    its replay memory holding ``stored`` ((x, v, x', v', R), action) quadruples."""
    low, high = observation_box(RigProfile())
    learner = make_learner(
        algo, variant, low=low, high=high, n_actions=N_ACTIONS,
        rng=np.random.default_rng(seed), agent=agent or AgentParams(),
    )  # fmt: skip
    learner.set_weights({"theta": theta, "w": w})
    m = learner.memory
    for (x, v, x2, v2, r), a in stored:
        replay_push(m.transitions, m.actions, m.meta, np.array([x, v]), a, np.array([x2, v2]), r)
    return learner


def _explore_step(algo, variant, x, v, action, b, x2, v2, theta, w, stored=(), **kw):
    """One exploration step of the learner; returns (R of the rig, theta', w')."""
    learner = learner_with(algo, variant, theta, w, stored=stored, **kw)
    r = rig_reward(RP, x2)
    learner.learn_explore(np.array([x, v]), action, b, r, np.array([x2, v2]), False)
    return r, learner.state.theta, learner.state.w


@pytest.mark.parametrize("algo", ["a2c", "a2c-lambda", "ppo"])
def test_exploration_step_under_offpac_uses_alpha_op_3_alpha(algo) -> None:
    """Table 1: alpha_OP = 3 alpha; the exploration step is Off-PAC on (S, A, R, S') with
    R = -(x' - 0.6)^2 and the current pi for rho."""
    theta, w = weights(3)
    (x, v), (x2, v2), a, b = (0.9, 0.3), (0.915, 0.28), 2, 1.0 / 6.0
    phi, phi_next = phi_of(x, v), phi_of(x2, v2)
    r = -((x2 - 0.6) ** 2)
    rho = pi_of(theta, phi)[a] / b
    delta = td_error(w, phi, phi_next, r)
    exp_w = w + 3 * 0.01 * rho * delta * phi
    exp_theta = theta + 3 * 0.01 * rho * delta * grad_ln_pi(theta, phi, a)
    got_r, got_theta, got_w = _explore_step(algo, "offpac", x, v, a, b, x2, v2, theta, w)
    assert got_r == pytest.approx(r, rel=RTOL)
    np.testing.assert_allclose(got_w, exp_w, rtol=RTOL)
    np.testing.assert_allclose(got_theta, exp_theta, rtol=RTOL)


def test_base_variant_learns_nothing_during_exploration() -> None:
    """§3.2: without Off-PAC or replay, 'the period of each exploration episode occurs without
    updating any weights for the actor or critic'."""
    theta, w = weights(4)
    _, got_theta, got_w = _explore_step("a2c", "base", 0.5, 0.0, 1, 1 / 6, 0.49, -0.02, theta, w)
    np.testing.assert_array_equal(got_theta, theta)
    np.testing.assert_array_equal(got_w, w)


# --------------------------------------------------------------------------------------
# §3.2 experience replay
# --------------------------------------------------------------------------------------
QUAD = (0.2, 0.4, 0.22, 0.38, -0.1444)  # (x, v, x', v', R)


def _replay_expected(theta, w, quads, draws, alpha, critic):
    """Each draw: features of S and S', pi and delta from the current weights, then
    theta += alpha delta grad ln pi(A|S) with ratio 1 (and w += alpha delta phi if critic)."""
    for (x, v, x2, v2, r), a in quads[:draws]:
        phi, phi_next = phi_of(x, v), phi_of(x2, v2)
        delta = td_error(w, phi, phi_next, r)
        theta = theta + alpha * delta * grad_ln_pi(theta, phi, a)
        if critic:
            w = w + alpha * delta * phi
    return theta, w


@pytest.mark.parametrize("critic", [0, 1], ids=["algorithm-1-actor-only", "critic-option"])
def test_replay_repeats_ratio_one_updates_on_the_stored_quadruple(critic) -> None:
    """One quadruple in the buffer: all 10 draws replay it, each from the weights the previous
    draw left; Algorithm 1 updates theta only, the option also updates w."""
    theta, w = weights(5)
    alpha = 0.2 * 0.01  # alpha_ER of A2C (Table 1)
    exp_theta, exp_w = _replay_expected(theta, w, [(QUAD, 7)] * 10, 10, alpha, critic)
    agent = AgentParams(replay_critic=bool(critic))
    _, got_theta, got_w = _explore_step(
        "a2c", "er", 0.5, 0.0, 3, 1 / 6, 0.5, -0.02, theta, w, stored=[(QUAD, 7)], agent=agent
    )
    np.testing.assert_allclose(got_theta, exp_theta, rtol=RTOL)
    np.testing.assert_allclose(got_w, exp_w, rtol=RTOL)


def test_replay_draws_uniformly_from_the_stored_quadruples() -> None:
    """Each draw picks one of the stored quadruples uniformly, with replacement, from the rng's
    next uniform (k = floor(u count)); the updates follow in draw order."""
    stored = [
        ((0.2, 0.4, 0.22, 0.38, -0.1444), 7),
        ((0.7, -0.1, 0.69, -0.12, -0.0081), 2),
        ((1.0, 0.0, 0.99, -0.02, -0.1521), 9),
    ]
    draws, alpha = 10, 0.001
    u = np.random.default_rng(42).random(draws)
    picked = [stored[int(k)] for k in np.floor(u * len(stored))]
    assert len({a for _, a in picked}) == 3, "the seed is meant to draw every quadruple"
    theta, w = weights(6)
    exp_theta, exp_w = _replay_expected(theta, w, picked, draws, alpha, critic=1)
    agent = AgentParams(alpha=alpha / 0.2, replay_critic=True)  # alpha_ER = 0.2 alpha = 0.001
    _, got_theta, got_w = _explore_step(
        "a2c", "er", 0.5, 0.0, 3, 1 / 6, 0.5, -0.02, theta, w, stored, agent=agent, seed=42
    )
    np.testing.assert_allclose(got_theta, exp_theta, rtol=RTOL)
    np.testing.assert_allclose(got_w, exp_w, rtol=RTOL)


def test_replay_buffer_keeps_the_most_recent_quadruples() -> None:
    """§3.2: the buffer holds the most recent quadruples; older ones are overwritten. A row is
    (S, S', R) flattened: (x, v, x', v', R)."""
    transitions, actions, meta = new_memory(3, 2)
    for k in range(5):
        s, s2 = np.array([0.1 * k, 0.0]), np.array([0.1 * k + 0.01, 0.1])
        replay_push(transitions, actions, meta, s, k, s2, -0.01 * k)
    assert meta[0] == 3  # count
    assert sorted(actions.tolist()) == [2, 3, 4]
    assert sorted(np.round(transitions[:, 0], 12).tolist()) == [0.2, 0.3, 0.4]
    row = transitions[actions.tolist().index(4)]
    np.testing.assert_allclose(row, [0.4, 0.0, 0.41, 0.1, -0.04], rtol=RTOL)


def test_replay_on_an_empty_buffer_does_nothing() -> None:
    theta, w = weights(7)
    _, got_theta, got_w = _explore_step("a2c", "er", 0.5, 0.0, 3, 1 / 6, 0.5, -0.02, theta, w)
    np.testing.assert_array_equal(got_theta, theta)
    np.testing.assert_array_equal(got_w, w)


def test_training_steps_fill_the_replay_memory_only_under_er() -> None:
    """Algorithm 1: ER stores each training step's (S, A, S', R); the other variants store
    nothing."""
    theta, w = weights(9)
    for variant, stored in (("er", 1), ("base", 0), ("offpac", 0)):
        learner = learner_with("a2c", variant, theta, w)
        s, s2 = np.array([0.35, -0.2]), np.array([0.34, -0.25])
        a, weight = learner.act(s)
        learner.learn(s, a, weight, -0.0676, s2, False)
        assert learner.memory.meta[0] == stored
        if stored:
            np.testing.assert_array_equal(
                learner.memory.transitions[0], [0.35, -0.2, 0.34, -0.25, -0.0676]
            )
            assert learner.memory.actions[0] == a


@pytest.mark.parametrize("algo, factor", [("a2c", 0.2), ("a2c-lambda", 0.2), ("ppo", 0.1)])
def test_exploration_step_under_er_is_ten_actor_replays_at_alpha_er(algo, factor) -> None:
    """Table 1 / §3.2: at every exploration step 10 replayed ratio-1 actor updates at
    alpha_ER = 0.2 alpha (A2C, A2C(lambda)) or 0.1 alpha (PPO); the critic is left alone."""
    assert AgentParams().replay_critic is False
    theta, w = weights(8)
    exp_theta, _ = _replay_expected(theta, w, [(QUAD, 1)] * 10, 10, factor * 0.01, critic=0)
    _, got_theta, got_w = _explore_step(
        algo, "er", 0.5, 0.0, 3, 1 / 6, 0.5, -0.02, theta, w, stored=[(QUAD, 1)]
    )
    np.testing.assert_allclose(got_theta, exp_theta, rtol=RTOL)
    np.testing.assert_array_equal(got_w, w)


# --------------------------------------------------------------------------------------
# §3.1 the exploration policy b and its safety zone
# --------------------------------------------------------------------------------------
LOW, HIGH = 0, 1
LOW_HALF, HIGH_HALF = set(range(0, 6)), set(range(5, 11))  # motor values 0-50 and 50-100
MAX_ACTION, MIN_ACTION = 10, 0


@pytest.mark.parametrize("half", [LOW, HIGH])
@pytest.mark.parametrize("x, v", [(0.0, 0.0), (0.03, -0.4), (0.049, 0.099), (0.01, 0.05)])
def test_bottom_zone_forces_the_max_action(half, x, v) -> None:
    """§3.1: within 5 cm of the bottom end, unless moving up at >= 0.1 m/s, the maximum action
    is forced, whatever the active half; b = 1 for it."""
    a, b, override = halves.half_action(POLICY, x, v, half, np.random.default_rng(0))
    assert (a, b, override) == (MAX_ACTION, 1.0, 1)


@pytest.mark.parametrize("half", [LOW, HIGH])
@pytest.mark.parametrize("x, v", [(1.2, 0.0), (1.17, 0.4), (1.151, -0.099), (1.19, -0.05)])
def test_top_zone_forces_the_min_action(half, x, v) -> None:
    """§3.1: within 5 cm of the top end, unless moving down at >= 0.1 m/s, the minimum action
    is forced; b = 1."""
    a, b, override = halves.half_action(POLICY, x, v, half, np.random.default_rng(0))
    assert (a, b, override) == (MIN_ACTION, 1.0, 1)


@pytest.mark.parametrize(
    "x, v",
    [(0.02, 0.1), (0.02, 0.5), (1.18, -0.1), (1.18, -0.6), (0.051, -0.5), (1.149, 0.5)],
    ids=[
        "bottom-exactly-0.1-up",
        "bottom-fast-up",
        "top-exactly-0.1-down",
        "top-fast-down",
        "just-outside-bottom-zone",
        "just-outside-top-zone",
    ],
)
def test_safety_zone_exempts_moving_to_the_centre_and_ends_at_5_cm(x, v) -> None:
    """'does not have a velocity of at least 0.1 m/s toward the center': 0.1 m/s exempts."""
    for half, allowed in ((LOW, LOW_HALF), (HIGH, HIGH_HALF)):
        a, b, override = halves.half_action(POLICY, x, v, half, np.random.default_rng(0))
        assert override == 0 and a in allowed and b == pytest.approx(1 / 6, rel=RTOL)


@pytest.mark.parametrize(
    "half, allowed", [(LOW, LOW_HALF), (HIGH, HIGH_HALF)], ids=["six-lowest", "six-highest"]
)
def test_exploration_actions_are_uniform_over_the_half(half, allowed) -> None:
    """§3.1: random actions from 'the six lowest motor outputs' or 'the six highest', uniform,
    so b(A|S) = 1/6 (chi-square, fixed seed)."""
    rng = np.random.default_rng(6)
    picks = [halves.half_action(POLICY, 0.6, 0.0, half, rng) for _ in range(12000)]
    assert {a for a, _, _ in picks} == allowed
    assert all(b == pytest.approx(1 / 6, rel=RTOL) and o == 0 for _, b, o in picks)
    counts = np.bincount([a for a, _, _ in picks], minlength=N_ACTIONS)[sorted(allowed)]
    assert stats.chisquare(counts).pvalue > 1e-3


@settings(max_examples=400, deadline=None)
@given(
    x=st.floats(0.0, TRACK, allow_nan=False),
    v=st.floats(-2.0, 2.0, allow_nan=False),
    half=st.sampled_from([LOW, HIGH]),
    seed=st.integers(0, 2**32 - 1),
)
def test_exploration_policy_is_forced_exactly_in_the_safety_zone(x, v, half, seed) -> None:
    """For any state: the max action iff x < 5 cm and v < 0.1; the min action iff
    x > 1.15 m and v > -0.1; otherwise an action of the active half with b = 1/6."""
    a, b, override = halves.half_action(POLICY, x, v, half, np.random.default_rng(seed))
    if x < 0.05 and v < 0.1:
        assert (a, b, override) == (MAX_ACTION, 1.0, 1)
    elif x > TRACK - 0.05 and v > -0.1:
        assert (a, b, override) == (MIN_ACTION, 1.0, 1)
    else:
        assert override == 0
        assert a in (LOW_HALF if half == LOW else HIGH_HALF)
        assert b == pytest.approx(1 / 6, rel=RTOL)


# --------------------------------------------------------------------------------------
# ER's feature cache: phi of a stored observation is computed once, with the same numbers
# --------------------------------------------------------------------------------------
#: the cache's bytes (None: as it comes) and the rows that gives a memory of 100 transitions
CACHES = {"none": (0, 0), "7 rows, shared": (7 * 16 * 8, 7), "a row a transition": (None, 100)}


@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_er_gives_the_same_run_whatever_its_feature_cache_holds(algo, monkeypatch) -> None:
    """The replayed quadruples' features come from a cache of the memory's rows (tagged with the
    observation each is phi of): a run is the same to the last bit with no cache, with a cache
    smaller than the memory (rows evict each other) and with one row per transition, while the
    ring overwrites its oldest quadruples."""
    from airsled.learners import actor_critic
    from airsled.scheme import Run

    scheme = SchemeParams(n_episodes=15, train_steps=50, explore_steps=40, replay_episodes=2)
    agent = AgentParams(step_scaling="fourier")
    runs = {}
    for name, (cache_bytes, rows) in CACHES.items():
        if cache_bytes is not None:
            monkeypatch.setattr(actor_critic, "REPLAY_CACHE_BYTES", cache_bytes)
        else:
            monkeypatch.undo()
        run = Run(algo, "er", seed=4, agent=agent, scheme=scheme).run()
        assert run.learner.memory.meta[0] == 100 and len(run.learner.arrays.row_phi) == rows
        runs[name] = run
    assert (runs["none"].learner.arrays.theta != 0).any()
    for name, run in runs.items():
        assert [r.ret for r in run.records] == [r.ret for r in runs["none"].records], name
        np.testing.assert_array_equal(run.learner.arrays.theta, runs["none"].learner.arrays.theta)


def test_er_cache_follows_a_memory_loaded_from_a_checkpoint(monkeypatch) -> None:
    """A memory loaded into a learner (set_state) holds other observations than its cache was
    filled from: the replays use phi of the loaded ones, as a learner without a cache does
    (here on a 3-dimensional box, the d-dimensional basis)."""
    from airsled.learners import actor_critic

    low, high = np.array([-1.0, 0.0, -2.0]), np.array([1.0, 1.0, 2.0])
    scheme = SchemeParams(train_steps=20, replay_episodes=1)

    def learner(seed: int):
        return make_learner(
            "a2c", "er", low=low, high=high, n_actions=3, rng=np.random.default_rng(seed),
            agent=AgentParams(fourier_order=2), scheme=scheme,
        )  # fmt: skip

    def fill(lr, seed: int) -> None:
        rng = np.random.default_rng(seed)
        s = rng.uniform(low, high)
        for _ in range(25):  # consecutive steps: S' is the next quadruple's S
            s2 = rng.uniform(low, high)
            a, weight = lr.act(s)
            lr.learn(s, a, weight, -float(s2[0] ** 2), s2, False)
            s = s2

    cached, other = learner(0), learner(1)
    assert cached.arrays.row_phi.shape == (20, 27)
    fill(cached, 10)
    cached.learn_explore(low, 0, 1 / 3, 0.0, low, False)  # the cache now holds its own rows
    fill(other, 11)
    state = other.get_state()
    monkeypatch.setattr(actor_critic, "REPLAY_CACHE_BYTES", 0)
    uncached = learner(2)
    assert uncached.arrays.row_phi.shape == (0, 27)
    for lr in (cached, uncached):
        lr.set_state(state)
        for _ in range(3):
            lr.learn_explore(low, 0, 1 / 3, 0.0, low, False)
    np.testing.assert_array_equal(cached.arrays.theta, uncached.arrays.theta)
    assert np.isfinite(cached.arrays.theta).all() and (cached.arrays.theta != 0).any()
