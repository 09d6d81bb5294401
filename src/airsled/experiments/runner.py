"""Grids of runs (algorithms × variants × seeds) with parallel seeds, checkpoints and resume.

Each run owns its random streams, so a run gives the same episodes alone, in a thread pool
beside others, or through the Python-driven loop. The compiled episode kernels release the GIL,
so a thread pool runs seeds on all cores without copying anything between processes.

A physical rig is one device: its runs go one after another on the same rig, step by step, with
a checkpoint after every episode.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from collections.abc import Callable
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airsled.config import RunConfig
from airsled.experiments.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from airsled.io import make_folder
from airsled.rig import Rig, RigError, SimulatedRig
from airsled.scheme import EpisodeAborted, EpisodeRecord, Run


class Interrupted(RuntimeError):
    """The grid stopped early (Ctrl-C or a rig fault); checkpoints hold what was completed.

    ``kept`` maps each run's label to the number of its episodes that are in its checkpoint on
    disk now (runs with none are absent), so a caller can say truthfully what was kept.
    """

    def __init__(
        self,
        reason: str,
        kept: dict[str, int] | None = None,
        n_episodes: int = 0,
        n_runs: int = 0,
    ):
        super().__init__(reason)
        self.kept: dict[str, int] = dict(kept or {})
        self.n_episodes = n_episodes
        self.n_runs = n_runs


class WriteFailed(OSError):
    """A file of the grid could not be written (a full disk); ``kept`` as for
    :class:`Interrupted`: what the checkpoints on disk hold, so that nothing is said lost that
    was kept."""

    def __init__(self, exc: OSError, kept: dict[str, int], n_episodes: int, n_runs: int):
        super().__init__(exc.errno, exc.strerror or str(exc), exc.filename)
        self.kept = dict(kept)
        self.n_episodes = n_episodes
        self.n_runs = n_runs


@dataclass(frozen=True)
class Divergence:
    """One run whose return or weights stopped being finite."""

    label: str
    seed: int
    episode: int
    what: str

    def to_dict(self) -> dict[str, Any]:
        return {"run": self.label, "seed": self.seed, "episode": self.episode, "what": self.what}


class Diverged(RuntimeError):
    """Some runs diverged (non-finite return or weights): each was stopped at that episode, the
    others ran to the end. ``runs`` holds the finished runs, ``failures`` the diverged ones."""

    def __init__(self, failures: list[Divergence], runs: dict[RunSpec, Run]):
        first = failures[0]
        more = f" (and {len(failures) - 1} more runs)" if len(failures) > 1 else ""
        super().__init__(
            f"run {first.label} diverged at episode {first.episode}: {first.what}{more}"
        )
        self.failures = failures
        self.runs = runs


def check_finite(run: Run, rec: EpisodeRecord) -> str:
    """Why ``run`` has diverged after the episode ``rec`` ('' when it has not).

    Called once per episode, outside the compiled kernels: 192 weights and one return. Measured
    15 us against 2.1 ms for a 400-step A2C episode (0.7 %, on the busy 2-core machine; the
    command is in docs/performance.md, hardware tests on a busy machine).
    """
    if not math.isfinite(rec.ret):
        return f"its return is {rec.ret!r}"
    for name, weights in run.learner.weights().items():
        if not np.isfinite(weights).all():
            return f"its weights {name} are not finite"
    return ""


@dataclass(frozen=True)
class RunSpec:
    algo: str
    variant: str
    seed: int

    @property
    def label(self) -> str:
        return f"{self.algo}-{self.variant}-seed{self.seed}"


def grid(config: RunConfig) -> list[RunSpec]:
    return [RunSpec(a, v, s) for a in config.algos for v in config.variants for s in config.seeds]


def checkpoint_path(out: Path, spec: RunSpec) -> Path:
    return out / "checkpoints" / f"{spec.label}.ckpt"


def make_run(
    config: RunConfig, spec: RunSpec, rig: Rig | None = None, record_trajectories: bool = False
) -> Run:
    return Run(
        spec.algo,
        spec.variant,
        config.selection,
        spec.seed,
        agent=config.agent,
        scheme=config.scheme,
        profile=config.rig,
        rig=rig,
        loop=config.loop,
        record_trajectories=record_trajectories,
        learner_params=config.learner_params(spec.algo),
    )


def _true_state(rig: Rig) -> tuple[float, float]:
    """A simulated rig's true (x, v) now; NaN for a rig that cannot know it."""
    if isinstance(rig, SimulatedRig):
        return rig.true_state()
    return math.nan, math.nan


class _Stop:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.reason = ""

    def __call__(self) -> bool:
        return self.event.is_set()

    def set(self, reason: str) -> None:
        if not self.event.is_set():
            self.reason = reason
            self.event.set()


def execute(
    config: RunConfig,
    out: Path | None = None,
    *,
    jobs: int = 1,
    checkpoint_every: int = 0,
    resume: bool = False,
    rig: Rig | None = None,
    record_trajectories: bool = False,
    on_episode: Callable[[RunSpec, EpisodeRecord], None] | None = None,
    checkpoint_meta: dict[str, Any] | None = None,
    steps: bool = False,
) -> dict[RunSpec, Run]:
    """Run every (algo, variant, seed) of ``config``; returns the finished runs.

    ``out``: the run directory for checkpoints (``out/checkpoints``); every finished run is
    checkpointed there, and with ``checkpoint_every = k > 0`` also after every k-th episode.
    ``resume``: continue from the checkpoints already in ``out``. ``rig``: a physical rig (runs
    go one at a time on it). Raises :class:`Interrupted` after Ctrl-C or a :class:`RigError`,
    with the motor made safe and the completed episodes checkpointed, and :class:`WriteFailed`
    when a checkpoint cannot be written.
    ``checkpoint_meta``: what every checkpoint records of the run beside its label (``train``:
    the configuration's digest and the rig kind); on ``resume`` each checkpoint must carry the
    same values, else it belongs to another run and is refused. ``steps``: log every
    completed episode's steps in ``out/steps`` (:mod:`airsled.experiments.steplog`; with
    ``resume``, each run's log is first cut back to its checkpoint).
    """
    specs = grid(config)
    stop = _Stop()
    runs: dict[RunSpec, Run] = {}
    kept: dict[str, int] = {}  # label -> episodes in its checkpoint on disk
    failures: list[Divergence] = []
    if out is not None:
        make_folder(out / "checkpoints")

    # Verify every checkpoint before anything runs: a bad one stops the resume untouched.
    saved: dict[RunSpec, dict[str, Any]] = {}
    if resume and out is not None:
        for spec in specs:
            path = checkpoint_path(out, spec)
            if path.exists():
                state, meta = load_checkpoint(path)
                if meta.get("label") != spec.label:
                    raise CheckpointError(
                        f"{path}: belongs to run {meta.get('label')!r}, not {spec.label!r}"
                    )
                for key, value in (checkpoint_meta or {}).items():
                    if meta.get(key) != value:
                        what = (
                            "was made with another configuration than this run's config.toml"
                            if key == "config_sha256"
                            else f"has {key} {meta.get(key)!r}, this run {value!r}"
                        )
                        raise CheckpointError(
                            f"{path}: belongs to another run (it {what}); it was left as is: "
                            "remove it to run that seed again from the start"
                        )
                try:  # arrays of the wrong shape or a malformed record: refused before any run
                    make_run(config, spec).set_state(state)
                except (ValueError, KeyError, TypeError, IndexError) as exc:
                    raise CheckpointError(
                        f"{path}: does not fit this run's settings ({exc}); it was left as is"
                    ) from None
                saved[spec] = state
                kept[spec.label] = int(state["episode"])
    log = None
    if steps and out is not None:
        from airsled.experiments.steplog import StepLog

        log = StepLog(out, [spec.label for spec in specs], kept, resume)

    def checkpoint(spec: RunSpec, run: Run) -> None:
        if out is None or run.episode == 0 or kept.get(spec.label) == run.episode:
            return
        if log is not None:
            log.sync(spec)  # the steps on the disk before the checkpoint that counts them
        meta = {"label": spec.label, **(checkpoint_meta or {})}
        save_checkpoint(checkpoint_path(out, spec), run.get_state(), meta)
        kept[spec.label] = run.episode
        if rig is not None and hasattr(rig, "rearm"):
            rig.rearm()  # the checkpoint's pause is not a control-loop over-run

    def one(spec: RunSpec) -> Run | None:
        run = make_run(config, spec, rig=rig, record_trajectories=record_trajectories or steps)
        # Only a physical rig is stopped inside an episode (the motor must stop now); a simulated
        # episode runs to its end, so that Ctrl-C can checkpoint every completed episode.
        if rig is not None:
            run.should_stop = stop
        if spec in saved:
            run.set_state(saved[spec])
        while not run.done:
            if stop():
                checkpoint(spec, run)  # the episodes completed so far, whatever checkpoint_every
                raise Interrupted(stop.reason)
            true_start = _true_state(run.rig)
            try:
                rec = run.run_episode()
            except EpisodeAborted:
                raise Interrupted(stop.reason) from None
            why = check_finite(run, rec)
            if why:
                failures.append(Divergence(spec.label, spec.seed, rec.episode, why))
                return None  # this run stops here; the other runs go on
            if log is not None:
                log.append(spec, rec, true_start)
                if not record_trajectories:
                    rec.trajectory = None  # on disk now: memory stays flat over a long run
            if on_episode is not None:
                on_episode(spec, rec)
            if run.done or (checkpoint_every and run.episode % checkpoint_every == 0):
                checkpoint(spec, run)
        runs[spec] = run
        return run

    def fault(reason: str) -> None:
        stop.set(reason)
        if rig is not None:
            # the rig may be gone already; then the device's own failsafe stops the motor
            with contextlib.suppress(Exception):
                rig.safe()

    # Ctrl-C sets the stop flag, which the step loop polls (a physical rig: within one step) and
    # the episode loop checks between episodes: the run then stops at a known point, never in a
    # finaliser or halfway through a checkpoint write. A second Ctrl-C interrupts at once.
    previous = None
    if threading.current_thread() is threading.main_thread():

        def on_sigint(signum: int, frame: Any) -> None:
            if stop():
                raise KeyboardInterrupt
            stop.set("interrupted by Ctrl-C")

        previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        if rig is not None or jobs <= 1:
            for spec in specs:
                one(spec)
        else:
            with ThreadPoolExecutor(max_workers=jobs) as pool:
                futures = [pool.submit(one, spec) for spec in specs]
                try:
                    done, _ = wait(futures, return_when=FIRST_EXCEPTION)
                    for f in done:
                        f.result()
                except BaseException:
                    stop.set(stop.reason or "interrupted")
                    for f in futures:
                        f.cancel()
                    raise
    except KeyboardInterrupt:
        fault("interrupted by Ctrl-C")
        raise Interrupted(stop.reason, kept, config.scheme.n_episodes, len(specs)) from None
    except RigError as exc:
        fault(str(exc))
        raise Interrupted(str(exc), kept, config.scheme.n_episodes, len(specs)) from None
    except Interrupted as exc:
        fault(stop.reason or "interrupted")
        raise Interrupted(str(exc), kept, config.scheme.n_episodes, len(specs)) from None
    except OSError as exc:
        if type(exc).__module__.split(".")[0] == "serial":  # pyserial's errors are OSErrors
            fault(str(exc))
            raise Interrupted(str(exc), kept, config.scheme.n_episodes, len(specs)) from None
        fault(f"cannot write {exc.filename or 'a checkpoint'}")  # a full disk, most likely
        raise WriteFailed(exc, kept, config.scheme.n_episodes, len(specs)) from None
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        if log is not None:
            log.close()
    finished = {spec: runs[spec] for spec in specs if spec in runs}
    if failures:
        order = {s.label: i for i, s in enumerate(specs)}
        raise Diverged(sorted(failures, key=lambda f: order[f.label]), finished)
    return finished


# ------------------------------------------------------------------------ size estimate
#: A run whose estimate passes one of these limits is refused unless the user confirms it
#: (``airsled train --yes``): a typo such as ``--seeds 0-100000`` must not fill a disk.
LIMIT_DISK_BYTES = 2 * 1024**3
LIMIT_MEMORY_BYTES = 4 * 1024**3
LIMIT_SECONDS = 12 * 3600.0
#: Steps per second assumed for the time estimate (docs/performance.md measured 0.5-1.5 M for
#: the compiled loop on one core, about 27 000 for the Python-driven one); a physical rig runs
#: in real time, one step per ``dt``.
COMPILED_STEPS_PER_S = 1_000_000.0
PYTHON_STEPS_PER_S = 25_000.0
_RECORD_BYTES_DISK = 240  # one episode record in a checkpoint (JSON), measured
_RECORD_BYTES_MEMORY = 1_200  # an EpisodeRecord plus its row in the results table, about
_STEP_BYTES = 72  # one trajectory step held in memory: nine float64 (scheme.TRAJECTORY_COLUMNS)
#: seconds one exploration episode's identification and plan take on a simulated model-based
#: run (plan, Dyna; docs/model_based.md measured 1-7 s on a busy 2-core machine): the fits of
#: several runs share the cores badly, so they are counted one after another
MODEL_SECONDS_PER_EXPLORATION = 5.0
#: step logs larger than this are announced before the run starts, whatever its time
STEP_LOG_NOTICE_BYTES = 100 * 1024**2


@dataclass(frozen=True)
class Estimate:
    """What a grid will cost before it starts: steps, disk, memory and wall time (about)."""

    runs: int
    steps: int
    disk_bytes: float
    memory_bytes: float
    seconds: float
    step_log_bytes: float = 0.0  # of disk_bytes: the step logs (DIR/steps, steps.parquet)

    def over_limits(self) -> list[str]:
        """The limits this estimate passes, as phrases ('' when none)."""
        over = []
        if self.disk_bytes > LIMIT_DISK_BYTES:
            over.append(f"disk over {human_bytes(LIMIT_DISK_BYTES)}")
        if self.memory_bytes > LIMIT_MEMORY_BYTES:
            over.append(f"memory over {human_bytes(LIMIT_MEMORY_BYTES)}")
        if self.seconds > LIMIT_SECONDS:
            over.append(f"time over {human_seconds(LIMIT_SECONDS)}")
        return over

    def describe(self) -> str:
        logs = f" (step logs {human_bytes(self.step_log_bytes)})" if self.step_log_bytes else ""
        return (
            f"{self.runs:,} runs, {self.steps:,} steps, about {human_bytes(self.disk_bytes)} on "
            f"disk{logs}, {human_bytes(self.memory_bytes)} of memory and "
            f"{human_seconds(self.seconds)}"
        )


def estimate(
    config: RunConfig,
    *,
    physical: bool = False,
    trajectories: bool = False,
    jobs: int = 1,
    steps: bool = False,
) -> Estimate:
    """Estimate the size of ``airsled train`` with ``config`` from its settings alone.

    ``trajectories``: every step kept in memory (``execute(record_trajectories=True)``);
    ``steps``: every step logged to disk (:mod:`airsled.experiments.steplog`), which keeps
    only the episode running in memory."""
    s, a, r = config.scheme, config.agent, config.rig
    n_runs = len(config.algos) * len(config.variants) * len(config.seeds)
    n_train = (s.n_episodes + 1) // 2
    n_explore = s.n_episodes // 2
    steps_per_run = n_train * s.train_steps + n_explore * s.explore_steps
    total_steps = n_runs * steps_per_run
    capacity = s.replay_episodes * s.train_steps
    n_weights = (r.n_actions + 1) * a.n_features()
    state_bytes = 48 * capacity + 16 * n_weights
    checkpoint = state_bytes + _RECORD_BYTES_DISK * s.n_episodes + 2048
    per_run_disk = checkpoint + 8 * n_weights + 1024 + 60 * s.n_episodes
    from airsled.experiments.steplog import step_bytes
    from airsled.learners.registry import EXPLORATION_UPDATES

    # a model-based run keeps its transitions in memory and in its checkpoint, and takes the
    # Python-driven loop with a fit and a plan per exploration episode
    model_variants = [
        v for v in config.variants if getattr(EXPLORATION_UPDATES.get(v), "episodes", None)
    ]
    model_runs = len(config.algos) * len(model_variants) * len(config.seeds)
    model_bytes = model_runs * 2 * _STEP_BYTES * steps_per_run
    logs = step_bytes(total_steps) if steps else 0.0
    disk = n_runs * per_run_disk + logs + model_bytes / 2
    memory = (
        n_runs * (2 * state_bytes + _RECORD_BYTES_MEMORY * s.n_episodes)
        + (trajectories * 3 * _STEP_BYTES * total_steps)
        + model_bytes
    )
    if physical:
        seconds = total_steps * r.dt
    else:
        rate = COMPILED_STEPS_PER_S if config.loop == "compiled" else PYTHON_STEPS_PER_S
        free_runs = n_runs - model_runs
        seconds = free_runs * steps_per_run / (rate * max(1, min(jobs, free_runs or 1)))
        seconds += model_runs * steps_per_run / PYTHON_STEPS_PER_S
        seconds += model_runs * n_explore * MODEL_SECONDS_PER_EXPLORATION
    return Estimate(n_runs, total_steps, float(disk), float(memory), float(seconds), logs)


def human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1024
    raise AssertionError  # pragma: no cover


def human_seconds(t: float) -> str:
    if t < 90:
        return f"{t:.0f} s"
    if t < 5400:
        return f"{t / 60:.0f} min"
    if t < 2 * 86400:
        return f"{t / 3600:.1f} h"
    if t < 3 * 365 * 86400:
        return f"{t / 86400:.0f} days"
    return f"{t / (365.25 * 86400):.3g} years"
