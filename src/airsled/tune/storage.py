"""Where an ``airsled tune`` study lives: Optuna's storages, made safe to share and to lose.

* **relational** (``--storage postgresql://…``, also ``sqlite:///…``): Optuna's ``RDBStorage``
  with a heartbeat. Optuna creates its tables when a storage is first opened, and several
  workers that open a new database at once race to create them (GitHub optuna/optuna#1092:
  "duplicate key value violates unique constraint pg_type_typname_nsp_index"). On PostgreSQL the
  creation therefore runs under a database advisory lock (:func:`_schema_lock`), so that any
  number of machines can start together on a fresh database; any storage retries a creation
  that lost such a race (:data:`CREATE_RETRIES`).
* **embedded** (no ``--storage``): Optuna's journal file ``DIR/study.journal``, one JSON record a
  line. :class:`StudyJournal` appends whole records only: a write that fails (a full disk)
  truncates the file back to where it was and raises :class:`JournalWriteError`. A record torn
  by a process killed mid-write is cut off by :func:`repair_journal` on the next start, and
  kept aside in ``study.journal.torn``. The record that starts a trial names the process that
  runs it (:func:`trial_worker`): a trial whose process died, even before it wrote anything
  else, is failed and retried by the next worker (``study.fail_dead_local_trials``).
* **secrets**: a storage URL may hold a password. :func:`redact` replaces it by ``***`` in any
  text, and every line, file and message of ``airsled tune`` passes through it. libpq reads a
  password from ``PGPASSWORD``, ``~/.pgpass`` or a ``PGSERVICE`` file as well, so a URL needs
  none (docs/tuning.md).

Everything here imports Optuna and SQLAlchemy inside functions.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, quote, unquote, urlsplit

__all__ = [
    "JOURNAL",
    "JournalCorrupt",
    "JournalWriteError",
    "StorageError",
    "StudyJournal",
    "disk_error",
    "is_storage_error",
    "masked_url",
    "open_storage",
    "redact",
    "repair_journal",
    "storage_error_reason",
    "storage_errors_in_threads",
    "trial_worker",
    "worker_alive",
]

HEARTBEAT_S = 10  # s between heartbeats of a running trial (RDB storages)
GRACE_S = 30  # s without a heartbeat after which a trial is FAILED and retried
MAX_RETRY = 3  # retries of one failed trial
JOURNAL = "study.journal"
TORN = JOURNAL + ".torn"  # where repair_journal keeps the bytes it cut off
#: the key of the PostgreSQL advisory lock held while Optuna creates its tables: "airsled!" as
#: a 64-bit integer (advisory locks are per database, so studies on other databases never wait)
SCHEMA_LOCK_KEY = int.from_bytes(b"airsled!", "big") & 0x7FFF_FFFF_FFFF_FFFF
SCHEMA_LOCK_WAIT_S = 120  # s a worker waits for another one creating the tables
CREATE_RETRIES = 5  # tries of a table creation that lost a race (storages without the lock)
_RECORD_START = b'{"op_code":'  # how Optuna's journal writes every record (compact JSON)


class StorageError(RuntimeError):
    """The storage cannot be opened; the message names the URL without its password."""


class JournalWriteError(OSError):
    """The study file could not be written (a full disk, a quota); nothing was half-written."""


class JournalCorrupt(RuntimeError):
    """The study file holds a line that is not a record, and not one this module can repair."""


# ----------------------------------------------------------------------------- secrets
def _secrets(url: str | None) -> list[str]:
    """The strings of ``url`` that must never be shown: its password as written, decoded and
    percent-encoded, and any ``password=`` of its query (libpq accepts both)."""
    if not url:
        return []
    found: list[str] = []
    with contextlib.suppress(ValueError):
        parts = urlsplit(url)
        userinfo, at, _ = parts.netloc.rpartition("@")
        if at and ":" in userinfo:
            raw = userinfo.split(":", 1)[1]
            found += [raw, unquote(raw)]
        for key, value in parse_qsl(parts.query, keep_blank_values=True):
            if key.lower() == "password":
                found.append(value)
        found += re.findall(r"password=([^&\s]+)", parts.query, flags=re.IGNORECASE)
    with contextlib.suppress(Exception):
        from sqlalchemy.engine import make_url

        password = make_url(url).password
        if password:
            found.append(str(password))
    found += [quote(s, safe="") for s in found]  # as a URL would carry it, percent-encoded
    # longest first, so that a password that contains another is replaced whole
    return sorted({s for s in found if s}, key=len, reverse=True)


#: a password this long is replaced wherever it appears; a shorter one only where a URL holds
#: it (``:PASSWORD@``, ``password=PASSWORD``), so that a password "1" leaves a report's numbers
SECRET_ANYWHERE = 6


def redact(text: str, url: str | None) -> str:
    """``text`` with every password of the storage URL ``url`` replaced by ``***``: the one
    function every line, file and message of ``airsled tune`` that may hold the URL goes
    through."""
    for secret in _secrets(url):
        text = text.replace(f":{secret}@", ":***@")
        text = re.sub(
            rf"(password=){re.escape(secret)}(?![\w%~.-])", r"\1***", text, flags=re.IGNORECASE
        )
        if len(secret) >= SECRET_ANYWHERE:
            text = text.replace(secret, "***")
    return text


def masked_url(url: str) -> str:
    """``url`` with its password replaced by ``***`` (for messages)."""
    return redact(url, url)


def _rdb_url(url: str) -> str:
    """Plain ``postgresql://`` means psycopg2 (the ``tune`` extra), whatever SQLAlchemy's
    default driver is."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg2://" + url[len(prefix) :]
    return url


# ----------------------------------------------------------------------------- relational
def _is_postgresql(url: str) -> bool:
    from sqlalchemy.engine import make_url

    return make_url(url).get_backend_name() == "postgresql"


@contextlib.contextmanager
def _schema_lock(url: str) -> Iterator[None]:
    """Hold PostgreSQL's session advisory lock :data:`SCHEMA_LOCK_KEY` on the database of
    ``url``: Optuna's ``RDBStorage`` creates its tables, its version row and its Alembic stamp
    while no other airsled worker does. The lock goes with the connection, so a worker killed
    meanwhile never blocks the others; one that waits longer than :data:`SCHEMA_LOCK_WAIT_S`
    fails with PostgreSQL's lock timeout."""
    import sqlalchemy

    engine = sqlalchemy.create_engine(url, poolclass=sqlalchemy.pool.NullPool)
    try:
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            conn.execute(sqlalchemy.text(f"SET lock_timeout = '{SCHEMA_LOCK_WAIT_S}s'"))
            conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:k)"), {"k": SCHEMA_LOCK_KEY})
            try:
                yield
            finally:
                with contextlib.suppress(Exception):
                    conn.execute(
                        sqlalchemy.text("SELECT pg_advisory_unlock(:k)"), {"k": SCHEMA_LOCK_KEY}
                    )
    finally:
        engine.dispose()


def _lost_creation_race(exc: BaseException) -> bool:
    """Whether ``exc`` is another worker's table creation getting there first (a duplicate
    type or table, an existing Alembic table, a second version row)."""
    import sqlalchemy

    if isinstance(exc, sqlalchemy.exc.IntegrityError):
        return True
    text = str(getattr(exc, "orig", exc) or exc).lower()
    return isinstance(exc, sqlalchemy.exc.DBAPIError) and "already exists" in text


def _create_rdb(url: str, heartbeat_s: int, grace_s: int) -> Any:
    from optuna.storages import RDBStorage

    def create() -> Any:
        return RDBStorage(
            url,
            heartbeat_interval=heartbeat_s,
            grace_period=grace_s,
            failed_trial_callback=retry_callback(),
            # no pool_pre_ping: its SELECT 1 before each of a trial's ~35 sessions cost 15-20 ms
            # a trial (docs/performance.md, "Tuning"). A connection the server dropped fails one
            # storage call instead; the worker then stops with one line (tune.cli), and its
            # running trial is failed and retried by the heartbeat, so nothing is lost.
        )

    for attempt in range(CREATE_RETRIES):
        try:
            if _is_postgresql(url):
                with _schema_lock(url):
                    return create()
            return create()
        except Exception as exc:
            if attempt + 1 == CREATE_RETRIES or not _lost_creation_race(exc):
                raise
            time.sleep(0.1 * (attempt + 1))  # the winner's creation is done by then
    raise AssertionError("unreachable")


def open_storage(
    storage: str | None,
    out_dir: Path | None,
    heartbeat_s: int = HEARTBEAT_S,
    grace_s: int = GRACE_S,
    notice: Callable[[str], None] | None = None,
) -> Any:
    """The Optuna storage of ``--storage`` (RDB, with heartbeat and retries) or the journal
    file in ``out_dir`` (repaired first: ``notice`` gets the one line that says so). Raises
    :class:`StorageError` with the masked URL, :class:`JournalCorrupt` for a study file beyond
    repair."""
    from optuna.storages import JournalStorage

    quiet_optuna()
    if storage is None:
        assert out_dir is not None
        path = out_dir / JOURNAL
        message = repair_journal(path)
        if message and notice is not None:
            notice(message)
        journal = JournalStorage(StudyJournal(str(path)))
        _name_workers(journal)
        return journal
    shown = masked_url(storage)
    if "://" not in storage:
        raise StorageError(
            f"--storage {shown!r} is not a URL; use e.g. postgresql://USER@HOST/DB "
            "(or leave it out for a study file in --out)"
        )
    try:
        return _create_rdb(_rdb_url(storage), heartbeat_s, grace_s)
    except ImportError:
        raise StorageError(
            f"no database driver for {shown}; install the tune extra: pip install 'airsled[tune]'"
        ) from None
    except Exception as exc:  # sqlalchemy's OperationalError and friends
        reason = str(getattr(exc, "orig", exc) or exc).strip().splitlines()
        text = reason[0] if reason else type(exc).__name__
        text = redact(text.replace(storage, shown), storage)
        raise StorageError(f"cannot open storage {shown}: {text}") from None


# ----------------------------------------------------------------------------- the journal
class _JournalLock:
    """Optuna's symlink lock of the journal, whose failure to create the link (a full disk)
    comes out as the ``OSError`` it is, not as Optuna's "did not possess lock"."""

    def __init__(self, path: str) -> None:
        from optuna.storages.journal import JournalFileSymlinkLock

        self._lock = JournalFileSymlinkLock(path)

    def acquire(self) -> bool:
        try:
            return self._lock.acquire()
        except RuntimeError as exc:
            cause = exc.__context__
            if isinstance(cause, OSError):
                raise cause from None
            raise

    def release(self) -> None:
        self._lock.release()


def _journal_backend_class() -> type:
    from optuna.storages.journal import JournalFileBackend

    class _StudyJournal(JournalFileBackend):
        """Optuna's journal file that appends whole records or nothing."""

        def __init__(self, file_path: str) -> None:
            try:
                super().__init__(file_path, lock_obj=_JournalLock(file_path))  # type: ignore[arg-type]
            except OSError as exc:
                raise JournalWriteError(exc.errno, exc.strerror, file_path) from None
            self.on_error: Callable[[BaseException], None] | None = None
            self.error: JournalWriteError | None = None  # the first write that failed
            #: the worker id of the record that started each trial, by its start time
            self.started_by: dict[str, str] = {}

        def read_logs(self, log_number_from: int) -> Iterator[dict[str, Any]]:
            for log in super().read_logs(log_number_from):
                if _starts_trial(log):
                    self.started_by[log["datetime_start"]] = str(log.get("worker_id", ""))
                yield log

        def append_logs(self, logs: list[dict[str, Any]]) -> None:
            payload = "\n".join(json.dumps(log, separators=(",", ":")) for log in logs) + "\n"
            try:
                self._lock.acquire()
            except OSError as exc:
                self._failed(exc)
            try:
                size = os.stat(self._file_path).st_size
                try:
                    with open(self._file_path, "ab") as f:
                        f.write(payload.encode("utf-8"))
                        f.flush()
                        os.fsync(f.fileno())
                except OSError as exc:
                    # a full disk can take part of the write: cut it off, so that the file
                    # ends with the last whole record (a truncation frees space, never needs it)
                    with contextlib.suppress(OSError):
                        os.truncate(self._file_path, size)
                    self._failed(exc)
            finally:
                self._lock.release()

        def _failed(self, exc: OSError) -> None:
            error = JournalWriteError(exc.errno, exc.strerror, self._file_path)
            if self.error is None:
                self.error = error
            if self.on_error is not None:
                self.on_error(error)
            raise error from None

    return _StudyJournal


def StudyJournal(path: str) -> Any:  # noqa: N802 (a class made on first use: Optuna is lazy)
    """Optuna's ``JournalFileBackend`` on ``path`` whose appends are whole records or nothing:
    a failed write is cut off and raises :class:`JournalWriteError`, which its ``error`` keeps
    (the first). Its ``on_error`` hook (``None``) is called first, so a worker can stop its
    other trials at once."""
    global _STUDY_JOURNAL
    if _STUDY_JOURNAL is None:
        _STUDY_JOURNAL = _journal_backend_class()
    return _STUDY_JOURNAL(path)


_STUDY_JOURNAL: type | None = None


# ----------------------------------------------------------------------------- a trial's worker
# Optuna writes a worker id into every journal record, and the record that makes a trial RUNNING
# (its creation, or the pop of an enqueued trial) is written in one piece. airsled's worker ids
# name the process, host:PID:START:..., START being when the process started: a trial is known
# to be its worker's from its first record on, and a PID that the system has since given to
# another process is not taken for the worker still alive.
_CREATE_TRIAL = 4  # optuna.storages.journal JournalOperation.CREATE_TRIAL
_SET_TRIAL_STATE = 6  # JournalOperation.SET_TRIAL_STATE_VALUES
_RUNNING = 0  # TrialState.RUNNING


def _starts_trial(log: dict[str, Any]) -> bool:
    op = log.get("op_code")
    if op == _CREATE_TRIAL:
        running = log.get("state", _RUNNING) == _RUNNING  # a trial created without a state runs
    else:
        running = op == _SET_TRIAL_STATE and log.get("state") == _RUNNING
    return running and isinstance(log.get("datetime_start"), str)


def process_start(pid: int) -> str:
    """When process ``pid`` started (clock ticks since boot, Linux's ``/proc/PID/stat``), or
    ``""`` where that cannot be read; ``"Z"`` for a process that has exited and not been waited
    for (a zombie runs nothing)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_bytes()
    except OSError:
        return ""
    fields = stat.rpartition(b")")[2].split()  # the command name may hold spaces and ')'
    if len(fields) < 20:
        return ""
    return "Z" if fields[0] == b"Z" else fields[19].decode()


def process_token() -> str:
    """This process as a worker: ``host:PID:START``."""
    import socket

    pid = os.getpid()
    return f"{socket.gethostname()}:{pid}:{process_start(pid)}"


def _name_workers(journal: Any) -> None:
    """Make ``journal``'s worker ids (Optuna's, one per thread) name this process; the random
    part keeps two storages of one process apart, as Optuna needs."""
    import uuid

    prefix = f"{process_token()}:{uuid.uuid4().hex[:8]}-"
    replay = getattr(journal, "_replay_result", None)
    if hasattr(journal, "_worker_id_prefix") and hasattr(replay, "_worker_id_prefix"):
        journal._worker_id_prefix = prefix
        replay._worker_id_prefix = prefix


def trial_worker(trial: Any, storage: Any) -> tuple[str, int, str] | None:
    """``(host, PID, START)`` of the process that started ``trial`` (a FrozenTrial), from the
    record that started it in a journal ``storage``; else from its ``worker`` attribute
    (``host:PID``, START ``""``: unknown); None when neither says."""
    started_by = getattr(getattr(storage, "_backend", None), "started_by", {})
    if trial.datetime_start is not None:
        wid = started_by.get(trial.datetime_start.isoformat(timespec="microseconds"), "")
        parts = wid.split(":")  # host:PID:START:RANDOM-THREAD; Optuna's own ids hold no ':'
        if len(parts) >= 4 and parts[0] and parts[1].isdigit():
            return parts[0], int(parts[1]), parts[2]
    host, _, pid = str(trial.user_attrs.get("worker", "")).rpartition(":")
    return (host, int(pid), "") if host and pid.isdigit() else None


def worker_alive(pid: int, start: str = "") -> bool:
    """Whether process ``pid`` of this host runs, and (``start`` given) is the one that started
    then, not a later one that was given its PID."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # it exists, as another user's
    now = process_start(pid)
    if now == "Z":
        return False
    return not start or not now or now == start


def _whole(line: bytes) -> bool:
    """Whether ``line`` is one whole record (a cheap test for a line as Optuna writes them; any
    other line is parsed)."""
    if not line.endswith(b"\n"):
        return False
    if line.startswith(_RECORD_START) and line.count(_RECORD_START) == 1:
        return True
    return _parses(line)


def _parses(line: bytes) -> bool:
    try:
        json.loads(line)
    except ValueError:
        return False
    return line.endswith(b"\n")


def repair_journal(path: Path) -> str | None:
    """Cut a torn record out of the journal at ``path`` (under its lock) and say so in one line;
    None when it is whole.

    A record is torn when its writer was killed, or (before :class:`StudyJournal`) the disk was
    full, halfway through it: the file then ends without a newline, or the next record was
    appended to the torn one's line. The torn bytes go to ``study.journal.torn`` beside it, the
    complete records stay as they were. A line that is neither a record nor a torn one followed
    by a record raises :class:`JournalCorrupt`."""
    try:
        if os.path.getsize(path) == 0:
            return None
    except OSError:
        return None  # no journal yet
    lock = _JournalLock(str(path))
    lock.acquire()
    try:
        data = Path(path).read_bytes()
        lines = data.splitlines(keepends=True)
        if all(_whole(line) for line in lines):
            return None
        kept: list[bytes] = []
        torn: list[bytes] = []
        for number, line in enumerate(lines, start=1):
            if _whole(line):
                kept.append(line)
                continue
            start = line.rfind(_RECORD_START)
            if start > 0 and _parses(line[start:]):
                torn.append(line[:start])  # a torn record, then a whole one on its line
                kept.append(line[start:])
            elif number == len(lines):
                torn.append(line)  # the last record, cut short: nothing follows it
            else:
                raise JournalCorrupt(
                    f"{path}: line {number} is not a study record; airsled cannot repair it "
                    "(restore the file from a copy, or start afresh with --overwrite)"
                )
        with open(Path(path).with_name(Path(path).name + ".torn"), "ab") as fh:
            for piece in torn:
                fh.write(piece if piece.endswith(b"\n") else piece + b"\n")
        if b"".join(kept) == data[: sum(map(len, kept))]:
            os.truncate(path, sum(map(len, kept)))  # only the tail went: cut it in place
        else:
            from airsled.config import atomic_write_bytes

            atomic_write_bytes(path, b"".join(kept))
        size = sum(map(len, torn))
        return (
            f"{path}: cut off {len(torn)} torn record(s) ({size} bytes, a write cut short by a "
            f"full disk or a killed worker; kept in {Path(path).name}.torn); the study keeps "
            f"its {len(kept)} complete records"
        )
    finally:
        lock.release()


def disk_error(exc: BaseException | None) -> JournalWriteError | None:
    """The :class:`JournalWriteError` behind ``exc`` (Optuna raises its own ``AssertionError``
    when storing a trial's state fails), or None."""
    for e in _chain(exc):
        if isinstance(e, JournalWriteError):
            return e
    return None


def disk_reason(exc: OSError) -> str:
    """``No space left on device`` and the like: the system's words for ``exc``."""
    return exc.strerror or os.strerror(exc.errno or errno.EIO)


# ----------------------------------------------------------------------------- errors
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
    import logging
    import warnings

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # Optuna logs a failed trial's traceback; airsled reports every trial (and a storage
    # failure) in one line of its own, so Optuna's handler stays silent.
    optuna.logging.disable_default_handler()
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
