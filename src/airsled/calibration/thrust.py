"""Thrust calibration: a rig's propeller force samples -> the simulator's thrust curve and noise.

This repeats what the paper did for its own rig (§3.3, Fig. 2): force was logged at 1 kHz for 5 s
at ten motor values; the samples of each motor value were fitted with scipy's triangular
distribution; a curve through the mean acceleration (force / sled mass) per motor value gave the
mean thrust of the actions in between; and "the average standard deviation of force output samples
for motor values up to 100" (0.005) set the simulated noise.

The fitted numbers go into the :class:`~airsled.params.RigProfile` fields the simulator reads:

* ``thrust_a_max``, ``thrust_tau``: a(m) = a_max (1 - exp(-m / tau)) fitted by least squares
  (``scipy.optimize.curve_fit``) to the mean acceleration per motor value (the default's family).
* ``thrust_noise_std``: the raw (one-sample) force std in N, averaged over motor values
  <= ``motor_max`` (paper §3.3).
* ``thrust_noise_mode``: the triangular shape c of ``scipy.stats.triang.fit``, averaged over the
  same motor values.
* ``thrust_sample_rate``: only when the file has a ``time_s`` column, the measured sample rate,
  since a simulated step averages ``dt * thrust_sample_rate`` samples.
* ``mass``: the base profile's, or ``mass=`` given to :func:`fit_thrust`.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize, stats

from airsled.calibration.csvtable import CalibrationError, read_table
from airsled.calibration.formats import FORCES_HEADER, MIN_SAMPLES_PER_MOTOR
from airsled.config import atomic_write_bytes
from airsled.params import ParameterError, RigProfile

__all__ = [
    "FORCES_HEADER",
    "MIN_MOTOR_VALUES",
    "MIN_SAMPLES_PER_MOTOR",
    "ForceSamples",
    "MotorFit",
    "ThrustCalibration",
    "fit_thrust",
    "plot_thrust",
    "read_forces",
    "thrust_curve",
    "thrust_table",
]


#: Fewest distinct motor values: the curve has two parameters, a third point checks the shape.
MIN_MOTOR_VALUES = 3

#: Fewest step-sized blocks needed to measure the std of a step's mean directly.
_MIN_BLOCKS = 10


def thrust_curve(motor: np.ndarray | float, a_max: float, tau: float) -> np.ndarray | float:
    """a(m) = a_max (1 - exp(-m / tau)) in m/s^2: the default profile's family fitted to Fig. 2."""
    return a_max * (1.0 - np.exp(-np.asarray(motor, dtype=np.float64) / tau))


@dataclass(frozen=True)
class ForceSamples:
    """Raw propeller force samples, in recording order.

    ``motor`` is in the profile's motor units (0 ... ``motor_max`` are the actions), already
    multiplied by the reader's ``motor_scale``; ``force_n`` is in N, positive up-track.
    """

    motor: np.ndarray
    force_n: np.ndarray
    time_s: np.ndarray | None = None
    lines: np.ndarray | None = None  # file line of each sample, for messages
    path: str = "<memory>"

    def line_of(self, index: int) -> int | None:
        return None if self.lines is None else int(self.lines[index])


def read_forces(path: str | os.PathLike[str], motor_scale: float = 1.0) -> ForceSamples:
    """Read a force CSV (header ``motor,force_n[,time_s]``) and check every value.

    ``motor_scale`` converts the file's motor column to the profile's motor units (profile motor
    = file motor x ``motor_scale``): 1 when the file logs the same 0 ... ``motor_max`` command the
    learner sends, as the paper's 25-250 values read (its 90 % point is "a motor value of 100",
    the top action).
    """
    if not (math.isfinite(motor_scale) and motor_scale > 0):
        raise CalibrationError(path, None, f"motor scale must be > 0, got {motor_scale!r}")
    table = read_table(path, ["motor", "force_n"], ["time_s"], FORCES_HEADER)
    motor, force = table["motor"], table["force_n"]
    checks = [
        ("motor", motor < 0, "negative motor value {v:g}"),
        (
            "motor",
            motor == 0,
            "motor value 0 makes no thrust by the model (a(0) = 0); leave its rows out "
            "(use them to tare the load cell)",
        ),
        (
            "force_n",
            force < 0,
            "negative force {v:g} N; thrust must read positive up-track (tare the load cell, "
            "check its sign)",
        ),
    ]
    time = table.get("time_s")
    if time is not None:
        checks.append(("time_s", time < 0, "negative time {v:g} s"))
    for name, bad, message in checks:
        if bad.any():
            i = int(np.argmax(bad))
            raise CalibrationError(path, int(table.lines[i]), message.format(v=table[name][i]))
    return ForceSamples(
        motor=motor * motor_scale,
        force_n=force,
        time_s=time,
        lines=table.lines,
        path=table.path,
    )


@dataclass(frozen=True)
class MotorFit:
    """What the samples of one motor value say."""

    motor: float  # profile motor units
    n: int
    mean_force: float  # N
    std_force: float  # N, raw one-sample std (ddof = 1)
    mean_accel: float  # m/s^2, mean force / mass
    step_std_accel: float  # m/s^2, std of one simulated step's mean: std / (mass sqrt(n_step))
    triang_c: float  # scipy.stats.triang shape
    triang_loc: float  # N
    triang_scale: float  # N
    ks_triangular: float  # KS statistic D of the fitted triangular distribution
    ks_normal: float  # KS statistic D of the fitted normal distribution
    block_ratio: float  # measured std of n_step-sample block means / (std / sqrt(n_step)); nan
    sample_rate: float  # Hz, measured from time_s; nan without it

    @property
    def better_fit(self) -> str:
        return "triangular" if self.ks_triangular <= self.ks_normal else "normal"


@dataclass(frozen=True)
class ThrustCalibration:
    """The fit of a force file and the profile that results."""

    motors: tuple[MotorFit, ...]
    a_max: float  # m/s^2
    tau: float  # motor units
    a_max_se: float  # standard errors from curve_fit's covariance
    tau_se: float
    curve_rms: float  # m/s^2, rms of mean accel - fitted curve
    noise_std: float  # N
    noise_mode: float
    noise_motors: tuple[float, ...]  # motor values the noise numbers average over
    sample_rate: float | None  # Hz, measured; None when the file has no time column
    n_step: int  # samples averaged per simulated step
    mass: float  # kg
    profile: RigProfile
    notes: tuple[str, ...] = field(default_factory=tuple)


def _group(samples: ForceSamples) -> list[np.ndarray]:
    """Row indices of each motor value, in file order (the recording order)."""
    return [np.flatnonzero(samples.motor == m) for m in np.unique(samples.motor)]


def _sample_rate(samples: ForceSamples, idx: np.ndarray) -> float:
    assert samples.time_s is not None
    t = samples.time_s[idx]
    dt = np.diff(t)
    if (dt < 0).any():
        j = int(np.argmax(dt < 0)) + 1
        raise CalibrationError(
            samples.path,
            samples.line_of(idx[j]),
            f"time_s goes backwards ({t[j - 1]:g} s then {t[j]:g} s) within motor value "
            f"{samples.motor[idx[0]]:g}; log each motor value's samples in time order",
        )
    positive = dt[dt > 0]
    if positive.size == 0:
        raise CalibrationError(
            samples.path,
            samples.line_of(idx[0]),
            f"time_s never advances within motor value {samples.motor[idx[0]]:g}",
        )
    return float(1.0 / np.median(positive))


def _fit_triangular(f: np.ndarray) -> tuple[float, float, float]:
    """``scipy.stats.triang.fit`` (maximum likelihood), started twice, the likelier kept.

    From its default start the optimiser now and then settles on a far worse local optimum
    (about 1 fit in 300 for c = 0.2, e.g. c = 0.91); a second start at the moment estimate of c
    over the sample's range avoids it.
    """
    lo, hi = float(f.min()), float(f.max())
    width = hi - lo
    c0 = float(np.clip((3.0 * f.mean() - 2.0 * lo - hi) / width, 0.01, 0.99))
    fits = [
        stats.triang.fit(f),
        stats.triang.fit(f, c0, loc=lo - 0.01 * width, scale=1.02 * width),
    ]
    best = min(fits, key=lambda p: stats.triang.nnlf(p, f))
    return float(best[0]), float(best[1]), float(best[2])


def _fit_motor(
    samples: ForceSamples, idx: np.ndarray, mass: float, n_step: int, rate: float
) -> MotorFit:
    motor = float(samples.motor[idx[0]])
    f = samples.force_n[idx]
    n = f.size
    if n < MIN_SAMPLES_PER_MOTOR:
        raise CalibrationError(
            samples.path,
            samples.line_of(idx[0]),
            f"motor value {motor:g} has {n} force samples; at least {MIN_SAMPLES_PER_MOTOR} "
            "are needed (the paper logged 5000: 5 s at 1 kHz)",
        )
    std = float(f.std(ddof=1))
    if std == 0.0:
        raise CalibrationError(
            samples.path,
            samples.line_of(idx[0]),
            f"all {n} force samples of motor value {motor:g} are equal ({f[0]:g} N): the load "
            "cell is not responding or logs too coarsely to see the noise",
        )
    c, loc, scale = _fit_triangular(f)
    ks_tri = float(stats.kstest(f, "triang", args=(c, loc, scale)).statistic)
    ks_norm = float(stats.kstest(f, "norm", args=stats.norm.fit(f)).statistic)
    blocks = n // n_step
    if blocks >= _MIN_BLOCKS:
        block_means = f[: blocks * n_step].reshape(blocks, n_step).mean(axis=1)
        block_ratio = float(block_means.std(ddof=1) / (std / math.sqrt(n_step)))
    else:
        block_ratio = math.nan
    return MotorFit(
        motor=motor,
        n=n,
        mean_force=float(f.mean()),
        std_force=std,
        mean_accel=float(f.mean() / mass),
        step_std_accel=std / (mass * math.sqrt(n_step)),
        triang_c=float(c),
        triang_loc=float(loc),
        triang_scale=float(scale),
        ks_triangular=ks_tri,
        ks_normal=ks_norm,
        block_ratio=block_ratio,
        sample_rate=rate,
    )


def fit_thrust(
    samples: ForceSamples, base: RigProfile | None = None, mass: float | None = None
) -> ThrustCalibration:
    """Fit the thrust curve and noise of ``samples``; the result's profile is ``base`` with them.

    Raises :class:`CalibrationError` (naming the file and line) when a motor value has fewer than
    :data:`MIN_SAMPLES_PER_MOTOR` samples, there are fewer than :data:`MIN_MOTOR_VALUES` motor
    values, the samples do not vary, time runs backwards, or the curve does not fit.
    """
    base = base or RigProfile()
    mass = base.mass if mass is None else float(mass)
    if not (math.isfinite(mass) and mass > 0):
        raise CalibrationError(samples.path, None, f"sled mass must be > 0 kg, got {mass!r}")
    groups = _group(samples)
    if len(groups) < MIN_MOTOR_VALUES:
        raise CalibrationError(
            samples.path,
            None,
            f"{len(groups)} distinct motor value(s); at least {MIN_MOTOR_VALUES} are needed to "
            "fit the thrust curve (the paper used ten, 25 to 250)",
        )

    rates = [_sample_rate(samples, g) for g in groups] if samples.time_s is not None else None
    rate = float(np.mean(rates)) if rates else base.thrust_sample_rate
    # A simulated step averages the samples that fall in it (paper §3.3: fifty for 0.05 s).
    n_step = max(1, round(base.dt * rate))
    motors = tuple(
        _fit_motor(samples, g, mass, n_step, rates[i] if rates else math.nan)
        for i, g in enumerate(groups)
    )

    m = np.array([f.motor for f in motors])
    acc = np.array([f.mean_accel for f in motors])
    try:
        popt, pcov = optimize.curve_fit(
            thrust_curve,
            m,
            acc,
            p0=(1.1 * float(acc.max()), float(np.median(m))),
            bounds=([1e-12, 1e-12], [np.inf, np.inf]),
            maxfev=20000,
        )
    except (RuntimeError, ValueError) as exc:
        raise CalibrationError(
            samples.path,
            None,
            f"the thrust curve a_max (1 - exp(-m / tau)) does not fit the mean accelerations "
            f"({exc})",
        ) from None
    a_max, tau = (float(v) for v in popt)
    se = np.sqrt(np.diag(pcov)) if np.all(np.isfinite(pcov)) else np.array([math.nan, math.nan])
    curve_rms = float(np.sqrt(np.mean((thrust_curve(m, a_max, tau) - acc) ** 2)))

    notes: list[str] = []
    # Paper §3.3: "for motor values up to 100", i.e. the action range 0 ... motor_max.
    in_range = [f for f in motors if f.motor <= base.motor_max * (1 + 1e-9)]
    if not in_range:
        in_range = list(motors)
        notes.append(
            f"no motor value <= motor_max ({base.motor_max:g}): the noise numbers average over "
            "all motor values"
        )
    noise_std = float(np.mean([f.std_force for f in in_range]))
    noise_mode = float(np.clip(np.mean([f.triang_c for f in in_range]), 0.0, 1.0))

    n_tri = sum(f.better_fit == "triangular" for f in motors)
    notes.append(
        f"triangular fits better than normal (smaller KS D) at {n_tri} of {len(motors)} motor "
        "values"
    )
    if tau > 10 * float(m.max()):
        notes.append(
            f"no saturation seen (tau = {tau:.3g} >> largest motor value {m.max():g}): a_max is "
            "an extrapolation; measure higher motor values"
        )
    if a_max > base.gravity:
        hover = -tau * math.log(1.0 - base.gravity / a_max)
        notes.append(
            f"hover (a = G = {base.gravity:g} m/s^2) at motor value {hover:.1f}; "
            f"a(motor_max) = {a_max * (1 - math.exp(-base.motor_max / tau)):.3f} m/s^2"
        )
    else:
        notes.append(
            f"a_max = {a_max:.3f} m/s^2 is below G = {base.gravity:g} m/s^2: this propeller "
            "cannot hold the sled on the incline"
        )
    ratios = [f.block_ratio for f in motors if math.isfinite(f.block_ratio)]
    if ratios and max(ratios) > 1.5:
        notes.append(
            f"step means vary up to {max(ratios):.1f}x more than independent samples predict: "
            "the force samples are correlated in time, so the simulated step noise is too small"
        )

    changes: dict[str, float] = {
        "mass": mass,
        "thrust_a_max": a_max,
        "thrust_tau": tau,
        "thrust_noise_std": noise_std,
        "thrust_noise_mode": noise_mode,
    }
    if rates:
        changes["thrust_sample_rate"] = round(rate, 3)
    try:
        profile = base.replace(**changes)
    except ParameterError as exc:
        raise CalibrationError(
            samples.path, None, f"the fitted profile is invalid: {exc}"
        ) from None
    return ThrustCalibration(
        motors=motors,
        a_max=a_max,
        tau=tau,
        a_max_se=float(se[0]),
        tau_se=float(se[1]),
        curve_rms=curve_rms,
        noise_std=noise_std,
        noise_mode=noise_mode,
        noise_motors=tuple(f.motor for f in in_range),
        sample_rate=rate if rates else None,
        n_step=n_step,
        mass=mass,
        profile=profile,
        notes=tuple(notes),
    )


def thrust_table(cal: ThrustCalibration) -> object:
    """A rich table of the per-motor-value fits; ``*`` marks the better KS fit (smaller D)."""
    from rich import box
    from rich.table import Table

    table = Table(
        title="Thrust calibration per motor value (paper §3.3)",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        collapse_padding=True,
    )
    for name in (
        "motor",
        "n",
        "mean a\nm/s²",
        "raw std\nmN",
        "step std\nmm/s²",
        "triang\nc",
        "KS D\ntriang",
        "KS D\nnormal",
        "block\n/iid",
    ):
        table.add_column(name, justify="right")
    for f in cal.motors:
        tri = "*" if f.better_fit == "triangular" else ""
        norm = "" if tri else "*"
        table.add_row(
            f"{f.motor:g}",
            str(f.n),
            f"{f.mean_accel:.4f}",
            f"{f.std_force * 1000:.3f}",
            f"{f.step_std_accel * 1000:.2f}",
            f"{f.triang_c:.3f}",
            f"{f.ks_triangular:.4f}{tri}",
            f"{f.ks_normal:.4f}{norm}",
            "-" if math.isnan(f.block_ratio) else f"{f.block_ratio:.2f}",
        )
    return table


def plot_thrust(cal: ThrustCalibration, path: str | os.PathLike[str], title: str = "") -> None:
    """A Fig. 2-like plot: mean acceleration per motor value, the fitted curve, a ±1 std band.

    The band is ±1 standard deviation of one simulated step's thrust, the mean of ``n_step``
    raw samples: raw std / (mass sqrt(n_step)), around the measured means (paper Fig. 2 shades
    "1 standard deviation from the averaged measurement values"). The file type follows the
    suffix (.png, .pdf, .svg); the write is atomic.
    """
    from matplotlib.figure import Figure

    m = np.array([f.motor for f in cal.motors])
    acc = np.array([f.mean_accel for f in cal.motors])
    band = np.array([f.step_std_accel for f in cal.motors])
    grid = np.linspace(0.0, float(m.max()) * 1.02, 300)
    p = cal.profile

    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax, res = fig.subplots(2, 1, sharex=True, height_ratios=(2.4, 1))
    band_label = f"±1 std of a step's thrust (mean of {cal.n_step} samples)"
    ax.fill_between(
        m, acc - band, acc + band, color="tab:blue", alpha=0.25, linewidth=0, label=band_label
    )
    ax.plot(m, acc, "o", color="tab:blue", label="measured mean acceleration")
    ax.plot(
        grid,
        thrust_curve(grid, cal.a_max, cal.tau),
        "-",
        color="tab:orange",
        label=f"fit: {cal.a_max:.3f} (1 − exp(−m / {cal.tau:.1f})) m/s²",
    )
    ax.axhline(p.gravity, color="0.4", linestyle="--", linewidth=1, label=f"G = {p.gravity:g}")
    for axis in (ax, res):
        axis.axvline(p.motor_max, color="0.6", linestyle=":", linewidth=1)
        axis.grid(alpha=0.3)
    ax.plot([], [], ":", color="0.6", linewidth=1, label="largest action")
    ax.set_ylabel("propeller acceleration (m/s²)")
    ax.set_xlim(0, grid[-1])
    ax.set_ylim(bottom=0)
    ax.set_title(title or "Thrust calibration (cf. paper Fig. 2)", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    # The band is ~0.5 % of the curve's height: show it again around the fit's residuals.
    fitted = thrust_curve(m, cal.a_max, cal.tau)
    res.fill_between(m, -band, band, color="tab:blue", alpha=0.25, linewidth=0)
    res.axhline(0.0, color="tab:orange", linewidth=1)
    res.plot(m, acc - fitted, "o", color="tab:blue", markersize=4)
    res.set_ylabel("mean − fit (m/s²)", fontsize=9)
    res.set_xlabel("motor value")
    buf = io.BytesIO()
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    fig.savefig(buf, format=fmt, dpi=120)
    atomic_write_bytes(path, buf.getvalue())
