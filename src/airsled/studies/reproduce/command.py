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

from airsled.cli_options import (
    JobsOption,
    OverwriteOption,
    QuickOption,
    SetOption,
    StudyEpisodesOption,
    StudyRigProfileOption,
    StudySeedsOption,
)

__all__ = ["FILES", "output_kind", "reproduce", "write_reproduction"]

#: What ``airsled reproduce`` writes into ``--out`` (the output rule, airsled.experiments.outdir).
FILES = ("REPORT.md", "reproduce.toml", "figures/*", "tables/*", "studies/*")

#: seeds × episodes per study above which reproduce asks for --yes (10 × the paper's 10 × 101)
REPRODUCE_MAX_SEED_EPISODES = 10 * 10 * 101


def output_kind() -> Any:
    """The output rule's :class:`~airsled.experiments.outdir.Kind` of ``airsled reproduce``."""
    from airsled.experiments.outdir import Kind

    return Kind("airsled reproduce", FILES, legacy="reproduce.toml", always_stage=True)


def write_reproduction(
    out: Path,
    options: Any,
    *,
    progress: Any = None,
    started: float | None = None,
    on_episode: Any = None,
) -> Any:
    """Run the studies of ``options`` (a :class:`~airsled.studies.plan.Options`) and write their
    report: everything in a staging folder beside ``out``, moved into place once complete (the
    output rule, :mod:`airsled.experiments.outdir`). Returns the
    :class:`~airsled.studies.reproduce.study.Reproduction`."""
    from airsled.experiments import outdir
    from airsled.io import atomic_write_text
    from airsled.studies.reproduce import report, report_files
    from airsled.studies.reproduce import study as rp

    t0 = time.perf_counter() if started is None else started
    progress = progress or (lambda description, units: None)
    output = outdir.new_output(out, output_kind(), overwrite=options.overwrite)
    root = output.work
    try:
        rep = rp.reproduce(root, options, out=out, progress=progress, on_episode=on_episode)
        with rp.stage(rep, progress, "figures and tables", rp.report_units(rep)):
            report_files.write_figures(rep, root)
            report_files.write_tables(rep, root)
        rep.wall_s = time.perf_counter() - t0
        atomic_write_text(root / "REPORT.md", report.render_report(rep))
        report_files.write_marker(rep, root)
    except BaseException:
        output.discard()
        raise
    output.finish()
    for res in rep.studies.values():
        res.path = out / "studies" / res.study.name
    return rep


def reproduce(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for REPORT.md, figures, tables, runs.")
    ] = Path("reproduction"),
    quick: QuickOption = False,
    seeds: StudySeedsOption = None,
    n_seeds: Annotated[
        int | None,
        typer.Option(
            "--n-seeds",
            help="Seeds of the paper-count verdicts in every study, 0..N-1 (default: 10 "
            "simulation, 5 rig; with --seeds: the first N of them).",
        ),
    ] = None,
    episodes: StudyEpisodesOption = None,
    n_powered_seeds: Annotated[
        int | None,
        typer.Option(
            "--n-powered-seeds",
            help="Seeds of the powered verdicts in every study (default: 30; --quick: 5; "
            "0: only the paper's counts).",
        ),
    ] = None,
    powered_seeds: Annotated[int | None, typer.Option(hidden=True)] = None,  # deprecated
    jobs: JobsOption = 0,
    rig_profile: StudyRigProfileOption = None,
    sim_selection: Annotated[
        str,
        typer.Option(
            help="Selection in the simulation study: stochastic (default) or "
            "deterministic (ε-greedy)."
        ),
    ] = "stochastic",
    set_: SetOption = None,
    overwrite: OverwriteOption = False,
    yes: Annotated[
        bool,
        typer.Option(
            "--yes",
            help="Start even when a study's seeds × episodes are over 10 × the paper's 10 × 101.",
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
    """Regenerate the paper's studies, check each of its claims, and write DIR/REPORT.md.

    Every study runs the seeds of --seeds (default 0-29, the powered count); the paper-count
    verdicts take their first 10 (simulation) or 5 (rig).
    """
    from airsled.cli_common import err, fail, out
    from airsled.experiments.outdir import check_new
    from airsled.studies import options as so
    from airsled.studies.reproduce import study as rp

    t0 = time.perf_counter()
    if powered_seeds is not None:
        so.deprecated("--powered-seeds", f"--n-powered-seeds {powered_seeds}")
        n_powered_seeds = powered_seeds if n_powered_seeds is None else n_powered_seeds
    seed_list, count = so.seeds_or_count(seeds, n_seeds)
    options = rp.Options(
        quick=quick,
        seeds=seed_list,
        n_seeds=count,
        episodes=episodes,
        jobs=jobs,
        rig_profile=rig_profile,
        sim_selection=sim_selection,
        overwrite=overwrite,
        n_powered_seeds=n_powered_seeds,
        settings=so.parse_settings(set_),
    )
    n_run = max(len(options.run_seeds(rp.SIM_SEEDS)), len(options.run_seeds(rp.RIG_SEEDS)))
    if n_run * options.n_episodes > REPRODUCE_MAX_SEED_EPISODES and not yes:
        fail(
            f"{n_run} seeds × {options.n_episodes} episodes is over "
            f"{REPRODUCE_MAX_SEED_EPISODES:,} seed-episodes per study (10 × the paper's 10 × 101); "
            "check --seeds and --episodes, or pass --yes to start it anyway"
        )
    _profile_warnings(rig_profile, err)
    check_new(out_dir, output_kind(), overwrite)
    studies = rp.plan_studies(options)  # a bad --rig-profile or --set fails here
    if tensorboard is not None:
        from airsled.tensorboard import check_logdir

        check_logdir(tensorboard)
    result = _run(out_dir, options, studies, tensorboard, t0)
    for judgement in result.judgements():
        verdicts = [c.verdict for c in judgement.claims]
        counts = "/".join(str(n) for n in judgement.seeds.values())
        out.print(
            f"claims at {judgement.label} seeds ({counts} simulation/selection/rig): "
            f"{verdicts.count('holds')} hold, {verdicts.count('does not hold')} do not "
            f"hold, {verdicts.count('inconclusive')} inconclusive, of {len(verdicts)}"
            + (" (reduced run)" if options.reduced else "")
        )
    out.print(f"wrote {out_dir / 'REPORT.md'} in {result.wall_s:.1f} s")


def _profile_warnings(rig_profile: Path | None, err: Any) -> None:
    """A rig profile that is valid but cannot work, said before anything runs."""
    if rig_profile is None or not rig_profile.is_file():
        return
    from airsled.config import ConfigError, load_profile, profile_warnings

    try:
        for warning in profile_warnings(load_profile(rig_profile)):
            err.print(f"airsled: warning: {warning}", soft_wrap=True, markup=False)
    except ConfigError:
        pass  # reproduce reports a bad profile itself, in its own words


def _run(out: Path, options: Any, studies: Any, tensorboard: Path | None, t0: float) -> Any:
    """:func:`write_reproduction` with one progress bar over the whole job (training episodes,
    then the stages) and, with ``tensorboard``, one event file per run."""
    import threading

    from airsled.cli_common import err, fail
    from airsled.experiments.runner import Diverged, Interrupted  # numba: after the checks
    from airsled.progress import progress_bar, warm_kernels
    from airsled.studies.reproduce import study as rp

    boards: dict[str, Any] = {}
    boards_lock = threading.Lock()  # episodes end in the grid's pool threads

    def on_episode(study: Any, spec: Any, rec: Any) -> None:
        from airsled.tensorboard import GridLogger

        with boards_lock:
            if study.name not in boards:
                boards[study.name] = GridLogger(tensorboard, study.config, prefix=f"{study.name}/")
        boards[study.name].episode(spec, rec)

    total = rp.total_units(studies)
    warm_kernels(studies[0].config, err)
    with progress_bar(err, percent=True) as progress:
        task = progress.add_task("reproduce", total=total)

        def advance(description: str, units: float) -> None:
            progress.update(task, advance=units, description=description)

        try:
            result = write_reproduction(
                out,
                options,
                progress=advance,
                started=t0,
                on_episode=on_episode if tensorboard is not None else None,
            )
        except (rp.ReproduceError, Diverged) as exc:
            fail(str(exc))
        except Interrupted as exc:
            err.print(f"airsled: stopped: {exc}; {out} was not written", soft_wrap=True)
            raise typer.Exit(3) from None
        finally:
            for board in boards.values():
                board.close()
        progress.update(task, completed=total, description="done")
    return result
