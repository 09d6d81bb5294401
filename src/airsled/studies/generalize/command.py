"""The ``airsled generalize`` command (mounted on the CLI by ``cli._mount_subcommands``).

Imports only typer at module level, so ``airsled --help`` stays instant; the study is
:mod:`airsled.studies.generalize.study`, its report :mod:`airsled.studies.generalize.report`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from airsled.cli_options import JobsOption, NSeedsOption, OverwriteOption

if TYPE_CHECKING:
    from airsled.experiments.outdir import Kind

__all__ = ["generalize_command"]


def generalize_command(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for STUDY.md, figures, tables, runs.")
    ] = Path("generalize"),
    quick: Annotated[
        bool,
        typer.Option(
            help="A reduced run for CI and tests, not for conclusions: seeds 0-2, tiny "
            "budgets, every family of learner; its STUDY.md says so."
        ),
    ] = False,
    seeds: Annotated[
        str | None,
        typer.Option(
            "--seeds", help="The seeds of every cell, e.g. 0-9 or 0,3,7 (default 0-9; --quick 0-2)."
        ),
    ] = None,
    n_seeds: NSeedsOption = None,
    env: Annotated[
        list[str] | None,
        typer.Option(
            "--env",
            help="A Gymnasium env id, or MODULE:ID (repeatable; default: AirSled-v0, "
            "Pendulum-v1, MountainCar-v0, Acrobot-v1).",
        ),
    ] = None,
    learner: Annotated[
        list[str] | None,
        typer.Option(
            help="ppo, sac, dqn, linear-a2c, linear-a2c-lambda, linear-ppo (repeatable; "
            "default: each task's learners that fit and are installed)."
        ),
    ] = None,
    budget: Annotated[
        int | None,
        typer.Option(help="Steps on the env per run, training and exploration (default: per env)."),
    ] = None,
    eval_every: Annotated[
        int | None,
        typer.Option(help="Evaluate the deployed policy every K steps (default: per env)."),
    ] = None,
    alpha_scaling: Annotated[
        str,
        typer.Option(
            help="The linear learners' step sizes on a basis of n features: features (Table "
            "1's times 16/n, the default) or none (as given; docs/generalize.md)."
        ),
    ] = "features",
    jobs: JobsOption = 0,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            help="Run on the existing Ray cluster at ADDRESS (HOST:PORT or auto) instead of "
            "local processes (needs the ray extra).",
        ),
    ] = None,
    overwrite: OverwriteOption = False,
) -> None:
    """Does the pseudo-episodic scheme generalise? Oracle resets, reset-free training and the
    scheme without and with exploration updates on other tasks; writes DIR/STUDY.md."""
    from airsled.cli_common import err, fail, out
    from airsled.experiments import outdir
    from airsled.studies import options as so
    from airsled.studies.generalize.options import GeneralizeOptions

    t0 = time.perf_counter()
    seed_list, count = so.seeds_or_count(seeds, n_seeds)
    options = GeneralizeOptions(
        quick=quick,
        seeds=seed_list,
        n_seeds=count,
        jobs=jobs,
        overwrite=overwrite,
        envs=tuple(env or ()),
        learners=tuple(learner or ()),
        budget=budget,
        eval_every=eval_every,
        alpha_scaling=alpha_scaling,
        ray=ray,
    )
    outdir.check_new(
        out_dir, output_kind(), overwrite
    )  # the output rule (README, "Output folders")
    from airsled.studies.generalize.study import GeneralizeError

    try:
        _probe_writable(out_dir)
    except GeneralizeError as exc:
        fail(str(exc))
    from airsled.studies.generalize.executors import ClusterError, RayMissing, check_ray

    if ray is not None:
        try:
            check_ray(ray)
        except RayMissing as exc:
            fail(str(exc))
        except ClusterError as exc:
            err.print(f"airsled: cluster error: {exc}", soft_wrap=True, markup=False)
            raise typer.Exit(3) from None

    from airsled.studies.generalize import report
    from airsled.studies.generalize.study import (
        estimate,
        plan_study,
        run_study,
        study_doc,
        write_results,
    )

    try:
        plan = plan_study(options)
    except GeneralizeError as exc:
        fail(str(exc))
    err.print(f"airsled generalize: {estimate(plan).line()}", soft_wrap=True, markup=False)

    from airsled.progress import progress_bar

    command = options.command_line(out_dir, *options.own_args())
    output = outdir.new_output(
        out_dir, output_kind(), overwrite=overwrite
    )  # locked until it is done
    with progress_bar(err) as bar:
        task = bar.add_task("generalize", total=len(plan.specs))

        def on_result(result: dict, done: int, total: int) -> None:
            label = f"{result['env_id']} {result['learner']} {result['condition']}"
            bar.update(task, completed=done, description=label)

        try:
            results = run_study(plan, on_result=on_result)
        except ClusterError as exc:
            output.discard()
            err.print(
                f"airsled: cluster error: {exc}; {out_dir} was not written",
                soft_wrap=True,
                markup=False,
            )
            raise typer.Exit(3) from None
        except KeyboardInterrupt:
            output.discard()
            err.print(f"airsled: stopped; {out_dir} was not written", markup=False)
            raise typer.Exit(130) from None
    wall = time.perf_counter() - t0
    doc = study_doc(plan, results, wall, command)
    try:
        write_results(output.work, doc, results)
        report.write_report(output.work, doc)
        output.finish()
    except OSError as exc:
        output.discard()
        fail(f"{exc.filename or out_dir}: cannot write ({exc.strerror or exc}); nothing was kept")
    for env_id, learners in doc["summary"]["envs"].items():
        for name, ldoc in learners.items():
            line = report.verdict_line(env_id, name, ldoc["verdict"]).replace("**", "")
            out.print(f"{env_id} {line}", soft_wrap=True, markup=False)
    out.print(f"wrote {out_dir / 'STUDY.md'} in {time.perf_counter() - t0:.1f} s")
    if doc["diverged"]:
        err.print(
            f"airsled: {len(doc['diverged'])} run(s) diverged (non-finite returns or weights); "
            "STUDY.md lists them",
            soft_wrap=True,
            markup=False,
        )
        raise typer.Exit(1)


def output_kind() -> Kind:
    """What ``airsled generalize`` writes into ``--out`` (the output rule, experiments/outdir.py);
    the whole study is written beside it first and swapped in when complete."""
    from airsled.experiments.outdir import Kind

    files = ("study.json", "runs.jsonl", "STUDY.md", "tables/*", "figures/*")
    return Kind("airsled generalize", files, legacy="study.json", always_stage=True)


def _probe_writable(out: Path) -> None:
    """Refuse an --out that cannot be written now, not after an hour of runs: a folder made and
    removed in its nearest existing parent (os.access says yes to root in /proc)."""
    import tempfile

    from airsled.studies.generalize.study import GeneralizeError

    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    try:
        Path(tempfile.mkdtemp(prefix=".airsled-probe-", dir=parent)).rmdir()
    except OSError as exc:
        raise GeneralizeError(
            f"cannot write into {parent} ({exc.strerror or exc}); choose a writable --out"
        ) from None
