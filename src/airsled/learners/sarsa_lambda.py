"""Linear Sarsa(λ) on the paper's Fourier basis (Sutton & Barto 2018 §12.7), written as a user
would add a learner: this file and one line of :mod:`airsled.learners.registry`.

Action values q(s, a, w) = w[a] . phi(s) on the same Fourier basis as the actor-critics (paper
§2.1); the policy is ε-greedy in them (S&B §10.1), with the paper's ε (AgentParams.epsilon).
A training step is Sarsa(λ) with accumulating traces (S&B §12.7):

    A' ~ ε-greedy(q(S', .))   (chosen now and taken at the next step)
    delta = R + gamma q(S', A') - q(S, A)        (R - q(S, A) at a terminal S')
    z <- gamma lambda z + grad q(S, A)           (grad q(S, A) = one-hot(A) (x) phi(S))
    w <- w + alpha delta z

Traces restart at zero with every training episode, as the actor-critics' do.

Variants (exploration-episode updates). Sarsa is on-policy, so an exploration transition, drawn
from the exploration policy b, cannot enter its λ-return. What it supports:

* ``base``: exploration episodes only re-seed the start state.
* ``offpac`` (labelled "off-policy" here): every exploration transition makes a one-step
  Expected Sarsa update toward the ε-greedy target policy pi (S&B §6.6),
      delta = R + gamma sum_b pi(b|S') q(S', b) - q(S, A),  w[A] <- w[A] + alpha_x delta phi(S),
  which needs no importance ratio: the action A is given, and the expectation over the next
  action is taken under pi itself (S&B §7.3). Traces are left alone.
* ``er``: the same one-step Expected Sarsa update on replayed training quadruples (S, A, R, S').
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple, cast

import numpy as np

from airsled.agents.policy import greedy as argmax
from airsled.agents.policy import row_dot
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
from airsled.params import FloatArray, IntArray, ObsArray, ParameterError

__all__ = ["SarsaParams", "make"]


def _p(default: Any, unit: str, source: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc})


@dataclass(frozen=True)
class SarsaParams:
    """Sarsa(λ)'s own parameters (a config file's ``[learner.sarsa-lambda]`` table). The basis,
    γ, ε and the initial weights are AgentParams' (fourier_order, feature_clip, step_scaling,
    gamma, epsilon, init_weight)."""

    alpha: float = _p(
        0.007,
        "-",
        "project choice: the best final test return of 0.003, 0.005, 0.007, 0.01 and 0.015 on "
        "the air sled (base variant, λ = 0.9, seeds 0-9; docs/algorithms.md)",
        "step size α of the action-value weights",
    )
    trace_decay: float = _p(
        0.9,
        "-",
        "Sutton & Barto 2018 §12.7, Fig. 12.10 (λ near 0.9 learns fastest on Mountain Car)",
        "λ of the accumulating eligibility trace",
    )
    explore_factor: float = _p(
        1.0,
        "× α",
        "project choice (docs/algorithms.md)",
        "step size of the off-policy and replayed updates of exploration steps, × α",
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.alpha) and self.alpha > 0):
            raise ParameterError(f"alpha must be a finite number > 0, got {self.alpha!r}")
        if not 0.0 <= self.trace_decay <= 1.0:
            raise ParameterError(f"trace_decay must be in [0, 1], got {self.trace_decay!r}")
        if not (math.isfinite(self.explore_factor) and self.explore_factor >= 0):
            raise ParameterError(f"explore_factor must be >= 0, got {self.explore_factor!r}")


class SarsaKernelParams(NamedTuple):
    alpha: float
    alpha_explore: float
    trace_decay: float
    gamma: float
    epsilon: float
    fourier_order: int
    clip_features: int
    fourier_steps: int


class SarsaArrays(NamedTuple):
    w: np.ndarray  # action-value weights (n_actions, n_features)
    z: np.ndarray  # eligibility trace, like w
    next_action: np.ndarray  # [A'] chosen by the last update, -1 for none
    next_obs: np.ndarray  # the S' it was chosen in
    low: tuple[float, ...]  # the observation box: its low bounds (d of them)
    span: tuple[float, ...]  # and high - low
    norms: np.ndarray  # ‖c_i‖ (step_scaling = fourier)
    phi: np.ndarray  # scratch: phi(S)
    phi_next: np.ndarray  # scratch: phi(S')
    values: np.ndarray  # scratch: q(., .) of one state
    grad: np.ndarray  # scratch: phi / ‖c‖
    acted_on: np.ndarray  # the S whose phi act left in the scratch (NaN: none)
    row_obs: np.ndarray  # scratch: a replayed S
    row_obs_next: np.ndarray  # scratch: a replayed S'


# ------------------------------------------------------------------------ helpers
@kernel
def action_values(w: FloatArray, phi: FloatArray, out: FloatArray) -> None:
    """q(s, b) = w[b] . phi(s) for every b."""
    for b in range(w.shape[0]):
        out[b] = row_dot(w, b, phi)


@kernel
def epsilon_greedy(values: FloatArray, epsilon: float, rng: np.random.Generator) -> int:
    """With probability ε a uniform action, else the greedy one (ties: the lowest index)."""
    n = values.shape[0]
    if rng.random() < epsilon:
        return min(int(rng.random() * n), n - 1)
    return argmax(values)


@kernel
def expected_value(values: FloatArray, epsilon: float) -> float:
    """sum_b pi(b|s) q(s, b) under ε-greedy pi: ε mean(q) + (1 - ε) max(q)."""
    n = values.shape[0]
    total = 0.0
    for b in range(n):
        total += values[b]
    best: float = values[argmax(values)]
    return epsilon * total / n + (1.0 - epsilon) * best


@kernel
def _direction(
    params: SarsaKernelParams, phi: FloatArray, norms: FloatArray, grad: FloatArray
) -> FloatArray:
    """phi, or phi / ‖c‖ into ``grad`` (step_scaling = fourier)."""
    if params.fourier_steps == 1:
        divide_by_norms(phi, norms, grad)
        return grad
    return phi


@kernel
def expected_sarsa_step(
    params: SarsaKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    w: FloatArray,
    norms: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    values: FloatArray,
    grad: FloatArray,
    obs: ObsArray,
    action: int,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> float:
    """w[A] += alpha_x (R + gamma E_pi q(S', .) - q(S, A)) phi(S) (S&B §6.6); returns delta."""
    learner_features(params, low, span, obs, phi)
    target = reward
    if not terminal:
        learner_features(params, low, span, obs_next, phi_next)
        action_values(w, phi_next, values)
        target += params.gamma * expected_value(values, params.epsilon)
    delta = target - row_dot(w, action, phi)
    g = _direction(params, phi, norms, grad)
    for i in range(g.shape[0]):
        w[action, i] += params.alpha_explore * delta * g[i]
    return delta


# ------------------------------------------------------------------------ the steps
# Each takes its arrays one by one; the interface below only takes them out of the named tuple
# (a named tuple of arrays passed through a call costs about 0.2 µs: learners.kernels.implements).
@kernel(inline="always")
def act_step(
    params: SarsaKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    w: FloatArray,
    phi: FloatArray,
    values: FloatArray,
    next_action: IntArray,
    next_obs: FloatArray,
    acted_on: FloatArray,
    obs: ObsArray,
    rng: np.random.Generator,
) -> tuple[int, float]:
    """A' of the last update if it was chosen in this S, else an ε-greedy draw; weight 1."""
    learner_features(params, low, span, obs, phi)
    acted_on[:] = obs
    if next_action[0] >= 0 and lk.same_observation(next_obs, obs):
        a = next_action[0]
    else:
        action_values(w, phi, values)
        a = epsilon_greedy(values, params.epsilon, rng)
    next_action[0] = -1
    return a, 1.0


@kernel(inline="always")
def learn_step(
    params: SarsaKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    w: FloatArray,
    z: FloatArray,
    norms: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    values: FloatArray,
    grad: FloatArray,
    next_action: IntArray,
    next_obs: FloatArray,
    acted_on: FloatArray,
    obs: ObsArray,
    action: int,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
    rng: np.random.Generator,
) -> int:
    """One Sarsa(λ) step (S&B §12.7, accumulating traces); chooses A' for the next step."""
    if not lk.same_observation(acted_on, obs):
        learner_features(params, low, span, obs, phi)
    acted_on[0] = math.nan
    q_sa = row_dot(w, action, phi)
    target = reward
    next_action[0] = -1
    if not terminal:
        learner_features(params, low, span, obs_next, phi_next)
        action_values(w, phi_next, values)
        a_next = epsilon_greedy(values, params.epsilon, rng)  # A' ~ ε-greedy(q(S', .))
        target += params.gamma * values[a_next]  # R + γ q(S', A')
        next_action[0] = a_next
        next_obs[:] = obs_next
    delta = target - q_sa
    g = _direction(params, phi, norms, grad)
    z *= params.gamma * params.trace_decay  # z <- γ λ z + ∇q(S, A)
    for i in range(g.shape[0]):
        z[action, i] += g[i]
    step = params.alpha * delta  # w <- w + α δ z
    for b in range(w.shape[0]):
        for i in range(w.shape[1]):
            w[b, i] += step * z[b, i]
    return 0


@kernel(inline="always")
def greedy_step(
    params: SarsaKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    w: FloatArray,
    phi: FloatArray,
    values: FloatArray,
    acted_on: FloatArray,
    obs: ObsArray,
) -> int:
    acted_on[0] = math.nan
    learner_features(params, low, span, obs, phi)
    action_values(w, phi, values)
    return argmax(values)


@kernel(inline="always")
def off_policy_step(
    params: SarsaKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    w: FloatArray,
    norms: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    values: FloatArray,
    grad: FloatArray,
    next_action: IntArray,
    acted_on: FloatArray,
    obs: ObsArray,
    action: int,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> None:
    acted_on[0] = math.nan
    next_action[0] = -1
    expected_sarsa_step(
        params, low, span, w, norms, phi, phi_next, values, grad, obs, action, reward, obs_next,
        terminal,
    )  # fmt: skip


@kernel(inline="always")
def replayed_steps(
    params: SarsaKernelParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    w: FloatArray,
    norms: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    values: FloatArray,
    grad: FloatArray,
    next_action: IntArray,
    acted_on: FloatArray,
    s: FloatArray,
    s_next: FloatArray,
    transitions: FloatArray,
    actions: IntArray,
    rows: IntArray,
    n: int,
) -> None:
    acted_on[0] = math.nan
    next_action[0] = -1
    d = s.shape[0]
    for i in range(n):
        k = rows[i]
        for j in range(d):
            s[j] = transitions[k, j]
            s_next[j] = transitions[k, d + j]
        expected_sarsa_step(
            params, low, span, w, norms, phi, phi_next, values, grad, s, actions[k],
            transitions[k, 2 * d], s_next, False,
        )  # fmt: skip


@kernel
def clear_trace(z: FloatArray, next_action: IntArray) -> None:
    z[:] = 0.0
    next_action[0] = -1


# ------------------------------------------------------------------------ the interface
@lk.implements(lk.start_train, SarsaKernelParams)
def sarsa_start_train(params: SarsaKernelParams, arrays: SarsaArrays) -> None:
    clear_trace(arrays.z, arrays.next_action)


@lk.implements(lk.act, SarsaKernelParams)
def sarsa_act(
    params: SarsaKernelParams, arrays: SarsaArrays, obs: ObsArray, rng: np.random.Generator
) -> tuple[int, float]:
    a = arrays
    return act_step(
        params, a.low, a.span, a.w, a.phi, a.values, a.next_action, a.next_obs, a.acted_on, obs,
        rng,
    )  # fmt: skip


@lk.implements(lk.learn, SarsaKernelParams)
def sarsa_learn(
    params: SarsaKernelParams,
    arrays: SarsaArrays,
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
        params, a.low, a.span, a.w, a.z, a.norms, a.phi, a.phi_next, a.values, a.grad,
        a.next_action, a.next_obs, a.acted_on, obs, action, reward, obs_next, terminal, rng,
    )  # fmt: skip


@lk.implements(lk.greedy, SarsaKernelParams)
def sarsa_greedy(params: SarsaKernelParams, arrays: SarsaArrays, obs: ObsArray) -> int:
    a = arrays
    return greedy_step(params, a.low, a.span, a.w, a.phi, a.values, a.acted_on, obs)


@lk.implements(lk.learn_off_policy, SarsaKernelParams)
def sarsa_learn_off_policy(
    params: SarsaKernelParams,
    arrays: SarsaArrays,
    obs: ObsArray,
    action: int,
    behaviour_prob: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> None:
    a = arrays
    off_policy_step(
        params, a.low, a.span, a.w, a.norms, a.phi, a.phi_next, a.values, a.grad, a.next_action,
        a.acted_on, obs, action, reward, obs_next, terminal,
    )  # fmt: skip


@lk.implements(lk.learn_replayed, SarsaKernelParams)
def sarsa_learn_replayed(
    params: SarsaKernelParams,
    arrays: SarsaArrays,
    transitions: FloatArray,
    actions: IntArray,
    rows: IntArray,
    n: int,
) -> None:
    a = arrays
    replayed_steps(
        params, a.low, a.span, a.w, a.norms, a.phi, a.phi_next, a.values, a.grad, a.next_action,
        a.acted_on, a.row_obs, a.row_obs_next, transitions, actions, rows, n,
    )  # fmt: skip


# ------------------------------------------------------------------------ the factory
def make(spec: LearnerSpec) -> CompiledLearner:
    """Sarsa(λ) of ``spec`` (registry entry ``sarsa-lambda``)."""
    own = cast(SarsaParams, spec.params) if spec.params is not None else SarsaParams()
    agent = spec.agent
    params = SarsaKernelParams(
        alpha=float(own.alpha),
        alpha_explore=float(own.explore_factor * own.alpha),
        trace_decay=float(own.trace_decay),
        gamma=float(agent.gamma),
        epsilon=float(agent.epsilon),
        fourier_order=int(agent.fourier_order),
        clip_features=int(agent.feature_clip == "clip"),
        fourier_steps=int(agent.step_scaling == "fourier"),
    )
    low = np.asarray(spec.low, dtype=np.float64)
    high = np.asarray(spec.high, dtype=np.float64)
    d, n = low.shape[0], spec.n_actions
    f = n_features(agent.fourier_order, d)
    arrays = SarsaArrays(
        w=np.full((n, f), float(agent.init_weight)),
        z=np.zeros((n, f)),
        next_action=np.full(1, -1, dtype=np.int64),
        next_obs=np.zeros(d),
        low=box_low(low),
        span=box_span(low, high),
        norms=fourier_norms(agent.fourier_order, d),
        phi=np.zeros(f),
        phi_next=np.zeros(f),
        values=np.zeros(n),
        grad=np.zeros(f),
        acted_on=np.full(d, np.nan),
        row_obs=np.zeros(d),
        row_obs_next=np.zeros(d),
    )
    return CompiledLearner(
        spec, params, arrays, ("w", "z", "next_action", "next_obs"), weights=("w",)
    )
