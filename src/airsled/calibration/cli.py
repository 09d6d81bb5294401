"""``airsled calibrate``: fit a rig profile to measurements from a real rig (paper §3.3, Fig. 2).

The core CLI mounts :data:`app` as a sub-command::

    from airsled.calibration.cli import app as calibrate_app
    app.add_typer(calibrate_app, name="calibrate")

Every problem with the input is one line on stderr, ``airsled: error: FILE:LINE: problem``, and exit
status 2; nothing is written then (an existing ``--out`` file is left as it was).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import shutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from airsled.calibration.formats import (
    FORCES_HEADER,
    MIN_DISTANCES,
    MIN_SAMPLES_PER_MOTOR,
    SENSOR_HEADER,
)

if TYPE_CHECKING:
    from airsled.params import RigProfile

# The fitting code (numpy, scipy, matplotlib), and even airsled.config, are imported by the
# commands that run them, so that ``airsled --help`` and ``airsled calibrate --help`` start at once.

__all__ = ["app", "example_command", "sensor_command", "thrust_command"]

HEADER_NAME = "airsled_calibration.h"

app = typer.Typer(
    name="calibrate",
    help="Fit a rig profile to measurements from your rig (paper §3.3, Fig. 2; "
    "docs/calibration.md).",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,  # plain help, as the main command's (airsled.cli)
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _fail(message: str) -> typer.Exit:
    # One plain line (no rich wrapping), so a log or a script can grep it.
    print(f"airsled: error: {message}", file=sys.stderr)
    return typer.Exit(code=2)


def _readable(*paths: Path) -> None:
    """Give written files the usual umask mode (atomic writes create 0600 temporaries)."""
    mask = os.umask(0)
    os.umask(mask)
    for path in paths:
        path.chmod(0o666 & ~mask)


def _base(path: Path | None) -> RigProfile:
    from airsled.config import load_profile
    from airsled.params import RigProfile

    return RigProfile() if path is None else load_profile(path)


def _check_output(path: Path, what: str) -> None:
    from airsled.config import ConfigError

    if path.is_dir():
        raise ConfigError(f"{path}: {what} is a folder; give a file name")
    if not path.parent.is_dir():
        raise ConfigError(f"{path}: the folder {path.parent} for the {what} does not exist")


FIGURE_TYPES = ("png", "pdf", "svg")  # the types docs/calibration.md promises


def _check_figure_type(path: Path) -> None:
    from airsled.config import ConfigError

    if path.suffix.lstrip(".").lower() not in FIGURE_TYPES:
        raise ConfigError(
            f"{path}: cannot draw a figure of type {path.suffix or '(none)'!r}; "
            f"use one of {', '.join('.' + k for k in FIGURE_TYPES)}"
        )


def _same_file(a: Path, b: Path | None) -> bool:
    return b is not None and a.exists() and b.exists() and os.path.samefile(a, b)


def _check_new_profile(out: Path, base_profile: Path | None, overwrite: bool) -> None:
    """Never replace a profile silently: its other fields (a sensor fit, a mass) would be lost.
    ``--base-profile OUT --out OUT`` updates OUT in place, keeping every other field."""
    from airsled.config import ConfigError

    if out.exists() and not overwrite and not _same_file(out, base_profile):
        raise ConfigError(
            f"{out} exists; to update it and keep its other fields pass --base-profile {out}, "
            "or pass --overwrite to replace it"
        )


def _check_not_inputs(
    outputs: dict[str, Path | None], inputs: dict[str, Path], base_profile: Path | None
) -> None:
    """An output is never one of the inputs, and two outputs are never one file (the output
    rule, :func:`airsled.experiments.outdir.check_outputs`). ``--base-profile`` may be
    ``--out`` itself (the profile is then updated in place) but no other output."""
    from airsled.config import ConfigError
    from airsled.experiments.outdir import OutDirError, check_outputs

    others = {k: v for k, v in outputs.items() if k != "--out"}
    try:
        check_outputs(outputs, dict(inputs))
        check_outputs(others, {"--base-profile": base_profile})
    except OutDirError as exc:
        raise ConfigError(str(exc)) from None


def _locked(*paths: Path | None, doing: str) -> contextlib.ExitStack:
    """The locks of the files about to be written (the output rule's lock beside each): a
    second calibrate writing one of them stops with one line naming this one's PID."""
    from airsled.experiments.outdir import lock_file

    stack = contextlib.ExitStack()
    try:
        for path in paths:
            if path is not None:
                stack.enter_context(lock_file(path, doing))
    except BaseException:
        stack.close()
        raise
    return stack


def _check_new_file(path: Path, what: str, overwrite: bool) -> None:
    from airsled.config import ConfigError

    if path.exists() and not overwrite:
        raise ConfigError(f"{path}: the {what} exists; pass --overwrite to replace it")


def _write_all(writes: list[tuple[Path, object]]) -> None:
    """Run each (path, write) in turn; when one fails, put every file back as it was (remove the
    new ones, restore the replaced ones), so a failure changes nothing."""
    from airsled.io import atomic_write_bytes

    done: list[tuple[Path, bytes | None]] = []
    try:
        for path, write in writes:
            previous = path.read_bytes() if path.is_file() else None
            done.append((path, previous))
            write()  # type: ignore[operator]
    except BaseException:
        for path, previous in reversed(done):
            with contextlib.suppress(OSError):
                if previous is None:
                    path.unlink(missing_ok=True)
                else:
                    atomic_write_bytes(path, previous)
        raise


LARGE_INPUT_BYTES = 1_000_000
"""A measurement file at least this large (about 50,000 rows) is read and fitted under a
labelled phase (a spinner on a terminal, one plain line when piped)."""


def _phase(path: Path, label: str) -> contextlib.AbstractContextManager[None]:
    try:
        large = path.stat().st_size >= LARGE_INPUT_BYTES
    except OSError:
        large = False  # the reader says what is wrong with the file
    if not large:
        return contextlib.nullcontext()
    from airsled.progress import phase

    return phase(label)


def _provenance(command: str, data: Path, base: Path | None) -> str:
    digest = hashlib.sha256(data.read_bytes()).hexdigest()[:12]
    on = f"base profile {base}" if base else "default profile"
    return f"airsled calibrate {command} {data.name} (sha256 {digest}) on the {on}"


def _fmt(value: float, se: float, unit: str) -> str:
    spread = f" ± {se:.2g}" if math.isfinite(se) else ""
    return f"{value:.5g}{spread} {unit}"


@app.command("thrust")
def thrust_command(
    forces: Annotated[
        Path,
        typer.Argument(
            metavar="FORCES.csv",
            help=f"force samples, header {FORCES_HEADER}; at least {MIN_SAMPLES_PER_MOTOR} "
            "samples per motor value",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="rig profile to write (TOML)")],
    base_profile: Annotated[
        Path | None,
        typer.Option(
            "--base-profile",
            help="profile whose other fields to keep (default: the default profile)",
        ),
    ] = None,
    figure: Annotated[
        Path | None, typer.Option("--figure", help="write a Fig. 2-like plot (.png, .pdf, .svg)")
    ] = None,
    motor_scale: Annotated[
        float,
        typer.Option(
            "--motor-scale",
            help="profile motor value = file motor value × this (1: the file logs the learner's "
            "0-motor_max command)",
        ),
    ] = 1.0,
    mass: Annotated[
        float | None,
        typer.Option("--mass", help="sled mass in kg (default: the base profile's)"),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace an existing --out profile and --figure")
    ] = False,
) -> None:
    """Fit the thrust curve a(m) = a_max (1 − exp(−m/τ)) and the triangular force noise."""
    from airsled.calibration.thrust import fit_thrust, plot_thrust, read_forces, thrust_table
    from airsled.cli_common import out as console
    from airsled.config import ConfigError, save_profile

    try:
        _check_output(out, "profile")
        if figure is not None:
            _check_output(figure, "figure")
            _check_figure_type(figure)
        _check_not_inputs({"--out": out, "--figure": figure}, {"FORCES.csv": forces}, base_profile)
        for name, value in (("--motor-scale", motor_scale), ("--mass", mass)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {value}")
        base = _base(base_profile)
        with _phase(forces, f"reading and fitting {forces.name}"):
            samples = read_forces(forces, motor_scale=motor_scale)
            cal = fit_thrust(samples, base, mass=mass)
        source = _provenance("thrust", forces, base_profile)
        _check_new_profile(out, base_profile, overwrite)  # the input's problems come first
        if figure is not None:
            _check_new_file(figure, "figure", overwrite)
    except ConfigError as exc:  # CalibrationError is a ConfigError
        raise _fail(str(exc)) from None

    console.print(thrust_table(cal))
    console.print(
        "KS D: Kolmogorov-Smirnov distance to each fitted distribution, * the smaller (the "
        "parameters were fitted to the same samples, so no p-values are claimed). "
        f"step std: std of one step's mean of {cal.n_step} samples, raw std/(mass √{cal.n_step}). "
        f"block/iid: measured std of {cal.n_step}-sample block means over raw std/√{cal.n_step} "
        "(1 when samples are independent).",
        markup=False,
    )
    rate = f"{cal.sample_rate:.1f} Hz measured" if cal.sample_rate else "no time_s: base rate"
    lines = [
        f"thrust_a_max       = {_fmt(cal.a_max, cal.a_max_se, 'm/s^2')}",
        f"thrust_tau         = {_fmt(cal.tau, cal.tau_se, 'motor units')}",
        f"  curve rms        = {cal.curve_rms:.3g} m/s^2",
        f"thrust_noise_std   = {cal.noise_std:.5g} N (mean raw std, motor values "
        f"{', '.join(f'{m:g}' for m in cal.noise_motors)})",
        f"thrust_noise_mode  = {cal.noise_mode:.3f} (mean triangular c, same motor values)",
        f"thrust_sample_rate = {cal.profile.thrust_sample_rate:g} Hz ({rate}); "
        f"a step averages {cal.n_step} samples",
        f"mass               = {cal.mass:g} kg",
    ]
    for line in lines + [f"note: {n}" for n in cal.notes]:
        console.print(line, markup=False)

    writes: list[tuple[Path, object]] = []
    if figure is not None:
        title = f"Thrust calibration of {forces.name} (cf. paper Fig. 2)"
        writes.append((figure, lambda: plot_thrust(cal, figure, title=title)))
    writes.append((out, lambda: save_profile(cal.profile, out, source=source)))
    try:
        with _locked(out, figure, doing="airsled calibrate thrust"):
            _write_all(writes)
        _readable(out, *([figure] if figure is not None else []))
    except OSError as exc:
        raise _fail(f"{exc.filename or out}: cannot write ({exc.strerror})") from None
    if figure is not None:
        console.print(
            f"wrote {figure} (band: ±1 std of one step's thrust, the mean of {cal.n_step} samples)",
            markup=False,
        )
    console.print(f"wrote {out}", markup=False)


@app.command("sensor")
def sensor_command(
    readings: Annotated[
        Path,
        typer.Argument(
            metavar="READINGS.csv",
            help=f"sensor readings, header {SENSOR_HEADER}; at least {MIN_DISTANCES} distances",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="rig profile to write (TOML)")],
    base_profile: Annotated[
        Path | None,
        typer.Option(
            "--base-profile",
            help="profile whose other fields to keep (default: the default profile)",
        ),
    ] = None,
    header: Annotated[
        Path | None,
        typer.Option(
            "--header", help=f"C header for the firmware (default: {HEADER_NAME} next to --out)"
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace an existing --out profile and --header")
    ] = False,
) -> None:
    """Fit the IR sensor curve V(d) = k/d + V0; write the profile and the firmware's C header."""
    from airsled.calibration.sensor import (
        firmware_header,
        fit_sensor,
        read_sensor_readings,
        sensor_table,
    )
    from airsled.cli_common import out as console
    from airsled.config import ConfigError, save_profile
    from airsled.io import atomic_write_text

    header = header if header is not None else out.parent / HEADER_NAME
    try:
        _check_output(out, "profile")
        _check_output(header, "header")
        _check_not_inputs(
            {"--out": out, "--header": header}, {"READINGS.csv": readings}, base_profile
        )
        base = _base(base_profile)
        with _phase(readings, f"reading and fitting {readings.name}"):
            data = read_sensor_readings(readings, base)
            cal = fit_sensor(data, base)
        source = _provenance("sensor", readings, base_profile)
        _check_new_profile(out, base_profile, overwrite)  # the input's problems come first
        _check_new_file(header, "firmware header", overwrite)
    except ConfigError as exc:
        raise _fail(str(exc)) from None

    console.print(sensor_table(cal))
    lines = [
        f"sensor_k         = {cal.k:.5g} V*m",
        f"sensor_v0        = {cal.v0:.5g} V",
        f"sensor_offset    = {cal.offset:.4g} m "
        f"({'fitted' if cal.offset_fitted else 'kept from the base profile'})",
        "sensor_noise_std = "
        + (
            f"{cal.noise_std:.3g} V (pooled within-distance std)"
            if cal.noise_std is not None
            else f"{cal.profile.sensor_noise_std:g} V (kept)"
        ),
        f"  fit rms        = {cal.rms_volts * 1000:.2f} mV; largest place error "
        f"{cal.max_place_error * 1000:.1f} mm",
    ]
    for line in lines + [f"note: {n}" for n in cal.notes]:
        console.print(line, markup=False)
    try:
        with _locked(out, header, doing="airsled calibrate sensor"):
            _write_all(
                [
                    (
                        header,
                        lambda: atomic_write_text(header, firmware_header(cal, source=source)),
                    ),
                    (out, lambda: save_profile(cal.profile, out, source=source)),
                ]
            )
        _readable(header, out)
    except OSError as exc:
        raise _fail(f"{exc.filename or out}: cannot write ({exc.strerror})") from None
    console.print(f"wrote {header}", markup=False)
    console.print(f"wrote {out}", markup=False)


@app.command("example")
def example_command(
    out_dir: Annotated[Path, typer.Argument(help="folder to copy the synthetic examples into")],
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace example files already in the folder")
    ] = False,
) -> None:
    """Copy the shipped SYNTHETIC example files (drawn from the default profile) to try it out."""
    from airsled.calibration.data import EXAMPLE_FORCES, EXAMPLE_SENSOR, example_path
    from airsled.io import atomic_write_bytes

    names = (EXAMPLE_FORCES, EXAMPLE_SENSOR)
    if out_dir.exists() and not out_dir.is_dir():
        raise _fail(f"{out_dir}: not a folder; give a folder for the example files")
    present = [out_dir / n for n in names if (out_dir / n).exists()]
    if present and not overwrite:
        raise _fail(
            f"{present[0]} exists; pass --overwrite to replace the example files, or give "
            "another folder"
        )
    top = out_dir.absolute()
    while not top.parent.exists():
        top = top.parent
    made_dir = not top.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_all(
            [
                (
                    out_dir / n,
                    lambda n=n: atomic_write_bytes(out_dir / n, example_path(n).read_bytes()),
                )
                for n in names
            ]
        )
    except OSError as exc:
        if made_dir:
            shutil.rmtree(top, ignore_errors=True)
        raise _fail(f"{exc.filename or out_dir}: cannot write ({exc.strerror})") from None
    for name in names:
        print(f"wrote {out_dir / name} (synthetic)")
