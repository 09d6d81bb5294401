"""What ``airsled train`` does, behind its options (:func:`train`): the run directory (new, or
replacing an old one only once the new run is complete, or continued with ``--resume`` after its
configuration, rig kind and checkpoints are checked), the grid run with its progress bars, live
view or TensorBoard logs, and the lines it prints when a run finishes, is interrupted, diverges
or cannot write. ``airsled.cli`` holds the command's options.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from airsled.cli_common import err, fail, out

if TYPE_CHECKING:
    from rich.progress import Progress

__all__ = [
    "TrainRequest",
    "TrainResult",
    "config_digest",
    "diverged_message",
    "learning_lines",
    "print_interrupted",
    "print_table",
    "rig_kind",
    "run_grid_with_progress",
    "train",
    "write_rig_timing",
]


@dataclass(frozen=True)
class TrainRequest:
    """One ``airsled train`` as its options give it (checked by the command)."""

    config: Any  # RunConfig (for --resume: read from the run directory)
    target: Path  # the run directory: --out, or --resume's
    command: str  # the command line, recorded in config.toml
    resume: bool = False
    overwrite: bool = False
    rig: str | None = None  # None or "sim": simulation; "serial:PORT": a physical rig
    jobs: int = 0
    checkpoint_every: int | None = None
    steps: bool | None = None  # --steps/--no-steps; None: on for a physical rig (step_logging)
    trajectories: bool = False  # the former name of --steps
    yes: bool = False
    tensorboard: Path | None = None
    live: bool = False


@dataclass
class TrainResult:
    """A finished ``train``: its metrics, the run directory, and the rig's verdict."""

    doc: dict[str, Any]
    target: Path
    seconds: float
    degraded: str | None = None  # a rig run whose missing or over-run steps passed the limit


def config_digest(config: Any) -> str:
    """The SHA-256 of everything in a run's configuration that its results depend on (the loop
    is left out: the compiled and the Python loop give the same episodes)."""
    doc = config.to_dict()
    doc.pop("loop", None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def rig_kind(spec: str | None) -> str:
    """``sim`` or ``serial`` (any physical rig of airsled.hardware.rigs): what a run ran on."""
    return "sim" if spec is None or spec == "sim" else "serial"


def _started_on(target: Path, owner: dict[str, Any] | None) -> str:
    """The rig kind a run directory was started on: its marker's, else (an earlier airsled)
    ``serial`` when it holds a rig's step timing."""
    if owner is not None and owner.get("rig") in ("sim", "serial"):
        return str(owner["rig"])
    return "serial" if any(target.glob("rig-*.json")) or any(target.glob("timing-*")) else "sim"


def check_resume(req: TrainRequest) -> dict[str, Any]:
    """Refuse a ``--resume`` whose configuration, rig kind or marker do not belong to the run;
    returns what every checkpoint must record (:func:`airsled.experiments.runner.execute`)."""
    from airsled.experiments import outdir

    target = req.target
    owner = outdir.read_owner(target)
    if owner is not None and owner["command"] != outdir.TRAIN.command:
        fail(f"{target} was written by {owner['command']}, not by airsled train; it has no run "
             "to resume")  # fmt: skip
    started = _started_on(target, owner)
    if started != rig_kind(req.rig):
        if started == "serial":
            fail(
                f"{target} was started on a physical rig; resume it there: airsled train "
                f"--resume {target} --rig serial:PORT (or start a new run in simulation)"
            )
        fail(
            f"{target} was trained in simulation; a rig cannot continue it: drop --rig, or start "
            "a new run on the rig with --out NEW"
        )
    digest = config_digest(req.config)
    if owner is None or "config_sha256" not in owner:
        err.print(
            f"airsled: warning: {target} was started by an earlier airsled: its configuration "
            "and checkpoints cannot be checked against each other",
            soft_wrap=True,
            markup=False,
        )
        return {}
    if owner["config_sha256"] != digest:
        fail(
            f"{target}/config.toml was changed after the run started (it no longer matches the "
            "configuration its checkpoints were made with); restore it, or start a new run with "
            f"airsled train --config {target / 'config.toml'} --out NEW"
        )
    return {"config_sha256": digest, "rig": started}


def step_logging(req: TrainRequest) -> bool:
    """Whether this train logs every step: the flag, else the resumed run's own setting (its
    DIR/steps), else on for a physical rig and off in simulation."""
    from airsled.experiments.steplog import STEPS_DIR

    if req.resume:
        logging = (req.target / STEPS_DIR).is_dir()
        if req.steps is False and logging:
            fail(
                f"{req.target} logs its steps ({req.target / STEPS_DIR}); resuming with "
                "--no-steps would leave the rest unlogged: drop --no-steps"
            )
        return logging or bool(req.steps or req.trajectories)
    if req.steps is not None:
        return req.steps
    return req.trajectories or rig_kind(req.rig) == "serial"


def _estimate(req: TrainRequest, n_jobs: int) -> Any:
    from airsled.experiments.runner import estimate

    size = estimate(req.config, physical=rig_kind(req.rig) == "serial", jobs=n_jobs,
                    steps=step_logging(req))  # fmt: skip
    if size.over_limits() and not req.yes:
        fail(
            f"this run would take {size.describe()} ({', '.join(size.over_limits())}); check "
            "--seeds and --episodes, or pass --yes to start it anyway"
        )
    return size


def _open_rig(spec: str | None, profile: Any) -> Any:
    if rig_kind(spec) == "sim":
        return None
    from airsled.hardware.rigs import open_rig
    from airsled.rig import RigError

    try:
        return open_rig(spec, profile)  # type: ignore[arg-type]
    except OSError as exc:  # a device error, not a file one
        raise RigError(f"{spec}: {exc.strerror or exc}") from None


def _say(line: str) -> None:
    err.print(f"airsled: {line}", soft_wrap=True, markup=False)


def _kept_message(kept: dict[str, int], n_episodes: int, n_runs: int, target: Path) -> str:
    """What the checkpoints of a stopped run hold, in words."""
    finished = sum(1 for n in kept.values() if n >= n_episodes)
    n = sum(kept.values())
    return (
        f"{n} completed episode{'s' * (n != 1)} ({len(kept)} of {n_runs} runs, {finished} of "
        f"them finished) are checkpointed in {target / 'checkpoints'}"
    )


def train(req: TrainRequest) -> TrainResult:
    """Run ``airsled train`` (or ``--resume``) as :class:`TrainRequest` says; the run directory
    follows the output rule of :mod:`airsled.experiments.outdir`."""
    from airsled.experiments import outdir
    from airsled.progress import warm_kernels

    t0 = time.perf_counter()
    config = req.config
    kind = rig_kind(req.rig)
    expect = check_resume(req) if req.resume else {}
    if kind == "serial":
        warm_kernels(config, err, loop="python")  # before the rig opens: its clock runs then
    n_jobs = req.jobs or os.cpu_count() or 1
    size = _estimate(req, n_jobs)
    digest = {"config_sha256": config_digest(config), "rig": kind}
    if req.resume:
        output = outdir.open_output(req.target, outdir.TRAIN, what="run directory to resume")
    else:
        output = outdir.new_output(
            req.target, outdir.TRAIN, overwrite=req.overwrite, meta=digest,
            hint=f"continue it with 'airsled train --resume {req.target}'",
        )  # fmt: skip
    try:
        result = _train_in(req, output, size, expect if req.resume else digest)
    finally:
        output.release()  # idempotent: every way out of _train_in has finished or kept it
    result.seconds = time.perf_counter() - t0
    return result


def _train_in(req: TrainRequest, output: Any, size: Any, meta: dict[str, Any]) -> TrainResult:
    """The run itself, into ``output.work``; every way out finishes, keeps or discards it."""
    from airsled import __version__
    from airsled.config import profile_warnings, save_config
    from airsled.experiments import rundir
    from airsled.experiments.runner import (
        STEP_LOG_NOTICE_BYTES,
        Diverged,
        Interrupted,
        WriteFailed,
    )

    config, work = req.config, output.work
    physical = None
    finished: dict[Any, Any] | None = None  # every run, once the grid is done
    try:
        if not req.resume:
            save_config(config, work / "config.toml", airsled_version=__version__,
                        command=req.command)  # fmt: skip
        physical = _open_rig(req.rig, config.rig)
        checkpoint_every = req.checkpoint_every
        if checkpoint_every is None:
            checkpoint_every = 1 if physical is not None else 0
        if output.created is not None and output.created != req.target.absolute():
            _say(f"created the missing folder(s) {output.created} for --out")
        # only once all can start: an error stays one line
        if size.over_limits() or size.seconds > 60 or size.step_log_bytes > STEP_LOG_NOTICE_BYTES:
            _say(f"estimate: {size.describe()}")
        for warning in profile_warnings(config.rig):
            _say(f"warning: {warning}")
        if physical is not None:
            physical.record_to(work)  # timing written per checkpoint: a kill keeps it
        try:
            runs = run_grid_with_progress(
                config, work, jobs=req.jobs or os.cpu_count() or 1, resume=req.resume,
                checkpoint_every=checkpoint_every, rig=physical, steps=step_logging(req),
                tensorboard=req.tensorboard, live=req.live, checkpoint_meta=meta,
            )  # fmt: skip
        finally:
            if physical is not None:
                physical.safe()
                write_rig_timing(physical, work)
        finished = runs
        doc = rundir.write_results(work, config, runs, steps=step_logging(req))
        for spec, run in runs.items():  # a model-based run that could not identify says so
            model = getattr(run, "model", None)
            for note in model.notes() if model is not None else ():
                _say(f"{spec.label}: {note}")
        degraded = None
        if physical is not None:
            from airsled.hardware.serial_rig import flag_run_quality

            degraded = flag_run_quality(physical, work)
    except Interrupted as exc:
        _stopped(req, output, exc)
    except Diverged as exc:
        _diverged(req, output, exc)
    except WriteFailed as exc:
        _write_failed(req, output, exc, exc.kept)
    except OSError as exc:  # the config, the results, a rig's timing
        done = None if finished is None else {spec.label: config.scheme.n_episodes
                                               for spec in finished}  # fmt: skip
        _write_failed(req, output, exc, done)
    except BaseException:  # a bug or a second Ctrl-C: keep what was checkpointed
        if req.resume or _checkpointed(work):
            output.keep()
        else:
            output.discard()
        raise
    finally:
        if physical is not None:
            physical.close()
    output.finish()
    return TrainResult(doc, req.target, 0.0, degraded)


def _checkpointed(work: Path) -> bool:
    return any((work / "checkpoints").glob("*.ckpt"))


def _stopped(req: TrainRequest, output: Any, exc: Any) -> None:
    """Ctrl-C or a rig fault: what was checkpointed stays (it is what --resume continues); an
    --overwrite run that stopped leaves the previous run as it was."""
    on_rig = rig_kind(req.rig) == "serial"
    motor = "Motor set safe; " if on_rig else ""
    if output.staged:
        output.discard()
        _say(
            f"stopped: {exc}. {motor}The previous run in {req.target} is as it was (--overwrite "
            "replaces it only with a finished run); nothing of this run was kept"
        )
        raise typer.Exit(3)
    output.keep()
    print_interrupted(exc, req.target, on_rig, req.rig)
    raise typer.Exit(3)


def _diverged(req: TrainRequest, output: Any, exc: Any) -> None:
    from airsled.experiments import rundir

    if exc.runs:
        rundir.write_results(output.work, req.config, exc.runs, diverged=exc.failures,
                             steps=step_logging(req))  # fmt: skip
        output.finish()
    elif req.resume:
        output.keep()
    else:
        output.discard()
    fail(diverged_message(exc, req.config, req.target))


def _write_failed(
    req: TrainRequest, output: Any, exc: OSError, kept: dict[str, int] | None
) -> None:
    """A write failed (a full disk): the checkpoints stay, and the message says what they
    hold; a run replacing another leaves the old one as it was. ``kept``: the episodes each
    run has checkpointed (None: not known, the write came before the grid ran)."""
    name = exc.filename or req.target
    why = f"{name}: cannot write ({exc.strerror or exc})"
    if output.staged:
        output.discard()
        fail(f"{why}; the previous run in {req.target} is as it was, nothing of this run was kept")
    n_runs = len(grid_of(req.config))
    if kept:
        kept_text = _kept_message(kept, req.config.scheme.n_episodes, n_runs, req.target)
    elif req.resume and _checkpointed(output.work):
        kept_text = f"the checkpoints in {req.target / 'checkpoints'} are as they were"
    else:
        kept_text = ""
    if not kept_text and not req.resume:
        output.discard()
        fail(f"{why}; no checkpoint could be written, so nothing was kept")
    output.keep()
    fail(
        f"{why}; {kept_text or 'the run directory is as it was'}: free some space, then "
        f"continue with airsled train --resume {req.target}"
        + (f" --rig {req.rig}" if rig_kind(req.rig) == "serial" else "")
    )


def grid_of(config: Any) -> list[Any]:
    from airsled.experiments.runner import grid

    return grid(config)


def _progress(disable: bool = False) -> Progress:
    """The shared progress bar on stderr (airsled.progress.progress_bar; off when piped)."""
    from airsled.progress import progress_bar

    return progress_bar(err, disable=disable)


def run_grid_with_progress(
    config: Any,
    out_dir: Path | None,
    *,
    jobs: int,
    resume: bool,
    checkpoint_every: int,
    rig: Any = None,
    trajectories: bool = False,
    steps: bool = False,
    description: str = "",
    tensorboard: Path | None = None,
    live: bool = False,
    checkpoint_meta: dict[str, Any] | None = None,
) -> dict:
    """Execute a grid with two progress bars (runs, episodes); returns the finished runs.

    ``tensorboard``: a folder checked by :func:`airsled.tensorboard.check_logdir`; each run's
    episodes (and, on a rig, its step timing) go there as TensorBoard event files.
    ``live``: on a rig, the full-terminal live view (:mod:`airsled.hardware.live`) instead of
    the bars. ``steps``: log every step in ``out_dir/steps`` (:mod:`airsled.experiments.steplog`).
    """
    import contextlib

    from airsled.experiments.runner import execute, grid
    from airsled.progress import warm_kernels

    specs = grid(config)
    n_ep = config.scheme.n_episodes
    warm_kernels(config, err, loop="python" if rig is not None else None)
    view: Any = contextlib.nullcontext()
    tracker = None
    if live and rig is not None:
        from airsled.hardware.live import GridTracker, LiveRig, LiveView

        info = rig.info() if hasattr(rig, "info") else {}
        view = LiveView(
            profile=rig.profile,
            scheme=config.scheme,
            title=f"airsled train · {out_dir}",
            device=f"{info.get('port', '')} {info.get('device', '')} "
            f"firmware {info.get('firmware_version', '?')}".strip(),
        )
        rig = LiveRig(rig, view)
        tracker = GridTracker(view, specs, config.scheme, rig, resume=resume)
    board = None
    if tensorboard is not None:
        from airsled.tensorboard import GridLogger

        board = GridLogger(tensorboard, config)
    timing = getattr(rig, "timing", None)
    seen = [len(timing) if timing is not None else 0]  # the rig's steps logged so far
    with view, _progress(disable=tracker is not None) as progress:
        runs_task = progress.add_task(f"{description}runs", total=len(specs))
        ep_task = progress.add_task(f"{description}episodes", total=len(specs) * n_ep)

        def on_episode(spec: Any, rec: Any) -> None:
            progress.advance(ep_task)
            if rec.episode == n_ep - 1:
                progress.advance(runs_task)
            if tracker is not None:
                tracker.on_episode(spec, rec)
            if board is not None:
                steps = None
                if timing is not None:
                    steps = timing.records[seen[0] :]
                    seen[0] = len(timing.records)
                board.episode(spec, rec, steps)

        try:
            runs = execute(
                config,
                out_dir,
                jobs=jobs,
                checkpoint_every=checkpoint_every,
                resume=resume,
                rig=rig,
                record_trajectories=trajectories,
                on_episode=on_episode,
                checkpoint_meta=checkpoint_meta,
                steps=steps,
            )
        finally:
            if board is not None:
                board.close()
        progress.update(runs_task, completed=len(specs))
        progress.update(ep_task, completed=len(specs) * n_ep)
    return runs


def print_interrupted(exc: Any, target: Path, on_rig: bool, rig: str | None) -> None:
    """Say truthfully what an interrupted run kept."""
    if exc.kept:
        what = _kept_message(exc.kept, exc.n_episodes, exc.n_runs, target)
    else:
        what = f"no episode was completed, so nothing was checkpointed in {target}"
    motor = "Motor set safe; " if on_rig else ""
    resume_rig = f" --rig {rig}" if on_rig else ""
    _say(f"stopped: {exc}. {motor}{what}. Resume with: airsled train --resume {target}{resume_rig}")


def diverged_message(exc: Any, config: Any, target: Path) -> str:
    runs = ", ".join(f"{f.label} at episode {f.episode} ({f.what})" for f in exc.failures)
    kept = (
        f"the other {len(exc.runs)} runs' results are in {target} (metrics.json lists the "
        "diverged runs)"
        if exc.runs
        else "no run finished, so nothing was kept"
    )
    return (
        f"{len(exc.failures)} run(s) diverged: {runs}; lower the learning rate (alpha = "
        f"{config.agent.alpha:g}) or check the [agent] and [rig] numbers; {kept}"
    )


def write_rig_timing(rig: Any, target: Path) -> None:
    """A physical rig's step timing (period, jitter, over-runs, compute) and its identity."""
    if rig.timing.recorder is None:
        rig.record_to(target)
    rig.timing.recorder.finish(rig.timing)  # the session's parts become timing-STAMP.parquet
    s = rig.timing.summary()
    if s["steps"]:
        err.print(
            f"rig timing: {s['steps']} steps, compute p99 {1e3 * s['compute_p99_s']:.2f} ms, "
            + (
                "stepped device (no deadline), "
                if getattr(rig, "stepped", False)
                else f"|jitter| p99 {1e3 * s['abs_jitter_p99_s']:.2f} ms, "
            )
            + f"over-runs {s['overruns']}, "
            f"missing {s['missing_steps']}",
            soft_wrap=True,
            markup=False,
        )


def print_table(doc: dict, paper: bool = False) -> None:
    from airsled import metrics

    rows = metrics.table2(doc["variants"])
    out.print(metrics.format_table2(rows, paper=metrics.PAPER_TABLE2 if paper else None))
    out.print(metrics.TABLE2_LEGEND, soft_wrap=True, markup=False)
    out.print(learning_lines(doc["variants"]))


def learning_lines(variants: dict) -> str:
    """Whether each variant learned: its mean test return (over seeds) untrained, at test
    episode 0, and at the end, the mean of the last tests (metrics' ``final_k``)."""
    from airsled.metrics import variant_label

    lines = ["Test return (mean over seeds): untrained (episode 0) -> final (last tests)"]
    width = max(len(variant_label(a, v)) for a, vs in variants.items() for v in vs)
    for algo, vs in variants.items():
        for variant, m in vs.items():
            first, final = m["mean"][0], m["final_mean"]
            lines.append(
                f"  {variant_label(algo, variant).ljust(width)}  {first:8.2f} -> {final:8.2f}"
                f"  ({final - first:+.2f})"
            )
    return "\n".join(lines)
