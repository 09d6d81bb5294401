"""A run's step logs cut into the windows the fit works on, and the sensor chain's delay.

The fit (:mod:`airsled.identify.fit`) predicts what the host measured from what the motor was
told, over short *windows* of consecutive steps of one episode (multiple shooting: each window
starts from a state of its own, and consecutive windows are tied together by the process
noise). This module turns the transitions (one row per step: episode, step, action, measured x
before and after the step) into those windows, and works out what the sensor chain adds: its
mean delay and the spread of that delay from step to step, computed by running the model's own
sensor chain (:func:`airsled.rig.kernels.step`) on a sled moving at constant speed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from airsled.params import TRACK_ENDS, RigProfile

__all__ = [
    "IdentifyError",
    "Structure",
    "Windows",
    "as_columns",
    "chain_delay",
    "make_windows",
    "lead_steps",
    "split_episodes",
]

#: steps of one window (1 s at 20 Hz): long enough to see an acceleration through the sensor
#: noise, short enough that a bounce or a wire's push cannot lead the fit far astray
WINDOW_STEPS = 20
#: the columns a transition log must have
REQUIRED_COLUMNS = ("episode", "step", "action", "x", "x_next")
#: the columns that name a run (a log of several runs keeps their episodes apart)
RUN_COLUMNS = ("algo", "variant", "seed")


class IdentifyError(ValueError):
    """The logs cannot give the profile asked for; the message says why and how to fix it."""


@dataclass(frozen=True)
class Structure:
    """What the fit takes from the base profile and does not fit: the track, the control
    period, the action set, the end rule, and the sensor chain's delay (s) and its step-to-step
    spread (s). ``realistic``: the realistic model (latency, wires, sensor chain) or the ideal
    one (eq. 10-11 and the thrust curve only, measured exactly)."""

    dt: float
    track_length: float
    motor_step: float  # motor units per action index
    track_ends: int  # index into params.TRACK_ENDS
    speed_limit: float
    realistic: bool
    delay: float
    delay_jitter: float
    spread: float = 0.0  # the spread of the readings one measurement averages (s)

    @classmethod
    def from_profile(cls, profile: RigProfile) -> Structure:
        realistic = profile.model == "realistic"
        delay, jitter, spread = chain_delay(profile) if realistic else (0.0, 0.0, 0.0)
        return cls(
            dt=float(profile.dt),
            track_length=float(profile.track_length),
            motor_step=float(profile.motor_max / (profile.n_actions - 1)),
            track_ends=TRACK_ENDS.index(profile.track_ends),
            speed_limit=float(profile.speed_limit),
            realistic=realistic,
            delay=delay,
            delay_jitter=jitter,
            spread=spread,
        )


def chain_delay(
    profile: RigProfile, speed: float = 0.5, steps: int = 200
) -> tuple[float, float, float]:
    """The realistic sensor chain's timing: (mean delay, its std from step to step, the rms
    spread of the reading times one measurement averages), in seconds.

    The sled is simulated with the chain's noise and quantisation removed, once at a constant
    ``speed`` (the measured position then lags the true one by the mean age of the readings it
    averages) and once at a constant acceleration as well (the average of positions on a
    parabola exceeds the parabola at the mean age by half the acceleration times the readings'
    variance). The chain is the sensor's hold, the ADC's schedule, the Nano's pairs and the
    host's average (paper §4.1); the first pairs come from the settled buffers of the placement
    and are left out. The timing depends only on the chain's fields (``sensor_period``,
    ``adc_period``, ``pair_average``, ``host_average``, ``dt``), which the fit does not
    estimate: the latency it finds is the delay the data show *beyond* this one.
    """
    from airsled.rig import kernels as rk

    accel = 0.2
    duration = steps * profile.dt
    length = 2.0 * (speed * duration + accel * duration**2) + 1.0
    quiet = profile.replace(
        model="realistic",
        sensor_noise_std=0.0,
        wire_accel=0.0,
        wire_accel_std=0.0,
        track_length=length,
        target=length / 2,
        speed_limit=10.0 * (speed + accel * duration),
        track_ends="clip",
        latency_steps=0,
    )
    runs = []
    for a in (0.0, accel):
        # motor value 0: no thrust, no noise; 2^40 ADC levels: no quantisation (beyond the
        # range a profile may hold, so set on the kernel parameters directly)
        kp = quiet.kernel_params()._replace(gravity=-a, adc_levels=2**40)
        state = rk.new_state()
        rng = np.random.default_rng(0)
        rk.place(state, kp, 0.5, speed)
        rows = []
        for _ in range(steps):
            x_meas, _ = rk.step(state, kp, 0, rng)
            rows.append((state[rk.X], state[rk.V], x_meas))
        runs.append(np.asarray(rows)[2 * quiet.host_average :])
    x, v, meas = runs[0].T
    age = (x - meas) / v
    x2, v2, meas2 = runs[1].T
    # the parabola's position at the mean age, back from the step's end
    at_mean = x2 - v2 * age + 0.5 * accel * age**2
    variance = np.clip(2.0 * (meas2 - at_mean) / accel, 0.0, None)
    return float(age.mean()), float(age.std()), float(np.sqrt(variance.mean()))


def lead_steps(structure: Structure) -> int:
    """Steps a window simulates before its first compared measurement: enough that the
    readings a measurement averages never reach back before the window's start state."""
    oldest = structure.delay + structure.spread
    return int(math.floor(oldest / structure.dt + 1e-12)) + 1


def as_columns(transitions: Any) -> dict[str, np.ndarray]:
    """The columns of a transition log as NumPy arrays: a pyarrow Table, a pandas DataFrame or a
    mapping of column name to sequence."""
    if hasattr(transitions, "column_names") and hasattr(transitions, "column"):  # pyarrow
        return {
            name: transitions.column(name).to_numpy(zero_copy_only=False)
            for name in transitions.column_names
        }
    if hasattr(transitions, "columns") and hasattr(transitions, "to_numpy"):  # pandas
        return {str(c): transitions[c].to_numpy() for c in transitions.columns}
    if isinstance(transitions, Mapping):
        return {str(k): np.asarray(v) for k, v in transitions.items()}
    raise TypeError(
        "transitions must be a pyarrow Table, a pandas DataFrame or a mapping of columns, "
        f"not {type(transitions).__name__}"
    )


@dataclass(frozen=True)
class Episode:
    """One episode's steps in order: the run it belongs to, its number, its kind and arrays."""

    run: str
    episode: int
    kind: str
    action: np.ndarray  # int, one per step
    x: np.ndarray  # measured position before each step (m)
    x_next: np.ndarray  # measured position after each step (m)
    true_x_next: np.ndarray | None  # the model's true position after each step (simulator)

    def __len__(self) -> int:
        return len(self.action)


def split_episodes(columns: Mapping[str, np.ndarray]) -> list[Episode]:
    """The episodes of a transition log, each with its steps in order (sorted by run, episode).

    Raises :class:`IdentifyError` for a missing column, non-finite measurements, or an episode
    whose steps are not 0, 1, 2, ... without gaps or repeats.
    """
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise IdentifyError(
            f"the step log has no column {missing[0]!r} (it needs {', '.join(REQUIRED_COLUMNS)})"
        )
    n = len(columns["step"])
    if n == 0:
        raise IdentifyError("the step log holds no steps")
    run_parts = [np.asarray(columns[c]).astype(str) for c in RUN_COLUMNS if c in columns]
    run = (
        np.array(["/".join(parts) for parts in zip(*run_parts, strict=True)])
        if run_parts
        else np.full(n, "run")
    )
    episode = np.asarray(columns["episode"]).astype(np.int64)
    step = np.asarray(columns["step"]).astype(np.int64)
    kind = np.asarray(columns["kind"]).astype(str) if "kind" in columns else np.full(n, "")
    action = np.asarray(columns["action"])
    x = np.asarray(columns["x"], dtype=float)
    x_next = np.asarray(columns["x_next"], dtype=float)
    true_next = (
        np.asarray(columns["true_x_next"], dtype=float) if "true_x_next" in columns else None
    )
    if not (np.isfinite(x).all() and np.isfinite(x_next).all()):
        raise IdentifyError("the step log has measured positions that are not finite numbers")
    if not np.isfinite(np.asarray(action, dtype=float)).all():
        raise IdentifyError("the step log has actions that are not finite numbers")
    action = np.asarray(action, dtype=float)
    if (action != np.round(action)).any() or (action < 0).any():
        raise IdentifyError("the step log has actions that are not action indices 0, 1, 2, ...")
    action = action.astype(np.int64)
    order = np.lexsort((step, episode, run))
    episodes = []
    keys = np.stack([run[order], episode[order].astype(str)], axis=1)
    starts = np.flatnonzero(np.r_[True, (keys[1:] != keys[:-1]).any(axis=1)])
    for a, b in zip(starts, np.r_[starts[1:], n], strict=True):
        idx = order[a:b]
        if not np.array_equal(step[idx], np.arange(b - a)):
            raise IdentifyError(
                f"run {run[idx[0]]} episode {episode[idx[0]]}: its steps are not 0, 1, 2, ... "
                "(a step is missing or logged twice); the log is damaged"
            )
        truth = None
        if true_next is not None and np.isfinite(true_next[idx]).all():
            truth = true_next[idx]
        episodes.append(
            Episode(
                run=str(run[idx[0]]),
                episode=int(episode[idx[0]]),
                kind=str(kind[idx[0]]),
                action=action[idx],
                x=x[idx],
                x_next=x_next[idx],
                true_x_next=truth,
            )
        )
    return episodes


@dataclass
class Windows:
    """The windows of a set of episodes, as arrays of shape (windows, ...).

    Window ``w`` simulates ``lead + K`` steps (:func:`lead_steps`) from its own start state, the
    state before step ``start[w]`` of its episode, and is compared with the measurements after
    steps ``start + lead ...``. ``next[w]`` is the index of the window that follows it in
    the same episode (-1 for an episode's last window): the fit ties the end state of one to the
    start state of the next.
    """

    episode: np.ndarray  # (W,) index into the episode list
    start: np.ndarray  # (W,) the step of the episode at which the window starts
    actions: np.ndarray  # (W, lead + K + 1): actions of steps start-1 ... start+lead+K-1
    measured: np.ndarray  # (W, K): measured x after steps start+lead ... start+lead+K-1 (m)
    speed: np.ndarray  # (W, K): |v| of the measurements, smoothed (m/s), for the weights
    first: np.ndarray  # (W,) measured x before step start (m), for the start guesses
    next: np.ndarray  # (W,) the following window of the same episode, or -1
    n_episodes: int

    @property
    def n(self) -> int:
        return len(self.episode)


def make_windows(episodes: list[Episode], lead: int, k: int = WINDOW_STEPS) -> Windows:
    """Cut ``episodes`` into windows of ``k`` measured steps; an episode's last steps that do not
    fill a window are left out (at most ``k`` + ``lead`` of them)."""
    ep_idx, starts, acts, meas, speed, first, nxt = [], [], [], [], [], [], []
    for e, ep in enumerate(episodes):
        n = len(ep)
        count = (n - 1 - lead) // k if n > lead + 1 else 0
        smooth = _smoothed_speed(ep.x_next, 2)
        for i in range(count):
            t0 = 1 + i * k
            ep_idx.append(e)
            starts.append(t0)
            acts.append(ep.action[t0 - 1 : t0 + lead + k])
            meas.append(ep.x_next[t0 + lead : t0 + lead + k])
            speed.append(smooth[t0 + lead : t0 + lead + k])
            first.append(ep.x[t0])
            nxt.append(len(ep_idx) if i + 1 < count else -1)
    w = len(ep_idx)
    return Windows(
        episode=np.asarray(ep_idx, dtype=np.int64),
        start=np.asarray(starts, dtype=np.int64),
        actions=np.asarray(acts, dtype=float).reshape(w, lead + k + 1),
        measured=np.asarray(meas, dtype=float).reshape(w, k),
        speed=np.asarray(speed, dtype=float).reshape(w, k),
        first=np.asarray(first, dtype=float),
        next=np.asarray(nxt, dtype=np.int64),
        n_episodes=len(episodes),
    )


def _smoothed_speed(x_next: np.ndarray, half: int) -> np.ndarray:
    """|v| from the measured positions over ±``half`` steps (per step, so the caller divides by
    dt): the sensor chain's delay moves a measurement by its speed times the delay's spread."""
    n = len(x_next)
    idx = np.arange(n)
    hi = np.minimum(idx + half, n - 1)
    lo = np.maximum(idx - half, 0)
    span = np.maximum(hi - lo, 1)
    return np.abs(x_next[hi] - x_next[lo]) / span


def measurement_sigma(profile: RigProfile, structure: Structure, windows: Windows) -> np.ndarray:
    """The expected spread (m) of each measurement about the chain's mean-delay prediction.

    The sensor noise and the ADC's step, seen through the slope of V(d) = k / d + V0 (a volt
    is 0.4 mm at the bottom of the default track and 40 mm at its top); the step-to-step spread
    of the chain's delay times the sled's speed; and a floor for what the model leaves out
    (the thrust and wire noise, 1 mm). Only the relative sizes matter to the fit.
    """
    speed = np.minimum(windows.speed / structure.dt, structure.speed_limit)
    floor = 1e-3
    if not structure.realistic:
        return np.full(windows.measured.shape, floor)
    x = np.clip(windows.measured, 0.0, structure.track_length)
    slope = profile.sensor_k / (x + profile.sensor_offset) ** 2  # |dV/dx|, V/m
    lsb = profile.adc_vref / 2**profile.adc_bits
    # a measurement averages pair_average * host_average ADC samples of one or two sensor
    # refreshes: about 0.7 of one refresh's noise variance remains (the chain's timing)
    volts = math.sqrt(0.7 * profile.sensor_noise_std**2 + lsb**2 / 12.0)
    return np.sqrt((volts / slope) ** 2 + (structure.delay_jitter * speed) ** 2 + floor**2)
