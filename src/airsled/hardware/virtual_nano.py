"""The virtual rig's device: a pseudo-terminal that behaves like the flashed Nano, byte for byte.

``airsled virtual-rig`` (or ``python -m airsled.hardware.virtual_rig``) opens a pseudo-terminal,
prints its device path, and answers on it like the Nano running ``firmware/airsled``: the same
banner, frames, sampling, pair averages, failsafe and status (docs/protocol.md), with the
simulator's ``realistic`` model behind it. Any program can open the path with pyserial, as it
would ``/dev/ttyUSB0``; ``airsled train --rig serial:/dev/pts/N`` runs the scheme on it.

Like the Nano, it resets when the port is opened (the DTR reset): a boot delay (the bootloader,
0.7 s by default), then the HELLO banner. Closing the port does not stop it: the sled goes on
moving and the failsafe cuts the motor.

Physics: the compiled kernels of :mod:`airsled.rig.kernels` (thrust with its noise, the wires'
push near the ends, eq. 10-11, the padded ends, the IR sensor's curve, refresh period and noise,
the 10-bit ADC), advanced in ticks of one ADC sampling period (10 ms):
:func:`~airsled.hardware.plant.rig_tick`
composes them, nothing is re-implemented. A motor command takes effect ``latency_steps`` x dt
after it arrives (the realistic model's actuation latency). The wires' random push is drawn
per tick, the thrust noise averages the force samples of each tick (10 at 1 kHz).

Speed: at ``--speed K`` the rig's physical time runs K times faster than the wall clock. The
device's clock (its timestamps) counts wall-clock microseconds and it advertises its periods
divided by K (sample 10/K ms, control 50/K ms, failsafe 250/K ms), so a host that follows the
advertised period (:class:`~airsled.hardware.serial_rig.SerialRig` does) steps K times faster
and sees the same physics per step. Fault times are given in the rig's physical seconds, so a
fault scenario happens at the same step at any speed.

Faults (:class:`Faults`): bytes dropped or corrupted on the line (both directions), sensor
dropouts (the sensor output reads 0 V: the ADC code is 0, out of range), a disconnect after N
seconds (the pseudo-terminal closes, as a USB unplug), a reboot after N seconds (reset, boot
delay, banner again, all firmware state lost; the sled keeps moving).

Linux only (pseudo-terminal hang-up semantics are used to see the port being opened).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from airsled.hardware.device import NANO, DeviceConfig
from airsled.hardware.device_options import check_speed
from airsled.hardware.device_pty import DevicePty, EmulatedDevice, serve
from airsled.hardware.plant import rig_tick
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
    position_to_um,
)
from airsled.params import RigProfile
from airsled.rig import kernels

__all__ = ["Faults", "VirtualRig", "run_virtual_rig"]

_U32 = 0xFFFFFFFF


@dataclass(frozen=True)
class Faults:
    """Faults the virtual rig injects. Times are the rig's physical seconds after the host
    first opens the port (at ``--speed K`` they pass K times faster than wall-clock seconds)."""

    byte_drop: float = 0.0
    """Probability that a byte on the line is lost (each direction)."""
    byte_corrupt: float = 0.0
    """Probability that a byte on the line has one bit flipped (each direction)."""
    dropout_prob: float = 0.0
    """Probability, at each ADC sample, that a sensor dropout of ``dropout_for`` s begins."""
    dropout_after: float | None = None
    """One sensor dropout of ``dropout_for`` s begins this long after connection."""
    dropout_for: float = 0.5
    """Length of each sensor dropout (s)."""
    disconnect_after: float | None = None
    """The line goes dead (the pseudo-terminal closes) this long after connection."""
    reboot_after: float | None = None
    """The device resets this long after connection (once)."""

    def __post_init__(self) -> None:
        for name in ("byte_drop", "byte_corrupt", "dropout_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(
                    f"{name} must be a probability in [0, 1], got {getattr(self, name)}"
                )
        for name in ("dropout_after", "disconnect_after", "reboot_after"):
            value = getattr(self, name)
            if value is not None and not 0 <= value < math.inf:
                raise ValueError(f"{name} must be a finite number of seconds >= 0, got {value}")
        if not 0 < self.dropout_for < math.inf:
            raise ValueError(
                f"dropout_for must be a finite number of seconds > 0, got {self.dropout_for}"
            )

    @property
    def on_line(self) -> bool:
        return self.byte_drop > 0 or self.byte_corrupt > 0


class _Firmware:
    """The sketch's state (firmware/airsled/airsled.ino), reset at every boot."""

    def __init__(self, boot_wall: float) -> None:
        self.boot_wall = boot_wall
        self.decoder = FrameDecoder()
        self.invalid_frames = 0
        self.rx_errors_reported = 0
        self.motor = 0
        self.failsafe = True  # no command yet: held at 0, not counted as a trip
        self.failsafe_trips = 0
        self.last_command = boot_wall
        self.last_status = boot_wall
        self.seq = 0
        self.samples_in_pair = 0
        self.first_position = 0.0
        self.first_code = 0
        self.first_out_of_range = False
        self.sensor_out_of_range = False

    def time_us(self, wall: float) -> int:
        return int((wall - self.boot_wall) * 1e6) & _U32

    def rx_errors(self) -> int:
        return (min(self.decoder.crc_errors, 0xFFFF) + self.invalid_frames) & 0xFFFF


class VirtualRig(EmulatedDevice):
    """A virtual Nano on a pseudo-terminal; see the module docstring.

    Parameters
    ----------
    profile:
        The physics; default ``RigProfile(model="realistic")``. Its sensor and ADC constants
        are also the firmware's calibration (they match ``config.h``; a test checks it). Its
        ``model`` field is not read: the virtual rig always runs the realistic chain.
    speed:
        Physical time per wall-clock time (K of ``--speed K``).
    seed:
        Seeds the physics noise and the faults (None: fresh entropy).
    faults:
        What to inject (:class:`Faults`).
    start_x:
        Where the sled rests at start (m).
    boot_delay:
        The bootloader's run time after a reset, in the rig's physical seconds (Nano: 0.5-1 s).
    device:
        The firmware constants to emulate (default: the shipped firmware).
    symlink:
        Also make this path a symbolic link to the device (like socat's ``link=``).
    """

    def __init__(
        self,
        profile: RigProfile | None = None,
        *,
        speed: float = 1.0,
        seed: int | None = None,
        faults: Faults | None = None,
        start_x: float = 0.0,
        boot_delay: float = 0.7,
        device: DeviceConfig = NANO,
        symlink: str | os.PathLike[str] | None = None,
    ) -> None:
        check_speed(speed)
        if not 0 <= boot_delay < math.inf:
            raise ValueError(
                f"boot_delay must be a finite number of seconds >= 0, got {boot_delay}"
            )
        self.profile = profile or RigProfile(model="realistic")
        if not 0.0 <= start_x <= self.profile.track_length:
            raise ValueError(f"start_x must be on the track [0, {self.profile.track_length}]")
        self.p = self.profile.kernel_params()
        self.speed = float(speed)
        self.stepped = self.speed == 0
        """Stepped mode (speed 0): the device's clock advances only by one control period
        per MOTOR command, never by itself (see :meth:`run`)."""
        clock = 1.0 if self.stepped else self.speed  # device-clock seconds per rig second
        self.faults = faults or Faults()
        self.device = device
        self.hello = device.hello(speed=clock, stepped=self.stepped)
        # The schedule runs on the periods as advertised (rounded to whole us), so what the
        # host measures and what the device claims agree exactly.
        self.tick_wall = self.hello.sample_period_us * 1e-6
        self.tick_rig = self.profile.adc_period
        self.rate = self.tick_rig / self.tick_wall  # effective speed
        self.boot_delay_wall = boot_delay / clock
        self.failsafe_wall = self.hello.failsafe_timeout_us * 1e-6
        self.status_wall = device.status_period_us * 1e-6 / clock
        self.control_wall = device.control_period_us * 1e-6 / clock
        self.latency_rig = self.profile.latency_steps * self.profile.dt

        seeds = np.random.SeedSequence(seed).spawn(2)
        self.rng = np.random.default_rng(seeds[0])
        self.fault_rng = np.random.default_rng(seeds[1])
        self.state = kernels.new_state()
        kernels.place(self.state, self.p, float(start_x), 0.0)
        rig_tick(kernels.new_state(), self.p, 0.0, self.tick_rig, np.random.default_rng(0))

        self.stats: collections.Counter[str] = collections.Counter()
        """Bytes in/out, bytes lost to faults, to a closed port or a full buffer; late ticks."""
        self.pty = DevicePty(symlink, self.stats)
        self.path = self.pty.path
        """The device path a host opens (``/dev/pts/N``)."""

        self._init_loop()
        self._fw: _Firmware | None = None
        self._boot_at: float | None = None
        self._rig_time = 0.0
        self._last_tick_wall = 0.0
        self._motor_queue: collections.deque[tuple[float, float]] = collections.deque()
        self.motor_applied = 0.0
        """The motor value the propeller runs at now (after the latency)."""
        self._connected_at: float | None = None
        self._dropout_until = -math.inf
        self._fired: set[str] = set()
        self.boots = 0
        """Boots (resets) so far."""
        self.stopped_because: str | None = None

    # -- public --------------------------------------------------------------------------
    def true_state(self) -> tuple[float, float]:
        """The model's exact (x, v), which a physical rig cannot know."""
        return float(self.state[kernels.X]), float(self.state[kernels.V])

    @property
    def failsafe(self) -> bool:
        """The emulated firmware holds the motor at 0 (or is not running)."""
        return self._fw is None or self._fw.failsafe

    @property
    def commanded_motor(self) -> int:
        """The motor value the emulated firmware applies now (0 while it is not running)."""
        return 0 if self._fw is None else self._fw.motor

    @property
    def rx_errors(self) -> int:
        """The emulated firmware's count of bad frames received since its boot."""
        return 0 if self._fw is None else self._fw.rx_errors()

    @property
    def running(self) -> bool:
        """The emulated sketch runs (booted, not in the bootloader)."""
        return self._fw is not None

    def run(self, duration: float | None = None) -> str:
        """Serve the device until stopped, a disconnect fault, or ``duration`` wall seconds.

        Returns why it stopped: ``"stopped"``, ``"disconnect"`` or ``"duration"``.

        In stepped mode the device's clock is virtual: it stands still until a MOTOR command
        arrives, then runs one control period (ticks, readings, status, failsafe, faults) as
        fast as the CPU allows, before the next frame is read. A reset (the port opening, a
        reboot fault) runs the bootloader's time and one control period with the motor off
        at once, so that the banner and the first readings are there for the host.
        """
        if self.stepped:
            return self._run_stepped(duration)
        start = time.perf_counter()
        end = math.inf if duration is None else start + duration
        self._last_tick_wall = start
        next_tick = start + self.tick_wall
        reason = "stopped"
        try:
            while not self._stop.is_set():
                now = time.perf_counter()
                if now >= end:
                    reason = "duration"
                    break
                self._watch_port(now)
                if self.pty.is_open:
                    self._read_input(now)
                if self._boot_at is not None and now >= self._boot_at:
                    self._boot(self._boot_at)
                if now - next_tick > 0.25:  # the process stalled: do not replay the backlog
                    skipped = int((now - next_tick) / self.tick_wall)
                    self.stats["late_ticks"] += skipped
                    next_tick += skipped * self.tick_wall
                while now >= next_tick:
                    self._tick(next_tick)
                    next_tick += self.tick_wall
                self._firmware_periodic(now)
                if self._check_faults(time.perf_counter()):
                    reason = "disconnect"
                    break
                self._idle(min(next_tick, self._next_firmware_event(), end))
        finally:
            self.stopped_because = reason
            self.pty.close()
        return reason

    def _run_stepped(self, duration: float | None) -> str:
        end = math.inf if duration is None else time.perf_counter() + duration
        self._vnow = 0.0  # the device's clock (s), virtual
        self._next_tick = self.tick_wall
        reason = "stopped"
        try:
            while not self._stop.is_set():
                if time.perf_counter() >= end:
                    reason = "duration"
                    break
                self._watch_port(self._vnow)
                if self._boot_at is not None and self._advance_to(self._vnow):
                    reason = "disconnect"
                    break
                if self.pty.is_open and self._read_input(self._vnow):
                    reason = "disconnect"
                    break
                self.pty.wait(0.02)
        finally:
            self.stopped_because = reason
            self.pty.close()
        return reason

    def _advance_to(self, until: float) -> bool:
        """Stepped mode: run the device's clock on to ``until`` (and through a pending boot
        and one control period after it). True when a disconnect fault fired."""
        while True:
            if self._boot_at is not None:
                until = max(until, self._boot_at + self.control_wall)
            t = self._next_tick
            if t > until + 1e-12:
                break
            if self._boot_at is not None and t >= self._boot_at:
                self._boot(self._boot_at)
            self._tick(t)
            self._next_tick = t + self.tick_wall
            self._vnow = t
            self._firmware_periodic(t)
            if self._check_faults(t):
                return True
        self._vnow = until
        return False

    # -- the port ------------------------------------------------------------------------
    def _watch_port(self, now: float) -> None:
        if self.pty.watch() == "opened":
            if self._connected_at is None:
                self._connected_at = self._rig_time_at(now)
            self._reset(now)  # opening the port pulses DTR: the Nano resets

    def _idle(self, until: float) -> None:
        self.pty.wait(until - time.perf_counter())

    def _read_input(self, now: float) -> bool:
        """Serve what the host sent. In stepped mode each MOTOR command then runs the clock
        one control period on; True when a disconnect fault fired meanwhile."""
        data = self.pty.read()
        if not data:
            return False
        data = self._line_faults(data, "in")
        fw = self._fw
        if fw is None:  # in the bootloader: the sketch does not see these bytes
            return False
        for frame in fw.decoder.feed(data):
            fw = self._fw  # a reboot fault may have replaced it during a stepped period
            if fw is None:
                return False
            if self.stepped:
                now = self._vnow
            try:
                msg = parse_message(frame)
            except ProtocolError:
                fw.invalid_frames += 1
                continue
            if isinstance(msg, Motor):
                self._command_motor(msg.value, now)
                fw.last_command = now
                if fw.failsafe:
                    fw.failsafe = False
                    self._send_status(now)
                if self.stepped and self._advance_to(now + self.control_wall):
                    return True
            elif isinstance(msg, Ping):
                self._send(Pong(msg.nonce, fw.time_us(now)).encode())
            elif isinstance(msg, HelloRequest):
                self._send(self.hello_as(Hello.REQUESTED).encode())
            else:  # device-to-host types sent to the device
                fw.invalid_frames += 1
        return False

    def hello_as(self, reason: int) -> Hello:
        """The banner this device sends for ``reason``."""
        return dataclasses.replace(self.hello, reason=reason)

    def _line_faults(self, data: bytes, direction: str) -> bytes:
        f = self.faults
        if not f.on_line:
            return data
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        n = buf.size
        if f.byte_corrupt > 0:
            hit = self.fault_rng.random(n) < f.byte_corrupt
            if hit.any():
                bits = self.fault_rng.integers(0, 8, size=int(hit.sum()))
                buf[hit] ^= (1 << bits).astype(np.uint8)
                self.stats[f"bytes_corrupted_{direction}"] += int(hit.sum())
        if f.byte_drop > 0:
            keep = self.fault_rng.random(n) >= f.byte_drop
            self.stats[f"bytes_dropped_{direction}"] += int(n - keep.sum())
            buf = buf[keep]
        return buf.tobytes()

    def _send(self, frame: bytes) -> None:
        if not self.pty.is_open:
            self.stats["bytes_lost_port_closed"] += len(frame)
            return
        self.pty.write(self._line_faults(frame, "out"))

    # -- time and physics ------------------------------------------------------------------
    def _rig_time_at(self, wall: float) -> float:
        return self._rig_time + (wall - self._last_tick_wall) * self.rate

    def _command_motor(self, value: float, wall: float) -> None:
        if self._fw is not None:
            self._fw.motor = int(value)
        self._motor_queue.append((self._rig_time_at(wall) + self.latency_rig, float(value)))

    def _tick(self, wall: float) -> None:
        t0 = self._rig_time
        queue = self._motor_queue
        while queue and queue[0][0] <= t0 + 1e-12:
            self.motor_applied = queue.popleft()[1]
        if self.faults.dropout_prob > 0 and self.fault_rng.random() < self.faults.dropout_prob:
            self._dropout_until = max(self._dropout_until, t0 + self.faults.dropout_for)
        code = rig_tick(self.state, self.p, self.motor_applied, self.tick_rig, self.rng)
        if t0 < self._dropout_until:
            code = 0  # sensor output lost: the ADC input reads 0 V
        self._rig_time = t0 + self.tick_rig
        self._last_tick_wall = wall
        if self._fw is not None:
            self._sample(int(code), wall)

    def _check_faults(self, now: float) -> bool:
        """Fire the timed faults that are due; True when the line must go dead."""
        if self._connected_at is None:
            return False
        f = self.faults
        since = self._rig_time - self._connected_at
        if (
            f.dropout_after is not None
            and "dropout" not in self._fired
            and since >= f.dropout_after
        ):
            self._fired.add("dropout")
            self._dropout_until = max(self._dropout_until, self._rig_time + f.dropout_for)
        if f.reboot_after is not None and "reboot" not in self._fired and since >= f.reboot_after:
            self._fired.add("reboot")
            self._reset(now)
        if f.disconnect_after is not None and since >= f.disconnect_after:
            self._fired.add("disconnect")
            return True
        return False

    # -- the firmware ------------------------------------------------------------------------
    def _reset(self, wall: float) -> None:
        """RESET low: pins float (the motor board sees no PWM, motor off), then the bootloader."""
        self._fw = None
        self._boot_at = wall + self.boot_delay_wall
        self._motor_queue.clear()
        self._motor_queue.append((self._rig_time_at(wall), 0.0))

    def _boot(self, wall: float) -> None:
        self._boot_at = None
        self._fw = _Firmware(wall)
        self.boots += 1
        self._send(self.hello_as(Hello.BOOT).encode())
        self._send_status(wall)

    def _send_status(self, wall: float) -> None:
        fw = self._fw
        assert fw is not None
        flags = 0
        if fw.failsafe:
            flags |= Status.FAILSAFE
        if fw.sensor_out_of_range:
            flags |= Status.SENSOR_RANGE
        rx = fw.rx_errors()
        if rx != fw.rx_errors_reported:
            flags |= Status.RX_ERROR
        fw.rx_errors_reported = rx
        fw.last_status = wall
        status = Status(flags, fw.motor, fw.failsafe_trips & 0xFFFF, rx, fw.time_us(wall))
        self._send(status.encode())

    def _sample(self, code: int, wall: float) -> None:
        """``sample_sensor`` of the sketch: calibration, range check, pair average, READING."""
        fw = self._fw
        assert fw is not None
        position = float(kernels.code_to_position(self.p, code))
        out_of_range = not (self.device.range_min_m <= position <= self.device.range_max_m)
        fw.sensor_out_of_range = out_of_range
        if fw.samples_in_pair == 0:
            fw.first_position, fw.first_code = position, code
            fw.first_out_of_range = out_of_range
            fw.samples_in_pair = 1
            return
        fw.samples_in_pair = 0
        reading = Reading(
            seq=fw.seq,
            time_us=fw.time_us(wall),
            position_um=position_to_um((fw.first_position + position) * 0.5),
            code_a=fw.first_code,
            code_b=code,
            flags=Reading.OUT_OF_RANGE if (fw.first_out_of_range or out_of_range) else 0,
        )
        fw.seq = (fw.seq + 1) & 0xFFFF
        self._send(reading.encode())

    def _firmware_periodic(self, now: float) -> None:
        fw = self._fw
        if fw is None:
            return
        if not fw.failsafe and now - fw.last_command >= self.failsafe_wall:
            # the Nano's timer does not stall as this process may: the trip happens, and is
            # stamped, when it was due, however late the loop got here
            due = fw.last_command + self.failsafe_wall
            fw.motor = 0
            self._motor_queue.append((self._rig_time_at(due) + self.latency_rig, 0.0))
            fw.failsafe = True
            fw.failsafe_trips += 1
            self._send_status(due)
        if now - fw.last_status >= self.status_wall:
            self._send_status(now)

    def _next_firmware_event(self) -> float:
        if self._boot_at is not None:
            return self._boot_at
        fw = self._fw
        if fw is None:
            return math.inf
        due = fw.last_status + self.status_wall
        if not fw.failsafe:
            due = min(due, fw.last_command + self.failsafe_wall)
        return due


# --------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------
def run_virtual_rig(
    profile: RigProfile | None = None,
    *,
    speed: float = 1.0,
    seed: int | None = None,
    faults: Faults | None = None,
    start_x: float = 0.0,
    boot_delay: float = 0.7,
    symlink: str | None = None,
    duration: float | None = None,
    on_ready: Callable[[VirtualRig], None] | None = None,
) -> str:
    """Open a virtual rig and serve it in this thread until Ctrl-C, a disconnect fault or
    ``duration`` wall seconds. ``on_ready`` gets the rig once its device path exists (default:
    print the path on stdout, flushed). Returns why it stopped."""
    rig = VirtualRig(
        profile,
        speed=speed,
        seed=seed,
        faults=faults,
        start_x=start_x,
        boot_delay=boot_delay,
        symlink=symlink,
    )
    return serve(rig, duration, on_ready)
