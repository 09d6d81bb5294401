"""``airsled tune``: hyperparameter search with Optuna, from one laptop to many machines.

Mounted on the ``airsled`` app by one line in :func:`airsled.cli._mount_subcommands`. Optuna
(the ``tune`` extra) is imported only when the command runs.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

from airsled.cli_options import (
    AlgoOption,
    EpisodesOption,
    ModelOption,
    RigProfileOption,
    VariantOption,
)

MARKER = "tune.toml"  # marks a directory written by airsled tune


def _need_optuna() -> None:
    from airsled.cli_common import fail

    try:
        import optuna  # noqa: F401
    except ImportError:
        fail("airsled tune needs Optuna; install the tune extra: pip install 'airsled[tune]'")


def _check_out(out_dir: Path, overwrite: bool) -> bool:
    """True when ``out_dir`` is an existing tune directory to continue."""
    from airsled.cli_common import fail

    if not out_dir.exists():
        probe = out_dir.absolute().parent
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir() or not os.access(probe, os.W_OK):
            fail(f"cannot write into {probe}; choose a writable --out")
        return False
    if not (out_dir / MARKER).exists():
        fail(
            f"{out_dir} exists and is not an airsled tune directory; choose another --out "
            "(a tune directory is continued, anything else is never replaced)"
        )
    return not overwrite


def _fmt(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f}"


def _eta(p: Any, timeout: float | None) -> str:
    if p.target:
        left = (p.target - p.finished) * p.elapsed / max(p.finished, 1)
    elif timeout:
        left = max(0.0, timeout - p.elapsed)
    else:
        return "–"
    return f"{left:.0f} s"


def command_line(ctx: typer.Context) -> str:
    """The command as given (the options from the command line, in their long form)."""
    import shlex

    parts = ["airsled", ctx.info_name or "tune"]
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name)
        if source is None or source.name != "COMMANDLINE":
            continue
        value = ctx.params[p.name]
        opt = max(p.opts, key=len)
        if getattr(p, "is_flag", False) or isinstance(value, bool):
            secondary = getattr(p, "secondary_opts", [])
            if value:
                parts.append(opt)
            elif secondary:
                parts.append(max(secondary, key=len))
        elif isinstance(value, list | tuple):
            for v in value:
                parts += [opt, str(v)]
        else:
            parts += [opt, str(value)]
    return shlex.join(parts)


def tune_command(
    ctx: typer.Context,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Directory for the study file (embedded storage), best.toml and TUNING.md; "
            "an existing one continues.",
        ),
    ] = None,
    trials: Annotated[
        int | None, typer.Option(help="Trials this command runs (0: only write the report).")
    ] = None,
    timeout: Annotated[
        float | None, typer.Option(help="Stop starting trials after this many seconds.")
    ] = None,
    objective: Annotated[
        str, typer.Option(help="max-avg, final (mean of the last 5 tests), control or auc.")
    ] = "max-avg",
    aggregate: Annotated[
        str, typer.Option(help="Over a trial's seeds: median, mean or min.")
    ] = "median",
    across: Annotated[
        str, typer.Option(help="Over the variants of a trial: mean, min or median.")
    ] = "mean",
    space_file: Annotated[
        Path | None, typer.Option("--space", help="Search-space TOML (default: docs/tuning.md).")
    ] = None,
    study_name: Annotated[
        str, typer.Option("--study", help="Study name; the same name continues it.")
    ] = "airsled",
    storage: Annotated[
        str | None,
        typer.Option(
            help="postgresql://USER:PASSWORD@HOST/DB for many workers (default: a file in --out)."
        ),
    ] = None,
    jobs: Annotated[int, typer.Option(help="Trials at once on this machine (0 = all cores).")] = 0,
    parallel: Annotated[
        str,
        typer.Option(
            help="How --jobs trials run at once: threads, or worker processes (auto: processes "
            "with --storage, threads with the study file in --out)."
        ),
    ] = "auto",
    pruner: Annotated[str, typer.Option(help="median, halving or none.")] = "median",
    heldout_seeds: Annotated[
        str, typer.Option(help="Seeds of the held-out evaluation (never searched).")
    ] = "100-109",
    validate: Annotated[
        int,
        typer.Option(
            help="Re-score this many of the best trials, and the paper's settings, on "
            "--validation-seeds and report the best there (0: the best in-search trial)."
        ),
    ] = 5,
    validation_seeds: Annotated[
        str,
        typer.Option(help="Seeds that choose among the best trials (not searched, not held out)."),
    ] = "200-219",
    report: Annotated[
        bool, typer.Option(help="Write best.toml and TUNING.md (held-out evaluation) at the end.")
    ] = True,
    sampler_seed: Annotated[
        int | None, typer.Option(help="Seed of the TPE sampler (a new study).")
    ] = 0,
    algo: AlgoOption = None,
    variant: VariantOption = None,
    selection: Annotated[
        str | None,
        typer.Option(help="The paper's selection for the baseline: stochastic or deterministic."),
    ] = None,
    seeds: Annotated[str | None, typer.Option(help="Search seeds of every trial, e.g. 0-9.")] = (
        None
    ),
    episodes: EpisodesOption = None,
    model: ModelOption = None,
    alpha: Annotated[float | None, typer.Option(help="α of the baseline configuration.")] = None,
    config_file: Annotated[
        Path | None,
        typer.Option("--config", help="Baseline config TOML (as airsled train --config)."),
    ] = None,
    rig_profile: RigProfileOption = None,
    heartbeat: Annotated[
        int, typer.Option(help="Seconds between a running trial's heartbeats (--storage).")
    ] = 10,
    grace: Annotated[
        int,
        typer.Option(help="Seconds without a heartbeat before a trial is failed and retried."),
    ] = 30,
    tensorboard: Annotated[
        Path | None,
        typer.Option(
            help="Also log every trial's runs for TensorBoard here: one run per trial × algorithm "
            "× variant × seed (needs the tensorboard extra); watch with tensorboard --logdir DIR."
        ),
    ] = None,
    overwrite: Annotated[bool, typer.Option(help="Start the tune directory --out afresh.")] = False,
) -> None:
    """Search the learner's hyperparameters with Optuna; report the best on held-out seeds.

    The flags and --config set the baseline (the paper's settings by default), which is the
    first trial of a new study and the comparison of the held-out evaluation; --space sets what
    varies.
    """
    from airsled.cli import _build_config
    from airsled.cli_common import err, fail, out
    from airsled.config import ConfigError, atomic_write_text, parse_seeds

    t0 = time.perf_counter()
    _need_optuna()
    from airsled.tune import objective as obj
    from airsled.tune import report as rep
    from airsled.tune import study as st
    from airsled.tune import workers
    from airsled.tune.space import SpaceError, default_space, load_space

    if trials is not None and trials < 0:
        fail(f"--trials must be >= 0, got {trials}")
    if timeout is not None and not timeout > 0:
        fail(f"--timeout must be > 0 seconds, got {timeout}")
    if trials is None and timeout is None:
        fail("give --trials N and/or --timeout SECONDS")
    if jobs < 0:
        fail(f"--jobs must be >= 0 (0 = all cores), got {jobs}")
    if not 0 < heartbeat < grace:
        fail(f"need 0 < --heartbeat < --grace, got {heartbeat} and {grace}")
    if pruner not in st.PRUNERS:
        fail(f"unknown --pruner {pruner!r}; choose from {', '.join(st.PRUNERS)}")
    if parallel not in workers.PARALLEL:
        fail(f"unknown --parallel {parallel!r}; choose from {', '.join(workers.PARALLEL)}")
    if tensorboard is not None:
        from airsled.tensorboard import check_logdir

        check_logdir(tensorboard)  # before anything is written
    try:
        settings = obj.Settings(objective=objective, aggregate=aggregate, across=across)
    except ValueError as exc:
        fail(f"--{str(exc).split()[1]}: {exc}")
    if out_dir is None and (storage is None or report):
        fail(
            "--out DIR is required (the study file and the report go there; with --storage and "
            "--no-report a worker needs none)"
        )
    base = _build_config(
        config_file, algo, variant, selection, seeds, episodes, model, alpha, None, rig_profile
    )
    if base.loop != "compiled":
        fail("airsled tune trains in simulation only: drop loop = 'python' from --config")
    own = [a for a in base.algos if base.learner_params(a) is not None]
    if own:  # its parameters are not the [agent] ones the search space holds
        fail(
            f"airsled tune searches the [agent]/[scheme] parameters of the paper's learners; "
            f"{own[0]} has its own ([learner.{own[0]}]): tune a2c, a2c-lambda or ppo"
        )
    try:
        space = load_space(space_file, base) if space_file is not None else default_space(base)
    except SpaceError as exc:
        fail(str(exc))
    held = parse_seeds(heldout_seeds)
    common = sorted(set(held) & set(base.seeds))
    if common:
        fail(
            f"held-out seeds {common} are also search seeds; choose disjoint --seeds and "
            "--heldout-seeds"
        )
    if validate < 0:
        fail(f"--validate must be >= 0 (0: no validation), got {validate}")
    valid = parse_seeds(validation_seeds) if validate else ()
    for other, flag in ((base.seeds, "--seeds"), (held, "--heldout-seeds")):
        common = sorted(set(valid) & set(other))
        if common:
            fail(
                f"validation seeds {common} are also {flag}; choose disjoint --validation-seeds "
                f"and {flag}"
            )
    continuing = _check_out(out_dir, overwrite) if out_dir is not None else False
    if trials == 0 and storage is None and not continuing:
        fail(f"--trials 0 only reports an existing study, and {out_dir} holds none")

    n_jobs = jobs or os.cpu_count() or 1
    label = "embedded study file " + str(out_dir / st.JOURNAL) if storage is None else ""
    try:
        store = st.open_storage(storage, None, heartbeat, grace) if storage else None
    except st.StorageError as exc:
        fail(str(exc))
    if storage is not None:
        label = st.masked_url(storage)

    def make_out() -> None:  # from here on files are written
        if out_dir is not None:
            from airsled.experiments import rundir

            if out_dir.exists() and not continuing:
                rundir.remove_tree(out_dir)  # --overwrite of a tune directory
            out_dir.mkdir(parents=True, exist_ok=True)

    embedded = store is None
    if embedded:  # the study file lives in --out
        make_out()
        store = st.open_storage(None, out_dir)
    try:
        ts = st.open_study(
            study_name,
            store,
            base,
            space,
            settings,
            pruner=pruner,
            sampler_seed=sampler_seed,
            storage_label=label,
            create=trials != 0,
        )
    except st.StudyMismatch as exc:
        fail(str(exc))
    if not embedded:  # a shared study is checked before anything is written here
        make_out()
    command = command_line(ctx)
    found_by = command  # what ran the trials: a report-only rerun (--trials 0) keeps the earlier
    if out_dir is not None:
        import tomllib

        import tomli_w

        if trials == 0 and continuing:
            with contextlib.suppress(OSError, ValueError):
                found_by = tomllib.loads((out_dir / MARKER).read_text()).get("command") or command
        marker = {
            "study": study_name,
            "storage": label,
            "command": found_by,
            "settings": settings.to_dict(),
        }
        atomic_write_text(out_dir / MARKER, tomli_w.dumps(marker))

    stop = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():

        def on_sigint(signum: int, frame: Any) -> None:
            if stop.is_set():
                raise KeyboardInterrupt
            stop.set()

        previous = signal.signal(signal.SIGINT, on_sigint)
    counts: dict[str, int] = {}
    wall = 0.0
    source = None
    if workers.resolve(parallel, storage, n_jobs) == "processes":
        source = workers.StudySource(
            study_name,
            storage,
            out_dir if embedded else None,
            heartbeat,
            grace,
            base,
            space,
            settings,
            pruner,
            sampler_seed,
            label,
        )
    died = None
    with st.storage_errors_in_threads(stop) as lost:
        try:
            counts, wall = _run(ts, trials, timeout, n_jobs, stop, err, tensorboard, source)
        except obj.Stopped:
            pass
        except workers.WorkerFailed as exc:
            died = str(exc)
        except Exception as exc:
            if not st.is_storage_error(exc):
                raise
            lost.insert(0, exc)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)

    def end(message: str, code: int) -> NoReturn:
        err.print(f"airsled: {message}. Continue with: {command}", soft_wrap=True, markup=False)
        raise typer.Exit(code)

    if died is not None:
        end(f"error: {died}; the study keeps its finished trials", 1)
    if lost:
        end(
            f"storage error: lost {label} ({st.storage_error_reason(lost[0])}); the study keeps "
            "its finished trials, and the next worker fails and retries any trial this one left "
            "running",
            3,
        )
    if stop.is_set():
        end("stopped by Ctrl-C; the study keeps its finished trials", 130)
    done = ", ".join(f"{n} {k.lower()}" for k, n in counts.items() if n)
    if trials != 0:
        out.print(f"{sum(counts.values())} trials ({done or 'none'}) in {wall:.1f} s", markup=False)
    if report and out_dir is not None:
        if not st.finished_trials(ts.study):
            fail(f"study {study_name!r} has no complete trial to report yet; run trials first")
        steps = f"the held-out evaluation on seeds {heldout_seeds}"
        if validate:
            steps = (
                f"re-scoring the {validate} best trials and the paper's settings on seeds "
                f"{validation_seeds}, then {steps}"
            )
        err.print(f"report: {steps}", markup=False, highlight=False, soft_wrap=True)
        try:
            path = rep.write_report(
                ts,
                out_dir,
                heldout=held,
                jobs=n_jobs,
                command=found_by,
                wall_s=wall,
                reported_by=command if command != found_by else None,
                validate=validate,
                validation_seeds=valid,
            )
        except ConfigError as exc:
            fail(str(exc))
        except (ZeroDivisionError, FloatingPointError, OverflowError):
            fail(
                "the best configuration diverged on a held-out seed (its weights blew up); "
                f"{out_dir / 'best.toml'} is written, but prefer a more robust trial: rerun with "
                "more search seeds or --aggregate min"
            )
        out.print(f"best: {out_dir / 'best.toml'}", markup=False)
        out.print(f"wrote {path} in {time.perf_counter() - t0:.1f} s", markup=False)


def _run(
    ts: Any,
    trials: int | None,
    timeout: float | None,
    jobs: int,
    stop: threading.Event,
    err: Any,
    tensorboard: Path | None = None,
    source: Any = None,
) -> tuple[dict[str, int], float]:
    """Run the trials with progress on ``err``: in ``jobs`` threads of this process, or in
    ``jobs`` worker processes that reopen the study from ``source`` (a
    :class:`airsled.tune.workers.StudySource`)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from airsled.tune import study as st

    t0 = time.perf_counter()
    if trials == 0:
        return {}, 0.0
    if err.is_terminal:
        bar: Any = Progress(
            TextColumn("[bold]trials"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("best {task.fields[best]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=err,
        )
        task = bar.add_task("trials", total=trials, best="–")

        def on_trial(p: Any) -> None:
            bar.update(task, advance=1, best=_fmt(p.best))

    else:  # piped: one plain line per trial, no control characters
        bar = contextlib.nullcontext()

        def on_trial(p: Any) -> None:
            of = f"/{p.target}" if p.target else ""
            state = f"pruned ({p.diverged})" if p.diverged else p.state.lower()
            err.print(
                f"trial {p.number} {state} {_fmt(p.value)}; best {_fmt(p.best)} "
                f"(trial {p.best_number}); {p.finished}{of} done, ETA {_eta(p, timeout)}",
                markup=False,
                highlight=False,
                soft_wrap=True,
            )

    run = dict(
        n_trials=trials, timeout=timeout, jobs=jobs, on_trial=on_trial, stop=stop,
        tensorboard=tensorboard,
    )  # fmt: skip
    with bar:
        if source is not None:
            from airsled.tune.workers import optimize_processes

            counts = optimize_processes(source, **run)
        else:
            counts = st.optimize(ts, **run)
    return counts, time.perf_counter() - t0
