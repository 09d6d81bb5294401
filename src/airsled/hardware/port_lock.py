"""One host per serial port: a second program opening a rig's port fails at once, by name.

Two hosts on one port both "work" for a while: each takes some of the device's frames and both
send motor commands, so each sees a silently degraded run (docs/protocol.md). :func:`lock_port`
takes two locks before a :class:`~airsled.hardware.serial_rig.SerialRig` opens its port:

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

from airsled.io import FileLock, LockHeld, take_lock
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
    (or process death) frees it (:class:`airsled.io.FileLock`)."""

    def __init__(self, port: str, path: Path, lock: FileLock | None) -> None:
        self.port = port
        self.path = path
        self._lock = lock

    def release(self) -> None:
        """Free the lock (idempotent). The file stays: removing it would race a waiter."""
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.release()


def lock_port(port: str) -> PortLock:
    """Take ``port``'s lock file or raise :class:`PortInUse` ("PORT is in use by PID N").

    Where lock files cannot work (no ``fcntl``: not POSIX; the lock folder not writable), the
    returned lock holds nothing and pyserial's own exclusive open is the only guard."""
    path = lock_path(port)
    try:
        lock = take_lock(path)
    except LockHeld as exc:
        who = f"PID {exc.pid}" if exc.pid else "another process"
        raise PortInUse(
            f"{port} is in use by {who} (lock {path}): stop that run first, or give another port"
        ) from None
    return PortLock(port, path, lock if lock.held else None)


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
