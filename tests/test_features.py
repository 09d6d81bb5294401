"""The Fourier cosine basis of the learner (paper §2.1; Konidaris et al. 2011).

The paper: "For linear function approximation, the gradient of v(S, w) is equal to the state
features ... for which we used 3rd order Fourier cosine basis functions". The project reads this as
phi_i(s) = cos(pi c_i . s~), c_i in {0..n}^2, over the state scaled to the unit box,
s~ = (x / 1.2, (v + 1) / 2) for x in [0, 1.2] m, v in [-1, 1] m/s (paper §3.3).

Every expected value here is computed from that formula with plain numpy, never by the kernel.
The feature order (i = c_x (n+1) + c_v) is the convention stated in ``airsled.features``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from airsled.features import fourier, fourier_basis, n_features
from airsled.params import RigProfile

# The paper's state box (§3.3), written out on purpose: the test checks the kernel against it.
TRACK = 1.2  # m
V_MAX = 1.0  # m/s

P = RigProfile().kernel_params()


def expected_phi(x: float, v: float, order: int) -> np.ndarray:
    """cos(pi c . s~) with s~ = (x / 1.2, (v + 1) / 2) clipped into [0, 1]^2, c in {0..n}^2."""
    s = np.clip([x / TRACK, (v + V_MAX) / (2.0 * V_MAX)], 0.0, 1.0)
    c = np.array(list(itertools.product(range(order + 1), repeat=2)), dtype=float)
    return np.cos(np.pi * c @ s)


def kernel_phi(x: float, v: float, order: int) -> np.ndarray:
    out = np.empty(n_features(order))
    fourier(P, order, x, v, out)
    return out


states_on_the_box = st.tuples(
    st.floats(0.0, TRACK, allow_nan=False), st.floats(-V_MAX, V_MAX, allow_nan=False)
)
any_state = st.tuples(
    st.floats(-10.0, 10.0, allow_nan=False), st.floats(-10.0, 10.0, allow_nan=False)
)


# --------------------------------------------------------------------------------------
# The explicit formula
# --------------------------------------------------------------------------------------
def test_third_order_basis_has_the_papers_16_features() -> None:
    """§2.1: a 3rd-order Fourier cosine basis over the 2-D state gives (3 + 1)^2 = 16 features."""
    assert n_features(3) == 16
    assert kernel_phi(0.3, 0.1, 3).shape == (16,)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
@pytest.mark.parametrize(
    "x, v",
    [(0.0, -1.0), (1.2, 1.0), (0.6, 0.0), (0.35, -0.2), (0.05, 0.73), (1.13, -0.91)],
)
def test_features_are_cos_pi_c_dot_scaled_state(order: int, x: float, v: float) -> None:
    """§2.1: phi_i(s) = cos(pi c_i . s~), s~ = (x / 1.2, (v + 1) / 2), orders 1 to 5."""
    np.testing.assert_allclose(
        kernel_phi(x, v, order), expected_phi(x, v, order), rtol=1e-12, atol=1e-12
    )


def test_feature_index_is_cx_times_order_plus_one_plus_cv() -> None:
    """The layout promised by airsled.features: feature i has c = (i // (n+1), i % (n+1))."""
    x, v = 0.37, 0.21
    sx, sv = x / TRACK, (v + 1.0) / 2.0
    phi = kernel_phi(x, v, 3)
    for i in range(16):
        cx, cv = divmod(i, 4)
        assert phi[i] == pytest.approx(math.cos(math.pi * (cx * sx + cv * sv)), abs=1e-12)


# --------------------------------------------------------------------------------------
# Inputs outside the state box are clipped onto its edge
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "outside, edge",
    [
        ((-0.01, 0.2), (0.0, 0.2)),  # measured position just below the bottom end
        ((1.25, 0.2), (1.2, 0.2)),  # measured position just past the top end
        ((0.6, 1.7), (0.6, 1.0)),  # faster than v_max up-track
        ((0.6, -3.0), (0.6, -1.0)),  # sliding down faster than v_max
        ((-0.5, 2.0), (0.0, 1.0)),  # both coordinates out at once
    ],
)
def test_state_outside_the_box_is_clipped_to_its_edge(outside, edge) -> None:
    """§3.3's state box is x in [0, 1.2], v in [-1, 1]; a state outside it (a noisy measurement,
    a fast slide) has the features of the nearest state on the edge, not an aliased inner one."""
    for order in (1, 3, 5):
        np.testing.assert_array_equal(kernel_phi(*outside, order), kernel_phi(*edge, order))
        np.testing.assert_allclose(
            kernel_phi(*outside, order), expected_phi(*outside, order), rtol=1e-12, atol=1e-12
        )


def test_velocity_beyond_the_box_is_not_aliased_back_inside() -> None:
    """Without clipping, cos is even and periodic: v = 3 would alias to v = -1 (s~ = 2)."""
    unclipped_alias = kernel_phi(0.6, -1.0, 3)
    assert not np.allclose(kernel_phi(0.6, 3.0, 3), unclipped_alias)


# --------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(state=any_state, order=st.integers(1, 5))
def test_features_lie_in_minus_one_one(state, order) -> None:
    """Every cosine feature lies in [-1, 1]; the Chebyshev recurrence must not round past it."""
    phi = kernel_phi(*state, order)
    assert np.all(np.isfinite(phi))
    assert np.all(np.abs(phi) <= 1.0)


@settings(max_examples=200, deadline=None)
@given(state=any_state, order=st.integers(1, 5))
def test_constant_feature_phi0_is_one(state, order) -> None:
    """c_0 = (0, 0): phi_0 = cos(0) = 1, the bias feature of the linear critic and actor."""
    assert kernel_phi(*state, order)[0] == 1.0


@settings(max_examples=200, deadline=None)
@given(state=states_on_the_box, order=st.integers(1, 5))
def test_feature_count_is_order_plus_one_squared(state, order) -> None:
    """(n + 1)^2 features for a 2-D state: fourier_basis returns that many columns."""
    out = fourier_basis(np.array([state]), order)
    assert out.shape == (1, (order + 1) ** 2) == (1, n_features(order))


@settings(max_examples=100, deadline=None)
@given(
    states=st.lists(any_state, min_size=1, max_size=40),
    order=st.integers(1, 5),
)
def test_fourier_basis_on_many_states_equals_the_scalar_kernel(states, order) -> None:
    """The vectorised call is the per-step kernel applied row by row, bit for bit."""
    many = fourier_basis(np.array(states), order)
    for row, s in zip(many, states, strict=True):
        np.testing.assert_array_equal(row, kernel_phi(*s, order))


def test_fourier_basis_matches_the_formula_on_a_grid() -> None:
    xs, vs = np.meshgrid(np.linspace(0.0, TRACK, 13), np.linspace(-V_MAX, V_MAX, 11))
    states = np.column_stack([xs.ravel(), vs.ravel()])
    expected = np.array([expected_phi(x, v, 3) for x, v in states])
    np.testing.assert_allclose(fourier_basis(states, 3), expected, rtol=1e-12, atol=1e-12)


def test_fourier_basis_rejects_bad_orders_and_shapes() -> None:
    with pytest.raises(ValueError, match="order"):
        fourier_basis(np.zeros((2, 2)), 0)
    with pytest.raises(ValueError, match="shape"):
        fourier_basis(np.zeros((2, 3)), 3)
