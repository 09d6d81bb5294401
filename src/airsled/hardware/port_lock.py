"""One host per serial port: a second program opening a rig's port fails at once, by name.

Two hosts on one port both "work" for a while: each takes some of the device's frames and both
send motor commands, so each sees a silently degraded run (issue #11). :func:`lock_port` takes
two locks before a :class:`~airsled.hardware.serial_rig.SerialRig` opens its port:

* a lock file named after the port's real path (``/run/lock/airsled-dev_ttyUSB0.lock``, or in
  the temporary folder where ``/run/lock`` is not writable) holding the owner's PID under an
  exclusive ``flock``; the kernel drops the lock when the owner dies, even by SIGKILL, so a
  stale file never blocks a port;
* the port itself is then opened with pyserial's ``exclusive=True`` (POSIX), an exclusive
  ``flock`` on the device that other pyserial programs honour too; whoever holds one is found
  in ``/proc/locks`` (Linux) to name its PID.

Both are advisory: a program that takes neither (a terminal emulator) is not kept out.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from airsled.rig.base import RigError

__all__ = ["PortInUse", "PortLock", "lock_dir", "lock_port", "flock_holder"]


class PortInUse(RigError):
    """Another process holds the port."""


def lock_dir() -> Path:
    """Where the lock files go: ``/run/lock`` (FHS) when writable, else the temp folder."""
    run_lock = Path("/run/lock")
    if run_lock.is_dir() and os.access(run_lock, os.W_OK):
        return run_lock
    return Path(tempfile.gettempdir())


def lock_path(port: str) -> Path:
    """The lock file of ``port`` (its real path, so a symlink and its target share one)."""
    real = os.path.realpath(port)
    name = real.strip("/").replace("/", "_") or "port"
    return lock_dir() / f"airsled-{name}.lock"


class PortLock:
    """An exclusive lock on a port's lock file, holding this process's PID; :meth:`release`
    (or process death) frees it."""

    def __init__(self, port: str, path: Path, fd: int | None) -> None:
        self.port = port
        self.path = path
        self._fd = fd

    def release(self) -> None:
        """Free the lock (idempotent). The file stays: removing it would race a waiter."""
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            os.close(fd)


def lock_port(port: str) -> PortLock:
    """Take ``port``'s lock file or raise :class:`PortInUse` ("PORT is in use by PID N").

    Where lock files cannot work (no ``fcntl``: not POSIX; the lock folder not writable), the
    returned lock holds nothing and pyserial's own exclusive open is the only guard."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        return PortLock(port, Path(), None)
    path = lock_path(port)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return PortLock(port, path, None)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            pid = os.read(fd, 32).decode(errors="replace").strip()
        finally:
            os.close(fd)
        who = f"PID {pid}" if pid.isdigit() else "another process"
        raise PortInUse(
            f"{port} is in use by {who} (lock {path}): stop that run first, or give another port"
        ) from None
    except OSError:
        os.close(fd)
        return PortLock(port, path, None)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return PortLock(port, path, fd)


def flock_holder(port: str) -> int | None:
    """The PID holding a ``flock`` on the device file ``port`` (Linux ``/proc/locks``), or
    None when unknown."""
    try:
        st = os.stat(port)
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    key = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in lines:
        parts = line.split()
        # "1: FLOCK  ADVISORY  WRITE 1234 00:1a:5 0 EOF" (a blocked waiter has "->" first)
        if "FLOCK" in parts and key in parts:
            i = parts.index(key)
            with contextlib.suppress(ValueError):
                return int(parts[i - 1])
    return None
