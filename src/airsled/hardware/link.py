"""The serial link to the rig's Nano: a reader thread that decodes frames and keeps the newest.

:class:`SerialLink` owns an open pyserial port. Its thread reads whatever arrives, decodes
frames (:class:`~airsled.hardware.protocol.FrameDecoder`) and keeps:

* the newest :class:`~airsled.hardware.protocol.Reading` values in a bounded buffer, which the
  control loop empties every step (:meth:`SerialLink.take_readings`), as the paper's host
  emptied the Nano's serial buffer (§4.1);
* the latest :class:`~airsled.hardware.protocol.Status` and
  :class:`~airsled.hardware.protocol.Hello`;
* counters: frames, CRC errors, protocol errors, readings lost (gaps in the sequence number),
  and boots seen (HELLO frames sent after a reset).

A read or write failure ends the thread and is kept in :attr:`SerialLink.error`; every later
call raises :class:`LinkError` with that one line. The link never raises from its thread.
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

from airsled.hardware.protocol import (
    FrameDecoder,
    Hello,
    HelloRequest,
    Motor,
    Ping,
    Pong,
    ProtocolError,
    Reading,
    Status,
    parse_message,
)

__all__ = ["LinkError", "SerialLink", "TimedReading", "SerialPort", "set_thread_realtime"]


def set_thread_realtime(priority: int) -> str | None:
    """Run the calling thread under SCHED_FIFO at ``priority`` (1-99), Linux.

    Returns None on success, else why not (one line). A loaded machine otherwise delays a
    woken thread by a scheduler slice (about 3 ms): that, not Python, dominates the control
    loop's jitter there. Needs CAP_SYS_NICE or an rtprio limit (``ulimit -r``), e.g.
    ``@users - rtprio 20`` in /etc/security/limits.d/, or ``sudo setcap cap_sys_nice+ep`` on
    the Python binary.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "real-time scheduling is not available on this OS"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return "not permitted: needs CAP_SYS_NICE or an rtprio limit (ulimit -r)"
    except OSError as exc:
        return f"sched_setscheduler failed: {exc}"
    return None


class LinkError(RuntimeError):
    """The serial link failed (port closed, device unplugged, write error)."""


class SerialPort(Protocol):
    """The part of ``serial.Serial`` the link uses."""

    timeout: float | None

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class TimedReading:
    """A reading with the host's monotonic clock (``time.perf_counter``) at its arrival."""

    reading: Reading
    host_time: float


class SerialLink:
    """Reader thread and writer for one open port; see the module docstring.

    ``max_readings`` bounds the reading buffer (the oldest are dropped first); the control
    loop takes them all every step, so it only matters when the loop stalls.
    ``realtime_priority`` runs the reader thread under SCHED_FIFO (see
    :func:`set_thread_realtime`), so that it is not the thread holding Python's GIL when it
    is preempted.
    """

    def __init__(
        self,
        port: SerialPort,
        *,
        name: str = "serial",
        max_readings: int = 64,
        realtime_priority: int | None = None,
    ) -> None:
        self.port = port
        self.realtime_priority = realtime_priority
        self.name = name
        self._decoder = FrameDecoder()
        self._readings: collections.deque[TimedReading] = collections.deque(maxlen=max_readings)
        self._cond = threading.Condition()
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._nonces = itertools.count(1)
        self._pongs: dict[int, tuple[Pong, float]] = {}
        self.error: str | None = None
        """Why the link failed (one line), or None while it works."""
        self.hello: Hello | None = None
        """The newest banner."""
        self.boots = 0
        """HELLO frames with reason BOOT seen: each is one device (re)start."""
        self.status: Status | None = None
        """The newest STATUS."""
        self.protocol_errors = 0
        """CRC-valid frames with an unknown type or a wrong length."""
        self.readings_received = 0
        self.readings_lost = 0
        """Readings missing from the sequence numbers (lost or corrupted on the line)."""
        self.bytes_received = 0
        self._last_seq: int | None = None

    # -- thread --------------------------------------------------------------------------
    def start(self) -> SerialLink:
        """Start the reader thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._run, name=f"airsled-link-{self.name}", daemon=True
            )
            self._thread.start()
        return self

    def _run(self) -> None:
        port = self.port
        if self.realtime_priority is not None:
            set_thread_realtime(self.realtime_priority)  # the caller reports a refusal
        try:
            while not self._stop.is_set():
                data = port.read(max(1, port.in_waiting))
                if data:
                    self._receive(data, time.perf_counter())
        except Exception as exc:  # the port's failure modes vary by OS and driver
            if not self._stop.is_set():
                self._fail(f"serial link {self.name} lost: {type(exc).__name__}: {exc}")

    def _fail(self, message: str) -> None:
        with self._cond:
            if self.error is None:
                self.error = message
            self._cond.notify_all()

    def _receive(self, data: bytes, now: float) -> None:
        frames = self._decoder.feed(data)
        with self._cond:
            self.bytes_received += len(data)
            for frame in frames:
                try:
                    msg = parse_message(frame)
                except ProtocolError:
                    self.protocol_errors += 1
                    continue
                if isinstance(msg, Reading):
                    if self._last_seq is not None:
                        self.readings_lost += (msg.seq - self._last_seq - 1) % 0x10000
                    self._last_seq = msg.seq
                    self.readings_received += 1
                    self._readings.append(TimedReading(msg, now))
                elif isinstance(msg, Status):
                    self.status = msg
                elif isinstance(msg, Hello):
                    self.hello = msg
                    if msg.reason == Hello.BOOT:
                        # readings from before a boot belong to the device's previous life
                        self.boots += 1
                        self._last_seq = None
                        self._readings.clear()
                elif isinstance(msg, Pong):
                    self._pongs[msg.nonce] = (msg, now)
                else:  # a host-to-device message coming back: a loop-back or a wiring fault
                    self.protocol_errors += 1
            if frames:
                self._cond.notify_all()

    # -- state -----------------------------------------------------------------------------
    @property
    def crc_errors(self) -> int:
        return self._decoder.crc_errors

    @property
    def bytes_skipped(self) -> int:
        return self._decoder.bytes_skipped

    def check(self) -> None:
        """Raise :class:`LinkError` if the link has failed."""
        if self.error is not None:
            raise LinkError(self.error)

    def stats(self) -> dict[str, Any]:
        """Counters of the link, for the run record."""
        with self._cond:
            return {
                "bytes_received": self.bytes_received,
                "frames": self._decoder.frames,
                "crc_errors": self._decoder.crc_errors,
                "bytes_skipped": self._decoder.bytes_skipped,
                "protocol_errors": self.protocol_errors,
                "readings_received": self.readings_received,
                "readings_lost": self.readings_lost,
                "boots": self.boots,
            }

    def take_readings(self) -> list[TimedReading]:
        """All readings received since the last call, oldest first; empties the buffer."""
        with self._cond:
            out = list(self._readings)
            self._readings.clear()
        return out

    def wait(self, predicate: Any, timeout: float) -> bool:
        """Wait until ``predicate()`` (called under the link's lock) is true, or time out.

        Returns the predicate's value; raises :class:`LinkError` if the link fails meanwhile.
        """
        deadline = time.perf_counter() + timeout
        with self._cond:
            while True:
                if self.error is not None:
                    raise LinkError(self.error)
                if predicate():
                    return True
                left = deadline - time.perf_counter()
                if left <= 0:
                    return False
                self._cond.wait(left)

    def wait_hello(self, timeout: float, request_after: float | None = 1.5) -> Hello | None:
        """Wait for a banner. Opening a Nano's port resets it (DTR), and its bootloader runs
        0.5-1 s before the sketch sends HELLO; a device that was not reset never sends one by
        itself, so after ``request_after`` seconds ask for it (HELLO_REQUEST), then every
        second. Returns the banner, or None on time-out."""
        start = time.perf_counter()
        next_request = None if request_after is None else start + request_after
        while True:
            now = time.perf_counter()
            left = start + timeout - now
            if left <= 0:
                return None
            step = left if next_request is None else max(0.0, min(left, next_request - now))
            if self.wait(lambda: self.hello is not None, step):
                return self.hello
            if next_request is not None and time.perf_counter() >= next_request:
                self.send(HelloRequest().encode())
                next_request += 1.0

    def wait_readings(self, count: int, timeout: float) -> bool:
        """Wait until at least ``count`` readings are buffered."""
        return self.wait(lambda: len(self._readings) >= count, timeout)

    # -- writing -------------------------------------------------------------------------
    def send(self, frame: bytes) -> None:
        """Write one encoded frame; :class:`LinkError` if the port fails."""
        self.check()
        try:
            with self._write_lock:
                self.port.write(frame)
        except Exception as exc:
            self._fail(f"serial link {self.name} lost on write: {type(exc).__name__}: {exc}")
            raise LinkError(self.error) from exc

    def send_motor(self, value: int) -> None:
        """Command the motor (0-100); each valid command also feeds the device's failsafe."""
        self.send(Motor(value).encode())

    def command_and_sync(self, value: int, timeout: float) -> bool:
        """Command the motor and PING in one write; wait for the PONG. A device answers
        frames in order, so once the PONG is in, everything it sent for the command is too
        (a stepped device: the whole control period). False on time-out."""
        nonce = next(self._nonces) & 0xFFFF
        self.send(Motor(value).encode() + Ping(nonce).encode())
        if not self.wait(lambda: nonce in self._pongs, timeout):
            return False
        with self._cond:
            self._pongs.pop(nonce, None)
        return True

    def ping(self, timeout: float = 1.0) -> float | None:
        """Round-trip time of a PING (s), or None if no PONG came back in time."""
        nonce = next(self._nonces) & 0xFFFF
        sent = time.perf_counter()
        self.send(Ping(nonce).encode())
        if not self.wait(lambda: nonce in self._pongs, timeout):
            return None
        with self._cond:
            _, received = self._pongs.pop(nonce)
        return received - sent

    # -- shutdown --------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the thread and close the port (idempotent)."""
        self._stop.set()
        # The reader returns within the port's read timeout; close the port after it, so the
        # thread is never inside read() on a closed descriptor.
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        with contextlib.suppress(Exception):  # closing a failed port may fail again
            self.port.close()
