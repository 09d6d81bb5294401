"""Trials in worker processes: ``airsled tune --parallel processes``, the default with
``--storage``.

Threads share one interpreter lock. A trial's storage calls on PostgreSQL are Optuna's, through
SQLAlchemy: about 50 ms of Python a trial, holding the lock while the other threads' trials need
it between their episodes. Worker processes each have their own lock and connection, and cut the
study's overhead on two cores from about 30 % to about 10 % (docs/performance.md, "Tuning"). The
embedded journal file costs a few ms a trial, so threads stay its default: each extra process
pays its own start-up (about a second) and replays the journal.

The parent process starts ``jobs`` workers (``multiprocessing``'s *spawn*: no connection,
thread or lock is inherited). Each reopens the study from a :class:`StudySource`. They share a
count of the trials still to start, so that together they run ``n_trials``, and the parent
relays each finished trial to ``on_trial``. Ctrl-C reaches the parent only; it sets a shared
event that every worker's trial checks between episodes. A worker that loses the database
stops, and the parent raises the storage error for the caller to report, as a thread's would
(and the journal's :class:`~airsled.tune.storage.JournalWriteError` for a full disk). A worker
that dies (killed, out of memory) stops the others and raises :class:`WorkerFailed`; its
running trial is failed and retried by the next worker, as for any killed worker (Optuna's
heartbeat, or the journal's dead-process check).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airsled.config import RunConfig
from airsled.tune.objective import Settings, Stopped
from airsled.tune.space import Space

__all__ = ["PARALLEL", "StudySource", "WorkerFailed", "n_workers", "optimize_processes", "resolve"]

#: how ``--jobs`` trials run at once; ``auto``: processes with ``--storage``, else threads
PARALLEL = ("auto", "threads", "processes")
_POLL_S = 0.2  # s between the parent's checks of its stop flag and of dead workers


class WorkerFailed(RuntimeError):
    """A worker process died, or raised something that is not a storage error or Ctrl-C."""


@dataclass(frozen=True)
class StudySource:
    """What a worker process needs to open the study its parent opened."""

    name: str
    storage: str | None  # the URL of --storage; None: the journal file in out_dir
    out_dir: Path | None
    heartbeat_s: int
    grace_s: int
    base: RunConfig
    space: Space
    settings: Settings
    pruner: str
    sampler_seed: int | None
    label: str


def resolve(parallel: str, storage: str | None, jobs: int) -> str:
    """``threads`` or ``processes`` for ``--parallel`` (one job always runs in this process)."""
    if parallel not in PARALLEL:
        raise ValueError(f"unknown --parallel {parallel!r}; choose from {', '.join(PARALLEL)}")
    if jobs <= 1:
        return "threads"
    if parallel == "auto":
        return "processes" if storage is not None else "threads"
    return parallel


def n_workers(n_trials: int | None, jobs: int) -> int:
    """How many worker processes: ``jobs``, but never one with nothing to do."""
    return jobs if n_trials is None else max(1, min(jobs, n_trials))


class _Slots:
    """The trials still to start, shared by the workers: each claims one before each of its
    trials, so that a worker whose trials happen to be cheap runs more of them and none waits
    idle at the end for another (a trial's cost varies threefold with its Fourier order)."""

    def __init__(self, ctx: Any, n_trials: int | None) -> None:
        self.left = None if n_trials is None else ctx.Value("i", n_trials)

    def claim(self) -> bool:
        if self.left is None:
            return True
        with self.left.get_lock():
            if self.left.value <= 0:
                return False
            self.left.value -= 1
            return True


def _worker_seed(sampler_seed: int | None, index: int) -> int | None:
    """A distinct sampler seed for each worker, derived from the command's: with one seed they
    would draw the same random start-up trials, and the command's seed repeats them all."""
    if sampler_seed is None:
        return None
    import numpy as np

    return int(np.random.SeedSequence([sampler_seed, index]).generate_state(1)[0])


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while workers start: a process started so ignores it from its first
    instruction (Python installs no KeyboardInterrupt handler), and Ctrl-C reaches the parent's
    handler only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _Stop:
    """The parent's stop event, also set once the parent is gone (killed): a worker whose
    parent died stops at its next episode instead of running on alone."""

    def __init__(self, event: Any, parent: int) -> None:
        self.event, self.parent = event, parent

    def orphaned(self) -> bool:
        return os.getppid() != self.parent

    def is_set(self) -> bool:
        return self.event.is_set() or self.orphaned()

    def set(self) -> None:
        self.event.set()


def _worker(
    source: StudySource,
    index: int,
    slots: _Slots,
    timeout: float | None,
    stop: Any,
    messages: Any,
    tensorboard: Path | None,
    parent: int,
) -> None:
    """A worker process: reopen the study, run its trials, and say how it ended."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from airsled.tune import study as st

    stop = _Stop(stop, parent)
    try:
        if not slots.claim():  # the others took every trial while this one started
            messages.put(("done", index, None))
            return
        storage = st.open_storage(
            source.storage, source.out_dir, source.heartbeat_s, source.grace_s
        )
        ts = st.open_study(
            source.name,
            storage,
            source.base,
            source.space,
            source.settings,
            pruner=source.pruner,
            sampler_seed=_worker_seed(source.sampler_seed, index),
            storage_label=source.label,
            create=False,
        )
        # Stopped: the parent knows, it set the event
        with st.storage_errors_in_threads(stop) as lost, contextlib.suppress(Stopped):
            st.optimize(
                ts,
                n_trials=None,
                timeout=timeout,
                jobs=1,
                on_trial=lambda p: messages.put(("trial", index, p)),
                stop=stop,
                tensorboard=tensorboard,
                next_trial=slots.claim,
            )
        if lost:
            raise lost[0]
        backend = getattr(storage, "_backend", None)
        if getattr(backend, "error", None) is not None:  # a full disk another trial saw first
            raise backend.error
        messages.put(("done", index, None))
    except Exception as exc:
        disk = st.disk_error(exc)
        if disk is not None:
            messages.put(("disk", index, (disk.errno, disk.strerror, disk.filename)))
        elif st.is_storage_error(exc):
            messages.put(("lost", index, st.redact(st.storage_error_reason(exc), source.storage)))
        else:
            text = st.redact(f"{type(exc).__name__}: {exc}", source.storage)
            messages.put(("error", index, text))
    finally:
        if stop.orphaned():  # nobody reads: exit without waiting to flush the messages
            messages.cancel_join_thread()


def optimize_processes(
    source: StudySource,
    *,
    n_trials: int | None,
    timeout: float | None,
    jobs: int,
    on_trial: Callable[[Any], None] | None = None,
    stop: threading.Event | None = None,
    tensorboard: Path | None = None,
) -> dict[str, int]:
    """Run ``n_trials`` (in all, on ``jobs`` worker processes) or until ``timeout``, as
    :func:`airsled.tune.study.optimize` does in threads, and return the counts by final state.

    ``on_trial`` gets each finished trial's :class:`~airsled.tune.study.Progress`, counted
    across the workers. ``stop`` set (Ctrl-C) stops every worker's trial between episodes and
    raises :class:`~airsled.tune.objective.Stopped` once they have all ended. A worker that lost
    the storage raises Optuna's ``StorageInternalError`` with the driver's reason.
    """
    import multiprocessing

    from optuna.exceptions import StorageInternalError

    stop = stop or threading.Event()
    ctx = multiprocessing.get_context("spawn")
    shared_stop = ctx.Event()
    messages = ctx.Queue()
    slots = _Slots(ctx, n_trials)
    procs = []
    with _sigint_ignored():
        for i in range(n_workers(n_trials, jobs)):
            p = ctx.Process(
                target=_worker,
                args=(source, i, slots, timeout, shared_stop, messages, tensorboard, os.getpid()),
                name=f"airsled-tune-{i}",
                daemon=True,
            )
            p.start()
            procs.append(p)
    t0 = time.perf_counter()
    counts = {"COMPLETE": 0, "PRUNED": 0, "FAIL": 0}
    best: tuple[float, int] | None = None
    running = set(range(len(procs)))
    lost: str | None = None
    failed: str | None = None
    disk: tuple[Any, ...] | None = None

    def handle(kind: str, index: int, payload: Any) -> None:
        nonlocal best, lost, failed, disk
        if kind == "trial":
            counts[payload.state] = counts.get(payload.state, 0) + 1
            if payload.best is not None and (best is None or payload.best > best[0]):
                best = (payload.best, payload.best_number)
            if on_trial is not None:
                on_trial(
                    dataclasses.replace(
                        payload,
                        finished=sum(counts.values()),
                        target=n_trials,
                        elapsed=time.perf_counter() - t0,
                        best=best[0] if best else None,
                        best_number=best[1] if best else None,
                    )
                )
            return
        running.discard(index)
        if kind == "lost" and lost is None:
            lost = payload
        elif kind == "disk" and disk is None:
            disk = payload
        elif kind == "error" and failed is None:
            failed = f"worker process {index + 1} of {len(procs)} failed: {payload}"
        if kind in ("lost", "error", "disk"):
            shared_stop.set()

    try:
        next_check = 0.0
        while running:
            if stop.is_set():
                shared_stop.set()
            with contextlib.suppress(queue.Empty):
                handle(*messages.get(timeout=_POLL_S))
            if time.monotonic() < next_check:
                continue
            next_check = time.monotonic() + _POLL_S  # dead workers, even while others report
            for i in sorted(running):
                code = procs[i].exitcode
                if code is None:
                    continue
                with contextlib.suppress(queue.Empty):  # its last words may still be queued
                    while i in running:
                        handle(*messages.get(timeout=1.0))
                if i in running:
                    running.discard(i)
                    how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
                    if failed is None:
                        failed = (
                            f"worker process {i + 1} of {len(procs)} died ({how}); any trial it "
                            "left running is failed and retried by the next worker"
                        )
                    shared_stop.set()
    finally:
        shared_stop.set()  # an exception here (a second Ctrl-C) stops the workers too
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
                p.join()
        messages.close()
    if disk is not None:
        from airsled.tune.storage import JournalWriteError

        raise JournalWriteError(*disk)
    if lost is not None:
        raise StorageInternalError(lost)
    if failed is not None:
        raise WorkerFailed(failed)
    if stop.is_set():
        raise Stopped("stopped")
    return counts
