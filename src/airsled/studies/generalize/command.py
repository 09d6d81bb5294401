"""The ``airsled generalize`` command (mounted on the CLI by ``cli._mount_subcommands``).

Imports only typer at module level, so ``airsled --help`` stays instant; the study is
:mod:`airsled.studies.generalize.study`, its report :mod:`airsled.studies.generalize.report`.
"""

from __future__ import annotations

import shlex
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from airsled.experiments.outdir import Kind
    from airsled.studies.generalize.study import GeneralizeOptions

__all__ = ["generalize_command"]


def generalize_command(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for STUDY.md, figures, tables, runs.")
    ] = Path("generalize"),
    quick: Annotated[
        bool,
        typer.Option(help="Two seeds and tiny budgets: checks the machinery (CI); says so."),
    ] = False,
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
    seeds: Annotated[
        str | None, typer.Option(help="Seeds per cell, e.g. 0-9 (default 0-9; --quick 0-1).")
    ] = None,
    budget: Annotated[
        int | None,
        typer.Option(help="Steps on the env per run, training and exploration (default: per env)."),
    ] = None,
    eval_every: Annotated[
        int | None,
        typer.Option(help="Evaluate the deployed policy every K steps (default: per env)."),
    ] = None,
    jobs: Annotated[int, typer.Option(help="Parallel runs (default: all cores).")] = 0,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            help="Run on the existing Ray cluster at ADDRESS (HOST:PORT or auto) instead of "
            "local processes (needs the ray extra).",
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing --out written by airsled generalize.")
    ] = False,
) -> None:
    """Does the pseudo-episodic scheme generalise? Oracle resets, reset-free training and the
    scheme without and with exploration updates on other tasks; writes DIR/STUDY.md."""
    from airsled.cli_common import err, fail, out
    from airsled.config import ConfigError, check_jobs, parse_seeds
    from airsled.experiments import outdir

    t0 = time.perf_counter()
    try:
        seed_list = parse_seeds(seeds) if seeds is not None else ()
    except ConfigError as exc:
        fail(f"--seeds: {exc}")
    check_jobs(jobs)
    from airsled.studies.generalize.study import GeneralizeError

    outdir.check_new(
        out_dir, output_kind(), overwrite
    )  # the output rule (README, "Output folders")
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
        GeneralizeOptions,
        plan_study,
        run_study,
        study_doc,
        write_results,
    )

    options = GeneralizeOptions(
        envs=tuple(env or ()),
        learners=tuple(learner or ()),
        seeds=tuple(seed_list),
        quick=quick,
        budget=budget,
        eval_every=eval_every,
        jobs=jobs,
        ray=ray,
    )
    try:
        plan = plan_study(options)
    except GeneralizeError as exc:
        fail(str(exc))

    from airsled.progress import progress_bar

    command = _command_line(out_dir, options, overwrite)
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
            f"airsled: {len(doc['diverged'])} run(s) diverged (non-finite returns); STUDY.md "
            "lists them",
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


def _command_line(out: Path, o: GeneralizeOptions, overwrite: bool) -> str:
    """The command that reruns this study into ``out`` (recorded in study.json, STUDY.md)."""
    args = ["airsled", "generalize", "--out", str(out)]
    args += [a for e in o.envs for a in ("--env", e)]
    args += [a for n in o.learners for a in ("--learner", n)]
    if o.seeds:
        args += ["--seeds", ",".join(map(str, o.seeds))]
    for flag, value in (("--budget", o.budget), ("--eval-every", o.eval_every)):
        if value is not None:
            args += [flag, str(value)]
    if o.jobs:
        args += ["--jobs", str(o.jobs)]
    if o.ray:
        args += ["--ray", o.ray]
    if o.quick:
        args.append("--quick")
    if overwrite:
        args.append("--overwrite")
    return shlex.join(args)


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
