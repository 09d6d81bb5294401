"""The serial link to the rig's Nano: a reader thread that decodes frames and keeps the newest.

:class:`SerialLink` owns an open pyserial port. Its thread reads whatever arrives, decodes
frames (:class:`~airsled.hardware.protocol.FrameDecoder`) and keeps:

* the newest :class:`~airsled.hardware.protocol.Reading` values in a bounded buffer, which the
  control loop empties every step (:meth:`SerialLink.take_readings`), as the paper's host
  emptied the Nano's serial buffer (§4.1);
* the latest :class:`~airsled.hardware.protocol.Status` and
  :class:`~airsled.hardware.protocol.Hello`;
* counters: frames, CRC errors, protocol errors, readings lost (gaps in the sequence number),
  boots seen (HELLO frames sent after a reset), and for a stepped device the replies asked for
  again and the commands sent again (:meth:`SerialLink.command_and_sync`);
  :meth:`SerialLink.describe_line` says them in one phrase.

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
        self._awaited: set[int] = set()  # the nonces of PINGs whose PONG is still wanted
        self._pong_time_us: int | None = None  # device time of the newest PONG taken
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
        self.replies_lost = 0
        """PINGs sent again because no PONG came within the reply timeout (stepped devices)."""
        self.commands_resent = 0
        """MOTOR commands sent again because the device's clock showed it never got them."""
        self.syncs_failed = 0
        """Commands that no PONG answered before their deadline, however often asked."""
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
                    if msg.nonce in self._awaited:  # a late answer to a finished wait is dropped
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
                "replies_lost": self.replies_lost,
                "commands_resent": self.commands_resent,
                "syncs_failed": self.syncs_failed,
            }

    def describe_line(self) -> str:
        """What the line carried, in one phrase: frames, CRC failures, bytes skipped, readings
        lost, replies asked for again, commands sent again (docs/protocol.md §2.2)."""
        s = self.stats()
        sent = s["readings_received"] + s["readings_lost"]
        parts = [
            f"{s['frames']} frames received",
            f"{s['crc_errors']} failed the CRC",
            f"{s['bytes_skipped']} bytes skipped",
            f"{s['readings_lost']} of {sent} readings lost",
        ]
        if s["protocol_errors"]:
            parts.append(f"{s['protocol_errors']} invalid frames")
        if s["replies_lost"] or s["commands_resent"] or s["syncs_failed"]:
            parts.append(f"{s['replies_lost']} replies asked for again")
            parts.append(f"{s['commands_resent']} commands sent again")
        return ", ".join(parts)

    def line_is_noisy(self) -> bool:
        """Whether the line damaged or lost anything: a CRC failure, a skipped byte, a lost
        reading, a reply asked for again."""
        s = self.stats()
        return any(s[k] for k in ("crc_errors", "bytes_skipped", "readings_lost", "replies_lost"))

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

    def _await_pong(self, nonces: set[int], timeout: float) -> Pong | None:
        """Wait for the PONG of any of ``nonces`` (PINGs of one wait); None on time-out."""
        if not self.wait(lambda: any(n in self._pongs for n in nonces), timeout):
            return None
        with self._cond:
            answered = [self._pongs.pop(n) for n in nonces if n in self._pongs]
        return min(answered, key=lambda pong: pong[1])[0]

    def _new_nonce(self, nonces: set[int]) -> int:
        nonce = next(self._nonces) & 0xFFFF
        with self._cond:
            self._awaited.add(nonce)
        nonces.add(nonce)
        return nonce

    def _forget(self, nonces: set[int]) -> None:
        with self._cond:
            self._awaited -= nonces
            for n in nonces:
                self._pongs.pop(n, None)

    def command_and_sync(
        self,
        value: int,
        timeout: float,
        *,
        reply_timeout: float = 0.25,
        min_advance_us: int | None = None,
    ) -> bool:
        """Command the motor and PING in one write; wait for the PONG. A device answers
        frames in order, so once the PONG is in, everything it sent for the command is too
        (a stepped device: the whole control period). False when ``timeout`` passed without
        one.

        A lost reply is asked for again within the deadline: after ``reply_timeout`` s without
        a PONG, a new PING (never a second MOTOR, which would run a second period); the PONG of
        any of the command's PINGs answers it (:attr:`replies_lost` counts the PINGs sent
        again). With ``min_advance_us`` (a stepped device), the PONG's device time tells
        whether the command ran: a stepped device's clock moves by a control period for each
        MOTOR and by little else, so a PONG less than ``min_advance_us`` after the previous one
        means the MOTOR itself was lost, and it is sent again with a new PING
        (:attr:`commands_resent`). docs/protocol.md §4.1 describes the rule."""
        deadline = time.perf_counter() + timeout
        nonces: set[int] = set()
        frame = Motor(value).encode()
        self.send(frame + Ping(self._new_nonce(nonces)).encode())
        try:
            while True:
                left = deadline - time.perf_counter()
                pong = self._await_pong(nonces, max(0.0, min(reply_timeout, left)))
                if pong is None:
                    if time.perf_counter() >= deadline:
                        self.syncs_failed += 1
                        return False
                    self.replies_lost += 1
                    self.send(Ping(self._new_nonce(nonces)).encode())
                    continue
                previous, self._pong_time_us = self._pong_time_us, pong.time_us
                ran = (
                    min_advance_us is None
                    or previous is None
                    or (pong.time_us - previous) & 0xFFFFFFFF >= min_advance_us
                )
                if ran:
                    return True
                if time.perf_counter() >= deadline:
                    self.syncs_failed += 1
                    return False
                self.commands_resent += 1  # the device's clock stood still: no MOTOR came
                self._pong_time_us = previous
                self._forget(nonces)
                nonces.clear()
                self.send(frame + Ping(self._new_nonce(nonces)).encode())
        finally:
            self._forget(nonces)

    def ping(self, timeout: float = 1.0) -> float | None:
        """Round-trip time of a PING (s), or None if no PONG came back in time."""
        nonces: set[int] = set()
        self._new_nonce(nonces)
        sent = time.perf_counter()
        self.send(Ping(next(iter(nonces))).encode())
        try:
            if not self.wait(lambda: any(n in self._pongs for n in nonces), timeout):
                return None
            with self._cond:
                pong, received = self._pongs.pop(next(iter(nonces)))
            self._pong_time_us = pong.time_us
            return received - sent
        finally:
            self._forget(nonces)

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
