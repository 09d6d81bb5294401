"""The ATmega328P in simavr: locating and building the C harness (``sim/simavr/harness.c``), the
models at its pins (ADC millivolts, motor duty), and the harness process with its line
protocol (:class:`Harness`). :mod:`airsled.hardware.firmware_rig` puts the rest of the rig
around it: the pseudo-terminal, the sled and its sensor in simulated time.
"""

from __future__ import annotations

import collections
import math
import os
import re
import select
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from airsled.hardware.device import NANO

__all__ = [
    "BYTE_S",
    "EM_AVR",
    "F_CPU",
    "HARNESS_DIR",
    "HARNESS_ENV",
    "MCU",
    "SIMAVR_ADC_FULL_SCALE",
    "SKETCH",
    "FirmwareRigError",
    "Harness",
    "HarnessEvent",
    "adc_millivolts",
    "build_harness",
    "check_avr_elf",
    "find_harness",
    "firmware_motor_pin",
    "motor_from_duty",
    "simavr_missing",
]

REPO_ROOT = Path(__file__).resolve().parents[3]
HARNESS_DIR = REPO_ROOT / "sim" / "simavr"
"""The harness's sources (``harness.c``, ``Makefile``) in a source checkout."""
HARNESS_ENV = "AIRSLED_SIMAVR_HARNESS"
"""Environment variable naming a built harness binary (overrides the checkout's)."""
SKETCH = REPO_ROOT / "firmware" / "airsled" / "airsled.ino"

MCU = "atmega328p"
"""The Nano's microcontroller (simavr's name for it)."""
F_CPU = 16_000_000
"""The Nano's clock (Hz): 16 simulated cycles per microsecond."""
BYTE_S = 10 / NANO.baud
"""One byte on the serial line, 8N1 (s)."""
SIMAVR_ADC_FULL_SCALE = 1023
"""simavr 1.6 converts ``mV * 1023 / VREF`` (avr_adc.c), not the datasheet's 1024."""


class FirmwareRigError(RuntimeError):
    """The harness could not be built or started, or the simulated firmware stopped."""


# --------------------------------------------------------------------------------------
# Locating and building the harness
# --------------------------------------------------------------------------------------
def simavr_missing(*, to_build: bool = False) -> str | None:
    """Why the firmware-in-the-loop rig cannot run here (None: it can).

    Needs a C compiler, make, and Debian's simavr 1.6 headers and library
    (``apt-get install simavr libsimavr-dev libsimavrparts1``), unless :data:`HARNESS_ENV`
    names an already built harness (ignored with ``to_build``: what building needs)."""
    built = os.environ.get(HARNESS_ENV)
    if built and not to_build:
        return None if os.access(built, os.X_OK) else f"{HARNESS_ENV}={built} is not executable"
    if sys.platform != "linux":
        return "the firmware-in-the-loop rig needs Linux (pseudo-terminals, simavr)"
    for tool in ("cc", "make"):
        if shutil.which(tool) is None:
            return f"{tool} not found (apt-get install build-essential)"
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        return "simavr headers not found (apt-get install simavr libsimavr-dev libsimavrparts1)"
    if not (HARNESS_DIR / "harness.c").exists():
        return f"the harness sources are not in {HARNESS_DIR} (a source checkout is needed)"
    return None


def find_harness() -> Path:
    """The harness binary: :data:`HARNESS_ENV` if set, else the checkout's build output."""
    built = os.environ.get(HARNESS_ENV)
    if built:
        return Path(built)
    return HARNESS_DIR / "build" / "airsled-simavr"


def build_harness(build_dir: str | os.PathLike[str] | None = None) -> Path:
    """Build the harness (``make -C sim/simavr``) unless it is up to date; return its path.

    ``build_dir`` puts the binary elsewhere (default ``sim/simavr/build``). Raises
    :class:`FirmwareRigError` with the compiler's output when the build fails."""
    if os.environ.get(HARNESS_ENV) and build_dir is None:
        return find_harness()
    missing = simavr_missing(to_build=True)
    if missing:
        raise FirmwareRigError(f"cannot build the simavr harness: {missing}")
    cmd = ["make", "-s", "-C", str(HARNESS_DIR)]
    if build_dir is not None:
        cmd.append(f"BUILD={Path(build_dir).resolve()}")
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if run.returncode != 0:
        raise FirmwareRigError(
            "building the simavr harness failed (make -C sim/simavr):\n" + run.stdout + run.stderr
        )
    out = Path(build_dir).resolve() if build_dir is not None else HARNESS_DIR / "build"
    return out / "airsled-simavr"


def firmware_motor_pin(sketch: str | os.PathLike[str] = SKETCH) -> int:
    """The motor pin the sketch drives (``MOTOR_PIN`` in ``airsled.ino``); 5 if unreadable."""
    try:
        text = Path(sketch).read_text()
    except OSError:
        return 5
    found = re.search(r"\bMOTOR_PIN\s*=\s*(\d+)", text)
    return int(found.group(1)) if found else 5


# --------------------------------------------------------------------------------------
# The models at the pins
# --------------------------------------------------------------------------------------
def adc_millivolts(code: int, vref_mv: int = 5000) -> int:
    """Whole millivolts that simavr's ADC (``mV * 1023 // vref``) converts to ``code``.

    The project's sensor model decides the code (:func:`~airsled.rig.kernels.adc_code`); this
    is the smallest input that simavr turns into that same code, so the firmware sees exactly
    the codes of the one model despite simavr's 1023 scale and 1 mV input resolution."""
    if not 0 <= code <= SIMAVR_ADC_FULL_SCALE:
        raise ValueError(f"a 10-bit ADC code is in 0..1023, got {code}")
    return -(-code * vref_mv // SIMAVR_ADC_FULL_SCALE)  # ceil


def motor_from_duty(duty: float, motor_max: float = 100.0) -> float:
    """The motor board: a PWM input high a fraction ``duty`` of the time means motor value
    ``duty * motor_max`` (linear; the board is not named by the paper, §4.1).

    The firmware writes ``(value * 255 + 50) / 100`` with ``analogWrite``; Timer0's fast PWM
    keeps the pin high (OCR + 1) / 256 of each period, so a command of 50 drives 50.4 and 10
    drives 10.5 (0 and 100 are exact: ``analogWrite`` writes the pin low or high)."""
    return min(max(duty, 0.0), 1.0) * motor_max


# --------------------------------------------------------------------------------------
# The harness process and its line protocol
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class HarnessEvent:
    """One line from the harness: ``kind`` is its letter (T K A M B P S E READY), ``cycle``
    the simulated clock when it happened, ``data`` the bytes (T, K), ``value`` the number (A:
    the ADC channel, M: the duty, B: the reset's hold in cycles, S: the lag behind the wall
    clock in us), ``text`` (E)."""

    kind: str
    cycle: int
    data: bytes = b""
    value: float = 0.0
    text: str = ""

    @property
    def time(self) -> float:
        """Simulated seconds since the harness started."""
        return self.cycle / F_CPU


def _parse_event(line: str) -> HarnessEvent:
    kind, _, rest = line.partition(" ")
    if kind in ("T", "K"):
        cycle, _, hex_bytes = rest.partition(" ")
        return HarnessEvent(kind, int(cycle), data=bytes.fromhex(hex_bytes))
    if kind in ("A", "M", "S", "B"):
        cycle, _, value = rest.partition(" ")
        return HarnessEvent(kind, int(cycle), value=float(value))
    if kind == "P":
        return HarnessEvent(kind, int(rest))
    if kind == "E":
        return HarnessEvent(kind, -1, text=rest)
    if kind == "READY":
        hz, _, speed = rest.partition(" ")
        return HarnessEvent(kind, 0, value=float(speed), text=hz)
    raise FirmwareRigError(f"unexpected line from the simavr harness: {line!r}")


EM_AVR = 83
"""ELF e_machine of Atmel AVR 8-bit microcontrollers (the System V ABI's machine list)."""


def check_avr_elf(path: str | os.PathLike[str]) -> None:
    """Raise :class:`FirmwareRigError` (one line) unless ``path`` is an AVR ELF file: the ELF
    magic, 32-bit little-endian (as avr-gcc writes it), e_machine EM_AVR."""
    path = Path(path)
    hint = "give the .elf that firmware/build.sh builds (firmware/build/nano/airsled.elf)"
    try:
        with path.open("rb") as fh:
            head = fh.read(20)
    except IsADirectoryError:
        raise FirmwareRigError(f"{path} is a folder, not a firmware ELF: {hint}") from None
    except FileNotFoundError:
        raise FirmwareRigError(f"no firmware ELF at {path}: {hint}") from None
    except OSError as exc:
        raise FirmwareRigError(f"cannot read the firmware {path}: {exc.strerror}") from None
    if len(head) < 20 or head[:4] != b"\x7fELF":
        kind = " (an Intel HEX file: the flashable image)" if head[:1] == b":" else ""
        raise FirmwareRigError(f"{path} is not an ELF file{kind}: {hint}")
    if head[5] == 1:  # EI_DATA: little-endian
        machine = int.from_bytes(head[18:20], "little")
    else:
        machine = int.from_bytes(head[18:20], "big")
    if machine != EM_AVR or head[4] != 1:
        raise FirmwareRigError(
            f"{path} is an ELF for another machine (e_machine {machine}, not AVR {EM_AVR}): {hint}"
        )


class Harness:
    """The simavr harness running one ELF: a subprocess spoken to in its line protocol.

    ``speed`` > 0 runs it throttled to ``speed`` x the wall clock; ``speed`` = 0 is the
    stepped mode, where it runs only during :meth:`run_until` (as fast as the CPU allows) --
    for measuring the firmware's timing in simulated time. Most users want
    :class:`FirmwareRig`; tests drive this class directly.
    """

    def __init__(
        self,
        elf: str | os.PathLike[str],
        *,
        speed: float = 1.0,
        motor_pin: int | None = None,
        vref_mv: int = 5000,
        binary: str | os.PathLike[str] | None = None,
    ) -> None:
        self.elf = Path(elf)
        check_avr_elf(self.elf)
        if not speed >= 0:
            raise ValueError(f"speed must be >= 0 (0: stepped), got {speed}")
        self.speed = float(speed)
        self.motor_pin = firmware_motor_pin() if motor_pin is None else int(motor_pin)
        self.vref_mv = int(vref_mv)
        exe = Path(binary) if binary is not None else find_harness()
        if not exe.exists():
            exe = build_harness()
        cmd = [
            str(exe),
            f"--speed={self.speed!r}",
            f"--motor-pin={self.motor_pin}",
            f"--mcu={MCU}",
            f"--freq={F_CPU}",
            f"--vcc={self.vref_mv}",
            str(self.elf),
        ]
        try:
            self.proc = subprocess.Popen(
                cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE
            )
        except OSError as exc:
            raise FirmwareRigError(f"cannot start the simavr harness {exe}: {exc}") from exc
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._in = self.proc.stdin
        self.fd = self.proc.stdout.fileno()
        """The harness's output, for ``select``/``poll`` (read it with :meth:`events`)."""
        os.set_blocking(self.fd, False)
        self._buf = bytearray()
        self._stderr: collections.deque[str] = collections.deque(maxlen=40)
        self._stderr_thread = threading.Thread(
            target=self._drain_stderr, name="airsled-simavr-stderr", daemon=True
        )
        self._stderr_thread.start()
        self.cycle = 0
        """The newest simulated clock reading seen (cycles)."""
        ready = self._next_blocking(10.0)
        if ready.kind != "READY":
            self.close()
            raise FirmwareRigError(f"the simavr harness did not start: {ready}")

    # -- io ------------------------------------------------------------------------------
    def _drain_stderr(self) -> None:
        assert self.proc.stderr is not None
        for raw in self.proc.stderr:
            self._stderr.append(raw.decode(errors="replace").rstrip())

    @property
    def stderr_tail(self) -> str:
        """The harness's last lines on stderr (simavr's own messages)."""
        return "\n".join(self._stderr)

    def _send(self, line: str) -> None:
        try:
            self._in.write(line.encode() + b"\n")
            self._in.flush()
        except (BrokenPipeError, ValueError) as exc:
            raise FirmwareRigError(f"the simavr harness has gone: {self._why()}") from exc

    def _why(self) -> str:
        code = self.proc.poll()
        tail = self.stderr_tail.splitlines()[-3:]
        return f"exit status {code}; " + " | ".join(tail) if code is not None else "running"

    def events(self) -> Iterator[HarnessEvent]:
        """The events that have arrived, without waiting."""
        while True:
            try:
                chunk = os.read(self.fd, 1 << 16)
            except BlockingIOError:
                break
            if not chunk:
                if not self._buf:
                    return
                break
            self._buf += chunk
            if len(chunk) < 1 << 16:
                break
        while True:
            end = self._buf.find(b"\n")
            if end < 0:
                return
            line = self._buf[:end].decode()
            del self._buf[: end + 1]
            event = _parse_event(line)
            if event.cycle > self.cycle:
                self.cycle = event.cycle
            yield event

    @property
    def buffered(self) -> bool:
        """Complete lines are waiting in this object's buffer (``select`` cannot see them)."""
        return b"\n" in self._buf

    def _next_blocking(self, timeout: float) -> HarnessEvent:
        deadline = time.monotonic() + timeout
        while True:
            for event in self.events():
                return event
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None and not self._readable(0):
                raise FirmwareRigError(f"no answer from the simavr harness ({self._why()})")
            self._readable(min(left, 0.1))

    def _readable(self, timeout: float) -> bool:
        return bool(select.select([self.fd], [], [], timeout)[0])

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    # -- commands --------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        """Bytes from the host to the MCU's RX pin (delivered at the UART's baud pace)."""
        for start in range(0, len(data), 4096):  # the harness's W lines hold 4096 bytes
            self._send("W " + data[start : start + 4096].hex())

    def answer_adc(self, millivolts: int, held_until: float | None = None) -> None:
        """The ADC input for the conversion an ``A`` event asked about; ``held_until``
        (simulated s): the input keeps this value until then, so the harness need not ask
        again before (the sensor's output is a sample-and-hold)."""
        if held_until is None:
            self._send(f"V {int(millivolts)}")
        else:
            self._send(f"V {int(millivolts)} {max(0, math.floor(held_until * F_CPU))}")

    def reset(self, hold_s: float) -> None:
        """Pulse RESET (the DTR reset) and hold it ``hold_s`` simulated seconds."""
        self._send(f"R {max(0, round(hold_s * F_CPU))}")

    def go(self, t: float) -> None:
        """Stepped mode: run until simulated time ``t`` (s) without waiting; a ``P`` event
        says when it is there (:meth:`run_until` waits and answers the ADC itself)."""
        self._send(f"G {round(t * F_CPU)}")

    def run_until(
        self,
        t: float,
        adc: Callable[[HarnessEvent], int | tuple[int, float]],
        timeout: float = 60.0,
    ) -> list[HarnessEvent]:
        """Stepped mode: run until simulated time ``t`` (s); answer each ADC request with
        ``adc(event)``: millivolts, or (millivolts, held until s) as :meth:`answer_adc` takes
        them; return the events (the answered A ones included)."""
        if self.speed != 0:
            raise FirmwareRigError("run_until needs the stepped mode (speed 0)")
        self._send(f"G {round(t * F_CPU)}")
        out: list[HarnessEvent] = []
        deadline = time.monotonic() + timeout
        while True:
            for event in self.events():
                out.append(event)
                if event.kind == "A":
                    answer = adc(event)
                    if isinstance(answer, tuple):
                        self.answer_adc(*answer)
                    else:
                        self.answer_adc(answer)
                elif event.kind == "E":
                    raise FirmwareRigError(f"the simulated firmware stopped: {event.text}")
                elif event.kind == "P":
                    return out
            if time.monotonic() > deadline:
                raise FirmwareRigError(f"the harness did not reach t = {t} s in {timeout} s")
            if not self.alive and not self._readable(0):
                raise FirmwareRigError(f"the simavr harness has gone: {self._why()}")
            self._readable(0.05)

    def close(self, timeout: float = 2.0) -> None:
        """Ask the harness to quit; kill it if it does not (idempotent)."""
        if self.proc.poll() is None:
            try:
                self._in.write(b"Q\n")
                self._in.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        for stream in (self.proc.stdin, self.proc.stdout):
            try:
                if stream is not None:
                    stream.close()
            except OSError:
                pass

    def __enter__(self) -> Harness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
