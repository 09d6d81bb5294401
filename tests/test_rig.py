"""The compiled rig kernels against the paper's physics (§3.3, §4.1) and the project's defaults
(docs/algorithms.md).

* eq. 10-11: x' = x + (T - G)/2 dt^2 + v dt, v' = v + (T - G) dt, G = 0.52 m/s^2, dt = 0.05 s.
* `stop` ends: x held in [0, 1.2] m, the velocity into an end becomes 0.
* the project's thrust curve: a(m) = a_max (1 - exp(-m / tau)), a_max = 0.85 m/s^2,
  tau = 100 / ln 10.
* §3.3 thrust noise: force sampled at 1 kHz, triangular samples (scipy's triang), one step's
  force the mean of 50 samples; raw std 0.005 (read as N), turned into m/s^2 by the 0.170 kg mass.
* §4.1 / docs/algorithms.md realistic model: an action acts one step late, velocity is the
  change of the measured position over the step, the IR sensor + 10-bit ADC quantise and add
  noise, the host averages the two newest pair averages, and hanging wires push the sled toward
  the centre near either end.

Expected values are computed here from those equations, not by the kernels under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from airsled.params import RigProfile
from airsled.rig import kernels as rk

# The paper's numbers (§3.3) and the project's defaults, written out on purpose.
DT = 0.05  # s
G = 0.52  # m/s^2
TRACK = 1.2  # m
MASS = 0.170  # kg
A_MAX = 0.85  # m/s^2
TAU = 100.0 / math.log(10.0)  # motor units
FORCE_STD = 0.005  # N, one raw 1 kHz sample
SAMPLES_PER_STEP = 50  # 0.05 s at 1 kHz
STEP_ACCEL_STD = FORCE_STD / math.sqrt(SAMPLES_PER_STEP) / MASS  # m/s^2, ~0.00416

NOISE_FREE = {"thrust_noise": "none"}
STOP = {
    "track_ends": "stop"
}  # the ends reading these tests check (the first default, docs/algorithms.md)
SENSOR_NOISE_FREE = {"sensor_noise_std": 0.0, "wire_accel_std": 0.0}


def a_of(action: int) -> float:
    """The project's thrust curve at motor value 10 * action (m/s^2)."""
    return A_MAX * (1.0 - math.exp(-10.0 * action / TAU))


def eq_10_11(x: float, v: float, action: int, extra: float = 0.0) -> tuple[float, float]:
    """eq. 10-11 with the mean thrust, then the padded ends (docs/algorithms.md)."""
    t_minus_g = a_of(action) - G + extra
    x2 = x + t_minus_g / 2.0 * DT**2 + v * DT
    v2 = v + t_minus_g * DT
    if x2 < 0.0:
        x2, v2 = 0.0, max(v2, 0.0)
    elif x2 > TRACK:
        x2, v2 = TRACK, min(v2, 0.0)
    return x2, v2


def rig(x: float = 0.0, v: float = 0.0, **profile):
    """A placed rig state and its kernel parameters."""
    p = RigProfile(**profile).kernel_params()
    state = rk.new_state()
    rk.place(state, p, x, v)
    return state, p


def run(state, p, actions, seed=0) -> np.ndarray:
    """Measured (x, v) after each action, and the true (x, v)."""
    rng = np.random.default_rng(seed)
    out = []
    for a in actions:
        xm, vm = rk.step(state, p, int(a), rng)
        out.append((xm, vm, state[rk.X], state[rk.V]))
    return np.array(out)


def hover_profile(**changes) -> dict:
    """A profile whose action 5 (motor 50) exactly cancels G: the sled rests where it is put."""
    tau = RigProfile().thrust_tau
    return {"thrust_a_max": G / (1.0 - math.exp(-50.0 / tau)), **changes}


# --------------------------------------------------------------------------------------
# eq. 10-11 and the padded ends (ideal model)
# --------------------------------------------------------------------------------------
def test_ideal_noise_free_step_is_eq_10_11_with_the_padded_ends() -> None:
    """Every step of the ideal model with thrust_noise='none' is eq. 10-11 from the current
    state, including steps that hit either end (held in [0, 1.2], velocity into it -> 0)."""
    state, p = rig(0.3, **NOISE_FREE, **STOP)
    g = np.random.default_rng(7)
    actions = [0] * 40 + [10] * 70 + list(g.integers(0, 11, 60)) + [10] * 80 + [0] * 120
    x, v = 0.3, 0.0
    ends = set()
    for a in actions:
        x, v = eq_10_11(x, v, int(a))
        xm, vm = rk.step(state, p, int(a), np.random.default_rng(0))
        np.testing.assert_allclose((xm, vm), (x, v), rtol=1e-12, atol=1e-15)
        # the ideal model measures the true state
        assert (xm, vm) == (state[rk.X], state[rk.V])
        if xm in (0.0, TRACK):
            ends.add(xm)
    assert ends == {0.0, TRACK}, "the sequence is meant to reach both ends"


def test_a_step_into_the_bottom_end_stops_the_sled() -> None:
    state, p = rig(0.001, -0.5, **NOISE_FREE, **STOP)
    assert rk.step(state, p, 0, np.random.default_rng(0)) == (0.0, 0.0)


def test_a_step_into_the_top_end_stops_the_sled() -> None:
    state, p = rig(1.199, 0.5, **NOISE_FREE, **STOP)
    assert rk.step(state, p, 10, np.random.default_rng(0)) == (TRACK, 0.0)


def test_only_the_velocity_into_an_end_is_zeroed() -> None:
    """Past the bottom end mid-step but already moving up: x is held at 0, v' > 0 is kept."""
    x, v, a = 0.0, -0.012, 10
    expected = eq_10_11(x, v, a)
    assert expected[0] == 0.0 and expected[1] > 0.0
    state, p = rig(x, v, **NOISE_FREE, **STOP)
    np.testing.assert_allclose(rk.step(state, p, a, np.random.default_rng(0)), expected, rtol=1e-12)


def test_motor_zero_falls_at_g_for_any_seed() -> None:
    """A stopped propeller gives no thrust and no noise: v' = v - G dt exactly."""
    for seed in range(5):
        state, p = rig(0.8, 0.1)
        _, v2 = rk.step(state, p, 0, np.random.default_rng(seed))
        assert v2 == pytest.approx(0.1 - G * DT, rel=1e-14)


@settings(max_examples=150, deadline=None)
@given(
    model=st.sampled_from(["ideal", "realistic"]),
    x0=st.floats(0.0, TRACK, allow_nan=False),
    v0=st.floats(-3.0, 3.0, allow_nan=False),
    actions=st.lists(st.integers(0, 10), min_size=1, max_size=150),
    seed=st.integers(0, 2**32 - 1),
)
def test_sled_stays_on_the_track_for_any_actions(model, x0, v0, actions, seed) -> None:
    """The `stop` ends: x in [0, 1.2] whatever the actions, on both models; at an end the velocity
    does not point into it. Measured positions stay within the IR sensor's range."""
    state, p = rig(x0, v0, model=model)
    offset = RigProfile().sensor_offset
    for xm, vm, x, v in run(state, p, actions, seed):
        assert 0.0 <= x <= TRACK
        assert not (x == 0.0 and v < 0.0) and not (x == TRACK and v > 0.0)
        assert math.isfinite(vm)
        assert -offset <= xm <= TRACK + offset


# --------------------------------------------------------------------------------------
# Thrust noise (§3.3)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("noise", ["triangular", "gaussian"])
@pytest.mark.parametrize("action", [1, 5, 10])
def test_one_steps_thrust_has_the_std_of_a_mean_of_50_samples(noise, action) -> None:
    """§3.3: a step's force is the mean of 50 samples of std 0.005 N, so its acceleration has
    mean a(m) and std 0.005 / sqrt(50) / 0.170 m/s^2; the gaussian option has the same std."""
    p = RigProfile(thrust_noise=noise).kernel_params()
    rng = np.random.default_rng(100 + action)
    n = 20000
    draws = np.array([rk.thrust(p, 10.0 * action, DT, rng) for _ in range(n)])
    # 20000 draws: the sample std is within ~0.5 % (1 SE) of the truth; allow 3 %
    assert draws.std(ddof=1) == pytest.approx(STEP_ACCEL_STD, rel=0.03)
    assert draws.mean() == pytest.approx(a_of(action), abs=5 * STEP_ACCEL_STD / math.sqrt(n))


def test_the_noisy_thrust_is_one_draw_shared_by_eq_10_and_eq_11() -> None:
    """T_k of eq. 10 is T_k of eq. 11: x' - x - v dt = (v' - v) dt / 2 on every noisy step."""
    state, p = rig(0.5, 0.1)
    out = run(state, p, [4, 5, 6, 5, 4, 5] * 5, seed=3)
    x = np.concatenate([[0.5], out[:-1, 2]])
    v = np.concatenate([[0.1], out[:-1, 3]])
    np.testing.assert_allclose(out[:, 2] - x - v * DT, (out[:, 3] - v) * DT / 2, rtol=1e-9)
    accel = (out[:, 3] - v) / DT + G
    expected = np.array([a_of(a) for a in [4, 5, 6, 5, 4, 5] * 5])
    assert not np.allclose(accel, expected, rtol=0, atol=1e-6), "noise is on by default"
    np.testing.assert_allclose(accel, expected, atol=6 * STEP_ACCEL_STD)


def _scaled_triang(c: float, std: float):
    """scipy.stats.triang(c) shifted to mean 0 and scaled to the given std (scipy's moments)."""
    unit = stats.triang(c)
    scale = std / unit.std()
    return stats.triang(c, loc=-scale * unit.mean(), scale=scale)


@pytest.mark.parametrize(
    "c", [0.5, 0.2, 0.0, 1.0], ids=["default-symmetric", "c=0.2", "c=0", "c=1"]
)
def test_raw_force_samples_are_scipys_triangular_with_std_0_005(c) -> None:
    """§3.3: raw samples 'best represented by the triangular distribution function in python's
    scipy statistics library'. KS against triang(c) scaled to std 0.005 with 40000 draws: a
    right sampler passes at p > 0.01; at this size the same test rejects a 10 % error in the
    std or the Gaussian of the right std (p < 1e-4), so the threshold is meaningful."""
    rng = np.random.default_rng(2024)
    # the simulator's own sampler: the mean of n = 1 sample is one raw sample
    draws = np.array([rk.mean_triangular(rng, 1, FORCE_STD, c) for _ in range(40000)])
    assert stats.kstest(draws, _scaled_triang(c, FORCE_STD).cdf).pvalue > 0.01
    assert stats.kstest(draws, _scaled_triang(c, 1.1 * FORCE_STD).cdf).pvalue < 1e-4
    assert stats.kstest(draws, stats.norm(0.0, FORCE_STD).cdf).pvalue < 1e-4


@pytest.mark.parametrize("noise", ["triangular", "gaussian", "none"])
def test_motor_zero_gives_no_thrust_noise(noise) -> None:
    """A stopped propeller makes no force: thrust at motor 0 is exactly 0 for every draw."""
    p = RigProfile(thrust_noise=noise).kernel_params()
    rng = np.random.default_rng(9)
    assert all(rk.thrust(p, 0.0, DT, rng) == 0.0 for _ in range(200))


def test_thrust_noise_none_is_the_mean_curve() -> None:
    p = RigProfile(**NOISE_FREE).kernel_params()
    rng = np.random.default_rng(0)
    for action in range(11):
        assert rk.thrust(p, 10.0 * action, DT, rng) == pytest.approx(a_of(action), rel=1e-14)


# --------------------------------------------------------------------------------------
# The realistic model (§4.1, docs/algorithms.md)
# --------------------------------------------------------------------------------------
LATENCY_ACTIONS = [10, 0, 7, 3, 10, 10, 0, 5, 5, 2, 8, 6, 4, 9, 1, 5, 5, 5, 10, 0]


def test_realistic_action_takes_effect_one_step_late() -> None:
    """Serial + motor-board latency: the action applied in a step is the one chosen the step
    before (motor off before the first choice). Mid-track, noise off, the true state is
    eq. 10-11 with the shifted actions."""
    state, p = rig(0.6, 0.0, model="realistic", wire_accel=0.0, **NOISE_FREE, **SENSOR_NOISE_FREE)
    out = run(state, p, LATENCY_ACTIONS)
    x, v = 0.6, 0.0
    for (_, _, x_true, v_true), applied in zip(out, [0] + LATENCY_ACTIONS[:-1], strict=True):
        x, v = eq_10_11(x, v, applied)
        np.testing.assert_allclose((x_true, v_true), (x, v), rtol=1e-12, atol=1e-15)


def test_realistic_without_latency_applies_the_current_action() -> None:
    state, p = rig(
        0.6,
        0.0,
        model="realistic",
        wire_accel=0.0,
        latency_steps=0,
        **NOISE_FREE,
        **SENSOR_NOISE_FREE,
    )
    out = run(state, p, LATENCY_ACTIONS)
    x, v = 0.6, 0.0
    for (_, _, x_true, v_true), a in zip(out, LATENCY_ACTIONS, strict=True):
        x, v = eq_10_11(x, v, a)
        np.testing.assert_allclose((x_true, v_true), (x, v), rtol=1e-12, atol=1e-15)


def test_realistic_velocity_is_the_change_of_measured_position_over_dt() -> None:
    """§4.1: 'Distance gauged by the infrared sensor is used to calculate the velocity of the
    air-sled after each 0.05 second timestep'."""
    state, p = rig(0.5, 0.0, model="realistic")
    actions = np.random.default_rng(1).integers(2, 9, 300)
    out = run(state, p, actions, seed=4)
    x_before = np.concatenate([[0.5], out[:-1, 0]])
    np.testing.assert_allclose(out[:, 1], (out[:, 0] - x_before) / DT, rtol=1e-12, atol=1e-12)
    assert not np.allclose(out[:, 0], out[:, 2]), "the measurement is not the true position"


def _bin_width(x: float) -> float:
    """The position width of one ADC code at x: (5 V / 1024) / |dV/dx|, V = k / (x + offset) + V0
    (the realistic model's sensor curve, 10-bit ADC)."""
    prof = RigProfile()
    return (prof.adc_vref / 2**prof.adc_bits) / (prof.sensor_k / (x + prof.sensor_offset) ** 2)


REST_POSITIONS = [0.0, 0.05, 0.3, 0.6, 0.9, 1.1, 1.2]


@pytest.mark.parametrize("x", REST_POSITIONS)
def test_noise_free_measurement_at_rest_is_quantised_to_one_adc_code(x) -> None:
    """Without sensor noise a resting sled reads one constant, quantised position, off by at
    most half an ADC code's width (the firmware maps a code to its bin centre)."""
    state, p = rig(
        x,
        model="realistic",
        latency_steps=0,
        wire_accel=0.0,
        **hover_profile(**NOISE_FREE, **SENSOR_NOISE_FREE),
    )
    out = run(state, p, [5] * 200)
    assert np.all(out[:, 2] == x), "the hover profile keeps the sled at rest"
    readings = np.unique(out[20:, 0])
    assert readings.size == 1
    assert abs(readings[0] - x) <= 0.5 * _bin_width(x) * 1.01


@pytest.mark.parametrize("x", REST_POSITIONS)
def test_noisy_measurement_at_rest_is_unbiased_on_average(x) -> None:
    """With the sensor's output noise (~1 ADC code) the readings scatter and the quantisation
    bias averages out: over 3000 steps at rest the mean measured position is within 0.15 of a
    code's width of the truth (<= 3 mm anywhere on the track), and the mean velocity ~ 0."""
    state, p = rig(
        x,
        model="realistic",
        latency_steps=0,
        wire_accel=0.0,
        wire_accel_std=0.0,
        **hover_profile(**NOISE_FREE),
    )
    out = run(state, p, [5] * 3000, seed=int(100 * x))
    assert np.all(out[:, 2] == x)
    xm, vm = out[:, 0], out[:, 1]
    assert xm.std() > 0.0, "the measurement is noisy"
    assert abs(xm.mean() - x) < 0.15 * _bin_width(x)
    assert abs(vm.mean()) < 0.01


@pytest.mark.parametrize(
    "x, toward_centre",
    [(0.02, 1), (0.1, 1), (0.19, 1), (0.4, 0), (0.8, 0), (1.01, -1), (1.1, -1), (1.18, -1)],
)
def test_wires_push_toward_the_centre_near_the_ends(x, toward_centre) -> None:
    """§4.1: 'when the air-sled moves closer to either end ... an additional force is applied to
    air-sled toward the center'. Compared with the ideal model from the same state and action:
    faster up-track near the bottom, down-track near the top, no change mid-track."""
    real, pr = rig(x, model="realistic", latency_steps=0, **NOISE_FREE, **SENSOR_NOISE_FREE)
    ideal, pi = rig(x, **NOISE_FREE)
    rk.step(real, pr, 5, np.random.default_rng(0))
    rk.step(ideal, pi, 5, np.random.default_rng(0))
    push = (real[rk.V] - ideal[rk.V]) / DT
    if toward_centre == 0:
        assert push == 0.0
    else:
        assert np.sign(push) == toward_centre


def test_wire_push_grows_toward_each_end_and_varies() -> None:
    """The push is strongest at the ends and, with the wires swinging, random ('greater
    variance'); its mean still points to the centre."""
    p = RigProfile(model="realistic").kernel_params()
    rng = np.random.default_rng(5)

    def mean_push(x):
        return np.mean([rk.wire_accel(p, x, rng) for _ in range(4000)])

    bottom = [mean_push(x) for x in (0.15, 0.08, 0.0)]
    top = [mean_push(x) for x in (1.05, 1.12, 1.2)]
    assert 0.0 < bottom[0] < bottom[1] < bottom[2]
    assert 0.0 > top[0] > top[1] > top[2]
    assert np.std([rk.wire_accel(p, 0.05, rng) for _ in range(500)]) > 0.0
    assert mean_push(0.6) == 0.0


@pytest.mark.parametrize("model", ["ideal", "realistic"])
def test_same_seed_gives_the_same_trajectory(model) -> None:
    """Every random draw of a model comes from the one generator it is given."""
    actions = np.random.default_rng(2).integers(0, 11, 400)

    def trajectory(seed):
        state, p = rig(0.4, model=model)
        return run(state, p, actions, seed=seed)

    np.testing.assert_array_equal(trajectory(11), trajectory(11))
    assert not np.array_equal(trajectory(11), trajectory(12))
