"""The ``airsled rig-fit`` command (mounted on the CLI by ``cli._mount_subcommands``).

Imports only typer at module level, so ``airsled --help`` stays instant. The command runs the
study (:mod:`airsled.studies.rigfit.study`) and then its report
(:mod:`~airsled.studies.rigfit.report`): :func:`write_rig_fit`.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

__all__ = ["rig_fit_command", "write_rig_fit"]


def write_rig_fit(out: Path, options: Any, progress: Any = None) -> Any:
    """Run the rig-fit study of ``options`` (a :class:`~airsled.studies.rigfit.study.Options`)
    and write its report: in a staging folder beside ``out``, renamed into place at the end.
    Returns the :class:`~airsled.studies.rigfit.study.Study`."""
    import shutil
    import time

    from airsled.studies import plan
    from airsled.studies.rigfit import report
    from airsled.studies.rigfit import study as rf

    t0 = time.perf_counter()
    rf.check_out_dir(out, options.overwrite)
    result = rf.rig_fit(out, options, progress=progress)
    staging = plan.staging_dir(out)
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    try:
        t = time.perf_counter()
        report.write_outputs(result, staging)
        result.timings["report"] = time.perf_counter() - t
        result.wall_s = time.perf_counter() - t0
        report.write_report(result, staging)
        plan.swap_into_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


def _opt(help_text: str, *names: str) -> Any:
    return typer.Option(*names, help=help_text)


def rig_fit_command(
    out_dir: Annotated[
        Path, _opt("New directory for RIGFIT.md, tables, figures, the profile.", "--out")
    ] = Path("rig-fit"),
    quick: Annotated[
        bool, _opt("Reduced run (3 seeds, 21 episodes, a 3-point grid) for CI and tests.")
    ] = False,
    seeds: Annotated[
        int | None, _opt("Seeds 0..N-1 of the sensitivity stage and the fit's check (default 20).")
    ] = None,
    fit_seeds: Annotated[int | None, _opt("Seeds 0..N-1 at each grid point (default 6).")] = None,
    episodes: Annotated[int | None, _opt("Episodes per run (paper: 101).")] = None,
    jobs: Annotated[int, _opt("Parallel runs (default: all cores).")] = 0,
    rig_profile: Annotated[
        Path | None, _opt("Base rig profile TOML (default: the built-in one).", "--rig-profile")
    ] = None,
    set_: Annotated[
        list[str] | None,
        _opt(
            "A reading the fit assumes, [rig|agent|scheme.]KEY=VALUE (repeatable), "
            "e.g. --set track_ends=bounce --set agent.episode_end=bootstrap.",
            "--set",
        ),
    ] = None,
    fit_: Annotated[
        list[str] | None,
        _opt(
            "A fitted parameter and its grid, NAME=V1,V2,... (repeatable; replaces the default "
            "grid wire_accel x wire_zone x latency_steps).",
            "--fit",
        ),
    ] = None,
    sensitivity: Annotated[
        bool, _opt("Run the one-at-a-time sensitivity stage.", "--sensitivity/--no-sensitivity")
    ] = True,
    overwrite: Annotated[
        bool, _opt("Replace an existing --out written by airsled rig-fit.")
    ] = False,
) -> None:
    """How the realistic model's assumed values move Table 2, and a fit of them to the paper's.

    Writes DIR/RIGFIT.md and DIR/paper-rig-fitted.toml (FITTED TO THE PAPER'S PUBLISHED
    RESULTS, NOT MEASURED), which --rig-profile accepts.
    """
    from airsled.experiments.runner import Interrupted
    from airsled.studies.rigfit.fit import fmt_values, rmse
    from airsled.studies.rigfit.study import (
        LABEL,
        PROFILE_NAME,
        Options,
        check_out_dir,
        prepare,
    )

    options = Options(
        quick=quick,
        seeds=seeds,
        fit_seeds=fit_seeds,
        episodes=episodes,
        jobs=jobs,
        rig_profile=rig_profile,
        sets=tuple(set_ or ()),
        fit=tuple(fit_ or ()),
        sensitivity=sensitivity,
        overwrite=overwrite,
    )
    check_out_dir(out_dir, overwrite)
    prepare(options)  # a bad --set, --fit or --rig-profile fails here, before any run

    def progress(message: str) -> None:
        print(f"rig-fit: {message}", file=sys.stderr, flush=True)

    try:
        study = write_rig_fit(out_dir, options, progress=progress)
    except Interrupted as exc:
        print(f"airsled: stopped: {exc}; {out_dir} was not written", file=sys.stderr)
        raise typer.Exit(3) from None
    best = study.result.best
    print(
        f"fit ({LABEL}): {fmt_values(best.values)}; RMSE {best.objective:.2f} "
        f"(default profile {rmse(study.default.expected, study.paper):.2f})"
    )
    print(f"wrote {out_dir / 'RIGFIT.md'} and {out_dir / PROFILE_NAME} in {study.wall_s:.1f} s")
