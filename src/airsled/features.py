"""The Fourier cosine basis of Konidaris et al. (2011) over the scaled state (paper §2.1).

phi_i(s) = cos(pi * c_i . s~), c_i in {0..n}^2, with s~ = (x / L, (v + v_max) / (2 v_max)).
Order n = 3 gives 16 features (paper). Feature i has c_i = (i // (n+1), i % (n+1)).

Inputs outside the state box (a velocity beyond ±v_max, a noisy measured position just past an
end) are clipped into [0, 1] before the basis is taken: the features of an out-of-range state
are those of the nearest state on the box's edge. The basis is even and periodic, so without
clipping a state past an edge would alias to one inside it. That clipping is a reading
(AgentParams.feature_clip): ``fourier_features(..., clip=0, ...)`` gives the unclipped basis.

The scalar kernel uses the Chebyshev recurrences cos(k a) = 2 cos(a) cos((k-1) a) - cos((k-2) a)
(and the same for sin) so that one feature vector costs four trigonometric calls.
"""

from __future__ import annotations

import math

import numpy as np

from airsled.jit import kernel
from airsled.params import RigKernelParams, RigProfile

MAX_ORDER = 12


def n_features(order: int = 3) -> int:
    return (order + 1) ** 2


@kernel
def scale_state(p, x, v, clip):
    """(x, v) -> the unit box [0, 1]^2, clipped when ``clip`` is 1 (0: not clipped)."""
    sx = x / p.track_length
    sv = (v + p.v_max) / (2.0 * p.v_max)
    if clip == 1:
        sx = min(max(sx, 0.0), 1.0)
        sv = min(max(sv, 0.0), 1.0)
    return sx, sv


@kernel
def fourier(p, order, x, v, out):
    """Write the (order+1)^2 Fourier features of state (x, v) into ``out`` (no allocation)."""
    fourier_features(p, order, 1, x, v, out)


@kernel
def fourier_features(p, order, clip, x, v, out):
    """:func:`fourier` with the scaled state clipped into the box (``clip`` = 1, the default
    reading; AgentParams.feature_clip) or not (0)."""
    sx, sv = scale_state(p, x, v, clip)
    c1x, s1x = math.cos(math.pi * sx), math.sin(math.pi * sx)
    c1v, s1v = math.cos(math.pi * sv), math.sin(math.pi * sv)
    n = order + 1
    # (c_{i-1}, c_i) and (s_{i-1}, s_i) for the x multiples, starting from i = 0
    cxp, cx, sxp, sx_ = c1x, 1.0, -s1x, 0.0
    for i in range(n):
        cvp, cv, svp, sv_ = c1v, 1.0, -s1v, 0.0
        for j in range(n):
            # cos(a + b) = cos a cos b - sin a sin b
            out[i * n + j] = cx * cv - sx_ * sv_
            cvp, cv = cv, 2.0 * c1v * cv - cvp
            svp, sv_ = sv_, 2.0 * c1v * sv_ - svp
        cxp, cx = cx, 2.0 * c1x * cx - cxp
        sxp, sx_ = sx_, 2.0 * c1x * sx_ - sxp


@kernel
def _basis_many(p, order, clip, states, out):
    for k in range(states.shape[0]):
        fourier_features(p, order, clip, states[k, 0], states[k, 1], out[k])


@kernel
def fourier_step_scale(order, grad, out):
    """out = grad / ‖c_i‖ per feature, grad for c = 0: Konidaris et al. (2011)'s per-feature
    step sizes α_i = α/‖c_i‖ applied to a gradient (AgentParams.step_scaling = fourier).
    Feature i has c_i = (i // (order+1), i % (order+1))."""
    n = order + 1
    for i in range(grad.shape[0]):
        cx = i // n
        cv = i - cx * n
        if cx == 0 and cv == 0:
            out[i] = grad[i]
        else:
            out[i] = grad[i] / math.sqrt(cx * cx + cv * cv)


def fourier_basis(
    states: np.ndarray,
    order: int = 3,
    profile: RigProfile | RigKernelParams | None = None,
    clip: bool = True,
) -> np.ndarray:
    """Features of many states at once: ``states`` (N, 2) of (x, v) -> (N, (order+1)^2).
    ``clip=False`` takes the basis of the unclipped scaled state (feature_clip = none)."""
    if not 1 <= order <= MAX_ORDER:
        raise ValueError(f"order must be in 1..{MAX_ORDER}, got {order}")
    states = np.ascontiguousarray(np.atleast_2d(states), dtype=np.float64)
    if states.shape[1] != 2:
        raise ValueError(f"states must have shape (N, 2) of (x, v), got {states.shape}")
    if profile is None:
        profile = RigProfile()
    p = profile.kernel_params() if isinstance(profile, RigProfile) else profile
    out = np.empty((states.shape[0], n_features(order)))
    _basis_many(p, order, int(clip), states, out)
    return out
