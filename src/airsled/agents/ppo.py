"""PPO's clipped objective applied at every step (paper eq. 9, Algorithm 1).

The paper updates at every step and does not say how many optimisation passes an update makes.
The project's reading (docs/algorithms.md): at each step, with advantage delta (eq. 4, from the
critic before its update) and pi_old = pi(.|S) frozen, run ``epochs`` gradient-ascent passes on
    L(theta) = w_b * min(r delta, clip(r, 1 - eps, 1 + eps) delta),  r = pi(A|S) / pi_old(A|S)
with grad L = w_b delta r grad ln pi(A|S) while the ratio is inside the clip range, and zero
(the pass stops) once the clip binds. w_b is the eq. 12 weight of deterministic selection.
The first pass has r = 1 and equals the A2C actor step; later passes are where the clip acts.
``epochs = 1`` is allowed as a reading: then the clip never binds and PPO's actor step is
A2C's. The critic takes one TD(0) step (eq. 1) at ``alpha_critic``.
"""

from __future__ import annotations

from airsled.agents.a2c import td_error
from airsled.agents.policy import add_grad_log_pi, add_scaled, softmax_policy
from airsled.jit import kernel
from airsled.params import FloatArray


@kernel
def ppo_update(
    theta: FloatArray,
    w: FloatArray,
    phi: FloatArray,
    phi_next: FloatArray,
    reward: float,
    action: int,
    probs_old: FloatArray,
    actor_weight: float,
    alpha: float,
    gamma: float,
    clip_epsilon: float,
    epochs: int,
    probs_scratch: FloatArray,
    alpha_critic: float,
    grad: FloatArray,
) -> tuple[float, int, int]:
    """One PPO step; returns (delta, passes applied, clipped) — clipped is 1 if the clip stopped
    the passes before ``epochs``. ``alpha_critic`` and ``grad`` as in
    :func:`~airsled.agents.a2c.a2c_update`."""
    delta = td_error(w, phi, phi_next, reward, gamma)
    add_scaled(w, grad, alpha_critic * delta)
    pi_old = probs_old[action]
    probs_scratch[:] = probs_old
    applied = 0
    for k in range(epochs):
        if k == 0:
            ratio = 1.0  # r(theta_old) = 1 exactly, also when pi_old(A|S) underflowed to 0
        elif pi_old > 0.0:
            ratio = probs_scratch[action] / pi_old
        else:  # pi_old(A|S) = 0 (a saturated policy): no ratio beyond the first pass
            break
        if (delta > 0.0 and ratio > 1.0 + clip_epsilon) or (
            delta < 0.0 and ratio < 1.0 - clip_epsilon
        ):
            return delta, applied, 1
        add_grad_log_pi(theta, grad, probs_scratch, action, alpha * actor_weight * delta * ratio)
        applied += 1
        softmax_policy(theta, phi, probs_scratch)
    return delta, applied, 0
