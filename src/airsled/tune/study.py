"""Optuna studies for ``airsled tune``: the study, its workers and their progress.

Storage (:mod:`airsled.tune.storage`):

* **embedded** (no ``--storage``): Optuna's journal file ``DIR/study.journal``, safe for several
  processes on one machine. Optuna's heartbeat is for relational storages only, so a worker
  here records its host and process id on each trial, and a starting worker marks the RUNNING
  trials of dead local processes FAILED and retries them.
* **relational** (``--storage postgresql://…``, also ``sqlite:///…``): Optuna's ``RDBStorage``
  with a heartbeat every :data:`HEARTBEAT_S` seconds; a trial whose worker stopped beating for
  :data:`GRACE_S` is FAILED by the next worker that starts a trial, and
  ``RetryFailedTrialCallback`` queues it again (up to :data:`MAX_RETRY` times).

Each process runs ``--jobs`` trials at once in threads (``study.optimize(n_jobs=…)``): the
compiled episode kernels release the GIL. Every command that runs trials draws its own sampler
seed, unless given one, and records it in the study (:func:`record_command`): two commands on
one study then never propose the same trials. Everything here imports Optuna inside functions.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airsled.config import RunConfig
from airsled.tune.objective import Diverged, Pruned, Settings, Stopped, evaluate
from airsled.tune.space import Space, apply
from airsled.tune.storage import (  # noqa: F401 (the storage API, also reached through here)
    GRACE_S,
    HEARTBEAT_S,
    JOURNAL,
    MAX_RETRY,
    JournalCorrupt,
    JournalWriteError,
    StorageError,
    _rdb_url,
    disk_error,
    disk_reason,
    is_storage_error,
    masked_url,
    open_storage,
    quiet_optuna,
    redact,
    retry_callback,
    storage_error_reason,
    storage_errors_in_threads,
    trial_worker,
    worker_alive,
)

__all__ = [
    "StorageError",
    "StudyMismatch",
    "TuneStudy",
    "masked_url",
    "open_storage",
    "open_study",
    "optimize",
    "PRUNERS",
    "storage_errors_in_threads",
]

PRUNERS = ("median", "halving", "none")
ATTR = "airsled"  # the study's user attribute that holds its settings
#: the prefix of the study's user attribute each command that runs trials records itself in:
#: its sampler seed and its command line (without a password), so that a run can be repeated
COMMAND_ATTR = "command "


class StudyMismatch(RuntimeError):
    """A study of that name exists with other settings (objective, seeds, models, ...)."""


@dataclass
class TuneStudy:
    """An open study and what its trials train."""

    study: Any
    base: RunConfig
    space: Space
    settings: Settings
    storage_label: str
    created: bool


def _signature(base: RunConfig, space: Space, settings: Settings) -> dict[str, Any]:
    """What every worker of a study must agree on."""
    return {
        **settings.to_dict(),
        "algo": list(base.algos),
        "variant": list(base.variants),
        "seeds": list(base.seeds),
        "episodes": base.scheme.n_episodes,
        "model": base.rig.model,
        "space": space.to_dict(),
    }


def open_study(
    name: str,
    storage: Any,
    base: RunConfig,
    space: Space,
    settings: Settings,
    pruner: str = "median",
    sampler_seed: int | None = None,
    storage_label: str = "",
    create: bool = True,
) -> TuneStudy:
    """Create the study (maximising; the paper's settings queued as its first trial) or load
    it, checking that it was created with the same settings."""
    import optuna

    from airsled.tune.pruners import make_pruner

    quiet_optuna()
    sampler = optuna.samplers.TPESampler(
        seed=sampler_seed, multivariate=True, constant_liar=True, n_startup_trials=10
    )
    kwargs = {
        "study_name": name,
        "storage": storage,
        "sampler": sampler,
        "pruner": make_pruner(pruner),
    }
    created = False
    try:  # exactly one of several workers starting together creates it (and queues the baseline)
        if not create:
            raise optuna.exceptions.DuplicatedStudyError
        study = optuna.create_study(direction="maximize", **kwargs)
        created = True
    except optuna.exceptions.DuplicatedStudyError:
        try:
            study = optuna.load_study(**kwargs)
        except KeyError:
            raise StudyMismatch(f"no study {name!r} in {storage_label}") from None
    if study.direction != optuna.study.StudyDirection.MAXIMIZE:
        raise StudyMismatch(f"study {name!r} in {storage_label} does not maximise; not ours")
    sig = _signature(base, space, settings)
    if created:
        study.set_user_attr(ATTR, sig)
        study.set_user_attr("base", _jsonable(base.to_dict()))
        baseline = space.baseline(base)
        if baseline:
            study.enqueue_trial(baseline, user_attrs={"baseline": True})
    else:
        saved = study.user_attrs.get(ATTR)
        if saved is not None and saved != sig:
            diff = next(k for k in sig if saved.get(k) != sig[k])
            raise StudyMismatch(
                f"study {name!r} in {storage_label} was created with {diff} = "
                f"{saved.get(diff)!r}, not {sig[diff]!r}; give the same settings or a new --study"
            )
    return TuneStudy(study, base, space, settings, storage_label, created)


def _jsonable(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_jsonable(v) for v in d]
    return d


def draw_sampler_seed() -> int:
    """A new sampler seed for a command that was given none (32 bits, as NumPy seeds are)."""
    import secrets

    return secrets.randbits(32)


def record_command(ts: TuneStudy, sampler_seed: int, command: str, started: str) -> list[str]:
    """Record in the study that this command runs trials with ``sampler_seed`` (``command``
    without its password), one user attribute per command so that workers on many machines
    never overwrite each other's. Returns the earlier commands that used the same seed (their
    random start-up trials are the same as this one's)."""
    same = [c["command"] for c in commands_of(ts.study) if c.get("sampler_seed") == sampler_seed]
    key = f"{COMMAND_ATTR}{started} {worker_id()} {uuid.uuid4().hex[:8]}"
    ts.study.set_user_attr(
        key, {"sampler_seed": sampler_seed, "command": command, "started": started}
    )
    return same


def commands_of(study: Any) -> list[dict[str, Any]]:
    """What :func:`record_command` recorded, oldest first."""
    found = [v for k, v in study.user_attrs.items() if k.startswith(COMMAND_ATTR)]
    return sorted((v for v in found if isinstance(v, dict)), key=lambda v: str(v.get("started")))


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def fail_dead_local_trials(ts: TuneStudy) -> list[int]:
    """Journal storage only: RUNNING trials of dead processes on this host → FAILED, retried.

    A trial's process is the one its starting record names (:func:`trial_worker`): known even
    when it died before it wrote anything else, and dead when its PID has gone or now belongs
    to a process that started later. (A relational storage does this with Optuna's heartbeat.)
    Returns the failed trial numbers.
    """
    from optuna.trial import TrialState

    study = ts.study
    host = socket.gethostname()
    retry = retry_callback()
    failed = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = trial_worker(t, study._storage)  # from the record that started it
        if worker is None or worker[0] != host or worker_alive(worker[1], worker[2]):
            continue
        with contextlib.suppress(Exception):  # another worker got there first
            study._storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
            failed.append(t.number)
            retry(study, study._storage.get_trial(t._trial_id))
    return failed


@dataclass
class Progress:
    """What the callback reports after every finished trial."""

    finished: int
    target: int | None
    number: int
    state: str
    value: float | None
    best: float | None
    best_number: int | None
    elapsed: float
    diverged: str | None = None  # why a pruned trial was stopped, when its weights blew up


def optimize(
    ts: TuneStudy,
    *,
    n_trials: int | None,
    timeout: float | None,
    jobs: int,
    on_trial: Callable[[Progress], None] | None = None,
    stop: threading.Event | None = None,
    tensorboard: Path | None = None,
    next_trial: Callable[[], bool] | None = None,
) -> dict[str, int]:
    """Run trials in this process (``jobs`` threads) until ``n_trials`` or ``timeout``.

    ``next_trial``: asked after each finished trial whether to start another; False stops the
    study (the worker processes of :mod:`airsled.tune.workers` share their trials so).

    ``tensorboard``: a folder (checked by :func:`airsled.tensorboard.check_logdir`) that gets
    one TensorBoard run per trial × algorithm × variant × seed, named
    ``STUDY/trial-NNNN/ALGO-VARIANT-seedN``, with the trial's configuration as its hparams.

    Returns counts of this process's trials by final state.
    """
    import optuna
    from optuna.storages import JournalStorage
    from optuna.trial import TrialState

    study = ts.study
    stop = stop or threading.Event()
    wid = worker_id()
    if isinstance(study._storage, JournalStorage):
        backend = study._storage._backend
        if hasattr(backend, "on_error"):  # a full disk: the other trials stop at their episode
            backend.on_error = lambda exc: stop.set()
        fail_dead_local_trials(ts)
    counts = {"COMPLETE": 0, "PRUNED": 0, "FAIL": 0}
    # without a pruner, intermediate reports would only cost storage round trips
    reports = not isinstance(study.pruner, optuna.pruners.NopPruner)
    lock = threading.Lock()
    t0 = time.perf_counter()

    def objective(trial: Any) -> float:
        trial.set_user_attr("worker", wid)
        params = ts.space.suggest(trial)
        config = apply(ts.base, params)

        def report(step: int, value: float) -> bool:
            trial.report(value, step)
            return trial.should_prune()

        board = None
        if tensorboard is not None:
            from airsled.tensorboard import GridLogger

            prefix = f"{study.study_name}/trial-{trial.number:04d}/"
            board = GridLogger(tensorboard, config, prefix=prefix)
        try:
            result = evaluate(
                config,
                ts.settings,
                report if reports else None,
                stop,
                on_episode=board.episode if board is not None else None,
            )
        except Pruned as exc:
            if isinstance(exc, Diverged):
                trial.set_user_attr("diverged", str(exc))
            raise optuna.TrialPruned(str(exc)) from None
        except Stopped:
            study.stop()
            raise
        finally:
            if board is not None:
                board.close()
        # one attribute, one storage call (each is a round trip on PostgreSQL)
        trial.set_user_attr("result", {"variants": result.variants, "seeds": result.seeds})
        return result.value

    def callback(study: Any, frozen: Any) -> None:
        if next_trial is not None and not next_trial():
            study.stop()
        with lock:
            counts[frozen.state.name] = counts.get(frozen.state.name, 0) + 1
            if on_trial is None:
                return
            try:
                best = study.best_trial
                best_value, best_number = best.value, best.number
            except ValueError:
                best_value = best_number = None
            on_trial(
                Progress(
                    finished=sum(counts.values()),
                    target=n_trials,
                    number=frozen.number,
                    state=frozen.state.name,
                    value=frozen.value,
                    best=best_value,
                    best_number=best_number,
                    elapsed=time.perf_counter() - t0,
                    diverged=frozen.user_attrs.get("diverged"),
                )
            )

    if n_trials == 0:
        return counts
    study.optimize(
        objective,
        n_trials=n_trials,
        timeout=timeout,
        n_jobs=max(1, jobs),
        callbacks=[callback],
        catch=(),
        gc_after_trial=False,
    )
    del TrialState
    return counts


def finished_trials(study: Any) -> list[Any]:
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def config_of(ts: TuneStudy, params: dict[str, Any]) -> RunConfig:
    """The RunConfig of a trial's parameters (unknown names from an older space ignored)."""
    known = {k: v for k, v in params.items() if k in ts.space.names or _known(k)}
    return apply(ts.base, known)


def _known(name: str) -> bool:
    from airsled.tune.space import _owner

    return _owner(name) is not None


def replace_seeds(config: RunConfig, seeds: tuple[int, ...]) -> RunConfig:
    return dataclasses.replace(config, seeds=seeds)
