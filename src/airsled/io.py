"""Files written whole or not at all, and locks that name their holder.

Only the standard library is imported here, so that any command can use it before anything
heavy loads.

* :func:`atomic_write_bytes` (and ``_text``, :func:`save_figure`): a temporary file in the same
  folder, flushed to disk, then renamed over the target. A reader never sees half a file, a
  crash or a full disk leaves the previous file whole, and a symlink at the target is replaced
  by the file, never written through (``os.replace`` renames over the link itself).
* :func:`take_lock`: an exclusive ``flock`` on a lock file that holds the owner's PID and what it
  is doing. The kernel drops the lock when its owner dies, even by SIGKILL, so a stale file
  never blocks anyone; a second taker gets :class:`LockHeld`, which names the first's PID.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import tempfile
from pathlib import Path
from typing import Any

__all__ = [
    "FileLock",
    "LockHeld",
    "atomic_write_bytes",
    "atomic_write_text",
    "make_folder",
    "save_figure",
    "take_lock",
]


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: str | os.PathLike[str], payload: bytes) -> None:
    """Write to a temporary file in the same folder, fsync, then rename over ``path``.

    An ``OSError`` names ``path``, never the temporary file, which is removed."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    except OSError as exc:  # name the file the user asked for, never the temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def make_folder(path: str | os.PathLike[str]) -> Path:
    """Create the folder ``path`` (and its parents) unless it exists; a symbolic link there is
    refused (``OSError`` ELOOP): results are written into real folders, never through a link."""
    path = Path(path)
    if path.is_symlink():
        raise OSError(
            errno.ELOOP,
            "is a symbolic link; airsled writes its results only into real folders: remove it",
            str(path),
        )
    path.mkdir(parents=True, exist_ok=True)
    return path


def save_figure(fig: Any, path: str | os.PathLike[str], **savefig: Any) -> Path:
    """``fig.savefig(path, **savefig)`` (a matplotlib figure), written atomically; the format is
    the path's suffix unless ``format`` is given."""
    path = Path(path)
    savefig.setdefault("format", path.suffix.lstrip(".").lower() or "png")
    buf = io.BytesIO()
    fig.savefig(buf, **savefig)
    atomic_write_bytes(path, buf.getvalue())
    return path


class LockHeld(OSError):
    """Another process holds the lock: ``pid`` (None when unknown) and what it said it does."""

    def __init__(self, path: Path, pid: int | None, doing: str) -> None:
        super().__init__(f"{path} is held by {'PID ' + str(pid) if pid else 'another process'}")
        self.path = path
        self.pid = pid
        self.doing = doing

    @property
    def holder(self) -> str:
        """ "PID 1234 (airsled train)", or "another process"."""
        who = f"PID {self.pid}" if self.pid else "another process"
        return f"{who} ({self.doing})" if self.doing else who


class FileLock:
    """An exclusive lock on a lock file, holding this process's PID; :meth:`release` (or the
    process's death) frees it. A lock that could not be taken where locks do not work (no
    ``fcntl``, a folder that cannot be written) holds nothing: ``held`` is False."""

    def __init__(self, path: Path, fd: int | None, remove: bool) -> None:
        self.path = path
        self._fd = fd
        self._remove = remove

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Free the lock (idempotent). A removable lock file is removed while still held, so
        that a process that opened it meanwhile finds it gone and opens the new one."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        if self._remove:
            with contextlib.suppress(OSError):
                self.path.unlink()
        else:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
        os.close(fd)

    def __enter__(self) -> FileLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def take_lock(path: str | os.PathLike[str], doing: str = "", *, remove: bool = False) -> FileLock:
    """Take the exclusive lock ``path`` at once or raise :class:`LockHeld` naming its holder.

    The file holds ``"PID doing"``. ``remove``: remove the file on :meth:`FileLock.release`
    (a lock beside a user's folder should leave nothing behind); a lock file that was removed
    or replaced between opening and locking it is opened again."""
    path = Path(path)
    try:
        import fcntl
    except ImportError:  # not POSIX
        return FileLock(path, None, remove)
    for _ in range(100):  # a removed file is opened again; far more tries than ever needed
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        except OSError:
            return FileLock(path, None, remove)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                text = os.read(fd, 4096).decode(errors="replace").strip()
            finally:
                os.close(fd)
            pid, _, doing = text.partition(" ")
            raise LockHeld(path, int(pid) if pid.isdigit() else None, doing) from None
        except OSError:
            os.close(fd)
            return FileLock(path, None, remove)
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path, follow_symlinks=False))
        except OSError:
            same = False
        if not same:  # released and removed by its last holder while this one waited
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {doing}".rstrip().encode() + b"\n")
        return FileLock(path, fd, remove)
    raise OSError(f"{path}: cannot take the lock (it keeps being replaced)")
