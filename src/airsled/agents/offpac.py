"""Off-PAC with trace decays 0 on exploration steps (paper §3.2; Degris et al. 2012).

The behaviour policy b of an exploration step is uniform over the six actions of the active half
(b = 1/6) or, for a forced safety action, b = 1. With lambda = 0 Off-PAC's updates become
one-step and importance-weighted by rho = pi(A|S) / b(A|S):
    delta = R + gamma v(S') - v(S)
    w <- w + alpha_OP rho delta grad v(S)
    theta <- theta + alpha_OP rho delta grad ln pi(A|S)
The critic is the importance-weighted TD(0) step; Degris et al.'s GTD(lambda) gradient-correction
term is left out (the paper asks for no extra parameters; docs/algorithms.md).
"""

from __future__ import annotations

from airsled.agents.a2c import td_error
from airsled.agents.policy import add_grad_log_pi, add_scaled
from airsled.jit import kernel
from airsled.params import FloatArray


@kernel
def offpac_update(
    theta: FloatArray,
    w: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    reward: float,
    action: int,
    probs: FloatArray,
    behaviour_prob: float,
    alpha_op: float,
    gamma: float,
    alpha_op_critic: float,
    grad: FloatArray,
) -> tuple[float, float]:
    """One Off-PAC step on an exploration transition; returns (delta, rho).

    The critic's rate is ``alpha_op_critic`` (alpha_op_factor × the critic rate: alpha_op under
    critic_step = alpha); ``grad`` as in :func:`~airsled.agents.a2c.a2c_update`."""
    rho = probs[action] / behaviour_prob
    delta = td_error(w, phi, phi_next, reward, gamma)
    add_scaled(w, grad, alpha_op_critic * rho * delta)
    add_grad_log_pi(theta, grad, probs, action, alpha_op * rho * delta)
    return delta, rho
