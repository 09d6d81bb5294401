"""Firmware in the loop: the Nano's own ELF, run by simavr, against the host and the rig model.

The promises of docs/firmware.md and docs/protocol.md: the firmware's failsafe cuts the motor 250 ms
(± one Timer0 tick) after the last valid command, measured in simulated time; the firmware and
the Python virtual rig answer the same host script with the same banner, framing, message
types, periods and behaviour; ``airsled train --rig serial:...`` runs against the firmware.

Needs avr-gcc with Debian's Arduino core (to build the ELF) and simavr 1.6 with its headers
(to build the harness); each test that needs them skips and says which is missing. The rigs
over a pseudo-terminal run in their own processes, as ``airsled virtual-rig`` does, so that the
host's threads and the rig's never share a GIL.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import serial

from airsled.hardware.device import NANO
from airsled.hardware.firmware_rig import FirmwareRig, _BannerRescaler
from airsled.hardware.protocol import (
    FrameDecoder,
    Hello,
    HelloRequest,
    Motor,
    MsgType,
    Ping,
    Pong,
    Reading,
    Status,
    encode_frame,
    parse_message,
    position_to_um,
)
from airsled.hardware.simavr import (
    F_CPU,
    HARNESS_ENV,
    Harness,
    HarnessEvent,
    adc_millivolts,
    build_harness,
    firmware_motor_pin,
    motor_from_duty,
    simavr_missing,
)
from airsled.params import RigProfile
from airsled.rig import kernels

ROOT = Path(__file__).resolve().parents[1]
BUILD_SH = ROOT / "firmware" / "build.sh"
ARDUINO_CORE = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h")

FAILSAFE_S = NANO.failsafe_timeout_us * 1e-6
TICK_S = 1024e-6
"""Timer0's overflow period at 16 MHz / 64 / 256: micros() advances and the sketch's loop()
wakes from sleep this often, so its failsafe check has this resolution."""
BYTE_S = 10 / (F_CPU / (8 * (16 + 1)))
"""One character on the simulated UART: 115200 baud with U2X (UBRR0 = 16) is 117647 baud."""


def _avr_missing() -> str | None:
    if shutil.which("avr-gcc") is None:
        return "avr-gcc not found (apt-get install gcc-avr avr-libc arduino-core-avr)"
    if not ARDUINO_CORE.exists():
        return "Debian's Arduino core not found (apt-get install arduino-core-avr)"
    return None


MISSING = _avr_missing() or simavr_missing(to_build=True)
needs_simavr = pytest.mark.skipif(MISSING is not None, reason=f"firmware in the loop: {MISSING}")


@pytest.fixture(scope="module")
def elf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sketch built as a user flashes it (firmware/build.sh), into a private folder."""
    out = tmp_path_factory.mktemp("nano")
    env = {**os.environ, "AIRSLED_FIRMWARE_BUILD": str(out)}
    run = subprocess.run(
        ["bash", str(BUILD_SH)], capture_output=True, text=True, env=env, timeout=300
    )
    assert run.returncode == 0, f"firmware/build.sh failed:\n{run.stdout}{run.stderr}"
    return out / "airsled.elf"


@pytest.fixture(scope="module")
def harness_bin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simavr harness built with -Wall -Wextra -Werror (make -C sim/simavr)."""
    return build_harness(tmp_path_factory.mktemp("simavr"))


# --------------------------------------------------------------------------------------
# The models at the pins (no simulator needed)
# --------------------------------------------------------------------------------------
def test_the_harness_gets_the_millivolts_that_simavr_converts_to_the_models_code():
    # simavr converts mV * 1023 // 5000; the model's code must come out whatever it is
    for code in range(1024):
        mv = adc_millivolts(code)
        assert mv * 1023 // 5000 == code
        assert 0 <= mv <= 5000
    p = RigProfile(model="realistic").kernel_params()
    for x in (0.0, 0.3, 0.6, 1.2):
        code = kernels.adc_code(p, kernels.sensor_voltage(p, x))
        assert adc_millivolts(code) * 1023 // 5000 == code


def test_the_motor_board_reads_the_duty_linearly():
    assert motor_from_duty(0.0) == 0.0 and motor_from_duty(1.0) == 100.0
    assert motor_from_duty(129 / 256) == pytest.approx(50.39, abs=0.01)  # analogWrite(128)
    assert motor_from_duty(1.5) == 100.0


def test_the_harness_watches_the_pin_the_sketch_drives():
    assert firmware_motor_pin() in (5, 6)  # Timer0's fast-PWM pins, the ones simavr models


def test_the_banner_is_rescaled_at_speed_k_and_every_other_byte_passes_unchanged():
    hello = NANO.hello(Hello.BOOT).encode()
    others = Reading(1, 2, 3, 4, 5).encode() + b"\x00\xa5\x11" + Status(1, 0, 0, 0, 9).encode()
    stream = others + hello + others
    assert _BannerRescaler(1.0).feed(stream) == stream
    scaler = _BannerRescaler(4.0)
    out = b"".join(scaler.feed(stream[i : i + 3]) for i in range(0, len(stream), 3))
    assert out == others + NANO.hello(Hello.BOOT, speed=4.0).encode() + others
    assert scaler.rewritten == 1


# --------------------------------------------------------------------------------------
# The firmware in simulated time (the harness's stepped mode)
# --------------------------------------------------------------------------------------
def decode(events: list[HarnessEvent]) -> list[tuple[float, object]]:
    """The messages the firmware transmitted, with the simulated time of their line."""
    decoder = FrameDecoder()
    out = []
    for e in events:
        if e.kind == "T":
            out.extend((e.time, parse_message(f)) for f in decoder.feed(e.data))
    assert decoder.crc_errors == 0 and decoder.bytes_skipped == 0
    return out


@needs_simavr
def test_the_firmware_boots_with_its_banner_and_reads_the_sensor_codes_of_the_model(
    elf, harness_bin
):
    """VCC/AVCC/AREF are 5 V before the ELF loads (else the ADC scales against 3.3 V): every
    code the model decides reaches the sketch's READING frames, converted by its calibration."""
    codes = [120, 409, 800]
    with Harness(elf, speed=0, binary=harness_bin) as h:
        events: list[HarnessEvent] = []
        for i, code in enumerate(codes):
            mv = adc_millivolts(code)
            events += h.run_until(0.3 * (i + 1), lambda e, mv=mv: mv)
    messages = decode(events)
    assert isinstance(messages[0][1], Hello) and messages[0][1] == NANO.hello(Hello.BOOT)
    assert isinstance(messages[1][1], Status) and messages[1][1].failsafe
    assert messages[0][0] < 0.1  # the sketch is up within 100 ms (no bootloader in the ELF)
    p = RigProfile(model="realistic").kernel_params()
    for i, code in enumerate(codes):
        window = [
            m for t, m in messages if isinstance(m, Reading) and 0.3 * i + 0.05 < t < 0.3 * (i + 1)
        ]
        assert window, f"no readings while the ADC saw code {code}"
        for reading in window:
            assert reading.code_a == reading.code_b == code
            assert reading.position_um == position_to_um(kernels.code_to_position(p, code))


@needs_simavr
def test_failsafe_cuts_the_motor_250_ms_after_the_last_valid_command(elf, harness_bin):
    """docs/protocol.md: motor to 0 when no valid MOTOR command arrives for 250 ms -- measured on
    the pin in simulated time, to within one Timer0 tick; an invalid frame does not feed it."""
    with Harness(elf, speed=0, binary=harness_bin) as h:
        events = h.run_until(0.2, lambda e: 2000)
        t = 0.2
        for _ in range(10):  # a host at 20 Hz
            h.write(Motor(60).encode())
            t += 0.05
            events += h.run_until(t, lambda e: 2000)
        last_valid = Motor(70).encode()
        h.write(last_valid)
        events += h.run_until(t + 0.02, lambda e: 2000)
        h.write(encode_frame(MsgType.MOTOR, b"\x65"))  # 101: well-formed, invalid
        bad_crc = bytearray(Motor(80).encode())
        bad_crc[-1] ^= 0xFF
        h.write(bytes(bad_crc))
        events += h.run_until(t + 0.6, lambda e: 2000)

    duties = [e for e in events if e.kind == "M"]
    received = [e for e in events if e.kind == "K"]
    sent = next(e for e in reversed(received) if last_valid.hex() in e.data.hex())
    # the firmware acts on the last valid command: its duty appears on the pin ...
    on = next(e for e in duties if e.time > sent.time)
    ocr = (70 * 255 + 50) // 100  # the sketch's set_motor(): 0..100 -> 0..255, rounded
    assert on.value == pytest.approx((ocr + 1) / 256)  # fast PWM: (OCR0B + 1) / 256
    assert on.time - sent.time < 2e-3  # 7 characters at 117647 baud, then the loop
    # ... and the pin goes low 250 ms later, to within the loop's wake-up tick
    off = next(e for e in duties if e.time > on.time)
    assert off.value == 0.0
    delay = off.time - on.time
    assert FAILSAFE_S - TICK_S <= delay <= FAILSAFE_S + TICK_S, f"failsafe after {delay * 1e3} ms"
    statuses = [m for t, m in decode(events) if isinstance(m, Status) and t >= off.time]
    assert statuses[0].failsafe and statuses[0].failsafe_trips == 1
    assert statuses[0].rx_errors == 2  # the invalid value and the bad CRC, counted not obeyed


@needs_simavr
def test_failsafe_latency_stays_within_one_tick_at_any_phase(elf, harness_bin):
    """The failsafe's bound, 250 ms ± one Timer0 tick from the command taking effect, holds
    whatever the command's phase against the tick and the 10 ms sampling schedule (200
    commands at random phases, in simulated time: deterministic)."""
    rng = np.random.default_rng(0)
    frame = Motor(60).encode()
    delays = []
    with Harness(elf, speed=0, binary=harness_bin) as h:
        t = 0.2
        h.run_until(t, lambda e: 2000)
        for _ in range(200):
            t += float(rng.uniform(0.0, 0.01))
            h.run_until(t, lambda e: 2000)
            h.write(frame)
            events = h.run_until(t + 0.27, lambda e: 2000)
            t += 0.27
            duties = [e for e in events if e.kind == "M"]
            on = next(e for e in duties if e.value > 0)
            off = next(e for e in duties if e.time > on.time and e.value == 0.0)
            delays.append(off.time - on.time)
    assert min(delays) >= FAILSAFE_S - TICK_S
    assert max(delays) <= FAILSAFE_S + TICK_S, f"worst {max(delays) * 1e3:.3f} ms"


@needs_simavr
def test_reset_holds_the_pin_low_then_boots_with_a_new_banner(elf, harness_bin):
    """Opening the port pulses DTR: pins tri-state (motor off) at once; the banner comes
    again after the bootloader's time."""
    with Harness(elf, speed=0, binary=harness_bin) as h:
        events = h.run_until(0.1, lambda e: 2000)
        h.write(Motor(100).encode())
        events += h.run_until(0.2, lambda e: 2000)
        h.reset(0.5)
        events += h.run_until(0.9, lambda e: 2000)
    duties = [(e.time, e.value) for e in events if e.kind == "M"]
    assert (duties[-2][1], duties[-1][1]) == (1.0, 0.0)  # analogWrite(255) writes the pin high
    reset_at = duties[-1][0]
    hellos = [t for t, m in decode(events) if isinstance(m, Hello)]
    assert len(hellos) == 2 and 0.5 <= hellos[1] - reset_at < 0.6


# --------------------------------------------------------------------------------------
# Over a pseudo-terminal: the firmware and the Python virtual rig, same host script
# --------------------------------------------------------------------------------------
SPEED = 4.0


@contextlib.contextmanager
def rig_process(args: list[str], env: dict[str, str]) -> Iterator[str]:
    """Start a rig (``python -m ...``) and yield the device path it prints first."""
    proc = subprocess.Popen(
        [sys.executable, "-m", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 30.0)
        line = proc.stdout.readline().strip() if ready else ""
        if not line.startswith("/dev/"):
            proc.kill()
            raise AssertionError(f"{args[0]} printed no device path: {proc.communicate()}")
        yield line
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def firmware_env(harness_bin: Path) -> dict[str, str]:
    return {**os.environ, HARNESS_ENV: str(harness_bin)}


@dataclass
class Transcript:
    """What a host saw: each message with the wall time of its arrival (s since opening)."""

    messages: list[tuple[float, object]] = field(default_factory=list)
    frames: list[bytes] = field(default_factory=list)
    decoder: FrameDecoder = field(default_factory=FrameDecoder)

    def of(self, kind: type) -> list:
        return [m for _, m in self.messages if isinstance(m, kind)]


def host_script(path: str) -> Transcript:
    """One host, byte for byte the same against either rig, both stepped (``--speed 0``): each
    command goes with a PING and the host waits for its PONG, so what it receives does not
    depend on how busy the machine is (docs/performance.md)."""
    out = Transcript()
    with serial.Serial(path, 115200, timeout=0.005) as port:
        start = time.perf_counter()

        def pump(until: Callable[[], bool], timeout: float = 30.0) -> None:
            end = time.perf_counter() + timeout
            while not until():
                assert time.perf_counter() < end, "the rig did not answer"
                data = port.read(max(1, port.in_waiting))
                now = time.perf_counter() - start
                for frame in out.decoder.feed(data):
                    out.frames.append(frame.encode())
                    out.messages.append((now, parse_message(frame)))

        nonces = iter(range(1, 1000))

        def step(motor: int) -> None:
            nonce = next(nonces)
            port.write(Motor(motor).encode() + Ping(nonce).encode())
            pump(lambda: any(p.nonce == nonce for p in out.of(Pong)))

        pump(lambda: bool(out.of(Hello)))  # the DTR reset, then the banner
        for _ in range(20):  # 1 s of full thrust at the host's 20 Hz
            step(100)
        port.write(HelloRequest().encode())
        port.write(encode_frame(MsgType.READING, bytes(15)))  # a device-to-host type
        bad = bytearray(Motor(50).encode())
        bad[-2] ^= 0x01
        port.write(bytes(bad))
        pump(lambda: len(out.of(Hello)) == 2)
        for _ in range(30):  # motor off: the sled slides back
            step(0)
    return out


@needs_simavr
def test_the_firmware_and_the_virtual_rig_answer_a_host_alike(elf, harness_bin):
    env = firmware_env(harness_bin)
    common = ["--speed", "0", "--seed", "1"]
    with rig_process(["airsled.hardware.firmware_rig", str(elf), *common], env) as path:
        fw = host_script(path)
    with rig_process(["airsled.hardware.virtual_rig", *common], env) as path:
        vr = host_script(path)

    for name, t in (("firmware", fw), ("virtual rig", vr)):
        # framing: every byte belonged to a CRC-valid frame
        assert t.decoder.crc_errors == 0 and t.decoder.bytes_skipped == 0, name
        # the boot sequence: banner, then status (failsafe: no command yet), then readings
        kinds = [type(m).__name__ for _, m in t.messages[:3]]
        assert kinds == ["Hello", "Status", "Reading"], (name, kinds)
        hellos = t.of(Hello)
        assert [h.reason for h in hellos] == [Hello.BOOT, Hello.REQUESTED], name
        assert [p.nonce for p in t.of(Pong)] == list(range(1, 51)), name

    # the banner, byte for byte (stepped: both advertise a control period of 0)
    assert fw.frames[0] == vr.frames[0] == NANO.hello(Hello.BOOT, stepped=True).encode()

    # the period: pair readings every 2 x 10 ms of device time (both clocks simulated)
    def reading_period(t: Transcript) -> float:
        times = [r.time_us for r in t.of(Reading)]
        return statistics.median(b - a for a, b in zip(times, times[1:], strict=False))

    for t in (fw, vr):
        assert reading_period(t) == pytest.approx(2 * NANO.sample_period_us, rel=0.05)
    # 5 samples per 50 ms command: 2.5 readings a step, 50 steps plus the boot's
    counts = [len(t.of(Reading)) for t in (fw, vr)]
    assert all(125 <= n <= 135 for n in counts), counts

    # behaviour: full thrust lifts the sled up-track, motor off lets it slide back
    for name, t in (("firmware", fw), ("virtual rig", vr)):
        positions = [r.position for r in t.of(Reading)]
        assert max(positions) - positions[0] > 0.1, name
        assert positions[-1] < max(positions) - 0.02, name
        statuses = t.of(Status)
        assert statuses[-1].rx_errors == 2, name  # the wrong type and the bad CRC
        # a stepped device's clock only runs with commands: its failsafe never trips
        assert all(s.failsafe_trips == 0 for s in statuses), name
    # the same physics behind both: the heights reached agree
    tops = [max(r.position for r in t.of(Reading)) for t in (fw, vr)]
    assert tops[0] == pytest.approx(tops[1], abs=0.1)


@needs_simavr
def test_airsled_train_runs_against_the_firmware(elf, harness_bin, tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(
        'seeds = "0"\nalgo = "a2c"\nvariant = "base"\nselection = "deterministic"\n'
        'model = "realistic"\n\n[scheme]\ntrain_steps = 40\nexplore_steps = 20\n'
        "test_every = 2\n"
    )
    out = tmp_path / "run"
    env = firmware_env(harness_bin)
    speed = "0"  # stepped: the firmware runs a control period per command, on any machine
    with rig_process(["airsled.hardware.firmware_rig", str(elf), "--speed", speed], env) as path:
        run = subprocess.run(
            [
                sys.executable, "-m", "airsled.cli", "train", "--rig", f"serial:{path}",
                "--config", str(config), "--episodes", "3", "--out", str(out),
            ],
            capture_output=True, text=True, env=env, timeout=120,
        )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert (out / "episodes.parquet").exists() and (out / "metrics.json").exists()
    assert list(out.glob("timing-*.parquet")), "the rig's step timing was not written"
    assert "A2C" in run.stdout


@needs_simavr
def test_the_stepped_firmware_and_the_stepped_virtual_rig_answer_a_host_alike(elf, harness_bin):
    """--speed 0 for both devices: one control period per command, whatever the machine's
    load, so no step misses its readings and the physics behind them agree."""
    from airsled.hardware import SerialRig
    from airsled.hardware.virtual_rig import VirtualRig

    actions = [10] * 30 + [0] * 10
    seen = {}
    for name, device in (
        ("firmware", lambda: FirmwareRig(elf, speed=0, seed=1, harness=harness_bin)),
        ("virtual rig", lambda: VirtualRig(speed=0, seed=1)),
    ):
        with device().start() as dev, SerialRig(dev.path) as rig:
            assert rig.stepped and rig.hello.control_period_us == 0, name
            xs = [rig.step(a)[0] for a in actions]
            records = rig.timing.records
            assert not any(r.missing or r.overrun for r in records), name
            # 5 samples of 10 ms per 50 ms period: 2 or 3 pair readings a step
            assert all(r.readings in (2, 3) for r in records[1:]), (name, records[:5])
            seen[name] = xs
    fw, vr = seen["firmware"], seen["virtual rig"]
    assert max(fw) > 0.3 and max(vr) > 0.3
    assert max(fw) == pytest.approx(max(vr), abs=0.1)  # the same physics behind both


@needs_simavr
def test_the_plan_learner_trains_against_the_firmware(elf, harness_bin, tmp_path):
    # model-based exploration (docs/model_based.md): identify, plan, follow, on the firmware
    config = tmp_path / "plan.toml"
    config.write_text(
        'seeds = "0"\nalgo = "a2c"\nvariant = "plan"\nmodel = "realistic"\n\n'
        "[scheme]\nn_episodes = 5\ntrain_steps = 100\nexplore_steps = 50\n"
    )
    out = tmp_path / "run"
    env = firmware_env(harness_bin)
    with rig_process(["airsled.hardware.firmware_rig", str(elf), "--speed", "0"], env) as path:
        run = subprocess.run(
            [
                sys.executable, "-m", "airsled.cli", "train", "--rig", f"serial:{path}",
                "--config", str(config), "--out", str(out),
            ],
            capture_output=True, text=True, env=env, timeout=300,
        )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    plan = json.loads((out / "plans" / "a2c-plan-seed0.json").read_text())
    assert [e["identified"] for e in plan["log"]] == [True, True], plan["log"]
    assert plan["model"]["latency_steps"] == 1
    episodes = pq.read_table(out / "episodes.parquet").to_pydict()
    # episodes 2 and 4 follow the plan: nearer the target than the untrained learner's 0 (the
    # returns on the firmware differ from run to run: -5.4 against -9.6 in one, so a sharper
    # bound than "better" does not hold in every run)
    assert max(episodes["return"][2], episodes["return"][4]) > episodes["return"][0]
