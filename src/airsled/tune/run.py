"""What ``airsled tune`` does, behind its options (:mod:`airsled.tune.cli`): check the flags,
open the study (the embedded journal in ``--out``, or ``--storage``), run the trials in threads
or worker processes with their progress, and write the held-out report.

``--out`` follows the output rule of :mod:`airsled.experiments.outdir`. Optuna (the ``tune``
extra) is imported only when the command runs.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any, NoReturn

import typer

from airsled.cli_options import build_config

__all__ = ["MARKER", "tune"]

MARKER = "tune.toml"  # marks a directory written by airsled tune


def _need_optuna() -> None:
    from airsled.cli_common import fail

    try:
        import optuna  # noqa: F401
    except ImportError:
        fail("airsled tune needs Optuna; install the tune extra: pip install 'airsled[tune]'")


def _check_out(out_dir: Path, overwrite: bool) -> tuple[bool, bool]:
    """``(continuing, replacing)``: whether ``out_dir`` is an existing tune directory to
    continue, or one that ``--overwrite`` replaces; else the output rule of
    :mod:`airsled.experiments.outdir` (a new folder, or ``--overwrite`` of one tune wrote).
    What a killed command left beside it is tidied first (:func:`outdir.recover`)."""
    from airsled.cli_common import fail
    from airsled.experiments import outdir

    outdir.recover(out_dir, outdir.TUNE.command)
    if out_dir.is_dir() and not overwrite:
        if not (out_dir / MARKER).exists():
            fail(
                f"{out_dir} exists and is not an airsled tune directory; choose another --out "
                "(a tune directory is continued, anything else is never replaced)"
            )
        return True, False
    return False, outdir.check_new(out_dir, outdir.TUNE, overwrite)


def _shown(path: Any, work: Path, out_dir: Path) -> Any:
    """``path`` as the user knows it: inside ``--out``, not inside its staging folder."""
    try:
        return out_dir / Path(path).relative_to(work)
    except (TypeError, ValueError):
        return path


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


def tune(
    command: str,
    *,
    out_dir: Any,
    trials: Any,
    timeout: Any,
    objective: Any,
    aggregate: Any,
    across: Any,
    space_file: Any,
    study_name: Any,
    storage: Any,
    jobs: Any,
    parallel: Any,
    pruner: Any,
    heldout_seeds: Any,
    validate: Any,
    validation_seeds: Any,
    report: Any,
    sampler_seed: Any,
    algo: Any,
    variant: Any,
    selection: Any,
    seeds: Any,
    episodes: Any,
    model: Any,
    alpha: Any,
    config_file: Any,
    rig_profile: Any,
    heartbeat: Any,
    grace: Any,
    tensorboard: Any,
    overwrite: Any,
) -> None:
    """Run ``airsled tune`` as its options say (:func:`airsled.tune.cli.tune_command`);
    ``command``: the command line as given (its password masked), recorded with the study."""
    from airsled.cli_common import err, fail, out
    from airsled.config import ConfigError, atomic_write_text, check_jobs, parse_seeds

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
    check_jobs(jobs)
    if sampler_seed is not None and not 0 <= sampler_seed < 2**32:
        fail(f"--sampler-seed must be in 0 … 2^32 - 1 (NumPy's seeds), got {sampler_seed}")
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
    base = build_config(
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
    continuing, staged = _check_out(out_dir, overwrite) if out_dir is not None else (False, False)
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
    embedded = store is None

    # --out under the output rule (airsled.experiments.outdir): locked while this command runs;
    # an --overwrite'n tune directory (``staged``) is built beside it (.DIR.partial) and takes
    # its place only once this command has finished (output.finish); any other end leaves the
    # old one as it was (cli.main settles it), and the next command removes what a killed one
    # left beside it
    output = None
    work: Path | None = None  # where this command writes: --out, or its staging folder

    def make_out() -> Path | None:  # from here on files are written
        nonlocal output
        if out_dir is None:
            return None
        from airsled.experiments import outdir

        if continuing:
            output = outdir.open_output(out_dir, outdir.TUNE)
        else:
            output = outdir.new_output(out_dir, outdir.TUNE, overwrite=overwrite)
        return output.work

    def hide(text: str) -> str:
        return st.redact(text, storage)

    def disk_full(exc: OSError) -> str:
        where = out_dir / st.JOURNAL if embedded and out_dir is not None else exc.filename
        return f"cannot write {where}: {st.disk_reason(exc)}"

    def notice(message: str) -> None:  # a study file that was repaired
        err.print(f"airsled: {message}", markup=False, highlight=False, soft_wrap=True)

    # the study file of a staged --overwrite goes with its folder: nothing of it is kept
    keeps = (
        "the new study is discarded"
        if staged and embedded
        else "the study keeps its finished trials"
    )
    if embedded:  # the study file lives in --out
        work = make_out()
        try:
            store = st.open_storage(None, work, notice=notice)
        except st.JournalCorrupt as exc:
            fail(str(exc))
        except OSError as exc:
            fail(f"{disk_full(exc)}; free some space and run the command again")
    seed = sampler_seed if sampler_seed is not None else st.draw_sampler_seed()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")
    try:
        ts = st.open_study(
            study_name,
            store,
            base,
            space,
            settings,
            pruner=pruner,
            sampler_seed=seed,
            storage_label=label,
            create=trials != 0,
        )
        same = st.record_command(ts, seed, command, started) if trials != 0 else []
    except st.StudyMismatch as exc:
        fail(hide(str(exc)))
    except Exception as exc:
        full = st.disk_error(exc)
        if full is None:
            raise
        fail(f"{disk_full(full)}; {keeps} (free some space)")
    if trials != 0:
        how = "given" if sampler_seed is not None else "drawn for this command"
        note = (
            f"; the same as {len(same)} earlier command(s) on this study, so their random "
            "start-up trials repeat"
            if same
            else ""
        )
        err.print(
            f"tune: sampler seed {seed} ({how}; --sampler-seed {seed} repeats it){note}",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
    if not embedded:  # a shared study is checked before anything is written here
        work = make_out()
    found_by = command  # what ran the trials: a report-only rerun (--trials 0) keeps the
    found_seed: int | None = seed if trials != 0 else None  # earlier command and its seed
    if work is not None:
        import tomllib

        import tomli_w

        if trials == 0 and continuing:
            with contextlib.suppress(OSError, ValueError):
                previous_marker = tomllib.loads((work / MARKER).read_text())
                found_by = previous_marker.get("command") or command
                found_seed = previous_marker.get("sampler_seed")
        marker = {
            "study": study_name,
            "storage": label,
            "command": found_by,
            "settings": settings.to_dict(),
        }
        if found_seed is not None:
            marker["sampler_seed"] = found_seed
        atomic_write_text(work / MARKER, hide(tomli_w.dumps(marker)))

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
            work if embedded else None,
            heartbeat,
            grace,
            base,
            space,
            settings,
            pruner,
            seed,
            label,
        )
    died = None
    disk: OSError | None = None
    with st.storage_errors_in_threads(stop) as lost:
        try:
            counts, wall = _run(ts, trials, timeout, n_jobs, stop, err, tensorboard, source)
        except obj.Stopped:
            pass
        except workers.WorkerFailed as exc:
            died = str(exc)
        except Exception as exc:
            disk = st.disk_error(exc)
            if disk is None:
                if not st.is_storage_error(exc):
                    raise
                lost.insert(0, exc)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
    if disk is None and embedded:  # a full disk seen by a trial that another one outran
        disk = getattr(store._backend, "error", None)

    def end(message: str, code: int) -> NoReturn:
        then = f"Continue with: {command}"
        if storage is not None and st.masked_url(storage) != storage:
            then += " (the password of --storage in place of ***, or in PGPASSWORD)"
        if staged:
            if output is not None:
                output.discard()  # the old study stays in --out as it was
            then = (
                f"{out_dir} keeps the old study as it was (--overwrite replaces it only "
                f"once the new one is complete). Start again with: {command}"
            )
        err.print(hide(f"airsled: {message}. {then}"), soft_wrap=True, markup=False)
        raise typer.Exit(code)

    if disk is not None:
        end(f"{disk_full(disk)}; {keeps}; free some space", 2)
    if died is not None:
        end(f"error: {died}; {keeps}", 1)
    if lost:
        end(
            f"storage error: lost {label} ({st.storage_error_reason(lost[0])}); {keeps}, "
            "and the next worker fails and retries any trial this one left running",
            3,
        )
    if stop.is_set():
        end(f"stopped by Ctrl-C; {keeps}", 130)
    done = ", ".join(f"{n} {k.lower()}" for k, n in counts.items() if n)
    if trials != 0:
        out.print(f"{sum(counts.values())} trials ({done or 'none'}) in {wall:.1f} s", markup=False)
    if report and work is not None and out_dir is not None:
        if not st.finished_trials(ts.study):
            every = ts.study.get_trials(deepcopy=False)
            diverged = sum(1 for t in every if t.user_attrs.get("diverged"))
            why = f" ({diverged} of its {len(every)} trials diverged)" if diverged else ""
            fail(
                f"study {study_name!r} has no complete trial to report yet{why}; run trials "
                "first" + (", with a narrower --space" if diverged else "")
            )
        steps = f"the held-out evaluation on seeds {heldout_seeds}"
        if validate:
            steps = (
                f"re-scoring the {validate} best trials and the paper's settings on seeds "
                f"{validation_seeds}, then {steps}"
            )
        err.print(f"report: {steps}", markup=False, highlight=False, soft_wrap=True)
        kept = f"; {out_dir} keeps the old study as it was" if staged else ""
        try:
            path = rep.write_report(
                ts,
                work,
                heldout=held,
                jobs=n_jobs,
                command=found_by,
                wall_s=wall,
                reported_by=command if command != found_by else None,
                validate=validate,
                validation_seeds=valid,
                storage_url=storage,
            )
        except ConfigError as exc:
            fail(hide(str(exc)))
        except rep.HeldoutDiverged as exc:
            fail(f"{exc}{kept}")
        except (ZeroDivisionError, FloatingPointError, OverflowError):
            fail(
                "the best configuration diverged on a held-out seed (its weights blew up); "
                "TUNING.md is not written: prefer a more robust trial, rerun with more "
                f"search seeds or --aggregate min{kept}"
            )
        except OSError as exc:
            then = "free some space, then report with --trials 0"
            if staged:
                then = f"{keeps}, and {out_dir} keeps the old study as it was"
            fail(
                f"cannot write the report: {_shown(exc.filename, work, out_dir)}: "
                f"{st.disk_reason(exc)}; {then}"
            )
        if output is not None:
            output.finish()  # the marker, then (--overwrite) the swap into place
        out.print(f"best: {out_dir / 'best.toml'}", markup=False, soft_wrap=True)
        took = time.perf_counter() - t0
        out.print(f"wrote {out_dir / path.name} in {took:.1f} s", markup=False, soft_wrap=True)
        return
    if output is not None:
        output.finish()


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
            best = (
                "none yet" if p.best_number is None else f"{_fmt(p.best)} (trial {p.best_number})"
            )
            err.print(
                f"trial {p.number} {state} {_fmt(p.value)}; best {best}; "
                f"{p.finished}{of} done, ETA {_eta(p, timeout)}",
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
