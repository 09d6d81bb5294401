"""Experience replay on exploration steps (paper §3.2, Algorithm 1).

A ring buffer holds the quadruples (S, A, S', R) of the most recent ``replay_episodes`` training
episodes. At every exploration step ``replay_draws`` quadruples are drawn uniformly (with
replacement) and the actor is updated with importance ratio 1 (the actions came from the trained
policy), using the current critic for delta. Algorithm 1 updates theta only; ``critic=1`` also
updates w.
"""

from __future__ import annotations

import numpy as np

from airsled.agents.a2c import td_error
from airsled.agents.policy import add_grad_log_pi, add_scaled, softmax_policy
from airsled.features import fourier_features, fourier_step_scale
from airsled.jit import kernel

# meta slots
COUNT = 0
POSITION = 1


def new_buffer(capacity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty buffer: transitions (capacity, 5) of (x, v, x', v', R), actions, meta [count, pos]."""
    return (
        np.zeros((capacity, 5), dtype=np.float64),
        np.zeros(capacity, dtype=np.int64),
        np.zeros(2, dtype=np.int64),
    )


@kernel
def replay_push(transitions, actions, meta, x, v, action, x_next, v_next, reward):
    pos = meta[POSITION]
    transitions[pos, 0] = x
    transitions[pos, 1] = v
    transitions[pos, 2] = x_next
    transitions[pos, 3] = v_next
    transitions[pos, 4] = reward
    actions[pos] = action
    capacity = transitions.shape[0]
    meta[POSITION] = (pos + 1) % capacity
    if meta[COUNT] < capacity:
        meta[COUNT] += 1


@kernel
def replay_update(
    theta,
    w,
    transitions,
    actions,
    meta,
    draws,
    alpha_er,
    gamma,
    critic,
    rp,
    order,
    phi,
    phi_next,
    probs,
    rng,
    alpha_er_critic,
    clip,
    fourier_steps,
    grad_scratch,
):
    """``draws`` replayed actor (and optionally critic) updates; returns the number applied.

    The critic's rate is ``alpha_er_critic`` (ER's factor × the critic rate); ``clip`` is the
    feature clip (AgentParams.feature_clip); with ``fourier_steps`` the steps follow the
    gradient with per-feature step sizes (computed into ``grad_scratch``)."""
    count = meta[COUNT]
    if count == 0:
        return 0
    for _ in range(draws):
        k = min(int(rng.random() * count), count - 1)
        fourier_features(rp, order, clip, transitions[k, 0], transitions[k, 1], phi)
        fourier_features(rp, order, clip, transitions[k, 2], transitions[k, 3], phi_next)
        softmax_policy(theta, phi, probs)
        delta = td_error(w, phi, phi_next, transitions[k, 4], gamma)
        grad = phi
        if fourier_steps == 1:
            fourier_step_scale(order, phi, grad_scratch)
            grad = grad_scratch
        add_grad_log_pi(theta, grad, probs, actions[k], alpha_er * delta)
        if critic == 1:
            add_scaled(w, grad, alpha_er_critic * delta)
    return draws
