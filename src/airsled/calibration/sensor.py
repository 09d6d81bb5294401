"""Sensor calibration: IR sensor readings at known distances -> V(d) = k / d + V0 and its constants.

The simulator's realistic model (docs/algorithms.md) and the firmware's code -> position
conversion both use the inverse law of Sharp's triangulating IR sensors, V(d) = k / d + V0
with d = x + sensor_offset
(``sensor_k`` in V*m, ``sensor_v0`` in V, ``sensor_offset`` in m from the sensor face to x = 0).
The fit keeps that form, so the profile, the simulator and the firmware header agree:

* readings against ``distance_m`` (from the sensor face): V is linear in 1/d, so k and V0 come
  from ordinary least squares over all readings; ``sensor_offset`` stays the base profile's.
* readings against ``position_m`` (on the track, x = 0 at the bottom end): V = k / (x + d0) + V0
  is fitted with ``scipy.optimize.curve_fit`` and d0 becomes ``sensor_offset``, so a rig builder
  need not measure where the sensor's reference plane is.

A free exponent, V = k / (d + d0)^p + V0, was left out: the simulator and the firmware use p = 1,
and over the 20-150 cm range of the GP2Y0A02YK0F the datasheet curve is close to p = 1 (the
residual table shows when it is not).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from airsled.calibration.csvtable import CalibrationError, read_table
from airsled.calibration.formats import MIN_DISTANCES, SENSOR_HEADER
from airsled.hardware.device import NANO
from airsled.params import ParameterError, RigProfile

__all__ = [
    "MIN_DISTANCES",
    "SENSOR_HEADER",
    "SENSOR_RANGE_M",
    "DistancePoint",
    "SensorCalibration",
    "SensorReadings",
    "adc_to_volts",
    "firmware_header",
    "fit_sensor",
    "read_sensor_readings",
    "sensor_table",
]

#: Distances from the sensor face where its readings are valid (m): the firmware's range
#: (hardware/device.py, config.h: rated 20-150 cm, 5 cm allowance at the near end) at the
#: default offset. The header shifts it to track coordinates with the calibrated offset.
SENSOR_RANGE_M: tuple[float, float] = (
    round(NANO.range_min_m + RigProfile().sensor_offset, 6),
    round(NANO.range_max_m + RigProfile().sensor_offset, 6),
)


def adc_to_volts(code: np.ndarray | float, profile: RigProfile) -> np.ndarray | float:
    """The centre of an ADC code's voltage bin, as the firmware converts (rig.kernels)."""
    return (np.asarray(code, dtype=np.float64) + 0.5) * profile.adc_vref / 2**profile.adc_bits


@dataclass(frozen=True)
class SensorReadings:
    """Sensor output at known places: ``distance`` is d from the sensor face, or the track
    position x when ``is_position``; ``volts`` are the readings (from ADC codes if ``adc``)."""

    distance: np.ndarray
    volts: np.ndarray
    adc: np.ndarray | None = None
    is_position: bool = False
    lines: np.ndarray | None = None
    path: str = "<memory>"

    def line_of(self, index: int) -> int | None:
        return None if self.lines is None else int(self.lines[index])


def read_sensor_readings(
    path: str | os.PathLike[str], profile: RigProfile | None = None
) -> SensorReadings:
    """Read ``distance_m,adc`` / ``distance_m,volts`` / ``position_m,...`` and check each value.

    ADC codes must be integers inside the converter's range and not at either rail (a clipped
    reading); volts must lie in [0, adc_vref]; distances > 0; positions >= 0.
    """
    profile = profile or RigProfile()
    table = read_table(path, [("distance_m", "position_m"), ("adc", "volts")], (), SENSOR_HEADER)
    is_position = "position_m" in table
    place = table["position_m"] if is_position else table["distance_m"]
    top = 2**profile.adc_bits - 1

    def fail(bad: np.ndarray, message: str, values: np.ndarray) -> None:
        if bad.any():
            i = int(np.argmax(bad))
            raise CalibrationError(path, int(table.lines[i]), message.format(v=values[i]))

    if is_position:
        fail(place < 0, "negative position {v:g} m (x = 0 is the bottom end of the track)", place)
    else:
        fail(place <= 0, "distance {v:g} m: distances from the sensor must be > 0", place)
    adc = None
    if "adc" in table:
        adc = table["adc"]
        fail(adc < 0, "negative ADC code {v:g}", adc)
        fail(adc != np.round(adc), "ADC code {v:g} is not an integer", adc)
        fail(adc > top, f"ADC code {{v:g}} exceeds the {profile.adc_bits}-bit maximum {top}", adc)
        fail(
            (adc == 0) | (adc == top),
            "ADC code {v:g} is at the converter's rail: the reading is clipped",
            adc,
        )
        volts = adc_to_volts(adc, profile)
    else:
        volts = table["volts"]
        fail(volts < 0, "negative voltage {v:g} V", volts)
        fail(
            volts > profile.adc_vref,
            f"voltage {{v:g}} V exceeds the ADC reference {profile.adc_vref:g} V",
            volts,
        )
    return SensorReadings(
        distance=place,
        volts=np.asarray(volts, dtype=np.float64),
        adc=adc,
        is_position=is_position,
        lines=table.lines,
        path=table.path,
    )


@dataclass(frozen=True)
class DistancePoint:
    """The readings at one distance and what the fitted curve makes of them."""

    distance: float  # as in the file: d (m) or x (m)
    n: int
    mean_volts: float
    std_volts: float  # nan for a single reading
    fitted_volts: float
    inverted: float  # the place the fitted curve gives for mean_volts (nan past V0)

    @property
    def place_error(self) -> float:
        return self.inverted - self.distance


@dataclass(frozen=True)
class SensorCalibration:
    """The fit of a sensor file and the profile that results."""

    k: float  # V*m
    v0: float  # V
    offset: float  # m, sensor face to x = 0
    offset_fitted: bool
    rms_volts: float  # rms residual of all readings
    max_place_error: float  # m, largest |inverted - true| over the distances
    noise_std: float | None  # V, estimated sensor output noise (None: not estimable)
    far_resolution: float  # m per ADC step at the top end of the track
    points: tuple[DistancePoint, ...]
    is_position: bool
    profile: RigProfile
    notes: tuple[str, ...] = field(default_factory=tuple)


def _model(x: np.ndarray, k: float, d0: float, v0: float) -> np.ndarray:
    return k / (x + d0) + v0


def fit_sensor(readings: SensorReadings, base: RigProfile | None = None) -> SensorCalibration:
    """Fit V(d) = k / d + V0 (and d0 = sensor_offset for positions) to ``readings``.

    Raises :class:`CalibrationError` when there are fewer than :data:`MIN_DISTANCES` distinct
    distances, when the mean reading rises with distance by more than one ADC step (the sensor
    curve must fall monotonically), or when the fit is not a falling inverse curve.
    """
    base = base or RigProfile()
    path = readings.path
    lsb = base.adc_vref / 2**base.adc_bits
    places = np.unique(readings.distance)
    if places.size < MIN_DISTANCES:
        raise CalibrationError(
            path,
            None,
            f"readings at {places.size} distinct distance(s); at least {MIN_DISTANCES} are "
            "needed (e.g. every 10 cm over the track)",
        )
    groups = [np.flatnonzero(readings.distance == d) for d in places]
    means = np.array([readings.volts[g].mean() for g in groups])
    rises = np.diff(means)
    if (rises > lsb).any():
        j = int(np.argmax(rises > lsb)) + 1
        raise CalibrationError(
            path,
            readings.line_of(groups[j][0]),
            f"the sensor curve is not monotonic: the mean reading rises from "
            f"{means[j - 1]:.3f} V at {places[j - 1]:g} m to {means[j]:.3f} V at {places[j]:g} m; "
            "it must fall with distance (readings closer than the sensor's minimum range, "
            "20 cm for the GP2Y0A02YK0F, fold back)",
        )

    x, v = readings.distance, readings.volts
    if readings.is_position:
        d0_guess = base.sensor_offset
        if float(x.min()) + d0_guess <= 0:
            d0_guess = 0.2 - float(x.min())
        a = np.column_stack([1.0 / (x + d0_guess), np.ones_like(x)])
        (k0, v00), *_ = np.linalg.lstsq(a, v, rcond=None)
        lower_d0 = -float(x.min()) + 1e-3
        try:
            (k, d0, v0), _ = optimize.curve_fit(
                _model,
                x,
                v,
                p0=(max(float(k0), 1e-3), d0_guess, float(v00)),
                bounds=([1e-9, lower_d0, -np.inf], [np.inf, 10.0, np.inf]),
                maxfev=20000,
            )
        except (RuntimeError, ValueError) as exc:
            raise CalibrationError(
                path, None, f"V = k / (x + d0) + V0 does not fit the readings ({exc})"
            ) from None
        k, d0, v0 = float(k), float(d0), float(v0)
    else:
        d0 = 0.0
        a = np.column_stack([1.0 / x, np.ones_like(x)])
        (k, v0), *_ = np.linalg.lstsq(a, v, rcond=None)
        k, v0 = float(k), float(v0)
    if not k > 0:
        raise CalibrationError(
            path,
            None,
            f"the fitted k = {k:.4g} V*m is not positive: the readings do not fall as 1/distance",
        )
    offset = d0 if readings.is_position else base.sensor_offset

    residual = v - _model(x, k, d0, v0)
    rms = float(np.sqrt(np.mean(residual**2)))
    points = []
    for d, g, mv in zip(places, groups, means, strict=True):
        above = mv - v0
        inverted = k / above - d0 if above > 0 else math.nan
        points.append(
            DistancePoint(
                distance=float(d),
                n=int(g.size),
                mean_volts=float(mv),
                std_volts=float(readings.volts[g].std(ddof=1)) if g.size > 1 else math.nan,
                fitted_volts=float(_model(np.asarray(d), k, d0, v0)),
                inverted=float(inverted),
            )
        )
    errors = [abs(p.place_error) for p in points if math.isfinite(p.place_error)]
    max_err = max(errors) if errors else math.nan

    # Output noise: pooled within-distance variance; ADC codes add their quantisation, lsb^2/12
    # (Sheppard's correction, fair when the noise is about one step or more).
    repeated = [g for g in groups if g.size > 1]
    noise_std: float | None = None
    notes: list[str] = []
    if len(repeated) >= 3:
        dof = sum(g.size - 1 for g in repeated)
        pooled = sum(float(((v[g] - v[g].mean()) ** 2).sum()) for g in repeated) / dof
        if readings.adc is not None:
            pooled -= lsb**2 / 12.0
        noise_std = math.sqrt(max(pooled, 0.0))
    else:
        notes.append("fewer than 3 distances have repeated readings: sensor_noise_std kept")

    far = offset + base.track_length
    far_resolution = far**2 / k * lsb
    lo, hi = float(places.min()), float(places.max())
    want_lo, want_hi = (0.0, base.track_length) if readings.is_position else (offset, far)
    if lo > want_lo + 0.05 or hi < want_hi - 0.05:
        notes.append(
            f"readings cover {lo:g}-{hi:g} m but the track needs {want_lo:g}-{want_hi:g} m: the "
            "curve is extrapolated outside"
        )
    notes.append(
        f"resolution at the top of the track (d = {far:.2f} m): {far_resolution * 1000:.1f} mm "
        "per ADC step"
    )

    changes: dict[str, float] = {"sensor_k": k, "sensor_v0": v0}
    if readings.is_position:
        changes["sensor_offset"] = offset
    if noise_std is not None:
        changes["sensor_noise_std"] = noise_std
    try:
        profile = base.replace(**changes)
    except ParameterError as exc:
        raise CalibrationError(path, None, f"the fitted profile is invalid: {exc}") from None
    return SensorCalibration(
        k=k,
        v0=v0,
        offset=offset,
        offset_fitted=readings.is_position,
        rms_volts=rms,
        max_place_error=max_err,
        noise_std=noise_std,
        far_resolution=far_resolution,
        points=tuple(points),
        is_position=readings.is_position,
        profile=profile,
        notes=tuple(notes),
    )


def sensor_table(cal: SensorCalibration) -> object:
    """A rich table of the readings per distance against the fitted curve."""
    from rich.table import Table

    place = "x (m)" if cal.is_position else "d (m)"
    table = Table(title="Sensor calibration: V(d) = k / d + V0 (docs/calibration.md)")
    for name in (place, "n", "mean V", "std V", "fitted V", f"inverted {place}", "error (mm)"):
        table.add_column(name, justify="right")
    for p in cal.points:
        table.add_row(
            f"{p.distance:g}",
            str(p.n),
            f"{p.mean_volts:.4f}",
            "-" if math.isnan(p.std_volts) else f"{p.std_volts:.4f}",
            f"{p.fitted_volts:.4f}",
            "-" if math.isnan(p.inverted) else f"{p.inverted:.4f}",
            "-" if math.isnan(p.place_error) else f"{p.place_error * 1000:+.1f}",
        )
    return table


def _c_float(value: float) -> str:
    text = f"{value:.7g}"
    if not any(ch in text for ch in ".eE"):
        text += ".0"
    return text + "f"


def firmware_header(cal: SensorCalibration, source: str = "") -> str:
    """``airsled_calibration.h``: the sensor constants of the Nano's code -> position conversion.

    The macro names are those of ``firmware/airsled/config.h`` (``AIRSLED_SENSOR_K_VM`` ...), so
    the generated values can stand in for its defaults; the conversion is the firmware's
    ``airsled_code_to_position`` and the simulator's :func:`airsled.rig.kernels.code_to_position`.
    The valid range in track coordinates moves with the offset: the sensor's valid distances
    :data:`SENSOR_RANGE_M` from its face, minus ``sensor_offset``. The ``_COUNTS`` forms are the
    same constants in ADC counts, for integer or fixed-point code.
    """
    p = cal.profile
    levels = 2**p.adc_bits
    counts_per_volt = levels / p.adc_vref
    origin = f" from {source}" if source else ""
    d_min, d_max = SENSOR_RANGE_M
    define = [
        ("AIRSLED_SENSOR_K_VM", _c_float(cal.k), "V*m: V(d) = K / d + V0"),
        ("AIRSLED_SENSOR_V0_V", _c_float(cal.v0), "V"),
        ("AIRSLED_SENSOR_OFFSET_M", _c_float(cal.offset), "m: d = x + OFFSET, sensor to x = 0"),
        ("AIRSLED_TRACK_LENGTH_M", _c_float(p.track_length), "m: x in [0, TRACK_LENGTH]"),
        ("AIRSLED_ADC_VREF_V", _c_float(p.adc_vref), "V: ADC reference"),
        ("AIRSLED_ADC_LEVELS", str(int(levels)), f"codes: {p.adc_bits}-bit ADC"),
        ("AIRSLED_RANGE_MIN_M", f"({_c_float(d_min - cal.offset)})", f"m: d = {d_min:g} m"),
        ("AIRSLED_RANGE_MAX_M", f"({_c_float(d_max - cal.offset)})", f"m: d = {d_max:g} m"),
        ("AIRSLED_SENSOR_K_COUNTS", _c_float(cal.k * counts_per_volt), "counts*m: K in counts"),
        ("AIRSLED_SENSOR_V0_COUNTS", _c_float(cal.v0 * counts_per_volt), "counts: V0 in counts"),
        ("AIRSLED_SENSOR_FIT_RMS_V", _c_float(cal.rms_volts), "V: rms residual of the fit"),
    ]
    width = max(len(name) + len(value) for name, value, _ in define) + 1
    body = "\n".join(
        f"#define {name} {value}{' ' * (width - len(name) - len(value))}/* {unit} */"
        for name, value, unit in define
    )
    return (
        f"/* airsled_calibration.h: generated by `airsled calibrate sensor`{origin}.\n"
        " * Do not edit by hand; rerun the calibration instead (docs/calibration.md).\n"
        " *\n"
        " * IR sensor model (docs/calibration.md): V(d) = K / d + V0, d = x + OFFSET.\n"
        " * The names are those of firmware/airsled/config.h, whose defaults these values\n"
        " * replace.\n"
        " * ADC code -> track position, as calibration.c and the simulator compute it:\n"
        " *   V = (code + 0.5) * VREF / LEVELS;  x = K / (V - V0) - OFFSET\n"
        " *   or in counts:  x = K_COUNTS / (code + 0.5 - V0_COUNTS) - OFFSET\n"
        " */\n"
        "#ifndef AIRSLED_CALIBRATION_GENERATED_H\n"
        "#define AIRSLED_CALIBRATION_GENERATED_H\n\n"
        f"{body}\n\n"
        "#endif /* AIRSLED_CALIBRATION_GENERATED_H */\n"
    )
