"""Optuna studies for ``airsled tune``: storages, the objective, workers and their progress.

Storage:

* **embedded** (no ``--storage``): Optuna's journal file ``DIR/study.journal`` (a
  ``JournalFileBackend``, safe for several processes on one machine). Optuna's heartbeat is for
  relational storages only, so a worker here records its host and process id on each trial, and
  a starting worker marks the RUNNING trials of dead local processes FAILED and retries them.
* **relational** (``--storage postgresql://…``, also ``sqlite:///…``): Optuna's ``RDBStorage``
  with a heartbeat every :data:`HEARTBEAT_S` seconds; a trial whose worker stopped beating for
  :data:`GRACE_S` is FAILED by the next worker that starts a trial, and
  ``RetryFailedTrialCallback`` queues it again (up to :data:`MAX_RETRY` times).

Each process runs ``--jobs`` trials at once in threads (``study.optimize(n_jobs=…)``): the
compiled episode kernels release the GIL. Everything here imports Optuna inside functions.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airsled.config import RunConfig
from airsled.tune.objective import Diverged, Pruned, Settings, Stopped, evaluate
from airsled.tune.space import Space, apply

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

HEARTBEAT_S = 10  # s between heartbeats of a running trial (RDB storages)
GRACE_S = 30  # s without a heartbeat after which a trial is FAILED and retried
MAX_RETRY = 3  # retries of one failed trial
JOURNAL = "study.journal"
PRUNERS = ("median", "halving", "none")
ATTR = "airsled"  # the study's user attribute that holds its settings


class StorageError(RuntimeError):
    """The storage cannot be opened; the message names the URL without its password."""


class StudyMismatch(RuntimeError):
    """A study of that name exists with other settings (objective, seeds, models, ...)."""


def masked_url(url: str) -> str:
    """``url`` with its password replaced by ``***`` (for messages)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        import re

        return re.sub(r"(//[^:/@]*:)[^@]*@", r"\1***@", url)


def _rdb_url(url: str) -> str:
    """Plain ``postgresql://`` means psycopg2 (the ``tune`` extra), whatever SQLAlchemy's
    default driver is."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg2://" + url[len(prefix) :]
    return url


def open_storage(
    storage: str | None,
    out_dir: Path | None,
    heartbeat_s: int = HEARTBEAT_S,
    grace_s: int = GRACE_S,
) -> Any:
    """The Optuna storage of ``--storage`` (RDB, with heartbeat and retries) or the journal
    file in ``out_dir``. Raises :class:`StorageError` with the masked URL."""
    from optuna.storages import JournalStorage, RDBStorage
    from optuna.storages.journal import JournalFileBackend

    quiet_optuna()
    if storage is None:
        assert out_dir is not None
        return JournalStorage(JournalFileBackend(str(out_dir / JOURNAL)))
    shown = masked_url(storage)
    if "://" not in storage:
        raise StorageError(
            f"--storage {shown!r} is not a URL; use e.g. postgresql://USER:PASSWORD@HOST/DB "
            "(or leave it out for a study file in --out)"
        )
    try:
        return RDBStorage(
            _rdb_url(storage),
            heartbeat_interval=heartbeat_s,
            grace_period=grace_s,
            failed_trial_callback=retry_callback(),
            # no pool_pre_ping: its SELECT 1 before each of a trial's ~35 sessions cost 15-20 ms
            # a trial (docs/performance.md, "Tuning"). A connection the server dropped fails one
            # storage call instead; the worker then stops with one line (tune.cli), and its
            # running trial is failed and retried by the heartbeat, so nothing is lost.
        )
    except ImportError:
        raise StorageError(
            f"no database driver for {shown}; install the tune extra: pip install 'airsled[tune]'"
        ) from None
    except Exception as exc:  # sqlalchemy's OperationalError and friends
        reason = str(getattr(exc, "orig", exc) or exc).strip().splitlines()
        text = reason[0] if reason else type(exc).__name__
        if storage != shown:
            text = text.replace(storage, shown)
        password = _password(storage)
        if password:
            text = text.replace(password, "***")
        raise StorageError(f"cannot open storage {shown}: {text}") from None


def _chain(exc: BaseException | None) -> list[BaseException]:
    seen: list[BaseException] = []
    while exc is not None and exc not in seen:
        seen.append(exc)
        exc = exc.__cause__ or exc.__context__
    return seen


def _is_storage(exc: BaseException) -> bool:
    import optuna

    if isinstance(exc, optuna.exceptions.StorageInternalError):
        return True
    return type(exc).__module__.split(".")[0] in ("sqlalchemy", "psycopg2")


def is_storage_error(exc: BaseException) -> bool:
    """Whether ``exc`` is, or was raised while handling, the storage failing under a running
    study (a database that went away or dropped the connection). Optuna can replace it: when
    storing a trial's state fails, its own ``assert False, "Should not reach."`` is raised from
    the storage error."""
    return any(_is_storage(e) for e in _chain(exc))


def storage_error_reason(exc: BaseException) -> str:
    """The first line of the deepest storage error behind ``exc`` (the driver's own words, e.g.
    "terminating connection due to administrator command"), not Optuna's generic wrapper."""
    storage = [e for e in _chain(exc) if _is_storage(e)] or [exc]
    deepest = storage[-1]
    deepest = getattr(deepest, "orig", None) or deepest  # SQLAlchemy wraps the driver's error
    lines = str(deepest).strip().splitlines()
    return lines[0] if lines else type(deepest).__name__


@contextlib.contextmanager
def storage_errors_in_threads(stop: Any) -> Iterator[list[BaseException]]:
    """Collect the storage errors raised in other threads, and set ``stop`` at the first.

    A storage error can come first in Optuna's heartbeat thread, which would print a traceback
    and die while the trial goes on: with this, it stops the worker instead, as one raised in the
    trial's own thread does. Other threads' errors go to the previous ``threading.excepthook``.
    """
    lost: list[BaseException] = []
    previous = threading.excepthook

    def hook(args: Any) -> None:
        if args.exc_value is not None and is_storage_error(args.exc_value):
            lost.append(args.exc_value)
            stop.set()
            return
        previous(args)

    threading.excepthook = hook
    try:
        yield lost
    finally:
        threading.excepthook = previous


def quiet_optuna() -> None:
    """Optuna's own log lines and its experimental/deprecation warnings off (ours report)."""
    import warnings

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # Optuna logs a failed trial's traceback; airsled reports every trial (and a storage
    # failure) in one line of its own, so Optuna's handler stays silent.
    optuna.logging.disable_default_handler()
    import logging

    logger = logging.getLogger("optuna")
    if not any(isinstance(h, logging.NullHandler) for h in logger.handlers):
        logger.addHandler(logging.NullHandler())  # else logging's last resort prints them
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    warnings.filterwarnings("ignore", category=FutureWarning, module=r"optuna\..*|airsled\.tune.*")


def retry_callback() -> Any:
    """Optuna's callback that queues a copy of a trial whose worker stopped beating (its name
    changed in Optuna 4.9: RetryHeartbeatStaleTrialCallback, formerly RetryFailedTrialCallback)."""
    import optuna

    quiet_optuna()
    cls = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
    if cls is None:
        cls = optuna.storages.RetryFailedTrialCallback
    return cls(max_retry=MAX_RETRY)


def _password(url: str) -> str | None:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).password
    except Exception:
        return None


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


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def fail_dead_local_trials(ts: TuneStudy) -> list[int]:
    """Journal storage only: RUNNING trials of dead processes on this host → FAILED, retried.

    (A relational storage does this with Optuna's heartbeat.) Returns the failed trial numbers.
    """
    from optuna.trial import TrialState

    study = ts.study
    host = socket.gethostname()
    retry = retry_callback()
    failed = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = t.user_attrs.get("worker", "")
        h, _, pid = owner.rpartition(":")
        if h != host or not pid.isdigit() or _alive(int(pid)):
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
