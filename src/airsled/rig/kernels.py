"""Compiled physics of the air sled: eq. 10-11, the thrust curve and noise, and the sensor chain.

All functions take a :class:`~airsled.params.RigKernelParams` ``p`` and, where randomness is
involved, a ``numpy.random.Generator`` whose stream they advance in place, so the same stream
serves a Python-driven loop and the fully compiled loop bit for bit.

The rig state is one float64 array of length :data:`STATE_SIZE`; its slots are named below.
"""

from __future__ import annotations

import math

import numpy as np

from airsled.jit import kernel
from airsled.params import FloatArray, RigKernelParams

# Slots of the rig state vector ---------------------------------------------------------
X = 0  # true position (m)
V = 1  # true velocity (m/s)
PENDING = 2  # action chosen last step, applied this step (latency_steps = 1)
X_MEAS = 3  # position as the host measures it (m)
V_MEAS = 4  # velocity as the host computes it (m/s)
SENSOR_V = 5  # the IR sensor's held output voltage (V)
SENSOR_PHASE = 6  # time since the sensor last refreshed its output (s)
ADC_PHASE = 7  # time since the Nano last sampled the ADC (s)
PAIR_SUM = 8  # sum of the samples of the pair being averaged (m)
PAIR_COUNT = 9  # samples in that pair so far
PAIRS_SEEN = 10  # pair averages produced since placement
PAIR_RING = 11  # newest pair averages, ring of MAX_HOST_AVERAGE (m)
MAX_HOST_AVERAGE = 8
STATE_SIZE = PAIR_RING + MAX_HOST_AVERAGE

_EPS_TIME = 1e-12


def new_state() -> FloatArray:
    return np.zeros(STATE_SIZE, dtype=np.float64)


@kernel
def motor_value(p: RigKernelParams, action: int) -> float:
    """Motor command (0 ... motor_max) of a discrete action index."""
    return action * p.motor_max / (p.n_actions - 1)


@kernel
def mean_thrust(p: RigKernelParams, motor: float) -> float:
    """a(m) = a_max (1 - exp(-m / tau)), m/s^2 (our curve for Fig. 2, docs/algorithms.md)."""
    return p.thrust_a_max * (1.0 - math.exp(-motor / p.thrust_tau))


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO53 = 9007199254740992.0
_TWO_M32 = 1.0 / 4294967296.0
_LOW32 = np.uint64(0xFFFFFFFF)


@kernel
def splitmix64(state: np.uint64) -> tuple[np.uint64, np.uint64]:
    """SplitMix64 (Steele et al. 2014): returns (new state, 64 random bits)."""
    state = state + _GOLDEN
    z = state
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return state, z ^ (z >> np.uint64(31))


@kernel
def triangular_from_uniform(u: float, std: float, c: float) -> float:
    """scipy.stats.triang(c) scaled to standard deviation ``std`` and shifted to mean 0, by
    inverting its CDF at ``u`` in [0, 1)."""
    scale = std * math.sqrt(18.0 / (1.0 - c + c * c))
    loc = -scale * (1.0 + c) / 3.0
    if u < c:
        return loc + scale * math.sqrt(c * u)
    return loc + scale * (1.0 - math.sqrt((1.0 - c) * (1.0 - u)))


@kernel
def mean_triangular(rng: np.random.Generator, n: int, std: float, c: float) -> float:
    """Mean of ``n`` i.i.d. zero-mean triangular samples (scipy.stats.triang(c), std ``std``).

    One draw of ``rng`` seeds a SplitMix64 stream for the step's ``n`` samples: one Generator
    call instead of n, and the Generator's state alone still fixes every sample. Each 64-bit
    output gives two 32-bit uniforms. The symmetric shape (c = 1/2, the default) is drawn exactly
    as the sum of two uniforms, (u1 + u2 - 1) * sqrt(6) * std; other shapes invert the CDF.
    """
    state = np.uint64(rng.random() * _TWO53)
    acc = 0.0
    symmetric = c == 0.5
    half_width = std * math.sqrt(6.0)
    for _ in range(n):
        state, bits = splitmix64(state)
        u1 = (bits >> np.uint64(32)) * _TWO_M32
        u2 = (bits & _LOW32) * _TWO_M32
        if symmetric:
            acc += (u1 + u2 - 1.0) * half_width
        else:
            acc += triangular_from_uniform(u1 + u2 * _TWO_M32, std, c)
    return acc / n


@kernel
def thrust(p: RigKernelParams, motor: float, duration: float, rng: np.random.Generator) -> float:
    """Propeller acceleration over one interval (m/s^2): mean curve plus the force noise.

    The paper measured force at ``thrust_sample_rate`` and, for a step, averaged the samples
    falling in it (50 for 0.05 s), each drawn from a triangular distribution. A stopped
    propeller (motor 0) makes no force and so no noise.
    """
    a = mean_thrust(p, motor)
    if motor <= 0.0 or p.thrust_noise == 2 or p.thrust_noise_std == 0.0:
        return a
    n = max(1, int(round(duration * p.thrust_sample_rate)))
    if p.thrust_noise == 0:  # triangular: mean of n samples
        force_noise = mean_triangular(rng, n, p.thrust_noise_std, p.thrust_noise_mode)
    else:  # gaussian: the distribution the mean of n samples converges to
        force_noise = rng.standard_normal() * p.thrust_noise_std / math.sqrt(n)
    return a + force_noise / p.mass


@kernel
def wire_weight(p: RigKernelParams, x: float) -> float:
    """How deep x is into an end zone: +1 at the bottom end, -1 at the top end, 0 in between."""
    if x < p.wire_zone:
        return (p.wire_zone - x) / p.wire_zone
    top = p.track_length - p.wire_zone
    if x > top:
        return -(x - top) / p.wire_zone
    return 0.0


@kernel
def wire_accel(p: RigKernelParams, x: float, rng: np.random.Generator) -> float:
    """Hanging wires push toward the centre near either end, with extra variance (paper §4.1)."""
    wgt = wire_weight(p, x)
    if wgt == 0.0:
        return 0.0
    return wgt * p.wire_accel + abs(wgt) * p.wire_accel_std * rng.standard_normal()


@kernel
def kinematics(x: float, v: float, a: float, h: float) -> tuple[float, float]:
    """Eq. 10-11 over an interval h with constant acceleration a."""
    return x + 0.5 * a * h * h + v * h, v + a * h


@kernel
def hold_in_track(p: RigKernelParams, x: float, v: float) -> tuple[float, float]:
    """track_ends = stop: x is held in [0, L] and the velocity into an end becomes 0
    (docs/algorithms.md).
    No speed limit."""
    if x < 0.0:
        x = 0.0
        if v < 0.0:
            v = 0.0
    elif x > p.track_length:
        x = p.track_length
        if v > 0.0:
            v = 0.0
    return x, v


@kernel
def limit_speed(p: RigKernelParams, v: float) -> float:
    """|v| clamped to ``speed_limit`` (paper §3.3: v in [-1, 1] m/s)."""
    if v > p.speed_limit:
        return p.speed_limit
    if v < -p.speed_limit:
        return -p.speed_limit
    return v


@kernel
def bounce(p: RigKernelParams, x: float, v: float) -> tuple[float, float]:
    """A partly elastic end (restitution e): the velocity into the end is reversed and scaled
    by e, and the overshoot past the end is reflected back into the track, scaled by e (the
    sled covers the rest of the step at e times its speed); then |v| <= speed_limit."""
    e = p.restitution
    if x < 0.0:
        x = min(-e * x, p.track_length)
        if v < 0.0:
            v = -e * v
    elif x > p.track_length:
        x = max(p.track_length - e * (x - p.track_length), 0.0)
        if v > 0.0:
            v = -e * v
    return x, limit_speed(p, v)


@kernel
def clip_to_track(p: RigKernelParams, x: float, v: float) -> tuple[float, float]:
    """x held in [0, L], the velocity kept; then |v| <= speed_limit."""
    if x < 0.0:
        x = 0.0
    elif x > p.track_length:
        x = p.track_length
    return x, limit_speed(p, v)


@kernel
def track_ends(p: RigKernelParams, x: float, v: float) -> tuple[float, float]:
    """The end rule of ``p.track_ends`` (RigProfile.track_ends: stop, bounce or clip)."""
    if p.track_ends == 0:
        return hold_in_track(p, x, v)
    if p.track_ends == 1:
        return bounce(p, x, v)
    return clip_to_track(p, x, v)


@kernel
def sensor_voltage(p: RigKernelParams, x: float) -> float:
    """Noise-free IR sensor output V(d) = k / d + V0 at d = x + offset (docs/algorithms.md)."""
    return p.sensor_k / (x + p.sensor_offset) + p.sensor_v0


@kernel
def adc_code(p: RigKernelParams, volts: float) -> int:
    """10-bit conversion against the reference, clipped to the converter's range."""
    code = int(math.floor(volts / p.adc_vref * p.adc_levels))
    if code < 0:
        return 0
    if code > p.adc_levels - 1:
        return p.adc_levels - 1
    return code


@kernel
def code_to_position(p: RigKernelParams, code: int) -> float:
    """The firmware's calibration: ADC code -> position on the track (m).

    Uses the centre of the code's voltage bin and inverts V(d). Codes at or below V0 (no
    reflection, out of range) map to the far end of the sensor curve's validity, the top of the
    track plus the sensor offset margin.
    """
    volts = (code + 0.5) * p.adc_vref / p.adc_levels
    far = p.track_length + p.sensor_offset
    if volts - p.sensor_v0 <= p.sensor_k / (far + p.sensor_offset):
        return far
    return p.sensor_k / (volts - p.sensor_v0) - p.sensor_offset


@kernel
def place(state: FloatArray, p: RigKernelParams, x: float, v: float) -> None:
    """Put the sled at (x, v) with every sensor buffer settled there (simulation only)."""
    state[:] = 0.0
    state[X] = x
    state[V] = v
    state[X_MEAS] = x
    state[V_MEAS] = v
    state[SENSOR_V] = sensor_voltage(p, x)
    for i in range(MAX_HOST_AVERAGE):
        state[PAIR_RING + i] = x
    state[PAIRS_SEEN] = MAX_HOST_AVERAGE


@kernel
def _push_sample(state: FloatArray, p: RigKernelParams, position: float) -> None:
    state[PAIR_SUM] += position
    state[PAIR_COUNT] += 1.0
    if state[PAIR_COUNT] >= p.pair_average:
        slot = int(state[PAIRS_SEEN]) % MAX_HOST_AVERAGE
        state[PAIR_RING + slot] = state[PAIR_SUM] / state[PAIR_COUNT]
        state[PAIRS_SEEN] += 1.0
        state[PAIR_SUM] = 0.0
        state[PAIR_COUNT] = 0.0


@kernel
def _host_average(state: FloatArray, p: RigKernelParams) -> float:
    """The host reads the newest ``host_average`` pair averages and averages them (paper §4.1)."""
    seen = int(state[PAIRS_SEEN])
    acc = 0.0
    for k in range(p.host_average):
        acc += state[PAIR_RING + (seen - 1 - k) % MAX_HOST_AVERAGE]
    return acc / p.host_average


@kernel
def sensor_events(
    state: FloatArray, p: RigKernelParams, x0: float, v0: float, a: float, rng: np.random.Generator
) -> None:
    """Run the sensor chain over one step, given the step's constant acceleration.

    The sensor refreshes its output every ``sensor_period`` (with output noise); the Nano samples
    the ADC every ``adc_period``, converts to position and averages pairs. Positions inside the
    step follow eq. 10 from (x0, v0).
    """
    t = 0.0
    while True:
        to_sensor = p.sensor_period - state[SENSOR_PHASE]
        to_adc = p.adc_period - state[ADC_PHASE]
        h = min(to_sensor, to_adc)
        if t + h > p.dt + _EPS_TIME:
            remaining = p.dt - t
            state[SENSOR_PHASE] += remaining
            state[ADC_PHASE] += remaining
            return
        t += h
        state[SENSOR_PHASE] += h
        state[ADC_PHASE] += h
        if state[SENSOR_PHASE] >= p.sensor_period - _EPS_TIME:
            state[SENSOR_PHASE] = 0.0
            xs, vs = kinematics(x0, v0, a, t)
            xs, vs = track_ends(p, xs, vs)
            state[SENSOR_V] = sensor_voltage(p, xs) + p.sensor_noise_std * rng.standard_normal()
        if state[ADC_PHASE] >= p.adc_period - _EPS_TIME:
            state[ADC_PHASE] = 0.0
            _push_sample(state, p, code_to_position(p, adc_code(p, state[SENSOR_V])))


@kernel
def step(
    state: FloatArray, p: RigKernelParams, action: int, rng: np.random.Generator
) -> tuple[float, float]:
    """Advance the rig one control period with ``action``; return the measured (x', v').

    ideal: eq. 10-11 with the noisy thrust; the measurement is the true state.
    realistic: one step of actuation latency, the wires' force near the ends, and the sensor
    chain (IR sensor, ADC, the Nano's pair averages, the host's average of the newest two);
    velocity is the change of measured position over the step (velocity_estimate =
    difference) or the true velocity (true).
    The ends follow ``track_ends`` (stop, bounce or clip).
    """
    applied = action
    if p.realistic == 1 and p.latency_steps == 1:
        applied = int(state[PENDING])
        state[PENDING] = action
    x, v = state[X], state[V]
    a = thrust(p, motor_value(p, applied), p.dt, rng) - p.gravity
    if p.realistic == 1:
        a += wire_accel(p, x, rng)
    x2, v2 = kinematics(x, v, a, p.dt)
    x2, v2 = track_ends(p, x2, v2)
    state[X] = x2
    state[V] = v2
    if p.realistic == 1:
        sensor_events(state, p, x, v, a, rng)
        xm = _host_average(state, p)
        if p.true_velocity == 1:
            state[V_MEAS] = v2
        else:
            state[V_MEAS] = (xm - state[X_MEAS]) / p.dt
        state[X_MEAS] = xm
    else:
        state[X_MEAS] = x2
        state[V_MEAS] = v2
    return state[X_MEAS], state[V_MEAS]


@kernel
def reward(p: RigKernelParams, x_next: float) -> float:
    """r = -(x' - x*)^2 (paper §3.1)."""
    d = x_next - p.target
    return -d * d
