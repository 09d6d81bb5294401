"""The physical air sled behind the :class:`~airsled.rig.base.Rig` interface, over USB serial.

The learner never sees bytes (SenseAct's split): :class:`SerialRig` turns an action index into
a motor command and the Nano's readings into the measured state, exactly as the paper's host
did (§4.1): each step it sends the action, waits for the step's deadline, takes the two most
recent pair-averaged readings, averages them, empties the buffer, and computes the velocity
from the change of position over the step.

Timing: the step period is the one the device advertises in its banner (50 ms on the Nano;
shorter on a sped-up virtual rig), kept by a deadline loop on the monotonic clock (sleep, then
a short spin). Every step is recorded (:attr:`SerialRig.timing`, see
:mod:`airsled.hardware.timing`).

Stepped devices: a simulated device started with ``--speed 0`` advertises a control period of 0
and keeps no time of its own; it runs one control period per MOTOR command. The rig then sends
each command with a PING and waits for the PONG (the device answers it after the period's
readings), however long the machine takes: no over-run, no reading missed because the host or
the device was descheduled. Tests use it; a real Nano never advertises 0. A reply lost on the
line is asked for again (a new PING after ``reply_timeout``), a command lost on the line is sent
again (the PONG's device time shows that the period did not run), both counted; a step that no
PONG answers within ``step_timeout`` stops the run with the line's counts.

One host per port: the port is locked (:mod:`airsled.hardware.port_lock`), so a second host
fails at once with "PORT is in use by PID N".

Failures: a serial disconnect, a device reset (its banner seen again) or too many steps in a
row without a valid reading raise :class:`~airsled.rig.base.RigError` with one line saying
what happened; the motor is set safe first (when the link still works; the device's own
failsafe stops it 250 ms after the last command in any case).
"""

from __future__ import annotations

import collections
import gc
import math
import os
import time
import warnings
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl

from airsled.hardware.device import NANO
from airsled.hardware.link import LinkError, SerialLink, SerialPort, set_thread_realtime
from airsled.hardware.port_lock import PortInUse, flock_holder, lock_port
from airsled.hardware.protocol import PROTOCOL_VERSION, Hello
from airsled.hardware.timing import StepTiming, TimingLog, TimingRecorder, consolidate_parts
from airsled.params import RigProfile
from airsled.rig.base import RigError

__all__ = ["RigSpecError", "SerialRig", "flag_run_quality", "open_rig", "parse_rig_spec"]

SAFE_MOTOR = 0
"""The rig's safe motor value: off, the sled slides to the padded bottom end (docs/protocol.md)."""


class RigSpecError(ValueError):
    """A ``--rig serial:PORT?...`` spec is malformed or one of its options is out of range; the
    message names it (the command line prints it as one line, exit code 2)."""


#: The options a rig spec takes: their type and the range a value must lie in.
_SPEC_OPTIONS: dict[str, tuple[type, float, float]] = {
    "baud": (int, 1, 10_000_000),
    "banner_timeout": (float, 1e-3, 3600.0),
    "max_missing_steps": (int, 0, 10**9),
    "spin": (float, 0.0, 1.0),
    "ready_timeout": (float, 1e-3, 3600.0),
    "realtime_priority": (int, 1, 99),
    "step_timeout": (float, 1e-3, 3600.0),
    "reply_timeout": (float, 1e-3, 3600.0),
}


class SerialRig:
    """The air-sled rig on a serial port.

    Action space: an index into ``profile.motor_values`` (0, 10, ..., 100), sent to the device
    as that motor value. Observation: (x, v), x in m along the track from the measured
    distance, v in m/s as the change of x over the step divided by ``profile.dt`` (the
    physical step: on a virtual rig at ``--speed K`` the wall-clock period is dt / K). The
    reward and the episodes are the scheme's business. There is no reset: the sled stays
    wherever it is; :meth:`place` raises.

    Parameters
    ----------
    port:
        A device path (``/dev/ttyUSB0``, ``COM3``, a virtual rig's ``/dev/pts/N``) or an
        already-open pyserial-like port.
    profile:
        The rig's profile (dt, actions, host_average); default ``RigProfile()``.
    baud:
        Serial speed (the firmware's 115200).
    banner_timeout:
        Seconds to wait for the device's HELLO after opening (the Nano's bootloader runs
        0.5-1 s after the DTR reset that opening the port causes).
    max_missing_steps:
        Steps in a row without a valid reading (none arrived, or the sensor was out of range)
        that are tolerated, holding the last state; one more raises :class:`RigError`.
    spin:
        The deadline loop sleeps until ``spin`` seconds (at most a fifth of the period) before
        the deadline, then spins.
    ready_timeout:
        Seconds to wait for the first ``host_average`` valid readings after the banner.
    gc_in_idle:
        Keep Python's garbage collector out of the timed part of the step. With the scheme's
        objects loaded, an automatic collection of the older generations pauses the process
        for 1-30 ms wherever it strikes (in the learner's compute, or in the link thread while
        the loop waits for its deadline). True (default): at opening, collect and freeze the
        objects that exist (they are never scanned again), turn automatic collection off, and
        collect the young generations each step (all generations every ``GC_FULL_EVERY``
        steps) while the loop sleeps toward its deadline, when at least ``GC_MIN_IDLE`` of
        the period is left. The collector's previous state is
        restored by :meth:`close`.
    realtime_priority:
        None (default): normal scheduling. 1-99: run the control loop's thread (the one that
        opens the rig and calls :meth:`step`) and the link's reader under SCHED_FIFO at this
        priority (Linux; needs CAP_SYS_NICE or an rtprio limit). On a loaded machine this is
        what keeps the jitter down (docs/performance.md). If it is refused, a warning says
        why and the rig runs with normal scheduling.
    step_timeout:
        Stepped devices only: the deadline of a step (s). A step no PONG answers by then, however
        often asked, stops the run (:class:`RigError`, with the line's counts); a stepped device
        answers as soon as the machine lets it run.
    reply_timeout:
        Stepped devices only: seconds without a PONG after which it is asked for again (a new
        PING; a late answer to the first one counts as well, so a slow machine costs nothing).
    """

    GC_MIN_IDLE = 0.5
    """Fraction of the period that must be left before the deadline to collect garbage."""

    GC_FULL_EVERY = 400
    """Steps between full collections (in the idle window; only objects made since opening)."""

    BOOT_GRACE = 1.2
    """Seconds (physical) to wait for a banner when the device falls silent: the Nano's
    bootloader runs 0.5-1 s after a reset."""

    def __init__(
        self,
        port: str | SerialPort,
        profile: RigProfile | None = None,
        *,
        baud: int = NANO.baud,
        banner_timeout: float = 3.0,
        max_missing_steps: int = 5,
        spin: float = 0.001,
        ready_timeout: float = 2.0,
        gc_in_idle: bool = True,
        realtime_priority: int | None = None,
        step_timeout: float = 10.0,
        reply_timeout: float = 0.25,
    ) -> None:
        self.profile = profile or RigProfile()
        for name, value in (("step_timeout", step_timeout), ("reply_timeout", reply_timeout)):
            if not 0 < value < math.inf:
                raise ValueError(f"{name} must be a finite number of seconds > 0, got {value}")
        self.step_timeout = step_timeout
        self.reply_timeout = reply_timeout
        # a stepped device's clock runs one period per MOTOR and very little per other frame
        self._min_advance_us = int(0.5 * self.profile.dt * 1e6)
        if max_missing_steps < 0:
            raise ValueError(f"max_missing_steps must be >= 0, got {max_missing_steps}")
        self.max_missing_steps = max_missing_steps
        self.spin = spin
        self.gc_in_idle = gc_in_idle
        self._gc_was_enabled: bool | None = None
        self._closed = False
        self._recent: collections.deque[float] = collections.deque(maxlen=self.profile.host_average)
        self._lock = None
        if isinstance(port, str):
            self.port_name = port
            self._lock = lock_port(port)
            try:
                handle = _open_serial(port, baud)
            except BaseException:
                self._lock.release()
                raise
        else:
            handle = port
            self.port_name = getattr(port, "port", None) or repr(port)
        self.realtime = False
        """Whether the control loop runs under real-time scheduling."""
        if realtime_priority is not None:
            refused = set_thread_realtime(realtime_priority)
            if refused is None:
                self.realtime = True
            else:
                warnings.warn(
                    f"real-time priority {realtime_priority} refused ({refused}); the control "
                    "loop runs with normal scheduling",
                    RuntimeWarning,
                    stacklevel=2,
                )
        self.link = SerialLink(
            handle,
            name=self.port_name,
            realtime_priority=realtime_priority if self.realtime else None,
        ).start()
        try:
            self.hello = self._await_banner(banner_timeout)
            self.stepped = self.hello.control_period_us == 0
            """The device is stepped (simulated, one control period per command)."""
            self.period = self.hello.control_period_us * 1e-6
            """The step period (s), as the device advertises it (0: a stepped device)."""
            self._boots = self.link.boots
            self._await_first_state(ready_timeout)
        except BaseException:
            self.link.close()
            self._closed = True
            self._restore_scheduling()
            if self._lock is not None:
                self._lock.release()
            raise
        if gc_in_idle:
            self._gc_was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
        self.timing = TimingLog(self.period)
        """One :class:`~airsled.hardware.timing.StepTiming` per step."""
        self._missing_run = 0
        self._silent_run = 0
        self._steps_since_valid = 1
        self._x_valid = self._x
        self._step = 0
        self._opened_at = time.perf_counter()
        self._deadline = self._opened_at  # the schedule: deadline k = deadline k-1 + period
        self._last_taken = self._opened_at  # when the previous step's readings were taken
        self._returned_at: float | None = None
        self._rearmed = True  # the first step starts the schedule

    # -- opening ---------------------------------------------------------------------------
    def _await_banner(self, timeout: float) -> Hello:
        try:
            hello = self.link.wait_hello(timeout)
        except LinkError as exc:
            raise RigError(str(exc)) from exc
        if hello is None:
            if self.link.line_is_noisy():
                raise RigError(
                    f"no banner from the device on {self.port_name} within {timeout:g} s: the "
                    f"serial line damages or loses frames ({self.link.describe_line()}): check "
                    f"the cable, the USB port and the baud rate ({NANO.baud}, docs/protocol.md §1)"
                )
            raise RigError(
                f"no banner from the device on {self.port_name} within {timeout:g} s: is the "
                "airsled firmware flashed and the port right? (firmware/build.sh, docs/protocol.md)"
            )
        if hello.protocol_version != PROTOCOL_VERSION:
            raise RigError(
                f"the device on {self.port_name} speaks protocol v{hello.protocol_version}, "
                f"this airsled speaks v{PROTOCOL_VERSION}: reflash the firmware from this "
                "release or update airsled"
            )
        if hello.control_period_us < 0:
            raise RigError(
                f"the device advertises a control period of {hello.control_period_us} us"
            )
        if self.profile.motor_max > hello.motor_max:
            raise RigError(
                f"the profile's motor_max {self.profile.motor_max:g} exceeds the device's "
                f"{hello.motor_max}"
            )
        return hello

    def _await_first_state(self, timeout: float) -> None:
        deadline = time.perf_counter() + timeout
        self._out_of_range_seen = 0
        try:
            if self.stepped:
                self._await_first_state_stepped(deadline, timeout)
            else:
                while len(self._recent) < self.profile.host_average:
                    left = deadline - time.perf_counter()
                    if left <= 0 or not self.link.wait_readings(1, left):
                        raise self._no_readings(timeout)
                    self._take_opening_readings()
        except LinkError as exc:
            raise RigError(str(exc)) from exc
        self._x = sum(self._recent) / len(self._recent)
        self._v = 0.0

    def _await_first_state_stepped(self, deadline: float, timeout: float) -> None:
        """A stepped device's clock stands still until a command. After a reset it ran its
        opening period, whose readings are all in once a PING is answered (so none is left to
        count in the first step). A banner that came only on request means the device did not
        reset when the port opened (a virtual device can miss a close and a reopen between two
        looks at the port), and a line that lost the opening readings leaves too few: then one
        more period with the motor off, as after a reset, gives the host its readings."""
        run_period = self.hello.reason == Hello.REQUESTED
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                raise self._no_readings(timeout)
            if run_period:
                answered = self.link.command_and_sync(
                    SAFE_MOTOR,
                    left,
                    reply_timeout=self.reply_timeout,
                    min_advance_us=self._min_advance_us,
                )
            else:
                answered = self.link.ping(min(self.reply_timeout, left)) is not None
                if not answered:
                    self.link.replies_lost += 1
            self._take_opening_readings()
            if answered and len(self._recent) >= self.profile.host_average:
                return
            run_period = answered  # all the device sent is in, and too little: one more period

    def _take_opening_readings(self) -> None:
        for timed in self.link.take_readings():
            if timed.reading.out_of_range:
                self._out_of_range_seen += 1
            else:
                self._recent.append(timed.reading.position)

    def _no_readings(self, timeout: float) -> RigError:
        """Why no valid distance came after the banner: the line (it damaged or lost frames),
        the sensor (its readings were out of range), or nothing arrived at all."""
        where = (
            f"no valid distance readings from the device on {self.port_name} within "
            f"{timeout:g} s after its banner"
        )
        line = self.link.describe_line()
        if self.link.line_is_noisy():
            return RigError(
                f"{where}: the serial line damages or loses frames ({line}): check the cable, "
                "the USB port and the baud rate"
            )
        if self._out_of_range_seen:
            return RigError(
                f"{where}: {self._out_of_range_seen} readings were out of the sensor's "
                "range: check the IR sensor on A0"
            )
        return RigError(f"{where} ({line}): check the IR sensor on A0")

    # -- the Rig interface -----------------------------------------------------------------
    @property
    def speed(self) -> float:
        """Physical time per wall-clock time: 1 on the Nano, K on a virtual rig at --speed K
        (a stepped device: infinite, it runs as fast as the host steps it)."""
        return math.inf if self.period == 0 else self.profile.dt / self.period

    def observe(self) -> tuple[float, float]:
        """The state measured at the end of the last step (or at opening)."""
        return self._x, self._v

    def motor_value(self, action: int) -> int:
        """The motor command (0-100) of an action index."""
        if not 0 <= action < self.profile.n_actions:
            raise ValueError(f"action must be in 0..{self.profile.n_actions - 1}, got {action}")
        return int(round(self.profile.motor_values[action]))

    def step(self, action: int) -> tuple[float, float]:
        """Send ``action``, wait for the step's deadline, return the measured (x, v)."""
        entered = time.perf_counter()
        if self._closed:
            raise RigError(f"the rig on {self.port_name} is closed")
        compute = math.nan if self._returned_at is None else entered - self._returned_at
        motor = self.motor_value(action)
        self._check()
        if self.stepped:
            return self._step_stepped(motor, entered, compute)
        try:
            self.link.send_motor(motor)
        except LinkError as exc:
            self._fail(str(exc))
        sent = time.perf_counter()

        if self._rearmed:
            self._rearmed = False
            self._deadline = self._last_taken = sent
            compute = math.nan
        deadline = self._deadline + self.period
        overrun = sent > deadline
        if overrun:
            deadline = sent  # re-anchor: no burst of short steps to catch up
        else:
            if self.gc_in_idle and deadline - sent > self.GC_MIN_IDLE * self.period:
                # the young generations every step (well under a millisecond); all of them
                # now and then, so that cycles promoted to the oldest are freed too
                gc.collect(2 if self._step % self.GC_FULL_EVERY == 0 else 1)
            pause = deadline - time.perf_counter() - min(self.spin, 0.2 * self.period)
            if pause > 0:
                time.sleep(pause)
            while time.perf_counter() < deadline:
                time.sleep(0)  # yield the GIL: the link thread may be decoding a reading
        taken = time.perf_counter()
        return self._take(motor, entered, sent, taken, compute, overrun, deadline)

    def _step_stepped(self, motor: int, entered: float, compute: float) -> tuple[float, float]:
        """A stepped device's step: the command and a PING, then wait for the PONG, which
        the device sends once it has run the period and sent its readings."""
        try:
            answered = self.link.command_and_sync(
                motor,
                self.step_timeout,
                reply_timeout=self.reply_timeout,
                min_advance_us=self._min_advance_us,
            )
        except LinkError as exc:
            self._fail(str(exc))
        if not answered:
            self._check()  # a reset or a lost port says more
            self._fail(
                f"the device on {self.port_name} did not answer step {self._step} within "
                f"{self.step_timeout:g} s, asked every {self.reply_timeout:g} s (the line: "
                f"{self.link.describe_line()}): is the virtual rig running and the machine not "
                "overloaded? (a slower machine: ?step_timeout=S in the rig spec)"
            )
        sent = taken = time.perf_counter()
        if self._rearmed:
            self._rearmed = False
            self._last_taken = taken
            compute = math.nan
        if self.gc_in_idle:
            gc.collect(2 if self._step % self.GC_FULL_EVERY == 0 else 1)
        return self._take(motor, entered, sent, taken, compute, False, taken)

    def _take(
        self,
        motor: int,
        entered: float,
        sent: float,
        taken: float,
        compute: float,
        overrun: bool,
        deadline: float,
    ) -> tuple[float, float]:
        """Take the step's readings, update the state, record the step's timing."""
        self._check()

        readings = self.link.take_readings()
        valid = [r.reading.position for r in readings if not r.reading.out_of_range]
        self._recent.extend(valid)
        missing = not valid
        if missing:
            self._missing_run += 1
            self._silent_run = self._silent_run + 1 if not readings else 0
            self._steps_since_valid += 1
            if self._missing_run > self.max_missing_steps:
                self._too_many_missing(readings)
        else:
            self._silent_run = 0
            x = sum(self._recent) / len(self._recent)
            # velocity over the steps since the last valid position (1 unless some were held)
            self._v = (x - self._x_valid) / (self.profile.dt * self._steps_since_valid)
            self._x = self._x_valid = x
            self._missing_run = 0
            self._steps_since_valid = 1

        status = self.link.status
        newest = readings[-1].reading if readings else None
        self.timing.append(
            StepTiming(
                step=self._step,
                t=taken - self._opened_at,
                period=taken - self._last_taken,
                jitter=math.nan if self.stepped else taken - self._last_taken - self.period,
                overrun=overrun,
                compute=compute,
                send=sent - entered,
                wait=taken - sent,
                motor=motor,
                readings=len(readings),
                valid=len(valid),
                missing=missing,
                seq=newest.seq if newest else -1,
                device_time_us=newest.time_us if newest else -1,
                failsafe_trips=status.failsafe_trips if status else -1,
            )
        )
        self._deadline = deadline
        self._last_taken = taken
        self._step += 1
        self._returned_at = time.perf_counter()
        return self._x, self._v

    def rearm(self) -> None:
        """Restart the step schedule at the next step, after a deliberate pause (a checkpoint
        between episodes): that step is then not counted as an over-run. The device's failsafe
        stops the motor during any pause longer than its timeout. The position is refreshed
        from the newest readings, so that the next step's velocity spans one step only; call
        :meth:`observe` afterwards for the state now."""
        self._rearmed = True
        self.timing.flush()  # a checkpoint was just written: keep its episodes' timing too
        if self._closed:
            return
        valid = [
            r.reading.position for r in self.link.take_readings() if not r.reading.out_of_range
        ]
        if valid:
            self._recent.extend(valid)
            self._x = self._x_valid = sum(self._recent) / len(self._recent)
            self._steps_since_valid = 1

    def record_to(self, target: str | os.PathLike[str]) -> TimingRecorder:
        """Write this session's timing into the run directory ``target`` as it runs (after
        each :meth:`rearm`, i.e. each checkpoint), first consolidating the parts a killed
        earlier session left there (:mod:`airsled.hardware.timing`)."""
        consolidate_parts(Path(target))
        self.timing.recorder = TimingRecorder(Path(target), info=self.info)
        self.timing.flush()
        return self.timing.recorder

    def quality(self) -> dict[str, Any]:
        """The session's missing and over-run steps against ``profile.max_bad_step_share``:
        ``degraded`` is True when their share exceeds it."""
        s = self.timing.summary()
        limit = self.profile.max_bad_step_share
        return {
            "steps": s["steps"],
            "missing_steps": s["missing_steps"],
            "overruns": s["overruns"],
            "bad_step_share": s["bad_step_share"],
            "max_bad_step_share": limit,
            "degraded": s["bad_step_share"] > limit,
        }

    def place(self, x: float, v: float = 0.0) -> None:
        """A physical rig cannot be placed: always raises ``NotImplementedError``."""
        raise NotImplementedError(
            "a physical rig cannot place the sled: there is no reset on the air track, the "
            "sled stays where it is (at rest it slides to the bottom end, x = 0, motor off)"
        )

    def safe(self) -> None:
        """Set the motor to 0 now (best effort: the device's failsafe backs this up)."""
        if self._closed or self.link.error is not None:
            return
        try:
            # twice: one lost or corrupted frame must not leave the motor running
            self.link.send_motor(SAFE_MOTOR)
            self.link.send_motor(SAFE_MOTOR)
        except LinkError:
            pass

    def close(self) -> None:
        """Motor safe, stop the link, close the port, free its lock (idempotent)."""
        if self._closed:
            return
        self.safe()
        self._closed = True
        self.link.close()
        if self._lock is not None:
            self._lock.release()
        self._restore_scheduling()
        if self._gc_was_enabled is not None:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self._gc_was_enabled = None

    def _restore_scheduling(self) -> None:
        if self.realtime:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            self.realtime = False

    def __enter__(self) -> SerialRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- failures --------------------------------------------------------------------------
    def _check(self) -> None:
        if self.link.error is not None:
            self._fail(self.link.error)
        if self.link.boots > self._boots:
            self._fail(
                f"the device on {self.port_name} reset during the run (its banner came again): "
                "power, USB cable or brown-out from the motor?"
            )

    def _too_many_missing(self, readings: list) -> None:
        self.safe()
        if self._silent_run == self._missing_run:
            # The device went silent. A reset is silent too while its bootloader runs (about
            # 1 s on the Nano): wait that long for a banner, to say which it was.
            self.link.wait(
                lambda: self.link.boots > self._boots or self.link.error is not None,
                self.BOOT_GRACE / self.speed,
            )
            self._check()
            cause = (
                "the serial line damages or loses frames: check the cable and the USB port"
                if self.link.line_is_noisy()
                else "is it powered and the cable in?"
            )
            self._fail(
                f"too many missing readings from {self.port_name}: no reading arrived for "
                f"{self._missing_run} steps (limit {self.max_missing_steps}; the line: "
                f"{self.link.describe_line()}): {cause}"
            )
        self._fail(
            f"too many missing readings from {self.port_name}: {self._missing_run} steps in a "
            f"row without a valid one (limit {self.max_missing_steps}; last step: "
            f"{len(readings)} readings all out of sensor range; the line: "
            f"{self.link.describe_line()}): check the IR sensor"
        )

    def _fail(self, message: str) -> None:
        self.safe()
        raise RigError(message)

    def info(self) -> dict[str, Any]:
        """What to record about the rig in the run directory."""
        h = self.hello
        return {
            "port": self.port_name,
            "device": h.name,
            "protocol_version": h.protocol_version,
            "firmware_version": ".".join(map(str, h.firmware_version)),
            "sample_period_us": h.sample_period_us,
            "control_period_us": h.control_period_us,
            "failsafe_timeout_us": h.failsafe_timeout_us,
            "speed": None if self.stepped else self.speed,
            "stepped": self.stepped,
            "max_missing_steps": self.max_missing_steps,
            "realtime": self.realtime,
            "link": self.link.stats(),
        }


def flag_run_quality(rig: SerialRig, target: str | os.PathLike[str]) -> str | None:
    """After a rig run's results are written: record the share of missing and over-run steps
    of all its sessions as ``rig_quality`` in ``metrics.json`` and in ``config.toml`` (a key
    that loading the config ignores, like ``airsled_version``); return the one-line message
    when it exceeds ``max_bad_step_share`` (the run is degraded), else None."""
    import json
    import tomllib

    import tomli_w

    from airsled.config import atomic_write_text
    from airsled.hardware.timing import run_quality

    target = Path(target)
    q = run_quality(target, rig.profile.max_bad_step_share)
    metrics = target / "metrics.json"
    try:
        doc = json.loads(metrics.read_text())
    except (OSError, ValueError):
        doc = None
    if isinstance(doc, dict):
        doc["rig_quality"] = q
        atomic_write_text(metrics, json.dumps(doc, indent=1))
    config = target / "config.toml"
    try:
        data = tomllib.loads(config.read_text())
    except (OSError, ValueError):
        data = None
    if isinstance(data, dict):
        data.pop("rig_quality", None)  # a resumed run's record covers all its sessions
        atomic_write_text(config, tomli_w.dumps({"rig_quality": q} | data))
    if not q["degraded"]:
        return None
    line = rig.link.describe_line()
    if rig.link.line_is_noisy():
        advice = "The serial line damages or loses frames: check the cable and the USB port"
    elif rig.stepped:
        advice = "The readings were out of the sensor's range: check the IR sensor"
    else:
        advice = (
            "Check the host's load and the cable; on a virtual rig, run it stepped (virtual-rig "
            "--speed 0), which never loses a step (docs/performance.md)"
        )
    return (
        f"the rig run is degraded: {q['missing_steps']} missing and {q['overruns']} over-run "
        f"steps of {q['steps']} ({100 * q['bad_step_share']:.1f}% > max_bad_step_share "
        f"{100 * q['max_bad_step_share']:g}%; this session's line: {line}); its results are "
        f"written to {target} and flagged in metrics.json and config.toml (rig_quality). "
        f"{advice}"
    )


def _open_serial(port: str, baud: int) -> Any:
    """Open ``port`` with pyserial, exclusively on POSIX; one-line :class:`RigError`s."""
    import serial

    exclusive = {"exclusive": True} if os.name == "posix" else {}
    try:
        # timeout: the reader thread wakes at least every 20 ms (to stop promptly)
        return serial.Serial(port, baudrate=baud, timeout=0.02, write_timeout=0.5, **exclusive)
    except (serial.SerialException, OSError) as exc:
        if "exclusively lock" in str(exc):
            pid = flock_holder(port)
            who = f"PID {pid}" if pid is not None else "another process"
            raise PortInUse(
                f"{port} is in use by {who} (it holds the port exclusively): stop it first, "
                "or give another port"
            ) from None
        raise RigError(f"cannot open serial port {port}: {exc}") from None


def parse_rig_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """Split ``serial:PORT[?key=value&...]`` into the port and SerialRig keyword options.

    Options: ``baud`` (int), ``banner_timeout``, ``max_missing_steps``, ``spin``,
    ``ready_timeout``, ``realtime_priority``, ``step_timeout``, ``reply_timeout``. Example:
    ``serial:/dev/ttyUSB0?max_missing_steps=10&realtime_priority=20``.
    """
    scheme, sep, rest = spec.partition(":")
    if scheme != "serial" or not sep or not rest:
        raise RigSpecError(
            f"rig spec must look like serial:PORT (e.g. serial:/dev/ttyUSB0), got {spec!r}"
        )
    port, _, query = rest.partition("?")
    if not port:
        raise RigSpecError(f"rig spec {spec!r} names no port")
    options: dict[str, Any] = {}
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise RigSpecError(
            f"rig spec {spec!r}: options are KEY=VALUE joined by &, e.g. "
            "serial:/dev/ttyUSB0?max_missing_steps=10&realtime_priority=20"
        ) from None
    for key, value in pairs:
        if key not in _SPEC_OPTIONS:
            known = ", ".join(_SPEC_OPTIONS)
            raise RigSpecError(f"unknown rig option {key!r} in {spec!r}; known: {known}")
        kind, low, high = _SPEC_OPTIONS[key]
        try:
            options[key] = kind(value)
        except ValueError:
            raise RigSpecError(
                f"rig option {key}={value!r} in {spec!r} is not a {kind.__name__}"
            ) from None
        if not low <= options[key] <= high:  # also refuses nan
            raise RigSpecError(
                f"rig option {key}={value} in {spec!r} must be in [{low:g}, {high:g}]"
            )
    return port, options


def open_rig(spec: str, profile: RigProfile | None = None, **overrides: Any) -> SerialRig:
    """Open the rig a ``serial:PORT`` spec names (see :func:`parse_rig_spec`)."""
    port, options = parse_rig_spec(spec)
    options.update(overrides)
    return SerialRig(port, profile, **options)
