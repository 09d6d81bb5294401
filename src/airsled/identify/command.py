"""The ``airsled identify`` command (mounted on the CLI by ``cli._mount_subcommands``).

Imports only typer at module level, so ``airsled --help`` stays instant; the fit is
:mod:`airsled.identify.estimate`.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer

__all__ = ["identify_command"]


def _opt(help_text: str, *names: str) -> Any:
    return typer.Option(*names, help=help_text)


def identify_command(
    run_dir: Annotated[
        Path, typer.Argument(help="A run directory with step logs (airsled train --steps).")
    ],
    out: Annotated[Path, _opt("The rig profile TOML to write (--rig-profile takes it).", "--out")],
    base_profile: Annotated[
        Path | None,
        _opt(
            "The profile whose other values (track, mass, sensor curve and timing, noise) the "
            "fit keeps and whose fitted values it starts from (default: the run's own; "
            "'default': the built-in profile).",
            "--base-profile",
        ),
    ] = None,
    model: Annotated[
        str | None,
        _opt(
            "The model to fit: ideal or realistic (default: the run's; realistic for a "
            "physical rig's logs).",
            "--model",
        ),
    ] = None,
    fix: Annotated[
        list[str] | None,
        _opt(
            "Keep this value at the base profile's (repeatable): thrust_a_max, thrust_tau, "
            "gravity, wire_accel, wire_zone, restitution, sensor_noise_std, latency_steps.",
            "--fix",
        ),
    ] = None,
    latency: Annotated[
        int | None, _opt("Take this latency (steps) instead of identifying it.", "--latency")
    ] = None,
    bootstrap: Annotated[
        int,
        _opt("Bootstrap resamples of the episodes for the intervals (0: none).", "--bootstrap"),
    ] = 2000,
    folds: Annotated[
        int,
        _opt(
            "Folds of episodes for the held-out k-step prediction (0: none).",
            "--folds",
        ),
    ] = 5,
    report_dir: Annotated[
        Path | None,
        _opt(
            "Folder for the residual and prediction figures and identify.json (default: "
            "beside --out, named after it with -identify).",
            "--report",
        ),
    ] = None,
    seed: Annotated[int, _opt("Seed of the bootstrap's resampling.", "--seed")] = 0,
    overwrite: Annotated[
        bool, _opt("Replace an existing --out profile and --report folder.", "--overwrite")
    ] = False,
) -> None:
    """Fit a rig profile to a run's own step logs (no load cell, no sensor sweep).

    Fits the thrust curve, the incline's gravity, and on the realistic model the latency, the
    wires' push and zone and the sensor noise, and the ends' restitution, each with a bootstrap
    interval over the episodes; checks the profile by k-step-ahead prediction on held-out
    episodes against the default profile; writes the profile and its figures (docs/identify.md).
    """
    from airsled.cli_common import err, fail
    from airsled.cli_common import out as stdout

    t0 = time.perf_counter()
    if not run_dir.is_dir():
        fail(f"{run_dir}: no such run directory")
    if out.suffix != ".toml":
        fail(f"--out {out}: a rig profile is a .toml file")
    if out.exists() and not overwrite:
        fail(f"{out} exists; choose another --out or pass --overwrite to replace it")
    if out.is_dir():
        fail(f"--out {out} is a folder; give a .toml file")
    report = report_dir if report_dir is not None else out.with_name(f"{out.stem}-identify")
    if report.exists() and not overwrite:
        fail(f"{report} exists; choose another --report or pass --overwrite to replace it")
    for where in (out.absolute().parent, report.absolute().parent):
        if not where.is_dir() or not os.access(where, os.W_OK):
            fail(f"cannot write into {where}; choose a writable --out / --report")
    if bootstrap < 0:
        fail(f"--bootstrap must be >= 0, got {bootstrap}")
    if folds < 0 or folds == 1:
        fail(f"--folds must be 0 (no held-out check) or at least 2, got {folds}")
    if latency is not None and latency not in (0, 1):
        fail(f"--latency must be 0 or 1 (the realistic model's latency_steps), got {latency}")
    if model is not None and model not in ("ideal", "realistic"):
        fail(f"unknown --model {model!r}; choose ideal or realistic")

    import dataclasses

    import numpy as np

    from airsled.config import ConfigError, load_profile
    from airsled.experiments import rundir
    from airsled.experiments.steplog import NoStepLogs, read_steps
    from airsled.identify.data import IdentifyError

    config = rundir.read_config(run_dir)
    try:
        table = read_steps(run_dir)
    except NoStepLogs:
        fail(
            f"{run_dir} has no step logs (steps.parquet or steps/): they are written by "
            "'airsled train --steps' (on by default with --rig serial:PORT); train again with it"
        )
    except Exception as exc:  # a damaged Parquet file: arrow's message, first line
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        fail(f"{run_dir}: its step log cannot be read ({first})")
    if table.num_rows == 0:
        fail(f"{run_dir}: its step log holds no completed episode yet")
    true_next = table.column("true_x_next").to_numpy(zero_copy_only=False)
    simulated = bool(np.isfinite(true_next).any())
    run_model = model or (config.rig.model if simulated else "realistic")
    from airsled.params import RigProfile

    try:
        if base_profile is None:
            base = config.rig
        elif str(base_profile) == "default" and not base_profile.exists():
            base = RigProfile()
        else:
            base = load_profile(base_profile)
    except ConfigError as exc:
        fail(str(exc))
    base = dataclasses.replace(base, model=run_model)
    truth = dataclasses.replace(config.rig, model=run_model) if simulated else None

    from airsled.identify.estimate import identify_profile
    from airsled.identify.predict import cross_validate

    try:
        result = identify_profile(
            table,
            base,
            fix=tuple(fix or ()),
            latency=latency,
            n_boot=bootstrap,
            seed=seed,
        )
        validation = None
        if folds and result.diagnostics["episodes"] >= 2:
            validation = cross_validate(
                result.episodes, base, folds, fix=tuple(fix or ()), latency=latency
            )
    except IdentifyError as exc:
        fail(str(exc))

    from airsled import __version__
    from airsled.config import atomic_write_bytes, save_profile
    from airsled.identify import report as rep

    default = RigProfile(model=run_model)
    table_text = rep.format_table(result, truth)
    files = {
        "residuals.png": rep.residual_figure(result),
        "prediction.png": rep.prediction_figure(result, validation, default, truth),
        "identify.json": rep.report_json(
            result,
            validation,
            truth,
            {
                "run_dir": str(run_dir),
                "base_profile": str(base_profile) if base_profile else "the run's config.toml",
                "airsled_version": __version__,
            },
        ).encode(),
    }
    made_report = not report.exists()
    try:
        report.mkdir(parents=True, exist_ok=True)
        for name, payload in files.items():
            atomic_write_bytes(report / name, payload)
        save_profile(
            result.profile,
            out,
            source=f"airsled identify {run_dir} ({result.diagnostics['episodes']} episodes, "
            f"{result.diagnostics['steps']} steps; airsled {__version__})",
        )
    except OSError as exc:
        if made_report:
            import shutil

            shutil.rmtree(report, ignore_errors=True)
        fail(f"{exc.filename or out}: cannot write ({exc.strerror or exc}); nothing was kept")
    d = result.diagnostics
    stdout.print(
        f"identified from {d['episodes']} episodes ({d['steps']} steps, {d['windows']} windows "
        f"of {d['window_steps']}), model {d['model']}, ends {d['track_ends']}",
        markup=False,
        soft_wrap=True,
    )
    stdout.print(table_text, markup=False, soft_wrap=True)
    if validation:
        horizons = validation["identified"].horizons
        head = "  ".join(f"k={k:<3d}" for k in horizons)
        stdout.print(
            f"held-out prediction, RMS error of the measured x in mm ({validation['folds']} "
            f"folds, {validation['identified'].count} predictions):\n"
            f"  {'profile':<10}  {head}",
            markup=False,
            soft_wrap=True,
        )
        for name in ("identified", "default", "base"):
            if name in validation:
                row = "  ".join(f"{1e3 * r:<5.1f}" for r in validation[name].rmse)
                stdout.print(f"  {name:<10}  {row}", markup=False, soft_wrap=True)
    for line in _warnings(result):
        err.print(f"airsled: warning: {line}", soft_wrap=True, markup=False)
    stdout.print(
        f"wrote {out} and {report}/ in {time.perf_counter() - t0:.1f} s",
        markup=False,
        soft_wrap=True,
    )


def _warnings(result: Any) -> list[str]:
    out = []
    for e in result.estimates.values():
        if e.held and e.note.startswith("not identified"):
            out.append(f"{e.field}: {e.note}")
        if not e.held and math.isfinite(e.high) and e.name == "latency_steps" and e.low != e.high:
            out.append(f"the latency is uncertain: {e.note}")
    return out
