"""The ``airsled model-based`` command (mounted on the CLI by ``cli._mount_subcommands``).

Imports only typer at module level, so ``airsled --help`` stays instant; the study is
:mod:`airsled.studies.model_based.study`, its report :mod:`airsled.studies.model_based.report`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from airsled.cli_options import (
    JobsOption,
    NSeedsOption,
    OverwriteOption,
    QuickOption,
    StudySeedsOption,
)

if TYPE_CHECKING:
    from airsled.experiments.outdir import Kind

__all__ = ["FILES", "model_based_command", "output_kind"]

#: What ``airsled model-based`` writes into ``--out`` (the output rule, airsled.experiments.outdir)
FILES = ("STUDY.md", "study.json", "runs.csv", "runs.jsonl", "figures/*")


def output_kind() -> Kind:
    """The output rule's Kind: the whole study is written beside ``--out`` first and swapped in
    when complete."""
    from airsled.experiments.outdir import Kind

    return Kind("airsled model-based", FILES, legacy="study.json", always_stage=True)


def model_based_command(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for STUDY.md, runs.csv, figures.")
    ] = Path("model-based"),
    quick: QuickOption = False,
    seeds: StudySeedsOption = None,
    n_seeds: NSeedsOption = None,
    episodes: Annotated[
        int | None,
        typer.Option(help="Episodes per model-free run (paper: 101; --quick: 21)."),
    ] = None,
    plan_episodes: Annotated[
        int | None,
        typer.Option(help="Episodes per plan and Dyna run (default 10; --quick: 4)."),
    ] = None,
    cases: Annotated[
        str,
        typer.Option(
            help="The rigs, comma-separated: ideal, realistic, ripple (the ideal model with "
            "the track's ripple, a force no rig profile can represent)."
        ),
    ] = "ideal,realistic,ripple",
    ripple_amplitude: Annotated[
        float,
        typer.Option(help="The ripple case's amplitude A in m/s^2 (assumed; default 0.1)."),
    ] = 0.1,
    ripple_wavelength: Annotated[
        float,
        typer.Option(help="The ripple's period λ along the track in m (assumed; default 0.25)."),
    ] = 0.25,
    baselines: Annotated[
        bool,
        typer.Option(
            help="Tune PID and LQR on each plan run's last model, ideal and realistic "
            "(docs/control.md)."
        ),
    ] = True,
    ripple_offpac: Annotated[
        bool,
        typer.Option(help="Also run Off-PAC of each learner on the ripple case (longer)."),
    ] = False,
    jobs: JobsOption = 0,
    overwrite: OverwriteOption = False,
) -> None:
    """plan, Dyna, PID and LQR beside the paper's model-free variants on the ideal model, the
    realistic one and a rig with a force no profile can represent; writes DIR/STUDY.md
    (docs/model_based.md)."""
    from airsled.cli_common import err, fail, out
    from airsled.experiments import outdir
    from airsled.studies import options as so
    from airsled.studies.model_based import study as mb

    t0 = time.perf_counter()
    try:
        seed_list, count = so.seeds_or_count(seeds, n_seeds)
        options = mb.ModelBasedOptions(
            quick=quick,
            seeds=seed_list,
            n_seeds=count,
            episodes=episodes,
            jobs=jobs,
            overwrite=overwrite,
            plan_episodes=plan_episodes,
            cases=tuple(c.strip() for c in cases.split(",") if c.strip()),
            ripple_amplitude=ripple_amplitude,
            ripple_wavelength=ripple_wavelength,
            baselines=baselines,
            ripple_offpac=ripple_offpac,
        )
    except so.StudyError as exc:
        fail(str(exc))
    outdir.check_new(out_dir, output_kind(), overwrite)  # the output rule (README)
    specs = mb.plan_runs(options)
    cpu = mb.estimate_cpu_s(specs)
    n_jobs = max(1, min(options.n_jobs, len(specs)))
    err.print(
        f"airsled model-based: {len(specs)} runs, estimated {cpu:,.0f} CPU s from measured "
        f"timings: about {max(cpu / n_jobs / 60, 1):.0f} min on {n_jobs} process(es) with a core "
        "each, longer on a loaded machine",
        soft_wrap=True,
        markup=False,
    )
    from airsled.progress import progress_bar

    command = options.command_line(out_dir, *options.own_args())
    output = outdir.new_output(out_dir, output_kind(), overwrite=overwrite)
    plain = not err.is_terminal
    step = max(1, len(specs) // 20)
    with progress_bar(err) as bar:
        task = bar.add_task("model-based", total=len(specs))

        def on_result(result: dict, done: int, total: int) -> None:
            label = f"{result['case']} {result['key']} seed {result['seed']}"
            bar.update(task, completed=done, description=label)
            if plain and (done % step == 0 or done == total):
                err.print(
                    f"airsled model-based: {done}/{total} runs, "
                    f"{(time.perf_counter() - t0) / 60:.1f} min",
                    markup=False,
                )

        try:
            results = mb.run_study(specs, options.jobs, on_result=on_result)
        except KeyboardInterrupt:
            output.discard()
            err.print(f"airsled: stopped; {out_dir} was not written", markup=False)
            raise typer.Exit(130) from None
        except BaseException:
            output.discard()
            raise
    from airsled.studies.model_based import report

    doc = mb.study_doc(options, results, time.perf_counter() - t0, command)
    try:
        report.write_report(output.work, doc, results, mb.make_cases(options.ripple))
        output.finish()
    except OSError as exc:
        output.discard()
        fail(f"{exc.filename or out_dir}: cannot write ({exc.strerror or exc}); nothing was kept")
    for name, rows in doc["summary"].items():
        plan = rows.get("a2c-plan")
        if plan is not None:
            out.print(
                f"{name}: plan {plan['median']:.3f} [{plan['low']:.3f}, {plan['high']:.3f}] "
                f"after {options.n_plan_episodes} episodes",
                soft_wrap=True,
                markup=False,
            )
    out.print(f"wrote {out_dir / 'STUDY.md'} in {time.perf_counter() - t0:.1f} s")
    bad = [r for r in results if not all(map(_finite, r["curve"]))]
    if bad:
        err.print(
            f"airsled: {len(bad)} run(s) have a non-finite control test; runs.csv lists them",
            markup=False,
        )
        raise typer.Exit(1)


def _finite(x: float) -> bool:
    return x == x and abs(x) != float("inf")
