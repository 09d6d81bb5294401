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

from airsled.cli_options import (
    JobsOption,
    NSeedsOption,
    OverwriteOption,
    QuickOption,
    StudyEpisodesOption,
)

__all__ = ["FILES", "output_kind", "rig_fit_command", "write_rig_fit"]

#: What ``airsled rig-fit`` writes into ``--out`` (the output rule, airsled.experiments.outdir).
FILES = ("RIGFIT.md", "rigfit.toml", "paper-rig-fitted.toml", "fit.json", "tables/*", "figures/*")


def output_kind() -> Any:
    """The output rule's :class:`~airsled.experiments.outdir.Kind` of ``airsled rig-fit``."""
    from airsled.experiments.outdir import Kind

    return Kind("airsled rig-fit", FILES, legacy="rigfit.toml", always_stage=True)


def write_rig_fit(out: Path, options: Any, progress: Any = None) -> Any:
    """Run the rig-fit study of ``options`` (a :class:`~airsled.studies.rigfit.study.Options`)
    and write its report: in a staging folder beside ``out``, moved into place once complete
    (the output rule, :mod:`airsled.experiments.outdir`). Returns the
    :class:`~airsled.studies.rigfit.study.Study`."""
    import time

    from airsled.experiments import outdir
    from airsled.studies.rigfit import report
    from airsled.studies.rigfit import study as rf

    t0 = time.perf_counter()
    output = outdir.new_output(out, output_kind(), overwrite=options.overwrite)
    try:
        result = rf.rig_fit(out, options, progress=progress)
        t = time.perf_counter()
        report.write_outputs(result, output.work)
        result.timings["report"] = time.perf_counter() - t
        result.wall_s = time.perf_counter() - t0
        report.write_report(result, output.work)
    except BaseException:
        output.discard()
        raise
    output.finish()
    return result


def rig_fit_command(
    out_dir: Annotated[
        Path,
        typer.Option("--out", help="New directory for RIGFIT.md, tables, figures, the profile."),
    ] = Path("rig-fit"),
    quick: QuickOption = False,
    seeds: Annotated[
        str | None,
        typer.Option(help="Seeds of the sensitivity stage and the fit's check (default: 0-19)."),
    ] = None,
    n_seeds: NSeedsOption = None,
    fit_seeds: Annotated[
        str | None, typer.Option(help="Seeds at each grid point (default: 0-5).")
    ] = None,
    n_fit_seeds: Annotated[
        int | None,
        typer.Option("--n-fit-seeds", help="A number of seeds N at each grid point: 0..N-1."),
    ] = None,
    episodes: StudyEpisodesOption = None,
    jobs: JobsOption = 0,
    rig_profile: Annotated[
        Path | None,
        typer.Option("--rig-profile", help="Base rig profile TOML (default: the built-in one)."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="A reading the fit assumes, with its section, KEY=VALUE (repeatable), e.g. "
            "--set rig.track_ends=bounce --set agent.episode_end=bootstrap.",
        ),
    ] = None,
    fit_: Annotated[
        list[str] | None,
        typer.Option(
            "--fit",
            help="A fitted parameter and its grid, NAME=V1,V2,... (repeatable; replaces the "
            "default grid wire_accel x wire_zone x latency_steps).",
        ),
    ] = None,
    sensitivity: Annotated[
        bool,
        typer.Option(
            "--sensitivity/--no-sensitivity", help="Run the one-at-a-time sensitivity stage."
        ),
    ] = True,
    overwrite: OverwriteOption = False,
) -> None:
    """How the realistic model's assumed values move Table 2, and a fit of them to the paper's.

    Writes DIR/RIGFIT.md and DIR/paper-rig-fitted.toml (FITTED TO THE PAPER'S PUBLISHED
    RESULTS, NOT MEASURED), which --rig-profile accepts.
    """
    from airsled.experiments.outdir import check_new
    from airsled.experiments.runner import Interrupted
    from airsled.studies import options as so
    from airsled.studies.rigfit.fit import fmt_values, rmse
    from airsled.studies.rigfit.study import LABEL, PROFILE_NAME, Options, prepare

    seed_list, count = so.seeds_or_count(seeds, n_seeds)
    fit_list, fit_count = so.seeds_or_count(fit_seeds, n_fit_seeds, "--fit-seeds", "--n-fit-seeds")
    options = Options(
        quick=quick,
        seeds=seed_list,
        n_seeds=count,
        fit_seeds=fit_list,
        n_fit_seeds=fit_count,
        episodes=episodes,
        jobs=jobs,
        rig_profile=rig_profile,
        settings=so.parse_settings(set_),
        fit=tuple(fit_ or ()),
        sensitivity=sensitivity,
        overwrite=overwrite,
    )
    check_new(out_dir, output_kind(), overwrite)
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
