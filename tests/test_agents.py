"""The learner's compiled kernels against the paper's equations (§2.1, §4.2); the
exploration-episode updates and the exploration policy (§3.1-3.2) are test_learners_explore.py.

Each update rule is checked on a tiny case against the update derived here, with plain numpy,
from the paper's equations: the kernels under test are called only to be tested, never to
produce an expected value. The pieces the paper fixes:

* Critic v(S, w) = w . phi(S), so grad v = phi(S) (§2.1, linear function approximation).
* Actor: softmax over linear preferences theta[b] . phi(S); with state-action features
  x(S, b) = one-hot(b) (x) phi(S), eq. 3 is grad ln pi(A|S) = x(S, A) - sum_b pi(b|S) x(S, b).
* eq. 4  delta = R + gamma v(S') - v(S), gamma = 1.
* eq. 1-2 (A2C): Delta w = alpha delta grad v, Delta theta = alpha delta grad ln pi.
* eq. 5-8 (A2C(lambda)): z_w <- gamma lambda_w z_w + grad v, z_theta <- gamma lambda_theta z_theta
  + grad ln pi, Delta w = alpha delta z_w, Delta theta = alpha delta z_theta.
* eq. 9 (PPO): L = min(r delta, clip(r, 1 - eps, 1 + eps) delta), r = pi(A|S) / pi_old(A|S).
* §3.2 Off-PAC with trace decays 0: rho = pi(A|S) / b(A|S), b = 1/6 (uniform over the active
  half) or 1 (a forced safety action).
* §3.2 / Algorithm 1 experience replay: ratio 1, theta only unless the critic option is on.
* eq. 12: deterministic epsilon-greedy weights the actor step by pi(A|S) / pi_b(A|S), pi_b = 1
  for a greedy pick and 1/11 for a random pick.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from airsled.agents.a2c import a2c_update
from airsled.agents.a2c_lambda import a2c_lambda_update
from airsled.agents.policy import add_grad_log_pi, select_action, softmax_policy
from airsled.agents.ppo import ppo_update
from airsled.params import AgentParams, ParameterError, RigProfile

RTOL = 1e-12
N_ACTIONS = 11  # motor values 0, 10, ..., 100 (§3.3)
TRACK = 1.2  # m (§3.3)
RP = RigProfile().kernel_params()


# --------------------------------------------------------------------------------------
# The paper's equations in plain numpy
# --------------------------------------------------------------------------------------
def phi_of(x: float, v: float, order: int = 3) -> np.ndarray:
    """Fourier features cos(pi c . s~), s~ = (x / 1.2, (v + 1) / 2) (§2.1)."""
    s = np.clip([x / TRACK, (v + 1.0) / 2.0], 0.0, 1.0)
    c = np.array(list(itertools.product(range(order + 1), repeat=2)), dtype=float)
    return np.cos(np.pi * c @ s)


def pi_of(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Softmax policy over the linear preferences theta[b] . phi (§2.1)."""
    h = theta @ phi
    e = np.exp(h - h.max())
    return e / e.sum()


def state_action_features(phi: np.ndarray, b: int, n_actions: int = N_ACTIONS) -> np.ndarray:
    """x(S, b) = one-hot(b) (x) phi(S), shaped like theta."""
    out = np.zeros((n_actions, phi.shape[0]))
    out[b] = phi
    return out


def grad_ln_pi(theta: np.ndarray, phi: np.ndarray, a: int) -> np.ndarray:
    """eq. 3: x(S, A) - sum_b pi(b|S) x(S, b)."""
    pi = pi_of(theta, phi)
    n = theta.shape[0]
    return state_action_features(phi, a, n) - sum(
        pi[b] * state_action_features(phi, b, n) for b in range(n)
    )


def td_error(w, phi, phi_next, r, gamma=1.0) -> float:
    """eq. 4."""
    return r + gamma * w @ phi_next - w @ phi


def a2c_expected(theta, w, phi, phi_next, r, a, weight, alpha, gamma=1.0):
    """eq. 1-2 (weighted per eq. 12): returns (theta', w', delta)."""
    delta = td_error(w, phi, phi_next, r, gamma)
    return (
        theta + alpha * delta * weight * grad_ln_pi(theta, phi, a),
        w + alpha * delta * phi,
        delta,
    )


def ppo_expected(theta, w, phi, phi_next, r, a, weight, alpha, eps, epochs, clip=True):
    """`epochs` ascent passes on eq. 9 with pi_old frozen; returns (theta', w', delta, passes).

    grad of min(r delta, clip(r) delta): the first branch is the min (and carries the
    gradient delta grad r = delta r grad ln pi) while 1 - eps <= r <= 1 + eps or while r delta
    is below the clipped value; otherwise the min is the constant clip(r) delta, gradient 0.
    A zero-gradient pass leaves theta unchanged, so every later pass is zero too.
    """
    delta = td_error(w, phi, phi_next, r)
    pi_old = pi_of(theta, phi)[a]
    passes = 0
    for _ in range(epochs):
        ratio = pi_of(theta, phi)[a] / pi_old
        clipped_ratio = min(max(ratio, 1.0 - eps), 1.0 + eps)
        first_branch_is_min = ratio * delta <= clipped_ratio * delta
        if clip and not first_branch_is_min:
            continue
        theta = theta + alpha * weight * delta * ratio * grad_ln_pi(theta, phi, a)
        passes += 1
    return theta, w + alpha * delta * phi, delta, passes


# --------------------------------------------------------------------------------------
# A tiny case: small non-zero random weights and two known states
# --------------------------------------------------------------------------------------
S = (0.35, -0.2)
S_NEXT = (0.34, -0.25)


def weights(seed: int = 0, n_features: int = 16) -> tuple[np.ndarray, np.ndarray]:
    g = np.random.default_rng(seed)
    return 0.1 * g.standard_normal((N_ACTIONS, n_features)), 0.1 * g.standard_normal(n_features)


@pytest.fixture
def case():
    theta, w = weights()
    return theta, w, phi_of(*S), phi_of(*S_NEXT)


# --------------------------------------------------------------------------------------
# eq. 3: the score function
# --------------------------------------------------------------------------------------
def test_grad_ln_pi_is_eq_3_and_the_true_gradient(case) -> None:
    """eq. 3 with one-hot state-action features, and the finite-difference gradient of
    ln pi(A|S) in theta: the kernel's ``theta += c grad ln pi`` applies exactly that."""
    theta, _, phi, _ = case
    a = 4
    got = np.zeros_like(theta)
    add_grad_log_pi(got, phi, pi_of(theta, phi), a, 1.0)
    np.testing.assert_allclose(got, grad_ln_pi(theta, phi, a), rtol=RTOL, atol=1e-15)

    h = 1e-6
    numeric = np.zeros_like(theta)
    for idx in np.ndindex(theta.shape):
        up, down = theta.copy(), theta.copy()
        up[idx] += h
        down[idx] -= h
        numeric[idx] = (np.log(pi_of(up, phi)[a]) - np.log(pi_of(down, phi)[a])) / (2 * h)
    np.testing.assert_allclose(got, numeric, rtol=1e-6, atol=1e-9)


# --------------------------------------------------------------------------------------
# eq. 1-4: A2C
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("weight", [1.0, 0.37], ids=["stochastic", "eq12-weight"])
@pytest.mark.parametrize("gamma", [1.0, 0.9], ids=["paper-gamma", "gamma-0.9"])
def test_a2c_update_is_eq_1_to_4(case, weight: float, gamma: float) -> None:
    """delta = R + gamma v(S') - v(S); Delta w = alpha delta phi(S);
    Delta theta = alpha delta weight grad ln pi(A|S), pi taken before the update."""
    theta, w, phi, phi_next = case
    r, a, alpha = -0.0625, 7, 0.01
    exp_theta, exp_w, exp_delta = a2c_expected(theta, w, phi, phi_next, r, a, weight, alpha, gamma)
    probs = pi_of(theta, phi)
    delta = a2c_update(theta, w, phi, phi_next, r, a, probs, weight, alpha, gamma, alpha, phi)
    assert delta == pytest.approx(exp_delta, rel=RTOL)
    np.testing.assert_allclose(w, exp_w, rtol=RTOL)
    np.testing.assert_allclose(theta, exp_theta, rtol=RTOL)


def test_a2c_at_zero_weights_critic_learns_the_reward(case) -> None:
    """§3.1's optimistic zero init: at theta = w = 0, delta = R and w moves by alpha R phi."""
    _, _, phi, phi_next = case
    theta, w = np.zeros((N_ACTIONS, 16)), np.zeros(16)
    probs = np.full(N_ACTIONS, 1.0 / N_ACTIONS)
    delta = a2c_update(theta, w, phi, phi_next, -0.04, 2, probs, 1.0, 0.01, 1.0, 0.01, phi)
    assert delta == -0.04
    np.testing.assert_allclose(w, 0.01 * -0.04 * phi, rtol=RTOL)
    # a negative delta makes the taken action less likely, every other action more likely
    assert pi_of(theta, phi)[2] < 1.0 / N_ACTIONS


# --------------------------------------------------------------------------------------
# eq. 5-8: A2C(lambda) over consecutive steps, so that the traces matter
# --------------------------------------------------------------------------------------
TRAJECTORY = [  # (x, v), the action taken there, the reward of the step, its eq. 12 weight
    ((0.35, -0.2), 3, -0.0676, 1.0),
    ((0.34, -0.25), 8, -0.0729, 0.6),
    ((0.33, -0.1), 5, -0.0784, 1.0),
    ((0.325, 0.05), None, None, None),
]


@pytest.mark.parametrize(
    "gamma, lambda_w, lambda_theta",
    [(1.0, 0.4, 0.4), (1.0, 0.4, 0.7), (0.9, 0.5, 0.3)],
    ids=["table-1", "distinct-lambdas", "gamma-0.9"],
)
def test_a2c_lambda_is_eq_5_to_8_over_three_steps(gamma, lambda_w, lambda_theta) -> None:
    """Three consecutive steps from zero traces: each step decays both traces by gamma lambda,
    adds the current gradients (eq. 5-6), then moves w and theta along the traces (eq. 7-8)."""
    theta, w = weights(1)
    z_theta, z_w = np.zeros_like(theta), np.zeros_like(w)
    e_theta, e_w, e_zt, e_zw = theta.copy(), w.copy(), z_theta.copy(), z_w.copy()
    alpha = 0.01
    for (s, a, r, weight), (s_next, *_) in itertools.pairwise(TRAJECTORY):
        phi, phi_next = phi_of(*s), phi_of(*s_next)
        # the paper, by hand
        delta_expected = td_error(e_w, phi, phi_next, r, gamma)
        e_zw = gamma * lambda_w * e_zw + phi
        e_zt = gamma * lambda_theta * e_zt + weight * grad_ln_pi(e_theta, phi, a)
        e_w = e_w + alpha * delta_expected * e_zw
        e_theta = e_theta + alpha * delta_expected * e_zt
        # the kernel
        probs = pi_of(theta, phi)
        delta = a2c_lambda_update(
            theta,
            w,
            z_theta,
            z_w,
            phi,
            phi_next,
            r,
            a,
            probs,
            weight,
            alpha,
            gamma,
            lambda_w,
            lambda_theta,
            alpha,
            phi,
        )
        assert delta == pytest.approx(delta_expected, rel=RTOL)
        np.testing.assert_allclose(z_w, e_zw, rtol=RTOL)
        np.testing.assert_allclose(z_theta, e_zt, rtol=RTOL, atol=1e-15)
        np.testing.assert_allclose(w, e_w, rtol=RTOL)
        np.testing.assert_allclose(theta, e_theta, rtol=RTOL)
    # the traces mattered: the third step moved weights along the first step's gradient too
    a2c_like = phi_of(*TRAJECTORY[2][0])
    assert not np.allclose(z_w, a2c_like)


def test_a2c_lambda_with_zero_decay_is_one_step_a2c() -> None:
    """lambda = 0 makes each trace the current gradient: eq. 5-8 become eq. 1-2."""
    theta, w = weights(2)
    z_theta, z_w = np.full_like(theta, 9.0), np.full_like(w, 9.0)  # stale traces are erased
    phi, phi_next = phi_of(*S), phi_of(*S_NEXT)
    exp_theta, exp_w, _ = a2c_expected(theta, w, phi, phi_next, -0.1, 6, 0.8, 0.01)
    a2c_lambda_update(
        theta,
        w,
        z_theta,
        z_w,
        phi,
        phi_next,
        -0.1,
        6,
        pi_of(theta, phi),
        0.8,
        0.01,
        1.0,
        0.0,
        0.0,
        0.01,
        phi,
    )
    np.testing.assert_allclose(w, exp_w, rtol=RTOL)
    np.testing.assert_allclose(theta, exp_theta, rtol=RTOL)


def test_table_1_lambdas_reach_only_a2c_lambda() -> None:
    """Table 1: lambda_w = lambda_theta = 0.4 for A2C(lambda); A2C and PPO have no traces."""
    ap = AgentParams()
    k = ap.kernel_params("a2c-lambda", "base", "stochastic")
    assert (k.lambda_w, k.lambda_theta) == (0.4, 0.4)
    for algo in ("a2c", "ppo"):
        k = ap.kernel_params(algo, "base", "stochastic")
        assert (k.lambda_w, k.lambda_theta) == (0.0, 0.0)


# --------------------------------------------------------------------------------------
# eq. 9: PPO, and its clip at work
# --------------------------------------------------------------------------------------
EPS = 0.2  # the clip epsilon (§2.1, Table 1)
EPOCHS = 4  # AgentParams.ppo_epochs default


def _ppo_kernel(theta, w, phi, phi_next, r, a, weight=1.0, alpha=0.01, epochs=EPOCHS):
    probs = pi_of(theta, phi)
    return ppo_update(
        theta,
        w,
        phi,
        phi_next,
        r,
        a,
        probs,
        weight,
        alpha,
        1.0,
        EPS,
        epochs,
        np.empty(N_ACTIONS),
        alpha,
        phi,
    )


@pytest.mark.parametrize("reward", [1.0, -1.5], ids=["delta>0", "delta<0"])
def test_ppo_clip_binds_and_stops_the_passes(case, reward: float) -> None:
    """eq. 9: once r = pi/pi_old leaves [1 - eps, 1 + eps] on the side delta pushes it, the min
    takes the constant clipped term, its gradient is 0 and the remaining passes change nothing.
    The result is neither the unclipped passes nor one A2C step."""
    theta, w, phi, phi_next = case
    a = 3
    pi_old = pi_of(theta, phi)[a]
    exp_theta, exp_w, exp_delta, exp_passes = ppo_expected(
        theta, w, phi, phi_next, reward, a, 1.0, 0.01, EPS, EPOCHS
    )
    assert 1 < exp_passes < EPOCHS, "the case is meant to clip after a PPO-only pass"

    theta0, w0 = theta.copy(), w.copy()
    delta, passes, clipped = _ppo_kernel(theta, w, phi, phi_next, reward, a)
    assert delta == pytest.approx(exp_delta, rel=RTOL)
    assert (passes, clipped) == (exp_passes, 1)
    np.testing.assert_allclose(theta, exp_theta, rtol=RTOL)
    np.testing.assert_allclose(w, exp_w, rtol=RTOL)

    ratio = pi_of(theta, phi)[a] / pi_old
    assert (ratio > 1 + EPS) if exp_delta > 0 else (ratio < 1 - EPS)

    unclipped, *_ = ppo_expected(
        theta0, w0, phi, phi_next, reward, a, 1.0, 0.01, EPS, EPOCHS, clip=False
    )
    one_a2c_step, *_ = a2c_expected(theta0, w0, phi, phi_next, reward, a, 1.0, 0.01)
    assert np.abs(theta - unclipped).max() > 1e-4
    assert np.abs(theta - one_a2c_step).max() > 1e-4


def test_ppo_with_an_action_of_zero_probability_takes_one_finite_pass(case) -> None:
    """A saturated policy can give the taken action pi_old(A|S) = 0 (an epsilon-greedy random
    pick): the first pass (r = 1, A2C's actor step) is taken, then the passes stop, with finite
    weights instead of a division by zero."""
    theta, w, phi, phi_next = case
    a = 3
    theta[:] = 0.0
    theta[0] = 800.0 / max(np.abs(phi).sum(), 1e-9)  # action 0 takes all the probability
    theta[0] *= np.sign(phi)
    assert pi_of(theta, phi)[a] == 0.0
    delta, passes, clipped = _ppo_kernel(theta, w, phi, phi_next, 1.0, a)
    assert (passes, clipped) == (1, 0)
    assert np.isfinite(theta).all() and np.isfinite(w).all() and np.isfinite(delta)


@pytest.mark.parametrize("weight", [1.0, 2.5], ids=["stochastic", "eq12-weight"])
def test_ppo_clip_idle_when_the_ratio_stays_inside(case, weight: float) -> None:
    """A small delta keeps r inside [1 - eps, 1 + eps] for all passes: every pass is the
    gradient delta r grad ln pi (times the eq. 12 weight), as without any clip."""
    theta, w, phi, phi_next = case
    a, reward = 6, -0.05
    pi_old = pi_of(theta, phi)[a]
    exp_theta, exp_w, exp_delta, exp_passes = ppo_expected(
        theta, w, phi, phi_next, reward, a, weight, 0.01, EPS, EPOCHS
    )
    unclipped, *_ = ppo_expected(
        theta, w, phi, phi_next, reward, a, weight, 0.01, EPS, EPOCHS, clip=False
    )
    np.testing.assert_array_equal(exp_theta, unclipped)
    delta, passes, clipped = _ppo_kernel(theta, w, phi, phi_next, reward, a, weight)
    assert delta == pytest.approx(exp_delta, rel=RTOL)
    assert (passes, clipped) == (EPOCHS, 0) == (exp_passes, 0)
    np.testing.assert_allclose(theta, exp_theta, rtol=RTOL)
    np.testing.assert_allclose(w, exp_w, rtol=RTOL)
    assert 1 - EPS <= pi_of(theta, phi)[a] / pi_old <= 1 + EPS


@pytest.mark.parametrize("reward", [-1.0, -0.3, -0.05, 0.05, 0.3])
def test_ppo_never_silently_reduces_to_a2c(case, reward: float) -> None:
    """docs/algorithms.md: with ppo_epochs >= 2 and a delta large enough to matter, PPO's actor
    step is not A2C's (the first pass has r = 1 and is A2C's; the later passes are PPO's own)."""
    theta, w, phi, phi_next = case
    a = 9
    one_a2c_step, *_ = a2c_expected(theta, w, phi, phi_next, reward, a, 1.0, 0.01)
    _ppo_kernel(theta, w, phi, phi_next, reward, a)
    assert np.abs(theta - one_a2c_step).max() > 1e-6
    assert AgentParams().kernel_params("ppo", "base", "deterministic").ppo_epochs >= 2


def test_ppo_with_no_pass_is_refused() -> None:
    """At least one pass (one pass is the reading whose actor step is A2C's; see
    tests/test_readings_options.py)."""
    with pytest.raises(ParameterError, match="ppo_epochs"):
        AgentParams(ppo_epochs=0)


def test_ppo_critic_takes_one_td0_step(case) -> None:
    """The critic of PPO is eq. 1 once per step, whatever the number of actor passes."""
    theta, w, phi, phi_next = case
    exp_w = w + 0.01 * td_error(w, phi, phi_next, -0.2) * phi
    _ppo_kernel(theta, w, phi, phi_next, -0.2, 1, epochs=7)
    np.testing.assert_allclose(w, exp_w, rtol=RTOL)


# --------------------------------------------------------------------------------------
# Probabilities: the softmax policy (§2.1)
# --------------------------------------------------------------------------------------
def softmax_of(preferences: np.ndarray) -> np.ndarray:
    """The kernel's pi for given preferences h: one feature phi = [1], theta[:, 0] = h."""
    probs = np.empty(preferences.shape[0])
    softmax_policy(np.ascontiguousarray(preferences[:, None]), np.ones(1), probs)
    return probs


preferences = st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=2, max_size=N_ACTIONS).map(
    np.array
)


@settings(max_examples=300, deadline=None)
@given(h=preferences)
def test_softmax_is_a_distribution_even_for_large_preferences(h) -> None:
    """pi(.|S) sums to 1 and is finite for preferences up to +-1e3 (max-shifted softmax)."""
    probs = softmax_of(h)
    assert np.all(np.isfinite(probs))
    assert probs.sum() == pytest.approx(1.0, abs=1e-12)
    assert probs[np.argmax(h)] >= 1.0 / h.shape[0]


@settings(max_examples=300, deadline=None)
@given(h=st.lists(st.floats(-30.0, 30.0, allow_nan=False), min_size=2, max_size=N_ACTIONS))
def test_softmax_gives_every_action_positive_probability(h) -> None:
    """A softmax policy keeps every action possible (§2.1: "each action as a probability")."""
    assert np.all(softmax_of(np.array(h)) > 0.0)


@settings(max_examples=300, deadline=None)
@given(h=preferences, shift=st.floats(-1e3, 1e3, allow_nan=False))
def test_softmax_is_invariant_to_a_common_shift(h, shift) -> None:
    """pi depends on the differences of the preferences only."""
    np.testing.assert_allclose(softmax_of(h + shift), softmax_of(h), rtol=1e-9, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(h=st.lists(st.floats(-50.0, 50.0, allow_nan=False), min_size=2, max_size=N_ACTIONS))
def test_softmax_matches_the_textbook_formula(h) -> None:
    h = np.array(h)
    e = np.exp(h - h.max())
    np.testing.assert_allclose(softmax_of(h), e / e.sum(), rtol=1e-12, atol=1e-300)


def test_softmax_at_extreme_preferences_is_exactly_greedy() -> None:
    probs = softmax_of(np.array([-1e3, 1e3, 0.0]))
    np.testing.assert_array_equal(probs, [0.0, 1.0, 0.0])


# --------------------------------------------------------------------------------------
# eq. 12: action selection and the actor weight (§4.2)
# --------------------------------------------------------------------------------------
PROBS = np.array([0.05, 0.02, 0.1, 0.08, 0.3, 0.12, 0.06, 0.04, 0.09, 0.07, 0.07])
GREEDY = 4


def _select(deterministic, epsilon, mixture, rng, probs=PROBS):
    return select_action(probs, deterministic, epsilon, mixture, rng)


def test_eq12_greedy_pick_has_weight_pi_over_one() -> None:
    """§4.2: 'When following the deterministic action selection policy this probability is equal
    to one': with epsilon = 0 every pick is greedy and the weight is pi(A|S) / 1."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, weight = _select(1, 0.0, 0, rng)
        assert (a, weight) == (GREEDY, PROBS[GREEDY])


def test_eq12_random_pick_has_weight_pi_times_eleven() -> None:
    """§4.2: for a random pick 'the action selection probability is the inverse number of
    available actions': weight pi(A|S) / (1/11), even when the random pick is the greedy one."""
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(400):
        a, weight = _select(1, 1.0, 0, rng)
        assert weight == pytest.approx(PROBS[a] * N_ACTIONS, rel=RTOL)
        seen.add(a)
    assert seen == set(range(N_ACTIONS))


def test_eq12_paper_weight_at_epsilon_0_1_is_one_of_the_two() -> None:
    """epsilon = 0.1 (§3.1): each weight is pi(A|S) or 11 pi(A|S), the latter on ~10 % of the
    picks (random non-greedy picks are the only way to a non-greedy action)."""
    rng = np.random.default_rng(2)
    n, random_weighted = 20000, 0
    for _ in range(n):
        a, weight = _select(1, 0.1, 0, rng)
        if weight == pytest.approx(PROBS[a] * N_ACTIONS, rel=RTOL):
            random_weighted += 1
        else:
            assert weight == PROBS[a]
            assert a == GREEDY
    assert random_weighted / n == pytest.approx(0.1, abs=4 * np.sqrt(0.09 / n))


@pytest.mark.parametrize("epsilon", [0.0, 0.1, 0.5, 1.0])
def test_eq12_mixture_option_uses_the_exact_epsilon_greedy_probability(epsilon) -> None:
    """The 'mixture' option (docs/algorithms.md, eq. 12):
    pi_b(A|S) = (1 - eps) 1[A = greedy] + eps / 11."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        a, weight = _select(1, epsilon, 1, rng)
        pi_b = (1 - epsilon) * (a == GREEDY) + epsilon / N_ACTIONS
        assert weight == pytest.approx(PROBS[a] / pi_b, rel=RTOL)
    assert (
        AgentParams(behaviour_ratio="mixture")
        .kernel_params("a2c", "base", "deterministic")
        .mixture_ratio
        == 1
    )


def test_epsilon_greedy_picks_follow_the_epsilon_greedy_distribution() -> None:
    """With probability 1 - eps the greedy action, else uniform over all 11 (chi-square)."""
    rng = np.random.default_rng(4)
    n, eps = 30000, 0.1
    counts = np.bincount([_select(1, eps, 0, rng)[0] for _ in range(n)], minlength=N_ACTIONS)
    expected = np.full(N_ACTIONS, eps / N_ACTIONS)
    expected[GREEDY] += 1 - eps
    assert stats.chisquare(counts, n * expected).pvalue > 1e-3


def test_greedy_ties_go_to_the_lowest_action() -> None:
    probs = np.array([0.1, 0.3, 0.3, 0.3])
    assert _select(1, 0.0, 0, np.random.default_rng(0), probs)[0] == 1


def test_stochastic_selection_samples_pi_with_weight_one() -> None:
    """§4.2 stochastic mode: A ~ pi(.|S), no correction (weight 1); sample frequencies match pi
    (chi-square, fixed seed)."""
    rng = np.random.default_rng(5)
    n = 30000
    picks = []
    for _ in range(n):
        a, weight = _select(0, 0.1, 0, rng)
        assert weight == 1.0
        picks.append(a)
    counts = np.bincount(picks, minlength=N_ACTIONS)
    assert stats.chisquare(counts, n * PROBS).pvalue > 1e-3
    # and the test has power: the same counts reject the uniform policy
    assert stats.chisquare(counts, np.full(N_ACTIONS, n / N_ACTIONS)).pvalue < 1e-6
