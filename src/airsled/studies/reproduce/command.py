"""The ``airsled reproduce`` command (mounted on the CLI by ``cli._mount_subcommands``).

Imports only typer at module level, so ``airsled --help`` stays instant. The command runs the
studies (:mod:`airsled.studies.reproduce.study`) and then their report
(:mod:`~airsled.studies.reproduce.report`, :mod:`~airsled.studies.reproduce.report_files`):
:func:`write_reproduction`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer

__all__ = ["reproduce", "write_reproduction"]

#: seeds × episodes per study above which reproduce asks for --yes (10 × the paper's 10 × 101)
REPRODUCE_MAX_SEED_EPISODES = 10 * 10 * 101


def write_reproduction(
    out: Path,
    options: Any,
    *,
    progress: Any = None,
    started: float | None = None,
    on_episode: Any = None,
) -> Any:
    """Run the studies of ``options`` (a :class:`~airsled.studies.plan.Options`) and write their
    report: everything in a staging folder beside ``out``, renamed into place at the end.
    Returns the :class:`~airsled.studies.reproduce.study.Reproduction`."""
    import shutil

    from airsled.config import atomic_write_text
    from airsled.studies import plan
    from airsled.studies.reproduce import report, report_files
    from airsled.studies.reproduce import study as rp

    t0 = time.perf_counter() if started is None else started
    progress = progress or (lambda description, units: None)
    rp.check_out_dir(out, options.overwrite)
    staging = plan.staging_dir(out)
    if staging.exists():
        shutil.rmtree(staging)  # a leftover of an interrupted reproduce into the same DIR
    staging.mkdir(parents=True)
    try:
        rep = rp.reproduce(staging, options, out=out, progress=progress, on_episode=on_episode)
        with rp.stage(rep, progress, "figures and tables", rp.report_units(rep)):
            report_files.write_figures(rep, staging)
            report_files.write_tables(rep, staging)
        rep.wall_s = time.perf_counter() - t0
        atomic_write_text(staging / "REPORT.md", report.render_report(rep))
        report_files.write_marker(rep, staging)
        plan.swap_into_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    for res in rep.studies.values():
        res.path = out / "studies" / res.study.name
    return rep


def reproduce(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for REPORT.md, figures, tables, runs.")
    ] = Path("reproduction"),
    quick: Annotated[
        bool, typer.Option(help="Reduced run (3 seeds, 21 episodes) for CI; says so in the report.")
    ] = False,
    seeds: Annotated[
        int | None,
        typer.Option(help="Seeds 0..N-1 in every study (default: 10 simulation, 5 rig)."),
    ] = None,
    episodes: Annotated[
        int | None, typer.Option(help="Episodes per run in every study (paper: 101).")
    ] = None,
    powered_seeds: Annotated[
        int | None,
        typer.Option(
            help="Seeds of the powered verdicts in every study (default: 30; --quick: 5; "
            "0: only the paper's counts)."
        ),
    ] = None,
    jobs: Annotated[int, typer.Option(help="Parallel runs (default: all cores).")] = 0,
    rig_profile: Annotated[
        Path | None,
        typer.Option("--rig-profile", help="Rig profile TOML for the rig and selection studies."),
    ] = None,
    sim_selection: Annotated[
        str,
        typer.Option(
            help="Selection in the simulation study: stochastic (default) or "
            "deterministic (ε-greedy)."
        ),
    ] = "stochastic",
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="A reading or parameter for every study: KEY=VALUE with a dotted key, e.g. "
            "rig.track_ends=stop (repeatable; airsled readings lists the readings).",
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing --out written by airsled reproduce.")
    ] = False,
    yes: Annotated[
        bool,
        typer.Option(
            "--yes", help="Start even when --seeds × --episodes is over 10 × the paper's 10 × 101."
        ),
    ] = False,
    tensorboard: Annotated[
        Path | None,
        typer.Option(
            help="Also write TensorBoard event files here: STUDY/ALGO-VARIANT-seedN per run "
            "(needs the tensorboard extra)."
        ),
    ] = None,
) -> None:
    """Regenerate the paper's studies, check each of its claims, and write DIR/REPORT.md."""
    from airsled.cli_common import err, fail, out
    from airsled.studies.options import parse_value
    from airsled.studies.reproduce import study as rp

    t0 = time.perf_counter()
    settings = []
    for item in set_ or []:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            fail(f"--set takes KEY=VALUE (e.g. rig.track_ends=stop), got {item!r}")
        settings.append((key.strip(), parse_value(value.strip())))
    # every study runs the larger of its paper-count seeds and the powered count
    n_seeds = max(
        seeds if seeds is not None else 10,
        powered_seeds if powered_seeds is not None else (5 if quick else 30),
    )
    n_episodes = episodes if episodes is not None else 101
    if n_seeds * n_episodes > REPRODUCE_MAX_SEED_EPISODES and not yes:
        fail(
            f"--seeds {n_seeds} × --episodes {n_episodes} is over {REPRODUCE_MAX_SEED_EPISODES:,} "
            "seed-episodes per study (10 × the paper's 10 × 101); check them, or pass --yes to "
            "start it anyway"
        )
    if rig_profile is not None and rig_profile.is_file():
        from airsled.config import ConfigError, load_profile, profile_warnings

        try:
            for warning in profile_warnings(load_profile(rig_profile)):
                err.print(f"airsled: warning: {warning}", soft_wrap=True, markup=False)
        except ConfigError:
            pass  # reproduce reports a bad profile itself, in its own words
    try:
        options = rp.Options(
            quick=quick,
            seeds=seeds,
            episodes=episodes,
            jobs=jobs,
            rig_profile=rig_profile,
            sim_selection=sim_selection,
            overwrite=overwrite,
            powered_seeds=powered_seeds,
            settings=tuple(settings),
        )
        rp.check_out_dir(out_dir, overwrite)
        total = rp.total_units(rp.plan_studies(options))  # a bad --rig-profile fails here
    except rp.ReproduceError as exc:
        fail(str(exc))
    if tensorboard is not None:
        from airsled.tensorboard import check_logdir

        check_logdir(tensorboard)
    import threading

    from airsled.experiments.runner import Diverged, Interrupted  # numba: after the checks
    from airsled.progress import progress_bar, warm_kernels

    boards: dict[str, Any] = {}
    boards_lock = threading.Lock()  # episodes end in the grid's pool threads

    def on_episode(study: Any, spec: Any, rec: Any) -> None:
        from airsled.tensorboard import GridLogger

        with boards_lock:
            if study.name not in boards:
                boards[study.name] = GridLogger(tensorboard, study.config, prefix=f"{study.name}/")
        boards[study.name].episode(spec, rec)

    warm_kernels(rp.plan_studies(options)[0].config, err)
    with progress_bar(
        err, percent=True
    ) as progress:  # one bar over the whole job: training episodes, then the stages
        task = progress.add_task("reproduce", total=total)

        def advance(description: str, units: float) -> None:
            progress.update(task, advance=units, description=description)

        try:
            result = write_reproduction(
                out_dir,
                options,
                progress=advance,
                started=t0,
                on_episode=on_episode if tensorboard is not None else None,
            )
        except (rp.ReproduceError, Diverged) as exc:
            fail(str(exc))
        except Interrupted as exc:
            err.print(f"airsled: stopped: {exc}; {out_dir} was not written", soft_wrap=True)
            raise typer.Exit(3) from None
        finally:
            for board in boards.values():
                board.close()
        progress.update(task, completed=total, description="done")
    for judgement in result.judgements():
        verdicts = [c.verdict for c in judgement.claims]
        seeds = "/".join(str(n) for n in judgement.seeds.values())
        out.print(
            f"claims at {judgement.label} seeds ({seeds} simulation/selection/rig): "
            f"{verdicts.count('holds')} hold, {verdicts.count('does not hold')} do not "
            f"hold, {verdicts.count('inconclusive')} inconclusive, of {len(verdicts)}"
            + (" (reduced run)" if options.reduced else "")
        )
    out.print(f"wrote {out_dir / 'REPORT.md'} in {result.wall_s:.1f} s")
