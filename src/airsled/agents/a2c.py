"""A2C: the one-step advantage actor-critic (paper eq. 1-4)."""

from __future__ import annotations

from airsled.agents.policy import add_grad_log_pi, add_scaled, value
from airsled.jit import kernel
from airsled.params import FloatArray


@kernel
def td_error(
    w: FloatArray, phi: FloatArray, phi_next: FloatArray, reward: float, gamma: float
) -> float:
    """delta = R + gamma v(S') - v(S)   (eq. 4)."""
    return reward + gamma * value(w, phi_next) - value(w, phi)


@kernel
def a2c_update(
    theta: FloatArray,
    w: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    reward: float,
    action: int,
    probs: FloatArray,
    actor_weight: float,
    alpha: float,
    gamma: float,
    alpha_critic: float,
    grad: FloatArray,
) -> float:
    """One A2C step; returns delta.

    Delta w = alpha_critic delta grad v(S)                   (eq. 1)
    Delta theta = alpha delta grad ln pi(A|S) * weight     (eq. 2, 3; weight of eq. 12)
    ``probs`` is pi(.|S) before the update. ``alpha_critic`` is the critic's rate (alpha under
    critic_step = alpha). ``grad`` is the feature vector the steps follow: ``phi`` itself, or
    phi with per-feature step sizes folded in (step_scaling = fourier); values use ``phi``.
    """
    delta = td_error(w, phi, phi_next, reward, gamma)
    add_scaled(w, grad, alpha_critic * delta)
    add_grad_log_pi(theta, grad, probs, action, alpha * delta * actor_weight)
    return delta
