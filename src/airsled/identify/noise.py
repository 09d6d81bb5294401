"""The IR sensor's output noise, by matching the logs to the model's own sensor chain.

A measurement averages noisy, quantised sensor readings taken at the chain's own times
(paper §4.1), so its spread is no simple function of the sensor's noise. Instead (indirect
inference, Gouriéroux, Monfort & Renault 1993): the statistic is the spread of the measured
positions' second differences in volts (the change of slope from one step to the next, times
dV/dx, where the sled's motion is smooth and the noise is not), taken over the steps of every
window. The same statistic is computed on measurements that the realistic model itself
(:func:`airsled.rig.kernels.step`, its sensor chain included) makes from each window's fitted
start state under the window's logged actions, for a grid of sensor noise values with common
random numbers; the noise is the value at which the two agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airsled.identify.data import Episode, Windows
from airsled.identify.fit import DynamicsFit
from airsled.identify.model import kernel_params
from airsled.jit import kernel
from airsled.params import RigProfile
from airsled.rig import kernels as rk

__all__ = ["NoiseFit", "fit_sensor_noise"]

#: multiples of the base profile's noise at which the model's statistic is computed
GRID = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)
#: steps at a synthetic window's start that still show the settled buffers of its placement
WARM_STEPS = 3


@dataclass
class NoiseFit:
    """The sensor noise (V) and what it came from: the data's statistic and the model's on the
    grid, each as per-episode sums (of squares) and counts so that a bootstrap can resample."""

    value: float
    grid: np.ndarray  # (G,) noise values (V)
    data_sum: np.ndarray  # (E,)
    data_count: np.ndarray  # (E,)
    model_sum: np.ndarray  # (G, E)
    model_count: np.ndarray  # (E,)

    def solve(self, counts: np.ndarray) -> float:
        """The noise for episode weights ``counts`` (E,): the data's statistic read off the
        model's curve (linear between grid points, beyond the last one along the line through
        the last two in variance)."""
        data = (counts @ self.data_sum) / max(counts @ self.data_count, 1)
        model = (self.model_sum @ counts) / max(counts @ self.model_count, 1)
        model = np.maximum.accumulate(model)
        if data <= model[0]:
            return 0.0
        if data >= model[-1]:
            g2 = self.grid[-2:] ** 2
            slope = (model[-1] - model[-2]) / max(g2[1] - g2[0], 1e-30)
            if slope <= 0:
                return float(self.grid[-1])
            return float(np.sqrt(g2[1] + (data - model[-1]) / slope))
        return float(np.interp(data, model, self.grid))


@kernel
def synthetic_measurements(p, x0, v0, actions, rng, out):
    """The realistic model's measurements after each step of windows placed at (x0, v0), with
    the action before the window pending (latency) and the sensor's refresh at a random phase.
    ``out`` (W, steps)."""
    state = np.zeros(rk.STATE_SIZE)
    n_windows, n_act = actions.shape
    for w in range(n_windows):
        x = min(max(x0[w], 0.0), p.track_length)
        rk.place(state, p, x, v0[w])
        state[rk.PENDING] = actions[w, 0]
        state[rk.SENSOR_PHASE] = rng.random() * p.sensor_period
        if rng.random() < 0.5:  # a pair half taken (the Nano's pairs straddle steps)
            state[rk.PAIR_SUM] = x
            state[rk.PAIR_COUNT] = 1.0
        for t in range(n_act - 1):
            xm, _ = rk.step(state, p, actions[w, t + 1], rng)
            out[w, t] = xm


def _second_differences(profile: RigProfile, measured: np.ndarray) -> np.ndarray:
    """(W, steps - WARM_STEPS - 2): second differences of measured positions, in volts."""
    m = measured[:, WARM_STEPS:]
    d2 = m[:, 2:] - 2.0 * m[:, 1:-1] + m[:, :-2]
    x = np.clip(m[:, 1:-1], 0.0, profile.track_length)
    return d2 * profile.sensor_k / (x + profile.sensor_offset) ** 2


def fit_sensor_noise(
    episodes: list[Episode],
    windows: Windows,
    fit: DynamicsFit,
    profile: RigProfile,
    lead: int,
    seed: int = 0,
) -> NoiseFit:
    """The sensor noise of the realistic model that makes its measurements as rough as the
    logged ones (see the module's text)."""
    n_steps = windows.actions.shape[1] - 1
    data = np.stack(
        [
            episodes[e].x_next[s : s + n_steps]
            for e, s in zip(windows.episode, windows.start, strict=True)
        ]
    )
    d2 = _second_differences(profile, data)
    mad = 1.4826 * np.median(np.abs(d2 - np.median(d2)))
    clip = 5.0 * max(mad, 1e-9)

    def sums(values: np.ndarray) -> np.ndarray:
        sq = np.clip(values, -clip, clip) ** 2
        return np.bincount(windows.episode, sq.sum(axis=1), minlength=windows.n_episodes)

    count = np.bincount(windows.episode, minlength=windows.n_episodes) * d2.shape[1]
    lsb = profile.adc_vref / 2**profile.adc_bits
    scale = max(profile.sensor_noise_std, lsb)
    grid = scale * np.asarray(GRID)
    actions = np.ascontiguousarray(windows.actions, dtype=np.int64)
    model_sum = np.empty((len(grid), windows.n_episodes))
    for i, sigma in enumerate(grid):
        p = kernel_params(
            profile.replace(sensor_noise_std=float(sigma)).kernel_params(), fit.physics
        )
        out = np.empty((windows.n, n_steps))
        rng = np.random.Generator(np.random.PCG64(seed))  # common random numbers
        synthetic_measurements(p, fit.x0, fit.v0, actions, rng, out)
        model_sum[i] = sums(_second_differences(profile, out))
    result = NoiseFit(0.0, grid, sums(d2), count, model_sum, count)
    result.value = result.solve(np.ones(windows.n_episodes))
    return result
