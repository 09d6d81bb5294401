"""Synthetic calibration data drawn from a rig profile, and the example files shipped with airsled.

The shipped files in ``airsled/data/`` are **synthetic**: drawn from the default
:class:`~airsled.params.RigProfile` (its thrust curve, noise and sensor: docs/algorithms.md),
not measured on a rig. They show the file formats and let a test check that calibration
recovers the numbers that generated them. Regenerate them with::

    python -m airsled.calibration.data            # into the package's data folder
    python -m airsled.calibration.data --out-dir DIR --seconds 5

Force samples follow the simulator's model exactly (:func:`airsled.rig.kernels.thrust`): each raw
sample is a(m) * mass plus a zero-mean triangular draw with std ``thrust_noise_std`` and shape
``thrust_noise_mode``. Sensor readings are V(d) = k / d + V0 plus Gaussian output noise
``sensor_noise_std``, converted by the 10-bit ADC (floor, as :func:`airsled.rig.kernels.adc_code`).
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from airsled.calibration.sensor import SensorReadings, adc_to_volts
from airsled.calibration.thrust import ForceSamples
from airsled.config import atomic_write_text
from airsled.params import RigProfile

__all__ = [
    "EXAMPLE_FORCES",
    "EXAMPLE_SENSOR",
    "PAPER_MOTOR_VALUES",
    "SHIPPED_SECONDS",
    "SYNTHETIC_POSITIONS",
    "example_path",
    "main",
    "make_synthetic_forces",
    "make_synthetic_readings",
    "write_examples",
    "write_forces_csv",
    "write_readings_csv",
]

#: Paper §3.3: "ten different motor values ranging from 25 to 250".
PAPER_MOTOR_VALUES: tuple[float, ...] = tuple(float(m) for m in range(25, 251, 25))
#: Track positions of the synthetic sensor readings: every 10 cm over the 1.2 m track.
SYNTHETIC_POSITIONS: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(13))
#: The shipped force file holds 1 s per motor value (the paper: 5 s) to stay small (~200 KB).
SHIPPED_SECONDS = 1.0

EXAMPLE_FORCES = "synthetic_forces.csv"
EXAMPLE_SENSOR = "synthetic_sensor.csv"


def example_path(name: str = EXAMPLE_FORCES) -> Path:
    """Path of a shipped example file (``synthetic_forces.csv``, ``synthetic_sensor.csv``)."""
    return Path(str(resources.files("airsled") / "data" / name))


def _triangular_zero_mean(rng: np.random.Generator, n: int, std: float, c: float) -> np.ndarray:
    """``n`` draws of scipy.stats.triang(c) scaled to ``std``, mean 0 (as rig.kernels draws)."""
    scale = std * math.sqrt(18.0 / (1.0 - c + c * c))
    loc = -scale * (1.0 + c) / 3.0
    u = rng.random(n)
    return np.where(
        u < c,
        loc + scale * np.sqrt(c * u),
        loc + scale * (1.0 - np.sqrt((1.0 - c) * (1.0 - u))),
    )


def make_synthetic_forces(
    profile: RigProfile | None = None,
    motor_values: Sequence[float] = PAPER_MOTOR_VALUES,
    seconds: float = 5.0,
    rate: float = 1000.0,
    seed: int = 0,
) -> ForceSamples:
    """Raw force samples as a load cell would log them: ``seconds`` at ``rate`` Hz per motor value.

    The defaults repeat the paper's protocol (§3.3: ten motor values 25-250, 1 kHz, 5 s).
    ``time_s`` restarts at 0 for each motor value.
    """
    profile = profile or RigProfile()
    rng = np.random.default_rng(seed)
    n = int(round(seconds * rate))
    motors, forces, times = [], [], []
    for m in motor_values:
        mean_force = profile.thrust(float(m)) * profile.mass
        noise = _triangular_zero_mean(rng, n, profile.thrust_noise_std, profile.thrust_noise_mode)
        motors.append(np.full(n, float(m)))
        forces.append(mean_force + noise)
        times.append(np.arange(n) / rate)
    return ForceSamples(
        motor=np.concatenate(motors),
        force_n=np.concatenate(forces),
        time_s=np.concatenate(times),
    )


def make_synthetic_readings(
    profile: RigProfile | None = None,
    positions: Sequence[float] = SYNTHETIC_POSITIONS,
    repeats: int = 20,
    seed: int = 0,
    as_position: bool = False,
) -> SensorReadings:
    """ADC readings of the IR sensor, ``repeats`` at each track position.

    Places are reported as distances from the sensor face (d = x + sensor_offset), or as track
    positions x when ``as_position``.
    """
    profile = profile or RigProfile()
    rng = np.random.default_rng(seed)
    x = np.repeat(np.asarray(positions, dtype=np.float64), repeats)
    d = x + profile.sensor_offset
    volts = profile.sensor_k / d + profile.sensor_v0
    volts = volts + profile.sensor_noise_std * rng.standard_normal(x.size)
    levels = 2**profile.adc_bits
    code = np.clip(np.floor(volts / profile.adc_vref * levels), 0, levels - 1)
    return SensorReadings(
        distance=np.round(x if as_position else d, 6),
        volts=np.asarray(adc_to_volts(code, profile)),
        adc=code,
        is_position=as_position,
    )


def _comment(lines: str) -> str:
    return "".join(f"# {line}\n" if line else "#\n" for line in lines.splitlines())


def write_forces_csv(
    samples: ForceSamples, path: str | os.PathLike[str], comment: str = ""
) -> None:
    """Write ``motor,force_n[,time_s]`` (atomically), with ``comment`` as ``#`` lines on top."""
    out = [_comment(comment)] if comment else []
    if samples.time_s is None:
        out.append("motor,force_n\n")
        out += [f"{m:g},{f:.6f}\n" for m, f in zip(samples.motor, samples.force_n, strict=True)]
    else:
        out.append("motor,force_n,time_s\n")
        out += [
            f"{m:g},{f:.6f},{t:.6g}\n"
            for m, f, t in zip(samples.motor, samples.force_n, samples.time_s, strict=True)
        ]
    atomic_write_text(path, "".join(out))


def write_readings_csv(
    readings: SensorReadings, path: str | os.PathLike[str], comment: str = ""
) -> None:
    """Write ``distance_m,adc`` (or ``position_m``, or ``volts`` without codes), atomically."""
    place = "position_m" if readings.is_position else "distance_m"
    out = [_comment(comment)] if comment else []
    if readings.adc is not None:
        out.append(f"{place},adc\n")
        out += [f"{d:g},{int(c)}\n" for d, c in zip(readings.distance, readings.adc, strict=True)]
    else:
        out.append(f"{place},volts\n")
        out += [f"{d:g},{v:.5f}\n" for d, v in zip(readings.distance, readings.volts, strict=True)]
    atomic_write_text(path, "".join(out))


_FORCES_NOTE = """SYNTHETIC DATA: drawn from airsled's default rig profile, not measured on a rig.
Generated by `python -m airsled.calibration.data` (seed {seed}); see docs/calibration.md.
Generating parameters: thrust a(m) = {a_max:g} (1 - exp(-m / {tau:.6g})) m/s^2, mass {mass:g} kg,
raw force noise triangular, std {std:g} N, shape c = {c:g}; {seconds:g} s at {rate:g} Hz per motor
value (the paper, section 3.3: 5 s at 1 kHz for ten motor values 25-250).
Columns: motor (profile motor units, the 0-100 action scale), force_n (N, one raw sample),
time_s (s since this motor value's recording started)."""

_SENSOR_NOTE = """SYNTHETIC DATA: drawn from airsled's default rig profile, not measured on a rig.
Generated by `python -m airsled.calibration.data` (seed {seed}); see docs/calibration.md.
Generating parameters: V(d) = {k:g} / d + {v0:g} V, output noise {noise:g} V (Gaussian),
{bits}-bit ADC against {vref:g} V; {repeats} readings at each of {n} distances.
Columns: distance_m (m from the sensor face: track position + {offset:g} m), adc (raw code)."""


def write_examples(
    out_dir: str | os.PathLike[str], seconds: float = SHIPPED_SECONDS, seed: int = 0
) -> tuple[Path, Path]:
    """Write the two synthetic example files into ``out_dir``; return their paths."""
    profile = RigProfile()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rate = 1000.0
    forces = make_synthetic_forces(profile, seconds=seconds, rate=rate, seed=seed)
    note = _FORCES_NOTE.format(
        seed=seed,
        a_max=profile.thrust_a_max,
        tau=profile.thrust_tau,
        mass=profile.mass,
        std=profile.thrust_noise_std,
        c=profile.thrust_noise_mode,
        seconds=seconds,
        rate=rate,
    )
    write_forces_csv(forces, out / EXAMPLE_FORCES, note)
    repeats = 20
    readings = make_synthetic_readings(profile, repeats=repeats, seed=seed)
    note = _SENSOR_NOTE.format(
        seed=seed,
        k=profile.sensor_k,
        v0=profile.sensor_v0,
        noise=profile.sensor_noise_std,
        bits=profile.adc_bits,
        vref=profile.adc_vref,
        repeats=repeats,
        n=len(SYNTHETIC_POSITIONS),
        offset=profile.sensor_offset,
    )
    write_readings_csv(readings, out / EXAMPLE_SENSOR, note)
    paths = out / EXAMPLE_FORCES, out / EXAMPLE_SENSOR
    for p in paths:
        p.chmod(0o644)  # atomic writes create 0600 temporaries; shipped data is world-readable
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m airsled.calibration.data``: regenerate the synthetic example files."""
    parser = argparse.ArgumentParser(
        prog="python -m airsled.calibration.data",
        description="Write synthetic calibration CSVs drawn from the default rig profile.",
    )
    parser.add_argument(
        "--out-dir", type=Path, default=None, help="folder (default: the package's data folder)"
    )
    parser.add_argument(
        "--seconds", type=float, default=SHIPPED_SECONDS, help="seconds of samples per motor value"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    out_dir = args.out_dir or example_path(EXAMPLE_FORCES).parent
    for p in write_examples(out_dir, seconds=args.seconds, seed=args.seed):
        print(f"wrote {p} ({p.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
