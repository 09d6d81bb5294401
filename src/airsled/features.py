"""The Fourier cosine basis of Konidaris et al. (2011) over the scaled state (paper §2.1).

phi_i(s) = cos(pi * c_i . s~), c_i in {0..n}^2, with s~ = (x / L, (v + v_max) / (2 v_max)).
Order n = 3 gives 16 features (paper). Feature i has c_i = (i // (n+1), i % (n+1)).

The same basis over any bounded observation box (:func:`box_features`): s~_j = (o_j - low_j) /
(high_j - low_j), c_i in {0..n}^d, feature i's c_i the d digits of i in base n + 1 (most
significant first), so for d = 2 it is the layout above, and on the air sled's box
[0, L] × [-v_max, v_max] it gives the same features to the last bit (x - 0 = x, v - (-v_max) =
v + v_max and v_max - (-v_max) = 2 v_max are exact).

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
from typing import Protocol

import numpy as np
from numba.core import types
from numba.extending import overload

from airsled.jit import kernel
from airsled.params import FloatArray, ObsArray, RigKernelParams, RigProfile

MAX_ORDER = 12
#: The most features a learner's basis may have, (order + 1)^d <= MAX_FEATURES: every step costs
#: O(features × actions) and the actor holds features × actions weights (project limit: order 3
#: in 8 dimensions, or order 12 in 4).
MAX_FEATURES = 65_536


def n_features(order: int = 3, dim: int = 2) -> int:
    """(order + 1)^dim: the size of the full Fourier basis over a dim-dimensional box."""
    size: int = (order + 1) ** dim  # int ** int is typed Any (a negative power is a float)
    return size


@kernel
def scale_state(p: RigKernelParams, x: float, v: float, clip: int) -> tuple[float, float]:
    """(x, v) -> the unit box [0, 1]^2, clipped when ``clip`` is 1 (0: not clipped)."""
    sx = x / p.track_length
    sv = (v + p.v_max) / (2.0 * p.v_max)
    if clip == 1:
        sx = min(max(sx, 0.0), 1.0)
        sv = min(max(sv, 0.0), 1.0)
    return sx, sv


@kernel
def fourier(p: RigKernelParams, order: int, x: float, v: float, out: FloatArray) -> None:
    """Write the (order+1)^2 Fourier features of state (x, v) into ``out`` (no allocation)."""
    fourier_features(p, order, 1, x, v, out)


@kernel
def fourier_features(
    p: RigKernelParams, order: int, clip: int, x: float, v: float, out: FloatArray
) -> None:
    """:func:`fourier` with the scaled state clipped into the box (``clip`` = 1, the default
    reading; AgentParams.feature_clip) or not (0)."""
    sx, sv = scale_state(p, x, v, clip)
    fourier_2d(order, sx, sv, out)


@kernel
def fourier_2d(order: int, sx: float, sv: float, out: FloatArray) -> None:
    """The (order+1)^2 features of a scaled 2-D state (sx, sv) into ``out``."""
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


def box_features(
    order: int,
    clip: int,
    low: tuple[float, ...],
    span: tuple[float, ...],
    obs: ObsArray,
    out: FloatArray,
) -> None:
    """The (order+1)^d Fourier features of an observation ``obs`` of the box [low, low + span]
    into ``out``; the scaled observation is clipped into [0, 1]^d when ``clip`` is 1. ``low``
    and ``span`` (= high - low) are tuples of d floats, and d picks the implementation when a
    kernel that calls this compiles: for d = 2 it is :func:`fourier_features` bit for bit
    (a 2-D kernel apart from the d-dimensional one, so that neither slows the other).
    From Python: :func:`box_basis`."""
    raise TypeError("box_features is a compiled kernel: call it from a kernel, or box_basis")


@kernel
def unit_coordinate(value: float, low: float, span: float, clip: int) -> float:
    """(value - low) / span, clipped into [0, 1] when ``clip`` is 1."""
    s = (value - low) / span
    if clip == 1:
        return min(max(s, 0.0), 1.0)
    return s


# The overload of box_features: numba wants the typing function and the implementations it
# returns to have one signature, annotations included, and the typing function is given numba
# types, the implementations values: so neither is annotated.
def _box_features_2d(order, clip, low, span, obs, out):  # type: ignore[no-untyped-def]
    s0 = unit_coordinate(obs[0], low[0], span[0], clip)
    s1 = unit_coordinate(obs[1], low[1], span[1], clip)
    fourier_2d(order, s0, s1, out)


def _box_features_nd(order, clip, low, span, obs, out):  # type: ignore[no-untyped-def]
    _fourier_nd(order, clip, low, span, obs, out)


@overload(box_features, inline="always")  # straight-line: its kernels take the arrays
def _box_features(order, clip, low, span, obs, out):  # type: ignore[no-untyped-def]
    if isinstance(low, types.UniTuple) and low.count == 2:
        return _box_features_2d
    return _box_features_nd


class BasisParams(Protocol):
    """A learner's parameters as :func:`learner_features` reads them (a named tuple's fields)."""

    @property
    def fourier_order(self) -> int: ...

    @property
    def clip_features(self) -> int: ...


@kernel(inline="always")
def learner_features(
    params: BasisParams,
    low: tuple[float, ...],
    span: tuple[float, ...],
    obs: ObsArray,
    out: FloatArray,
) -> None:
    """:func:`box_features` in a learner's basis: ``params`` has ``fourier_order`` and
    ``clip_features`` (AgentParams.fourier_order, feature_clip)."""
    box_features(params.fourier_order, params.clip_features, low, span, obs, out)


@kernel
def _fourier_nd(
    order: int,
    clip: int,
    low: tuple[float, ...],
    span: tuple[float, ...],
    obs: ObsArray,
    out: FloatArray,
) -> None:
    """cos(pi c . s~) = Re prod_j exp(i pi c_j s~_j): per dimension the multiples k pi s~_j by
    the Chebyshev recurrences (two trigonometric calls), then the products of the first j
    dimensions' factors built level by level (each level one complex product per entry), and
    the real part of the last level's: about 4 floating-point operations a feature."""
    d = obs.shape[0]
    n = order + 1
    cos_k = np.empty((d, n))
    sin_k = np.empty((d, n))
    for j in range(d):
        s = (obs[j] - low[j]) / span[j]
        if clip == 1:
            s = min(max(s, 0.0), 1.0)
        c1, s1 = math.cos(math.pi * s), math.sin(math.pi * s)
        cp, c, sp, sn = c1, 1.0, -s1, 0.0
        for k in range(n):
            cos_k[j, k] = c
            sin_k[j, k] = sn
            cp, c = c, 2.0 * c1 * c - cp
            sp, sn = sn, 2.0 * c1 * sn - sp
    size = out.shape[0] // n  # the products over the first d - 1 dimensions
    re = np.empty(size)
    im = np.empty(size)
    re[0], im[0] = 1.0, 0.0
    filled = 1
    for j in range(d - 1):  # expand in place, from the back, so that no entry is read late
        for p in range(filled - 1, -1, -1):
            rp, ip = re[p], im[p]
            for k in range(n - 1, -1, -1):
                re[p * n + k] = rp * cos_k[j, k] - ip * sin_k[j, k]
                im[p * n + k] = rp * sin_k[j, k] + ip * cos_k[j, k]
        filled *= n
    last = d - 1
    for p in range(size):
        rp, ip = re[p], im[p]
        for k in range(n):
            out[p * n + k] = rp * cos_k[last, k] - ip * sin_k[last, k]


def box_low(low: np.ndarray) -> tuple[float, ...]:
    """The low bounds of an observation box as :func:`box_features` takes them."""
    return tuple(float(x) for x in low)


def box_span(low: np.ndarray, high: np.ndarray) -> tuple[float, ...]:
    """high - low of an observation box as :func:`box_features` takes it."""
    return tuple(float(h) - float(lo) for lo, h in zip(low, high, strict=True))


def fourier_norms(order: int, dim: int = 2) -> FloatArray:
    """‖c_i‖ of every feature (1 for c = 0): the divisors of Konidaris et al. (2011)'s
    per-feature step sizes α_i = α/‖c_i‖ (AgentParams.step_scaling = fourier)."""
    digits = np.array(np.unravel_index(np.arange(n_features(order, dim)), (order + 1,) * dim))
    norms: FloatArray = np.sqrt((digits.astype(np.float64) ** 2).sum(axis=0))
    norms[0] = 1.0
    return norms


@kernel
def divide_by_norms(grad: FloatArray, norms: FloatArray, out: FloatArray) -> None:
    """out = grad / ‖c_i‖ per feature: :func:`fourier_step_scale` with the divisors of
    :func:`fourier_norms` computed once (the same quotient, bit for bit)."""
    for i in range(grad.shape[0]):
        out[i] = grad[i] / norms[i]


@kernel
def _basis_many(
    p: RigKernelParams, order: int, clip: int, states: FloatArray, out: FloatArray
) -> None:
    for k in range(states.shape[0]):
        fourier_features(p, order, clip, states[k, 0], states[k, 1], out[k])


@kernel
def fourier_step_scale(order: int, grad: FloatArray, out: FloatArray) -> None:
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


@kernel
def _box_many(
    order: int,
    clip: int,
    low: tuple[float, ...],
    span: tuple[float, ...],
    observations: FloatArray,
    out: FloatArray,
) -> None:
    for k in range(observations.shape[0]):
        box_features(order, clip, low, span, observations[k], out[k])


def box_basis(
    observations: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    order: int = 3,
    clip: bool = True,
) -> np.ndarray:
    """Features of many observations of the box [low, high] at once: (N, d) -> (N, (order+1)^d)
    (the basis of :func:`airsled.learners.make_linear_learner`)."""
    low = np.asarray(low, dtype=np.float64)
    high = np.asarray(high, dtype=np.float64)
    d = low.shape[0]
    if not 1 <= order <= MAX_ORDER or n_features(order, d) > MAX_FEATURES:
        raise ValueError(f"order {order} in {d} dimensions is out of range")
    observations = np.ascontiguousarray(np.atleast_2d(observations), dtype=np.float64)
    if observations.shape[1] != d:
        raise ValueError(f"observations must have shape (N, {d}), got {observations.shape}")
    out = np.empty((observations.shape[0], n_features(order, d)))
    _box_many(order, int(clip), box_low(low), box_span(low, high), observations, out)
    return out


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
