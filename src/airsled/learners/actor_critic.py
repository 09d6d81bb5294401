"""The paper's linear actor-critic learners: A2C (eq. 1-4), A2C(λ) (eq. 5-8) and PPO (eq. 5-9) on
the Fourier basis of the observation (paper §2.1), with stochastic or deterministic ε-greedy
selection (§4.2, eq. 12), and their exploration-step updates: Off-PAC (§3.2) and the replayed
step of experience replay (Algorithm 1).

The update rules are :mod:`airsled.agents`; this file composes them with the features and the
policy into the compiled learner interface (:mod:`airsled.learners.kernels`). Parameters are
:class:`~airsled.params.AgentKernelParams` (``AgentParams.kernel_params``); the three algorithms
share one set of kernels and branch on ``params.algo``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from airsled.agents.a2c import a2c_update
from airsled.agents.a2c_lambda import a2c_lambda_update
from airsled.agents.offpac import offpac_update
from airsled.agents.policy import greedy as greedy_action
from airsled.agents.policy import select_action, softmax_policy
from airsled.agents.ppo import ppo_update
from airsled.agents.replay import replay_step
from airsled.features import (
    box_low,
    box_span,
    divide_by_norms,
    fourier_norms,
    learner_features,
    n_features,
)
from airsled.jit import kernel
from airsled.learners import kernels as lk
from airsled.learners.base import CompiledLearner, LearnerSpec
from airsled.params import (
    ALGORITHMS,
    VARIANTS,
    AgentKernelParams,
    FloatArray,
    IntArray,
    ObsArray,
)

__all__ = ["ActorCriticArrays", "make"]

A2C, A2C_LAMBDA, PPO = (ALGORITHMS.index(a) for a in ("a2c", "a2c-lambda", "ppo"))


class ActorCriticArrays(NamedTuple):
    """The arrays of one actor-critic learner."""

    theta: np.ndarray  # actor weights (n_actions, n_features)
    w: np.ndarray  # critic weights (n_features,)
    z_theta: np.ndarray  # actor eligibility trace (A2C(λ))
    z_w: np.ndarray  # critic eligibility trace (A2C(λ))
    low: tuple[float, ...]  # the observation box: its low bounds (d of them)
    span: tuple[float, ...]  # and high - low
    norms: np.ndarray  # ‖c_i‖ of each feature (step_scaling = fourier)
    phi: np.ndarray  # scratch: phi(S)
    phi_next: np.ndarray  # scratch: phi(S')
    probs: np.ndarray  # scratch: pi(.|S)
    probs_scratch: np.ndarray  # scratch: pi during PPO passes and replay
    grad: np.ndarray  # scratch: phi with per-feature step sizes
    acted_on: np.ndarray  # the observation whose phi and pi act left in the scratch (NaN: none)
    next_of: np.ndarray  # the observation whose phi the scratch phi_next holds (NaN: none)
    row_obs: np.ndarray  # scratch: a replayed S
    row_obs_next: np.ndarray  # scratch: a replayed S'
    row_phi: np.ndarray  # ER: phi of replayed observations, by memory row (replay_cache_rows)
    row_phi_of: np.ndarray  # and the observation each row of row_phi is phi of (NaN: none)


#: what a checkpoint keeps (the rest is derived or scratch)
PERSISTENT = ("theta", "w", "z_theta", "z_w")

#: The most bytes of features ER keeps of its memory's observations (a project limit, not the
#: paper's): the Acrobot-v1 basis, 4,096 features of each of the 2,000 stored transitions of
#: the default memory (SchemeParams: 5 episodes of 400 steps), is 62.5 MiB and fits; the air
#: sled's 16 features of 2,000 transitions are 250 KiB.
REPLAY_CACHE_BYTES = 64 * 2**20


def replay_cache_rows(spec: LearnerSpec) -> int:
    """The rows of ER's feature cache: one per transition of the memory, as many as
    :data:`REPLAY_CACHE_BYTES` holds (0 for the variants that replay nothing)."""
    if spec.variant != "er":
        return 0
    capacity = spec.scheme.replay_episodes * spec.scheme.train_steps
    row_bytes = 8 * n_features(spec.agent.fourier_order, spec.obs_dim)
    return int(min(capacity, REPLAY_CACHE_BYTES // row_bytes))


def new_arrays(
    n_actions: int,
    order: int,
    low: np.ndarray,
    high: np.ndarray,
    init: float = 0.0,
    cache_rows: int = 0,
) -> ActorCriticArrays:
    d = len(low)
    f = n_features(order, d)
    return ActorCriticArrays(
        theta=np.full((n_actions, f), init),
        w=np.full(f, init),
        z_theta=np.zeros((n_actions, f)),
        z_w=np.zeros(f),
        low=box_low(low),
        span=box_span(low, high),
        norms=fourier_norms(order, d),
        phi=np.zeros(f),
        phi_next=np.zeros(f),
        probs=np.zeros(n_actions),
        probs_scratch=np.zeros(n_actions),
        grad=np.zeros(f),
        acted_on=np.full(d, np.nan),
        next_of=np.full(d, np.nan),
        row_obs=np.zeros(d),
        row_obs_next=np.zeros(d),
        row_phi=np.zeros((cache_rows, f)),
        row_phi_of=np.full((cache_rows, d), np.nan),
    )


@kernel
def copy_into(source: ObsArray, target: FloatArray) -> None:
    for i in range(source.shape[0]):
        target[i] = source[i]


# ------------------------------------------------------------------------ the steps
# Each takes its arrays one by one (see learners.kernels.implements); the interface below only
# takes them out of the named tuple.
@kernel(inline="always")
def act_step(
    params: AgentKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    theta: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    probs: FloatArray,
    acted_on: FloatArray,
    next_of: FloatArray,
    obs: ObsArray,
    rng: np.random.Generator,
) -> tuple[int, float]:
    """Features of S, pi(.|S), the choice (§4.2); returns (action, actor weight). phi(S) is the
    last update's phi(S') when S is that S' (the same numbers, computed once)."""
    if lk.same_observation(next_of, obs):
        copy_into(phi_next, phi)
    else:
        learner_features(params, low, span, obs, phi)
    softmax_policy(theta, phi, probs)
    copy_into(obs, acted_on)
    return select_action(probs, params.deterministic, params.epsilon, params.mixture_ratio, rng)


@kernel(inline="always")
def learn_step(
    params: AgentKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    theta: FloatArray,
    w: FloatArray,
    z_theta: FloatArray,
    z_w: FloatArray,
    norms: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    probs: FloatArray,
    probs_scratch: FloatArray,
    grad: FloatArray,
    acted_on: FloatArray,
    next_of: FloatArray,
    obs: ObsArray,
    action: int,
    weight: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> int:
    """The base algorithm's update of a training step; returns 1 if PPO's clip stopped it.

    ``terminal`` marks the last step of an episode treated as terminal (v(S') = 0 there;
    AgentParams.episode_end). The critic steps at ``alpha_critic`` (critic_step)."""
    if not lk.same_observation(acted_on, obs):  # not the S of the last act: afresh
        learner_features(params, low, span, obs, phi)
        softmax_policy(theta, phi, probs)
    acted_on[0] = math.nan  # theta moves: the scratch no longer holds pi(.|S)
    learner_features(params, low, span, obs_next, phi_next)
    if terminal:
        phi_next[:] = 0.0
        next_of[0] = math.nan
    else:
        copy_into(obs_next, next_of)
    g = phi
    if params.fourier_steps == 1:  # step_scaling = fourier: the steps follow phi / ‖c‖
        divide_by_norms(phi, norms, grad)
        g = grad
    clipped = 0
    if params.algo == A2C:
        a2c_update(
            theta, w, phi, phi_next, reward, action, probs, weight, params.alpha, params.gamma,
            params.alpha_critic, g,
        )  # fmt: skip
    elif params.algo == A2C_LAMBDA:
        a2c_lambda_update(
            theta, w, z_theta, z_w, phi, phi_next, reward, action, probs, weight, params.alpha,
            params.gamma, params.lambda_w, params.lambda_theta, params.alpha_critic, g,
        )  # fmt: skip
    else:
        _, _, clipped = ppo_update(
            theta, w, phi, phi_next, reward, action, probs, weight, params.alpha, params.gamma,
            params.clip_epsilon, params.ppo_epochs, probs_scratch, params.alpha_critic, g,
        )  # fmt: skip
    return clipped


@kernel(inline="always")
def greedy_step(
    params: AgentKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    theta: FloatArray,
    phi: FloatArray,
    probs: FloatArray,
    acted_on: FloatArray,
    obs: ObsArray,
) -> int:
    """The most probable action of pi(.|S) (the control test, Fig. 6)."""
    acted_on[0] = math.nan
    learner_features(params, low, span, obs, phi)
    softmax_policy(theta, phi, probs)
    return greedy_action(probs)


@kernel(inline="always")
def off_policy_step(
    params: AgentKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    theta: FloatArray,
    w: FloatArray,
    norms: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    probs: FloatArray,
    grad: FloatArray,
    acted_on: FloatArray,
    next_of: FloatArray,
    obs: ObsArray,
    action: int,
    behaviour_prob: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> None:
    """Off-PAC on an exploration transition (§3.2), importance-weighted by pi(A|S) / b(A|S)."""
    acted_on[0] = math.nan
    next_of[0] = math.nan
    learner_features(params, low, span, obs, phi)
    learner_features(params, low, span, obs_next, phi_next)
    if terminal:
        phi_next[:] = 0.0
    softmax_policy(theta, phi, probs)
    g = phi
    if params.fourier_steps == 1:
        divide_by_norms(phi, norms, grad)
        g = grad
    offpac_update(
        theta, w, phi, phi_next, reward, action, probs, behaviour_prob, params.alpha_op,
        params.gamma, params.alpha_op_critic, g,
    )  # fmt: skip


@kernel
def same_bits(a: FloatArray, i: int, a_at: int, b: FloatArray, k: int, b_at: int, d: int) -> bool:
    """Whether ``a[i, a_at:a_at + d]`` and ``b[k, b_at:b_at + d]`` are the same observation bit
    for bit (signed zeros told apart; NaN, the empty tag, equals nothing)."""
    for m in range(d):
        x = a[i, a_at + m]
        y = b[k, b_at + m]
        if x != y or math.copysign(1.0, x) != math.copysign(1.0, y):
            return False
    return True


@kernel(inline="always")
def stored_features(
    params: AgentKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    transitions: FloatArray,
    k: int,
    offset: int,
    obs: FloatArray,
    out: FloatArray,
) -> None:
    """phi of the stored observation ``transitions[k, offset:offset + d]`` into ``out``
    (``obs``: scratch for it)."""
    for j in range(obs.shape[0]):
        obs[j] = transitions[k, offset + j]
    learner_features(params, low, span, obs, out)


@kernel(inline="always")
def remember_features(
    params: AgentKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    transitions: FloatArray,
    k: int,
    offset: int,
    obs: FloatArray,
    row_phi: FloatArray,
    row_phi_of: FloatArray,
    j: int,
) -> None:
    """phi of ``transitions[k, offset:offset + d]`` into the cache's row ``j``, tagged."""
    stored_features(params, low, span, transitions, k, offset, obs, row_phi[j])
    for i in range(obs.shape[0]):
        row_phi_of[j, i] = obs[i]


@kernel(inline="always")
def replayed_steps(
    params: AgentKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    theta: FloatArray,
    w: FloatArray,
    norms: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    probs: FloatArray,
    grad: FloatArray,
    acted_on: FloatArray,
    next_of: FloatArray,
    s: FloatArray,
    s_next: FloatArray,
    row_phi: FloatArray,
    row_phi_of: FloatArray,
    transitions: FloatArray,
    actions: IntArray,
    rows: IntArray,
    n: int,
) -> None:
    """ER's update on each replayed quadruple (Algorithm 1): ratio 1, theta (and w with
    replay_critic) at ER's rates. ``s``, ``s_next``: scratch for the rows' S and S'.

    phi of a stored S is computed once and kept in the cache row of its memory row
    (``row_phi``, tagged in ``row_phi_of`` with the observation it is phi of, so that a row
    the memory overwrote is computed afresh); S' is the next row's S when the two training
    steps followed each other, and shares its cache row. The same function of the same
    observation: the same numbers as computing phi at every draw, to the last bit."""
    acted_on[0] = math.nan
    next_of[0] = math.nan
    d = s.shape[0]
    capacity = transitions.shape[0]
    cached = row_phi.shape[0]
    for i in range(n):
        k = rows[i]
        if cached == 0:
            stored_features(params, low, span, transitions, k, 0, s, phi)
            stored_features(params, low, span, transitions, k, d, s_next, phi_next)
            f_s = phi
            f_next = phi_next
        else:
            j = k % cached
            if not same_bits(row_phi_of, j, 0, transitions, k, 0, d):
                remember_features(params, low, span, transitions, k, 0, s, row_phi, row_phi_of, j)
            f_s = row_phi[j]
            k1 = (k + 1) % capacity
            j1 = k1 % cached
            if j1 != j and same_bits(row_phi_of, j1, 0, transitions, k, d, d):
                f_next = row_phi[j1]
            elif j1 != j and same_bits(
                transitions, k1, 0, transitions, k, d, d
            ):  # the next row's S
                remember_features(
                    params, low, span, transitions, k, d, s_next, row_phi, row_phi_of, j1
                )
                f_next = row_phi[j1]
            else:
                stored_features(params, low, span, transitions, k, d, s_next, phi_next)
                f_next = phi_next
        softmax_policy(theta, f_s, probs)
        g = f_s
        if params.fourier_steps == 1:
            divide_by_norms(f_s, norms, grad)
            g = grad
        replay_step(
            theta, w, f_s, f_next, transitions[k, 2 * d], actions[k], probs, params.alpha_er,
            params.gamma, params.replay_critic, params.alpha_er_critic, g,
        )  # fmt: skip


@kernel
def clear_traces(z_theta: FloatArray, z_w: FloatArray) -> None:
    """A2C(λ)'s traces restart at zero at each training episode."""
    z_theta[:] = 0.0
    z_w[:] = 0.0


# ------------------------------------------------------------------------ the interface
@lk.implements(lk.start_train, AgentKernelParams)
def ac_start_train(params: AgentKernelParams, arrays: ActorCriticArrays) -> None:
    clear_traces(arrays.z_theta, arrays.z_w)


@lk.implements(lk.act, AgentKernelParams)
def ac_act(
    params: AgentKernelParams, arrays: ActorCriticArrays, obs: ObsArray, rng: np.random.Generator
) -> tuple[int, float]:
    a = arrays
    return act_step(
        params, a.low, a.span, a.theta, a.phi, a.phi_next, a.probs, a.acted_on, a.next_of, obs,
        rng,
    )  # fmt: skip


@lk.implements(lk.learn, AgentKernelParams)
def ac_learn(
    params: AgentKernelParams,
    arrays: ActorCriticArrays,
    obs: ObsArray,
    action: int,
    weight: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
    rng: np.random.Generator,
) -> int:
    a = arrays
    return learn_step(
        params, a.low, a.span, a.theta, a.w, a.z_theta, a.z_w, a.norms, a.phi, a.phi_next,
        a.probs, a.probs_scratch, a.grad, a.acted_on, a.next_of, obs, action, weight, reward,
        obs_next, terminal,
    )  # fmt: skip


@lk.implements(lk.greedy, AgentKernelParams)
def ac_greedy(params: AgentKernelParams, arrays: ActorCriticArrays, obs: ObsArray) -> int:
    a = arrays
    return greedy_step(params, a.low, a.span, a.theta, a.phi, a.probs, a.acted_on, obs)


@lk.implements(lk.learn_off_policy, AgentKernelParams)
def ac_learn_off_policy(
    params: AgentKernelParams,
    arrays: ActorCriticArrays,
    obs: ObsArray,
    action: int,
    behaviour_prob: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> None:
    a = arrays
    off_policy_step(
        params, a.low, a.span, a.theta, a.w, a.norms, a.phi, a.phi_next, a.probs, a.grad,
        a.acted_on, a.next_of, obs, action, behaviour_prob, reward, obs_next, terminal,
    )  # fmt: skip


@lk.implements(lk.learn_replayed, AgentKernelParams)
def ac_learn_replayed(
    params: AgentKernelParams,
    arrays: ActorCriticArrays,
    transitions: FloatArray,
    actions: IntArray,
    rows: IntArray,
    n: int,
) -> None:
    a = arrays
    replayed_steps(
        params, a.low, a.span, a.theta, a.w, a.norms, a.phi, a.phi_next, a.probs_scratch,
        a.grad, a.acted_on, a.next_of, a.row_obs, a.row_obs_next, a.row_phi, a.row_phi_of,
        transitions, actions, rows, n,
    )  # fmt: skip


# ------------------------------------------------------------------------ the factory
def make(spec: LearnerSpec) -> CompiledLearner:
    """The actor-critic ``spec.algo`` (a2c, a2c-lambda or ppo) of ``spec``."""
    # the model-based updates (plan, Dyna) learn through the kernels of the paper's variants:
    # their rates are those of AgentParams whatever the variant (the index is only recorded)
    variant = spec.variant if spec.variant in VARIANTS else "base"
    params = spec.agent.kernel_params(spec.algo, variant, spec.selection)
    arrays = new_arrays(
        spec.n_actions,
        spec.agent.fourier_order,
        spec.low,
        spec.high,
        spec.agent.init_weight,
        replay_cache_rows(spec),
    )
    return CompiledLearner(spec, params, arrays, PERSISTENT, weights=("theta", "w"))
