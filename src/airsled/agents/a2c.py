"""A2C: the one-step advantage actor-critic (paper eq. 1-4)."""

from __future__ import annotations

import numba as nb

from airsled.agents.policy import add_grad_log_pi, add_scaled, value


@nb.njit(cache=True, nogil=True)
def td_error(w, phi, phi_next, reward, gamma):
    """delta = R + gamma v(S') - v(S)   (eq. 4)."""
    return reward + gamma * value(w, phi_next) - value(w, phi)


@nb.njit(cache=True, nogil=True)
def a2c_update(theta, w, phi, phi_next, reward, action, probs, actor_weight, alpha, gamma):
    """One A2C step; returns delta.

    Delta w = alpha delta grad v(S)                          (eq. 1)
    Delta theta = alpha delta grad ln pi(A|S) * weight     (eq. 2, 3; weight of eq. 12)
    ``probs`` is pi(.|S) before the update.
    """
    delta = td_error(w, phi, phi_next, reward, gamma)
    add_scaled(w, phi, alpha * delta)
    add_grad_log_pi(theta, phi, probs, action, alpha * delta * actor_weight)
    return delta
