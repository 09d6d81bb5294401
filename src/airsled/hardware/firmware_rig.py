"""Firmware in the loop: the Nano's own firmware, run by simavr, answers on a pseudo-terminal.

``airsled virtual-rig --firmware FILE.elf`` (or ``python -m airsled.hardware.firmware_rig
FILE.elf``) is the virtual rig with the Python emulation of the device replaced by the device:
the very ELF that ``firmware/build.sh`` builds and a user flashes runs, cycle-counted, in
simavr (the C harness ``sim/simavr/harness.c``); its UART0 is the serial port the host opens;
its ADC0 sees the simulated sled's sensor voltage; its motor pin's PWM drives the simulated
propeller. A host opens the printed ``/dev/pts/N`` with pyserial like ``/dev/ttyUSB0``, and
``airsled train --rig serial:/dev/pts/N`` trains against the firmware.

Who does what (docs/firmware.md has the picture):

* the harness (a separate process, line protocol on its stdin/stdout) is the ATmega328P and
  nothing else: it runs the ELF at 16 MHz with VCC = AVCC = AREF = 5 V, keeps simulated time in
  step with the wall clock (``speed`` x), and reports UART bytes, ADC conversion triggers and
  the motor pin's duty, each stamped with the cycle counter;
* this module is the rest of the rig, in simulated time: the pseudo-terminal and the USB
  bridge's DTR reset (opening the port resets the Nano; RESET is then held for the
  bootloader's ``boot_delay``), the motor board (duty -> motor value), and the physics and
  sensor -- the project's one rig model, :func:`airsled.hardware.plant.rig_tick` over
  the kernels of :mod:`airsled.rig.kernels`, exactly as the Python virtual rig composes them.
  Nothing physical is re-implemented in C.

The sensor voltage enters the ADC as whole millivolts (simavr's ADC input). simavr converts
``mV * 1023 / AVCC`` where the datasheet (and :func:`~airsled.rig.kernels.adc_code`) has
``V * 1024 / VREF``: :func:`adc_millivolts` hands simavr the millivolts that make it produce
the project's code exactly, so the firmware sees the ADC codes of the one sensor model.

Speed: at ``speed`` K the simulated clock runs K times the wall clock (the harness throttles by
cycle count). The firmware's constants are built for 1x, so that a host that follows the
advertised period (:class:`~airsled.hardware.serial_rig.SerialRig`) steps K times faster, the
HELLO banner's three periods are divided by K on their way to the host (the only bytes this
bridge ever changes, and only when K != 1): that is what the Python virtual rig advertises. The
device times in READING, STATUS and PONG stay the firmware's own simulated microseconds.

The harness itself (finding or building it, its process and line protocol, the models at the
pins) is :mod:`airsled.hardware.simavr`.

Not modelled: see docs/firmware.md (the pty ignores the baud rate, simavr's peripherals are
approximations, no bootloader runs, the motor board reads the PWM duty linearly).
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import math
import os
import select
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from airsled.config import load_profile
from airsled.hardware.device import NANO, DeviceConfig
from airsled.hardware.device_options import option
from airsled.hardware.device_pty import DevicePty, EmulatedDevice, serve
from airsled.hardware.plant import rig_tick
from airsled.hardware.protocol import (
    CRC_SIZE,
    HEADER_SIZE,
    MAX_FRAME,
    MAX_PAYLOAD,
    SYNC0,
    SYNC1,
    Frame,
    Hello,
    MsgType,
    ProtocolError,
    crc16_ccitt,
)
from airsled.hardware.simavr import (
    BYTE_S,
    F_CPU,
    MCU,
    FirmwareRigError,
    Harness,
    HarnessEvent,
    adc_millivolts,
    check_avr_elf,
    motor_from_duty,
)
from airsled.params import RigProfile
from airsled.rig import kernels

__all__ = ["FirmwareRig", "firmware_rig_command", "main", "run_firmware_rig"]


def _valid_motor(frame: bytes, motor_max: int) -> bool:
    """A MOTOR frame the firmware accepts: its CRC checks and its value is in range."""
    length = frame[2]
    received = frame[-2] | frame[-1] << 8
    if crc16_ccitt(frame[2 : HEADER_SIZE + length]) != received:
        return False
    return length == 1 and frame[HEADER_SIZE] <= motor_max


# --------------------------------------------------------------------------------------
# The sled behind the pins
# --------------------------------------------------------------------------------------
class _Plant:
    """The rig model in simulated time: :func:`rig_tick` between the events the harness
    reports, the motor value changing ``latency`` s after the pin's duty does."""

    def __init__(
        self, profile: RigProfile, rng: np.random.Generator, start_x: float, latency: float
    ) -> None:
        self.profile = profile
        self.p = profile.kernel_params()
        self.rng = rng
        self.state = kernels.new_state()
        kernels.place(self.state, self.p, float(start_x), 0.0)
        self.t = 0.0
        self.latency = latency
        self.motor = 0.0
        """The motor value the propeller runs at now (after the latency)."""
        self._queue: collections.deque[tuple[float, float]] = collections.deque()

    def command(self, t: float, motor: float) -> None:
        self._queue.append((t + self.latency, motor))

    def advance(self, t: float) -> None:
        """Move the sled on to simulated time ``t`` (s)."""
        queue = self._queue
        while queue and queue[0][0] <= t:
            at, motor = queue.popleft()
            if at > self.t:
                rig_tick(self.state, self.p, self.motor, at - self.t, self.rng)
                self.t = at
            self.motor = motor
        if t > self.t:
            rig_tick(self.state, self.p, self.motor, t - self.t, self.rng)
            self.t = t

    def adc_code(self) -> int:
        """The code the ADC converts from the sensor's held (noisy) output now."""
        return int(kernels.adc_code(self.p, self.state[kernels.SENSOR_V]))

    def sensor_held_until(self) -> float:
        """When the IR sensor next refreshes its output (s): until then it holds its value
        (docs/algorithms.md, one measurement every ``sensor_period``), whatever the sled does."""
        return self.t + self.p.sensor_period - self.state[kernels.SENSOR_PHASE]


class _BannerRescaler:
    """At ``speed`` K != 1, divides the HELLO banner's three periods by K on the way to the
    host (as :meth:`DeviceConfig.hello` does for the Python virtual rig); at ``speed`` 0 (the
    stepped mode) sets its control period to 0, what a stepped device advertises. Every other
    byte passes unchanged and in order. The firmware's UART output is clean, so frames are found
    by their header; a candidate HELLO whose CRC does not check passes unchanged."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self._buf = bytearray()
        self._passthrough = 0  # bytes left of a non-HELLO frame already being forwarded
        self.rewritten = 0

    def feed(self, data: bytes) -> bytes:
        if self.speed == 1.0:
            return data
        buf = self._buf
        buf += data
        out = bytearray()
        while buf:
            if self._passthrough:
                n = min(self._passthrough, len(buf))
                out += buf[:n]
                del buf[:n]
                self._passthrough -= n
                continue
            if buf[0] != SYNC0:
                start = buf.find(SYNC0)
                n = len(buf) if start < 0 else start
                out += buf[:n]
                del buf[:n]
                continue
            if len(buf) < HEADER_SIZE:
                break
            if buf[1] != SYNC1 or buf[2] > MAX_PAYLOAD:
                out.append(buf[0])
                del buf[0]
                continue
            total = HEADER_SIZE + buf[2] + CRC_SIZE
            if buf[3] != MsgType.HELLO:
                self._passthrough = total
                continue
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            del buf[:total]
            out += self._rescale(frame)
        return bytes(out)

    def _rescale(self, frame: bytes) -> bytes:
        length = frame[2]
        crc = frame[-2] | frame[-1] << 8
        if crc16_ccitt(frame[2 : HEADER_SIZE + length]) != crc:
            return frame
        try:
            hello = Hello.from_frame(Frame(frame[3], frame[HEADER_SIZE : HEADER_SIZE + length]))
        except ProtocolError:
            return frame
        k = self.speed or 1.0  # stepped: the periods stay the firmware's
        scaled = Hello(
            protocol_version=hello.protocol_version,
            reason=hello.reason,
            firmware_version=hello.firmware_version,
            samples_per_reading=hello.samples_per_reading,
            motor_max=hello.motor_max,
            sample_period_us=round(hello.sample_period_us / k),
            control_period_us=0 if self.speed == 0 else round(hello.control_period_us / k),
            failsafe_timeout_us=round(hello.failsafe_timeout_us / k),
            name=hello.name,
            reserved=hello.reserved,
        )
        self.rewritten += 1
        return scaled.encode()


# --------------------------------------------------------------------------------------
# The rig on a pseudo-terminal
# --------------------------------------------------------------------------------------
class FirmwareRig(EmulatedDevice):
    """The Nano's firmware in simavr behind a pseudo-terminal; see the module docstring.

    Same face as :class:`~airsled.hardware.virtual_nano.VirtualRig` (``path``, ``start``,
    ``run``, ``stop``, ``true_state``, ``boots``, ``stats``), minus its fault injection.

    Parameters
    ----------
    elf:
        The firmware image (``firmware/build/nano/airsled.elf``).
    profile:
        The physics; default ``RigProfile(model="realistic")``, as for the virtual rig.
    speed:
        Simulated time per wall-clock time (K of ``--speed K``), > 0.
    seed:
        Seeds the physics noise (None: fresh entropy).
    start_x:
        Where the sled rests at start (m).
    boot_delay:
        The bootloader's run time after a reset, simulated seconds (Nano: 0.5-1 s); RESET is
        held that long, as no bootloader is in the ELF.
    motor_latency:
        Seconds from a change of the motor pin's duty to the propeller's new thrust; default
        the realistic model's actuation latency, ``latency_steps * dt``.
    motor_pin:
        The sketch's motor pin (5 or 6); default read from ``airsled.ino``.
    symlink:
        Also make this path a symbolic link to the device.
    record:
        Keep every harness event in :attr:`events` (tests).
    """

    def __init__(
        self,
        elf: str | os.PathLike[str],
        profile: RigProfile | None = None,
        *,
        speed: float = 1.0,
        seed: int | None = None,
        start_x: float = 0.0,
        boot_delay: float = 0.7,
        motor_latency: float | None = None,
        motor_pin: int | None = None,
        device: DeviceConfig = NANO,
        symlink: str | os.PathLike[str] | None = None,
        record: bool = False,
        harness: str | os.PathLike[str] | None = None,
    ) -> None:
        if not 0 <= speed < math.inf:
            raise ValueError(f"speed must be a finite number > 0, or 0 (stepped), got {speed}")
        if not 0 <= boot_delay < math.inf:
            raise ValueError(f"boot_delay must be finite seconds >= 0, got {boot_delay}")
        self.profile = profile or RigProfile(model="realistic")
        if self.profile.adc_bits != 10:
            raise ValueError(
                f"the ATmega328P's ADC has 10 bits; the profile says {self.profile.adc_bits}"
            )
        if not 0.0 <= start_x <= self.profile.track_length:
            raise ValueError(f"start_x must be on the track [0, {self.profile.track_length}]")
        self.speed = float(speed)
        self.device = device
        self.boot_delay = float(boot_delay)
        latency = (
            self.profile.latency_steps * self.profile.dt
            if motor_latency is None
            else float(motor_latency)
        )
        self.vref_mv = round(self.profile.adc_vref * 1000)
        self.plant = _Plant(self.profile, np.random.default_rng(seed), start_x, latency)
        # compile the kernels now, not while the firmware waits for its first ADC answer
        rig_tick(kernels.new_state(), self.plant.p, 0.0, 0.01, np.random.default_rng(0))
        self.harness = Harness(
            elf, speed=self.speed, motor_pin=motor_pin, vref_mv=self.vref_mv, binary=harness
        )
        self._rescaler = _BannerRescaler(self.speed)

        self.stats: collections.Counter[str] = collections.Counter()
        """Bytes in/out, bytes lost to a closed port or a full buffer, ADC samples, the
        largest lag behind the wall clock (us)."""
        try:
            self.pty = DevicePty(symlink, self.stats)
        except (OSError, ValueError):
            self.harness.close()
            raise
        self.path = self.pty.path
        """The device path a host opens (``/dev/pts/N``)."""

        self._init_loop()
        self._resetting = False
        self._reached = False  # stepped mode: the harness reached the time asked for
        self.duty = 0.0
        """The motor pin's PWM duty now (0..1)."""
        self.boots = 0
        """Resets (port openings) so far."""
        self.events: list[HarnessEvent] = []
        """Every harness event, when ``record`` is set."""
        self.record = record
        self.stopped_because: str | None = None
        self.error: str | None = None
        """Why the simulated firmware stopped, if it did."""

    # -- public --------------------------------------------------------------------------
    @property
    def sim_time(self) -> float:
        """Simulated seconds since the harness started (the newest event's stamp)."""
        return self.harness.cycle / F_CPU

    def true_state(self) -> tuple[float, float]:
        """The model's exact (x, v), which a physical rig cannot know."""
        return float(self.plant.state[kernels.X]), float(self.plant.state[kernels.V])

    @property
    def motor_applied(self) -> float:
        """The motor value the propeller runs at now (after the latency)."""
        return self.plant.motor

    @property
    def commanded_motor(self) -> int:
        """The motor command the pin's duty encodes (the firmware's 0-100, rounded)."""
        return round(self.duty * self.profile.motor_max) if self.duty > 0 else 0

    def _release(self) -> None:
        self.harness.close()
        self.pty.close()

    def run(self, duration: float | None = None) -> str:
        """Serve the device until stopped, the firmware stops, or ``duration`` wall seconds.

        Returns why it stopped: ``"stopped"``, ``"duration"`` or ``"firmware: ..."``.

        At ``speed`` 0 (stepped) the simulated clock stands still until the host sends a
        frame: a MOTOR command runs one control period (less the time lent to the frames
        before it), any other frame a short answer window (its bytes at the baud rate and the
        reply's, plus 2 ms), so a PING sent after a command is answered after that period's
        readings; opening the port runs the bootloader's delay and two control periods."""
        if self.speed == 0:
            return self._run_stepped(duration)
        end = math.inf if duration is None else time.perf_counter() + duration
        reason = "stopped"
        hfd = self.harness.fd
        try:
            while not self._stop.is_set():
                if time.perf_counter() >= end:
                    reason = "duration"
                    break
                self._watch_port()
                pfd = self.pty.fd
                fds = [hfd, pfd] if self.pty.is_open and pfd is not None else [hfd]
                buffered = self.harness.buffered
                readable, _, _ = select.select(fds, [], [], 0.0 if buffered else 0.005)
                if pfd is not None and pfd in readable:
                    self._read_host()
                harness_due = buffered or hfd in readable or not self.harness.alive
                try:
                    served = not harness_due or self._serve_harness()
                except FirmwareRigError as exc:  # the harness went away mid-conversation
                    self.error, served = str(exc), False
                if not served:
                    reason = f"firmware: {self.error}"
                    break
        finally:
            self.stopped_because = reason
            self.harness.close()
            self.pty.close()
        return reason

    def _run_stepped(self, duration: float | None) -> str:
        end = math.inf if duration is None else time.perf_counter() + duration
        reason = "stopped"
        self._sim_target = 0.0
        self._lent = 0.0
        self._host_buf = bytearray()
        control = self.device.control_period_us * 1e-6
        try:
            while not self._stop.is_set():
                if time.perf_counter() >= end:
                    reason = "duration"
                    break
                ok = True
                if self._watch_port():
                    ok = self._advance(self.boot_delay + 2 * control)
                if ok and self.pty.is_open:
                    data = self.pty.read()
                    if data:
                        ok = self._host_stepped(data, control)
                if not ok:
                    reason = f"firmware: {self.error}"
                    break
                self.pty.wait(0.02)
        finally:
            self.stopped_because = reason
            self.harness.close()
            self.pty.close()
        return reason

    def _host_stepped(self, data: bytes, control: float) -> bool:
        """Stepped mode: hand the host's bytes to the MCU frame by frame, running the clock
        after each (see :meth:`run`). False when the firmware stopped."""
        buf = self._host_buf
        buf += data
        while buf:
            if buf[0] != SYNC0:
                start = buf.find(SYNC0)
                chunk, run = bytes(buf if start < 0 else buf[:start]), None
            elif len(buf) < 3:
                return True  # a header's start: wait for the rest
            elif buf[1] != SYNC1 or buf[2] > MAX_PAYLOAD:
                chunk, run = bytes(buf[:1]), None
            else:
                total = HEADER_SIZE + buf[2] + CRC_SIZE
                if len(buf) < total:
                    return True
                chunk, run = bytes(buf[:total]), buf[3]
            del buf[: len(chunk)]
            self.harness.write(chunk)
            if run == MsgType.MOTOR and _valid_motor(chunk, self.device.motor_max):
                step, self._lent = max(control - self._lent, 0.0), 0.0
            else:  # the bytes, a reply of a maximal frame, and 2 ms to act
                step = (len(chunk) + MAX_FRAME) * BYTE_S + 0.002
                self._lent = min(self._lent + step, 0.5 * control)
            if not self._advance(step):
                return False
        return True

    def _advance(self, dt: float) -> bool:
        """Stepped mode: run the MCU ``dt`` simulated seconds on, serving its pins; False
        when the firmware stopped."""
        self._sim_target += dt
        self._reached = False
        deadline = time.monotonic() + 60.0
        try:
            self.harness.go(self._sim_target)
            while not self._reached:
                if not self.harness.buffered:
                    self.harness._readable(0.05)
                if not self._serve_harness():
                    return False
                if time.monotonic() > deadline:
                    self.error = f"the harness did not reach t = {self._sim_target:.3f} s in 60 s"
                    return False
        except FirmwareRigError as exc:
            self.error = str(exc)
            return False
        return True

    # -- the port ------------------------------------------------------------------------
    def _watch_port(self) -> bool:
        """Reset the MCU when the host opens the port; True when it did."""
        if self.pty.watch() == "opened":
            self._rescaler = _BannerRescaler(self.speed)
            # opening the port pulses DTR: the Nano resets, its bootloader runs, the sketch
            # starts and sends its banner. What it sends until the reset takes effect (B)
            # stays behind, as with the Python virtual rig, which resets at once.
            self.harness.reset(self.boot_delay)
            self._resetting = True
            self.boots += 1
            return True
        return False

    def _read_host(self) -> None:
        data = self.pty.read()
        if data:
            self.harness.write(data)

    def _to_host(self, data: bytes) -> None:
        data = self._rescaler.feed(data)
        if data:
            self.pty.write(data)

    # -- the pins ------------------------------------------------------------------------
    def _serve_harness(self) -> bool:
        """Handle the harness's events; False when the firmware has stopped."""
        plant = self.plant
        for event in self.harness.events():
            if self.record:
                self.events.append(event)
            kind = event.kind
            if kind == "A":
                plant.advance(event.time)
                if int(event.value) == 0:  # A0: the IR sensor
                    millivolts = adc_millivolts(plant.adc_code(), self.vref_mv)
                    self.harness.answer_adc(millivolts, plant.sensor_held_until())
                else:  # nothing else is wired
                    self.harness.answer_adc(0)
                self.stats["adc_requests"] += 1
            elif kind == "T":
                if self._resetting:
                    self.stats["bytes_lost_reset"] += len(event.data)
                else:
                    self._to_host(event.data)
            elif kind == "B":
                self._resetting = False
            elif kind == "M":
                plant.advance(event.time)
                self.duty = event.value
                plant.command(event.time, motor_from_duty(event.value, self.profile.motor_max))
            elif kind == "S":
                plant.advance(event.time)
                self.stats["max_lag_us"] = max(self.stats["max_lag_us"], int(event.value))
            elif kind == "E":
                self.error = event.text
                return False
            elif kind == "P":  # stepped mode: the clock reached the time asked for
                self._reached = True
        if not self.harness.alive:
            self.error = self.error or f"the harness exited ({self.harness._why()})"
            return False
        return True


# --------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------
def run_firmware_rig(
    elf: str | os.PathLike[str],
    profile: RigProfile | None = None,
    *,
    speed: float = 1.0,
    seed: int | None = None,
    start_x: float = 0.0,
    boot_delay: float = 0.7,
    symlink: str | None = None,
    duration: float | None = None,
    on_ready: Callable[[FirmwareRig], None] | None = None,
) -> str:
    """Run the firmware ``elf`` in simavr behind a pseudo-terminal, in this thread, until
    Ctrl-C, the firmware stopping, or ``duration`` wall seconds. ``on_ready`` gets the rig once
    its device path exists (default: print the path on stdout, flushed). Returns why it
    stopped. Raises :class:`FirmwareRigError` when the harness cannot be built or started."""
    rig = FirmwareRig(
        elf,
        profile,
        speed=speed,
        seed=seed,
        start_x=start_x,
        boot_delay=boot_delay,
        symlink=symlink,
    )
    return serve(rig, duration, on_ready)


def firmware_rig_command(
    firmware: Annotated[
        Path, typer.Argument(help="The firmware ELF (firmware/build/nano/airsled.elf).")
    ],
    speed: Annotated[
        float,
        option(
            "Simulated time per wall-clock time (K): the firmware runs K times faster and "
            "its banner advertises the periods divided by K. 0: stepped, one control period "
            "per MOTOR command."
        ),
    ] = 1.0,
    seed: Annotated[int | None, option("Seed of the physics noise.")] = None,
    start_x: Annotated[float, option("Where the sled rests at start (m).")] = 0.0,
    boot_delay: Annotated[float, option("Bootloader time after a reset (s; Nano 0.5-1).")] = 0.7,
    link: Annotated[str | None, option("Also create this symlink to the device path.")] = None,
    duration: Annotated[float | None, option("Stop after this many wall-clock seconds.")] = None,
    rig_profile: Annotated[
        Path | None, option("Rig profile TOML (airsled calibrate writes one); its realistic model.")
    ] = None,
) -> None:
    """Run the Nano's firmware FILE.elf in simavr on a pseudo-terminal, the model at its pins.

    Prints the device path first, on its own line: open it like any serial port.

    The ELF is what firmware/build.sh builds; the harness is built from sim/simavr if needed.

    Example: airsled train --rig serial:/dev/pts/N
    """
    check_avr_elf(firmware)
    profile = None
    if rig_profile is not None:
        profile = dataclasses.replace(load_profile(rig_profile), model="realistic")

    served: list[FirmwareRig] = []

    def ready(rig: FirmwareRig) -> None:
        served.append(rig)
        print(rig.path, flush=True)
        extra = f", link {link}" if link else ""
        print(
            f"firmware-in-the-loop airsled rig: {Path(firmware).name} in simavr "
            f"({MCU} at {F_CPU // 1_000_000} MHz), speed {speed:g}x{extra}; Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )

    try:
        rig = FirmwareRig(
            firmware,
            profile,
            speed=speed,
            seed=seed,
            start_x=start_x,
            boot_delay=boot_delay,
            symlink=link,
        )
    except ValueError as exc:  # an option out of its range, a link that cannot be made
        raise FirmwareRigError(str(exc)) from None
    reason = serve(rig, duration, ready)
    summary = ""
    if served:
        rig = served[0]
        summary = (
            f" ({rig.sim_time:.1f} s simulated, {rig.boots} boot(s), at most "
            f"{rig.stats['max_lag_us'] / 1000:.1f} ms behind the wall clock)"
        )
    print(f"firmware-in-the-loop rig stopped: {reason}{summary}", file=sys.stderr, flush=True)
    if reason.startswith("firmware:"):
        raise typer.Exit(3)  # the firmware crashed or the harness died: a device failure


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m airsled.hardware.firmware_rig FILE.elf [OPTIONS]``: see
    :func:`firmware_rig_command`. SIGTERM (and SIGINT, which a non-interactive shell's
    background job ignores) stop it cleanly: the harness quits, the pseudo-terminal closes."""

    def terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    signal.signal(signal.SIGINT, signal.default_int_handler)

    def command(*args: Any, **kwargs: Any) -> None:
        try:
            firmware_rig_command(*args, **kwargs)
        except (FirmwareRigError, ValueError) as exc:
            print(f"airsled: error: {exc}", file=sys.stderr)
            raise typer.Exit(2) from None

    functools.update_wrapper(command, firmware_rig_command)
    app = typer.Typer(add_completion=False, rich_markup_mode=None)  # plain help, as airsled.cli
    app.command()(command)
    app(
        args=None if argv is None else list(argv),
        prog_name="python -m airsled.hardware.firmware_rig",
    )


if __name__ == "__main__":
    main()
