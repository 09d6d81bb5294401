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

__all__ = ["readings_command", "write_readings"]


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
    folder beside ``out``, renamed into place at the end. Returns the
    :class:`~airsled.studies.readings.study.ReadingsStudy`."""
    import shutil

    from airsled.studies import plan
    from airsled.studies.readings import report
    from airsled.studies.readings import study as rd

    t0 = time.perf_counter() if started is None else started
    plan.check_out_dir(out, options.overwrite, rd.MARKER, "airsled readings")
    result = rd.readings_study(out, options, progress=progress, set_total=set_total)
    if progress is not None:
        progress("figures and tables", 0.0)
    staging = plan.staging_dir(out)
    if staging.exists():
        shutil.rmtree(staging)
    try:
        staging.mkdir(parents=True)
        report.write_all(result, staging, t0)
        plan.swap_into_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


def readings_command(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for READINGS.md, figures, tables.")
    ] = Path("readings"),
    quick: Annotated[
        bool, typer.Option(help="Reduced run (3 seeds, 9 episodes) for CI; says so in the report.")
    ] = False,
    seeds: Annotated[
        int | None,
        typer.Option(help="Seeds per variant in every study (default: 30; --quick: 3)."),
    ] = None,
    episodes: Annotated[
        int | None, typer.Option(help="Episodes per run (paper: 101; --quick: 9).")
    ] = None,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="Run only this reading, NAME or NAME=VALUE (repeatable; default: every "
            "reading of the registry)."
        ),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Change the baseline: KEY=VALUE with a dotted key, e.g. rig.track_ends=bounce "
            "(repeatable).",
        ),
    ] = None,
    studies: Annotated[
        str, typer.Option(help="Studies to run: simulation, rig or both (comma-separated).")
    ] = "simulation,rig",
    jobs: Annotated[int, typer.Option(help="Parallel runs (default: all cores).")] = 0,
    rig_profile: Annotated[
        Path | None,
        typer.Option("--rig-profile", help="Rig profile TOML for the rig and selection studies."),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing --out written by airsled readings.")
    ] = False,
) -> None:
    """Run the paper's studies under each reading of its ambiguities; write DIR/READINGS.md."""
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    from airsled.cli_common import err, fail, out
    from airsled.config import ConfigError, load_profile
    from airsled.experiments.runner import Interrupted
    from airsled.studies.options import parse_value
    from airsled.studies.readings import study as rd

    t0 = time.perf_counter()
    try:
        settings = []
        for item in set_ or []:
            key, eq, value = item.partition("=")
            if not eq or not key:
                fail(f"--set takes KEY=VALUE (e.g. rig.track_ends=bounce), got {item!r}")
            settings.append((key.strip(), parse_value(value.strip())))
        if rig_profile is not None:
            load_profile(rig_profile)  # a bad profile fails before anything runs
        options = rd.ReadingsOptions(
            quick=quick,
            seeds=seeds,
            episodes=episodes,
            jobs=jobs,
            only=tuple(only or ()),
            settings=tuple(settings),
            studies=tuple(s.strip() for s in studies.split(",") if s.strip()),
            rig_profile=rig_profile,
            overwrite=overwrite,
        )
        if options.episodes is not None and options.episodes < 5:
            fail(f"--episodes must be >= 5 (test episodes 0 and 4 at least), got {episodes}")
        rd.studies_mod.check_out_dir(out_dir, overwrite, rd.MARKER, "airsled readings")
        rd.plan_variants(options)
    except (rd.ReproduceError, ConfigError) as exc:
        fail(str(exc))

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
            study = write_readings(
                out_dir, options, progress=advance, set_total=set_total, started=t0
            )
        except rd.ReproduceError as exc:
            fail(str(exc))
        except Interrupted as exc:
            err.print(f"airsled: stopped: {exc}; {out_dir} was not written", soft_wrap=True)
            raise typer.Exit(3) from None
        progress.update(task, completed=progress.tasks[0].total or 0, description="done")
    cons = ", ".join(study.consequential) or "none"
    out.print(f"variants: {len(study.results)}; consequential: {cons}", soft_wrap=True)
    if study.best is not None:
        out.print(f"best combination: {study.best.value}", soft_wrap=True)
    out.print(f"wrote {out_dir / 'READINGS.md'} in {study.wall_s:.1f} s")
