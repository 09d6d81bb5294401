"""Experience replay on exploration steps (paper §3.2, Algorithm 1).

A ring buffer holds the quadruples (S, A, S', R) of the most recent ``replay_episodes`` training
episodes. At every exploration step ``replay_draws`` quadruples are drawn uniformly (with
replacement) and the actor is updated with importance ratio 1 (the actions came from the trained
policy), using the current critic for delta. Algorithm 1 updates theta only; ``critic=1`` also
updates w.

The buffer is :class:`airsled.learners.kernels.Memory`; the draws and the schedule are the ER
exploration-episode update's (:mod:`airsled.learners.explore.replay`), the update on one
quadruple is :func:`replay_step`.
"""

from __future__ import annotations

import numpy as np

from airsled.agents.a2c import td_error
from airsled.agents.policy import add_grad_log_pi, add_scaled
from airsled.jit import kernel
from airsled.params import FloatArray, IntArray, ObsArray

# meta slots
COUNT = 0
POSITION = 1


@kernel
def replay_push(
    transitions: FloatArray,
    actions: IntArray,
    meta: IntArray,
    obs: ObsArray,
    action: int,
    obs_next: ObsArray,
    reward: float,
) -> None:
    """Store (S, A, S', R) at the ring's next position: the row is (S, S', R) flattened."""
    pos = meta[POSITION]
    d = obs.shape[0]
    for j in range(d):
        transitions[pos, j] = obs[j]
        transitions[pos, d + j] = obs_next[j]
    transitions[pos, 2 * d] = reward
    actions[pos] = action
    capacity = transitions.shape[0]
    meta[POSITION] = (pos + 1) % capacity
    if meta[COUNT] < capacity:
        meta[COUNT] += 1


@kernel
def replay_draw(meta: IntArray, rng: np.random.Generator) -> int:
    """A uniform draw (with replacement) of a stored quadruple's row; -1 if the buffer is empty
    (then no uniform is used)."""
    count: int = meta[COUNT]
    if count == 0:
        return -1
    return min(int(rng.random() * count), count - 1)


@kernel(inline="always")  # in the replay loop (a call per draw costs its arrays' refcounts)
def replay_step(
    theta: FloatArray,
    w: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    reward: float,
    action: int,
    probs: FloatArray,
    alpha_er: float,
    gamma: float,
    critic: int,
    alpha_er_critic: float,
    grad: FloatArray,
) -> float:
    """One replayed update; returns delta. ``probs`` is pi(.|S) under the current theta.

    delta = R + gamma v(S') - v(S)              (eq. 4, the current critic)
    Delta theta = alpha_ER delta grad ln pi(A|S)  (ratio 1: A came from the trained policy)
    Delta w = alpha_ER_critic delta grad v(S)   (only with ``critic`` = 1; replay_critic)
    ``grad`` as in :func:`~airsled.agents.a2c.a2c_update`."""
    delta = td_error(w, phi, phi_next, reward, gamma)
    add_grad_log_pi(theta, grad, probs, action, alpha_er * delta)
    if critic == 1:
        add_scaled(w, grad, alpha_er_critic * delta)
    return delta
