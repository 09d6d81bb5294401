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
from airsled.params import ALGORITHMS, AgentKernelParams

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


#: what a checkpoint keeps (the rest is derived or scratch)
PERSISTENT = ("theta", "w", "z_theta", "z_w")


def new_arrays(
    n_actions: int, order: int, low: np.ndarray, high: np.ndarray, init: float = 0.0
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
    )


@kernel
def step_direction(fourier_steps, phi, norms, grad):
    """The vector the steps follow: phi, or phi / ‖c‖ into ``grad`` (step_scaling = fourier)."""
    if fourier_steps == 1:
        divide_by_norms(phi, norms, grad)
        return grad
    return phi


# ------------------------------------------------------------------------ the interface
@lk.implements(lk.start_train, AgentKernelParams)
@kernel
def ac_start_train(params, arrays):
    """A2C(λ)'s traces restart at zero at each training episode."""
    arrays.z_theta[:] = 0.0
    arrays.z_w[:] = 0.0


@lk.implements(lk.act, AgentKernelParams)
@kernel
def ac_act(params, arrays, obs, rng):
    """Features of S, pi(.|S), the choice (§4.2); returns (action, actor weight). phi(S) is the
    last update's phi(S') when S is that S' (the same numbers, computed once)."""
    if lk.same_observation(arrays.next_of, obs):
        arrays.phi[:] = arrays.phi_next
    else:
        learner_features(params, arrays.low, arrays.span, obs, arrays.phi)
    softmax_policy(arrays.theta, arrays.phi, arrays.probs)
    arrays.acted_on[:] = obs
    return select_action(
        arrays.probs, params.deterministic, params.epsilon, params.mixture_ratio, rng
    )


@lk.implements(lk.learn, AgentKernelParams)
@kernel
def ac_learn(params, arrays, obs, action, weight, reward, obs_next, terminal, rng):
    """The base algorithm's update of a training step; returns 1 if PPO's clip stopped it.

    ``terminal`` marks the last step of an episode treated as terminal (v(S') = 0 there;
    AgentParams.episode_end). The critic steps at ``alpha_critic`` (critic_step)."""
    if not lk.same_observation(arrays.acted_on, obs):  # not the S of the last act: afresh
        learner_features(params, arrays.low, arrays.span, obs, arrays.phi)
        softmax_policy(arrays.theta, arrays.phi, arrays.probs)
    arrays.acted_on[0] = math.nan  # theta moves: the scratch no longer holds pi(.|S)
    learner_features(params, arrays.low, arrays.span, obs_next, arrays.phi_next)
    if terminal:
        arrays.phi_next[:] = 0.0
        arrays.next_of[0] = math.nan
    else:
        arrays.next_of[:] = obs_next
    grad = step_direction(params.fourier_steps, arrays.phi, arrays.norms, arrays.grad)
    theta, w, phi, phi_next, probs = (
        arrays.theta,
        arrays.w,
        arrays.phi,
        arrays.phi_next,
        arrays.probs,
    )
    clipped = 0
    if params.algo == A2C:
        a2c_update(
            theta, w, phi, phi_next, reward, action, probs, weight, params.alpha, params.gamma,
            params.alpha_critic, grad,
        )  # fmt: skip
    elif params.algo == A2C_LAMBDA:
        a2c_lambda_update(
            theta, w, arrays.z_theta, arrays.z_w, phi, phi_next, reward, action, probs, weight,
            params.alpha, params.gamma, params.lambda_w, params.lambda_theta,
            params.alpha_critic, grad,
        )  # fmt: skip
    else:
        _, _, clipped = ppo_update(
            theta, w, phi, phi_next, reward, action, probs, weight, params.alpha, params.gamma,
            params.clip_epsilon, params.ppo_epochs, arrays.probs_scratch, params.alpha_critic,
            grad,
        )  # fmt: skip
    return clipped


@lk.implements(lk.greedy, AgentKernelParams)
@kernel
def ac_greedy(params, arrays, obs):
    """The most probable action of pi(.|S) (the control test, Fig. 6)."""
    arrays.acted_on[0] = math.nan
    learner_features(params, arrays.low, arrays.span, obs, arrays.phi)
    softmax_policy(arrays.theta, arrays.phi, arrays.probs)
    return greedy_action(arrays.probs)


@lk.implements(lk.learn_off_policy, AgentKernelParams)
@kernel
def ac_learn_off_policy(params, arrays, obs, action, behaviour_prob, reward, obs_next, terminal):
    """Off-PAC on an exploration transition (§3.2), importance-weighted by pi(A|S) / b(A|S)."""
    arrays.acted_on[0] = math.nan
    arrays.next_of[0] = math.nan
    learner_features(params, arrays.low, arrays.span, obs, arrays.phi)
    learner_features(params, arrays.low, arrays.span, obs_next, arrays.phi_next)
    if terminal:
        arrays.phi_next[:] = 0.0
    softmax_policy(arrays.theta, arrays.phi, arrays.probs)
    grad = step_direction(params.fourier_steps, arrays.phi, arrays.norms, arrays.grad)
    offpac_update(
        arrays.theta, arrays.w, arrays.phi, arrays.phi_next, reward, action, arrays.probs,
        behaviour_prob, params.alpha_op, params.gamma, params.alpha_op_critic, grad,
    )  # fmt: skip


@lk.implements(lk.learn_replayed, AgentKernelParams)
@kernel
def ac_learn_replayed(params, arrays, transitions, actions, rows, n):
    """ER's update on each replayed quadruple (Algorithm 1): ratio 1, theta (and w with
    replay_critic) at ER's rates."""
    arrays.acted_on[0] = math.nan
    arrays.next_of[0] = math.nan
    d = len(arrays.low)
    for i in range(n):
        k = rows[i]
        learner_features(params, arrays.low, arrays.span, transitions[k, :d], arrays.phi)
        learner_features(
            params, arrays.low, arrays.span, transitions[k, d : 2 * d], arrays.phi_next
        )
        softmax_policy(arrays.theta, arrays.phi, arrays.probs_scratch)
        grad = step_direction(params.fourier_steps, arrays.phi, arrays.norms, arrays.grad)
        replay_step(
            arrays.theta, arrays.w, arrays.phi, arrays.phi_next, transitions[k, 2 * d], actions[k],
            arrays.probs_scratch, params.alpha_er, params.gamma, params.replay_critic,
            params.alpha_er_critic, grad,
        )  # fmt: skip


# ------------------------------------------------------------------------ the factory
def make(spec: LearnerSpec) -> CompiledLearner:
    """The actor-critic ``spec.algo`` (a2c, a2c-lambda or ppo) of ``spec``."""
    params = spec.agent.kernel_params(spec.algo, spec.variant, spec.selection)
    arrays = new_arrays(
        spec.n_actions, spec.agent.fourier_order, spec.low, spec.high, spec.agent.init_weight
    )
    return CompiledLearner(spec, params, arrays, PERSISTENT, weights=("theta", "w"))
