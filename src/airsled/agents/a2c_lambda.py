"""A2C(lambda): actor-critic with accumulating eligibility traces (paper eq. 5-8).

The eq. 12 weight of deterministic selection multiplies the actor gradient as it enters the
trace (the project's reading; docs/algorithms.md). Traces restart at zero at each training
episode (the scheme zeroes them).
"""

from __future__ import annotations

from airsled.agents.a2c import td_error
from airsled.agents.policy import add_grad_log_pi, add_scaled
from airsled.jit import kernel
from airsled.params import FloatArray


@kernel
def a2c_lambda_update(
    theta: FloatArray,
    w: FloatArray,
    z_theta: FloatArray,
    z_w: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    reward: float,
    action: int,
    probs: FloatArray,
    actor_weight: float,
    alpha: float,
    gamma: float,
    lambda_w: float,
    lambda_theta: float,
    alpha_critic: float,
    grad: FloatArray,
) -> float:
    """One A2C(lambda) step; returns delta.

    z_w <- gamma lambda_w z_w + grad v(S)                     (eq. 5)
    z_theta <- gamma lambda_theta z_theta + grad ln pi(A|S)   (eq. 6, weighted per eq. 12)
    Delta w = alpha_critic delta z_w,  Delta theta = alpha delta z_theta  (eq. 7, 8)
    ``alpha_critic`` and ``grad`` as in :func:`~airsled.agents.a2c.a2c_update` (a constant
    per-feature step size folded into the gradients is folded into the traces).
    """
    delta = td_error(w, phi, phi_next, reward, gamma)
    z_w *= gamma * lambda_w
    add_scaled(z_w, grad, 1.0)
    z_theta *= gamma * lambda_theta
    add_grad_log_pi(z_theta, grad, probs, action, actor_weight)
    add_scaled(w, z_w, alpha_critic * delta)
    n_actions = theta.shape[0]
    scale = alpha * delta
    for b in range(n_actions):
        add_scaled(theta[b], z_theta[b], scale)
    return delta
