"""The ``airsled readings`` command (mounted on the CLI by ``cli._mount_subcommands``).

Imports only typer at module level, so ``airsled --help`` stays instant. The command runs the
study (:mod:`airsled.studies.readings.study`) and then its report
(:mod:`~airsled.studies.readings.report`): :func:`write_readings`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer

from airsled.cli_options import (
    JobsOption,
    NSeedsOption,
    OverwriteOption,
    QuickOption,
    SetOption,
    StudyEpisodesOption,
    StudyRigProfileOption,
)

__all__ = ["FILES", "output_kind", "readings_command", "write_readings"]

#: What ``airsled readings`` writes into ``--out`` (the output rule, airsled.experiments.outdir).
FILES = ("READINGS.md", "readings.toml", "figures/*", "tables/*")


def output_kind() -> Any:
    """The output rule's :class:`~airsled.experiments.outdir.Kind` of ``airsled readings``."""
    from airsled.experiments.outdir import Kind

    return Kind("airsled readings", FILES, legacy="readings.toml", always_stage=True)


def write_readings(
    out: Path,
    options: Any,
    *,
    progress: Any = None,
    set_total: Any = None,
    started: float | None = None,
) -> Any:
    """Run the readings study of ``options`` (a
    :class:`~airsled.studies.readings.study.ReadingsOptions`) and write its report: in a staging
    folder beside ``out``, moved into place once complete (the output rule,
    :mod:`airsled.experiments.outdir`). Returns the
    :class:`~airsled.studies.readings.study.ReadingsStudy`."""
    from airsled.experiments import outdir
    from airsled.studies.readings import report
    from airsled.studies.readings import study as rd

    t0 = time.perf_counter() if started is None else started
    output = outdir.new_output(out, output_kind(), overwrite=options.overwrite)
    try:
        result = rd.readings_study(out, options, progress=progress, set_total=set_total)
        if progress is not None:
            progress("figures and tables", 0.0)
        report.write_all(result, output.work, t0)
    except BaseException:
        output.discard()
        raise
    output.finish()
    return result


def readings_command(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for READINGS.md, figures, tables.")
    ] = Path("readings"),
    quick: QuickOption = False,
    seeds: Annotated[
        str | None,
        typer.Option(help="The seeds of every variant in every study (default: 0-29)."),
    ] = None,
    n_seeds: NSeedsOption = None,
    episodes: StudyEpisodesOption = None,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="Run only this reading, NAME or NAME=VALUE (repeatable; default: every "
            "reading of the registry)."
        ),
    ] = None,
    set_: SetOption = None,
    studies: Annotated[
        str, typer.Option(help="Studies to run: simulation, rig or both (comma-separated).")
    ] = "simulation,rig",
    jobs: JobsOption = 0,
    rig_profile: StudyRigProfileOption = None,
    overwrite: OverwriteOption = False,
) -> None:
    """Run the paper's studies under each reading of its ambiguities; write DIR/READINGS.md."""
    from airsled.cli_common import out
    from airsled.config import load_profile
    from airsled.experiments.outdir import check_new
    from airsled.studies import options as so
    from airsled.studies.readings import study as rd

    t0 = time.perf_counter()
    seed_list, count = so.seeds_or_count(seeds, n_seeds)
    if rig_profile is not None:
        load_profile(rig_profile)  # a bad profile fails before anything runs
    options = rd.ReadingsOptions(
        quick=quick,
        seeds=seed_list,
        n_seeds=count,
        episodes=episodes,
        jobs=jobs,
        only=tuple(only or ()),
        settings=so.parse_settings(set_),
        studies=tuple(s.strip() for s in studies.split(",") if s.strip()),
        rig_profile=rig_profile,
        overwrite=overwrite,
    )
    check_new(out_dir, output_kind(), overwrite)
    rd.plan_variants(options)  # a bad --only, --set or --studies fails here
    study = _run(out_dir, options, t0)
    cons = ", ".join(study.consequential) or "none"
    out.print(f"variants: {len(study.results)}; consequential: {cons}", soft_wrap=True)
    if study.best is not None:
        out.print(f"best combination: {study.best.value}", soft_wrap=True)
    out.print(f"wrote {out_dir / 'READINGS.md'} in {study.wall_s:.1f} s")


def _run(out: Path, options: Any, t0: float) -> Any:
    """:func:`write_readings` with a progress bar on stderr (off when piped)."""
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    from airsled.cli_common import err
    from airsled.experiments.runner import Interrupted

    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TaskProgressColumn(),
        TimeElapsedColumn(),
        console=err,
        disable=not err.is_terminal,
    )
    with bar as progress:
        task = progress.add_task("readings", total=None)

        def advance(description: str, units: float) -> None:
            progress.update(task, advance=units, description=description)

        def set_total(total: float) -> None:
            progress.update(task, total=total)

        try:
            study = write_readings(out, options, progress=advance, set_total=set_total, started=t0)
        except Interrupted as exc:
            err.print(f"airsled: stopped: {exc}; {out} was not written", soft_wrap=True)
            raise typer.Exit(3) from None
        progress.update(task, completed=progress.tasks[0].total or 0, description="done")
    return study
