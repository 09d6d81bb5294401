"""The device end of a pseudo-terminal: what the Nano's USB-serial bridge is to the host.

Both emulated devices (the Python virtual rig and the firmware in simavr) present one of these.
A host opens :attr:`DevicePty.path` like any serial port; the device sees the opening as the
hang-up clearing (which on a real Nano pulses DTR and resets it), and what it writes while no
host reads is lost, as a USB bridge loses it.

Both serve the same way too: :func:`serve` announces a device and runs it until Ctrl-C, SIGTERM,
its own stop or a duration.
"""

from __future__ import annotations

import collections
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any, Self


class DevicePty:
    """A raw, non-blocking pseudo-terminal master, its ``/dev/pts/N`` path and an optional
    symlink. ``stats`` counts ``bytes_in``, ``bytes_out``, ``bytes_lost_port_closed`` and
    ``bytes_lost_buffer_full``."""

    def __init__(
        self,
        symlink: str | os.PathLike[str] | None = None,
        stats: collections.Counter[str] | None = None,
    ) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        """The device path a host opens (``/dev/pts/N``)."""
        os.close(slave)  # the host's open() is then seen as the hang-up clearing
        os.set_blocking(master, False)
        self.fd: int | None = master
        self._poller = select.poll()
        self._poller.register(master, select.POLLIN)
        self.symlink = Path(symlink) if symlink is not None else None
        if self.symlink is not None:
            try:
                if self.symlink.exists() and not self.symlink.is_symlink():
                    raise FileExistsError(17, "a file that is not a link is there")
                # a new link, renamed over the old one: the path always names a device
                temp = self.symlink.with_name(f".{self.symlink.name}.{os.getpid()}.{master}")
                temp.unlink(missing_ok=True)
                temp.symlink_to(self.path)
                os.replace(temp, self.symlink)
            except OSError as exc:
                os.close(master)
                self.fd = None
                raise ValueError(
                    f"cannot create the link {symlink} to the device: {exc.strerror}; give a "
                    "new path in a folder you can write"
                ) from None
        self.is_open = False
        """Whether a host has the port open now."""
        self.stats = stats if stats is not None else collections.Counter()

    def watch(self) -> str | None:
        """Look for the host opening or closing the port: ``"opened"``, ``"closed"`` or None."""
        if self.fd is None:
            return None
        events = dict(self._poller.poll(0)).get(self.fd, 0)
        open_now = not events & select.POLLHUP
        if open_now and not self.is_open:
            self.is_open = True
            return "opened"
        if not open_now and self.is_open:
            self.is_open = False
            return "closed"
        return None

    def read(self) -> bytes:
        """What the host has sent (b"" if nothing)."""
        if self.fd is None:
            return b""
        try:
            data = os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: the host closed the port between the poll and the read
            self.is_open = False
            return b""
        self.stats["bytes_in"] += len(data)
        return data

    def write(self, data: bytes) -> None:
        """Send to the host; bytes that find the port closed or its buffer full are lost."""
        if not self.is_open or self.fd is None:
            self.stats["bytes_lost_port_closed"] += len(data)
            return
        try:
            written = os.write(self.fd, data)
        except BlockingIOError:  # the host does not read: the USB bridge drops
            written = 0
        except OSError:
            self.is_open = False
            written = 0
        self.stats["bytes_out"] += written
        if written < len(data):
            self.stats["bytes_lost_buffer_full"] += len(data) - written

    def wait(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for the host to send something."""
        if not self.is_open or self.fd is None:
            # a closed pty reports hang-up at once: sleep instead, checking for the host
            if timeout > 0:
                time.sleep(min(timeout, 0.005))
            return
        self._poller.poll(max(0.0, timeout) * 1e3)

    def close(self) -> None:
        """Close the master (the host sees a hang-up) and remove the symlink if it is still
        this device's (idempotent): a second device started with the same link has replaced
        it, and its link must stay while it runs."""
        fd, self.fd = self.fd, None
        if fd is not None:
            os.close(fd)
        link, self.symlink = self.symlink, None
        if link is not None:
            try:
                if os.readlink(link) == self.path:
                    link.unlink()
            except OSError:  # gone already, or not a link any more: not ours to remove
                pass


class EmulatedDevice:
    """What both emulated devices share: a :class:`DevicePty`, and a ``run`` loop that can
    serve in this thread (the CLI) or in a background thread (:meth:`start`; tests, notebooks).
    Subclasses set ``self.pty`` and implement ``run(duration)``, polling ``self._stop``, and
    may extend :meth:`_release`."""

    pty: DevicePty
    _JOIN_TIMEOUT = 3.0

    def _init_loop(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def run(self, duration: float | None = None) -> str:
        raise NotImplementedError

    def start(self) -> Self:
        """Run in a background thread."""
        if self._thread is None:
            name = f"airsled-{type(self).__name__.lower()}"
            self._thread = threading.Thread(target=self.run, name=name, daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """End :meth:`run` and release the device (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=self._JOIN_TIMEOUT)
        self._release()

    def _release(self) -> None:
        self.pty.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve(rig: Any, duration: float | None, on_ready: Callable[[Any], None] | None) -> str:
    """Announce a device rig (``on_ready``, default: its path on stdout) and run it until
    Ctrl-C, its own stop or ``duration`` wall seconds; always stop it. Returns why it stopped.
    Serves the Python emulation and the firmware in simavr alike."""
    restore = _stop_on_signals()
    try:
        if on_ready is None:
            print(rig.path, flush=True)
        else:
            on_ready(rig)
        return rig.run(duration)
    except KeyboardInterrupt:
        return "interrupted"
    finally:
        rig.stop()
        restore()


def _stop_on_signals() -> Callable[[], None]:
    """In the main thread, make SIGINT and SIGTERM stop the device cleanly (KeyboardInterrupt).
    SIGINT needs it too: a non-interactive shell starts a background job (``cmd &``) with
    SIGINT ignored, so ``kill -INT`` would otherwise do nothing. Returns the undo."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    return restore
