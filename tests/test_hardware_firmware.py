"""The firmware: its plain-C protocol code agrees with the Python one byte for byte, its
calibration is the simulator's (docs/algorithms.md), its constants are the ones the host and
the virtual rig assume, its host unit tests pass, and the sketch compiles for the Nano within
budget."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airsled.hardware.device import NANO
from airsled.hardware.protocol import MAX_FRAME, FrameDecoder, Motor, Ping, Reading, Status
from airsled.params import RigProfile
from airsled.rig import kernels

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
TESTS_DIR = FIRMWARE / "tests"
HOST_BINARY = FIRMWARE / "build" / "host" / "test_protocol"

needs_gcc = pytest.mark.skipif(
    shutil.which("gcc") is None or shutil.which("make") is None, reason="needs gcc and make"
)


@pytest.fixture(scope="module")
def c_tests() -> subprocess.CompletedProcess[str]:
    """Build and run the firmware's host unit tests once (make -C firmware/tests test)."""
    run = subprocess.run(
        ["make", "-s", "-C", str(TESTS_DIR), "test"], capture_output=True, text=True, timeout=120
    )
    return run


@needs_gcc
def test_the_c_unit_tests_pass(c_tests):
    assert c_tests.returncode == 0, c_tests.stdout + c_tests.stderr
    summary = c_tests.stdout.strip().splitlines()[-1]
    assert summary.endswith("0 failed -- PASS"), summary


def run_c(*args: str, stdin: bytes = b"") -> str:
    out = subprocess.run([str(HOST_BINARY), *args], input=stdin, capture_output=True, timeout=30)
    assert out.returncode == 0, out.stderr.decode()
    return out.stdout.decode()


@needs_gcc
def test_c_and_python_encode_the_same_bytes(c_tests):
    assert c_tests.returncode == 0
    for msg in (
        NANO.hello(),
        Reading(65535, 2**32 - 1, -101_515, 1023, 0, 1),
        Status(7, 100, 2, 3, 4),
        Motor(100),
        Ping(0xBEEF),
    ):
        c_hex = run_c("--encode", str(int(msg.TYPE)), msg.payload().hex()).strip()
        assert bytes.fromhex(c_hex) == msg.encode(), msg


frames = st.lists(
    st.one_of(
        st.builds(
            Reading,
            st.integers(0, 0xFFFF),
            st.integers(0, 2**32 - 1),
            st.integers(-(2**31), 2**31 - 1),
            st.integers(0, 1023),
            st.integers(0, 1023),
            st.integers(0, 1),
        ),
        st.builds(Motor, st.integers(0, 100)),
        st.builds(Ping, st.integers(0, 0xFFFF)),
    ).map(lambda m: m.encode()),
    max_size=6,
)
noise = st.binary(max_size=40) | st.sampled_from([b"\xa5", b"\xa5\x5a", b"\xa5\x5a\x20"])


@needs_gcc
@settings(
    max_examples=40,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(st.lists(st.tuples(noise, frames), max_size=5), st.data())
def test_c_and_python_decoders_agree_on_any_stream(c_tests, pieces, data):
    assert c_tests.returncode == 0
    stream = bytearray(b"".join(n + b"".join(f) for n, f in pieces))
    for _ in range(data.draw(st.integers(0, 3))):
        if stream:
            bit = data.draw(st.integers(0, len(stream) * 8 - 1))
            stream[bit // 8] ^= 1 << (bit % 8)
    stream = bytes(stream)
    dec = FrameDecoder()
    py_frames = dec.feed(stream)
    py_lines = [f"{f.type} {f.payload.hex()}" for f in py_frames]
    py_lines.append(f"crc_errors={dec.crc_errors} skipped={dec.bytes_skipped}")
    assert run_c("--decode", stdin=stream).splitlines() == py_lines


@needs_gcc
def test_firmware_calibration_is_the_simulators(c_tests):
    assert c_tests.returncode == 0
    p = RigProfile(model="realistic").kernel_params()
    for line in run_c("--calibration").splitlines():
        code, position = line.split()
        expected = kernels.code_to_position(p, int(code))
        # the Nano computes in 32-bit float: within a micrometre of the 64-bit model
        assert float(position) == pytest.approx(expected, abs=1e-6), code


def _config_h() -> dict[str, str]:
    text = (FIRMWARE / "airsled" / "config.h").read_text()
    return dict(re.findall(r"^#define\s+(AIRSLED_\w+)\s+(.+?)\s*(?:/\*.*)?$", text, re.M))


def _number(token: str) -> float:
    return float(token.strip("()").rstrip("fUL"))


def test_firmware_constants_match_the_host_and_the_simulator():
    c = _config_h()
    profile = RigProfile()
    dev = NANO
    assert (
        int(c["AIRSLED_FW_MAJOR"]),
        int(c["AIRSLED_FW_MINOR"]),
        int(c["AIRSLED_FW_PATCH"]),
    ) == dev.firmware_version
    assert c["AIRSLED_DEVICE_NAME"].strip('"') == dev.name
    assert _number(c["AIRSLED_BAUD"]) == dev.baud
    assert _number(c["AIRSLED_SAMPLE_PERIOD_US"]) == dev.sample_period_us
    assert _number(c["AIRSLED_CONTROL_PERIOD_US"]) == dev.control_period_us
    assert _number(c["AIRSLED_FAILSAFE_TIMEOUT_US"]) == dev.failsafe_timeout_us
    assert _number(c["AIRSLED_STATUS_PERIOD_US"]) == dev.status_period_us
    assert _number(c["AIRSLED_SAMPLES_PER_READING"]) == dev.samples_per_reading
    assert _number(c["AIRSLED_RANGE_MIN_M"]) == pytest.approx(dev.range_min_m)
    assert _number(c["AIRSLED_RANGE_MAX_M"]) == pytest.approx(dev.range_max_m)
    # ... and the firmware is the rig the simulator models (docs/algorithms.md, paper §4.1)
    assert dev.sample_period_us * 1e-6 == pytest.approx(profile.adc_period)
    assert dev.control_period_us * 1e-6 == pytest.approx(profile.dt)
    assert dev.samples_per_reading == profile.pair_average
    assert dev.motor_max == profile.motor_max
    assert _number(c["AIRSLED_SENSOR_K_VM"]) == pytest.approx(profile.sensor_k)
    assert _number(c["AIRSLED_SENSOR_V0_V"]) == pytest.approx(profile.sensor_v0)
    assert _number(c["AIRSLED_SENSOR_OFFSET_M"]) == pytest.approx(profile.sensor_offset)
    assert _number(c["AIRSLED_TRACK_LENGTH_M"]) == pytest.approx(profile.track_length)
    assert _number(c["AIRSLED_ADC_VREF_V"]) == pytest.approx(profile.adc_vref)
    assert _number(c["AIRSLED_ADC_LEVELS"]) == 2**profile.adc_bits
    # the failsafe rides out lost commands but stops a silent host within a few steps
    assert 2 * dev.control_period_us < dev.failsafe_timeout_us <= 10 * dev.control_period_us


def test_the_sketch_drives_the_motor_from_a_timer0_pin():
    # simavr 1.6 (a later issue's harness) models Timer0's fast PWM, not Timers 1/2's
    # phase-correct PWM: the motor must be on D5 or D6.
    sketch = (FIRMWARE / "airsled" / "airsled.ino").read_text()
    pin = re.search(r"MOTOR_PIN\s*=\s*(\d+)", sketch)
    assert pin and int(pin.group(1)) in (5, 6)


@pytest.mark.skipif(
    shutil.which("avr-gcc") is None, reason="needs gcc-avr, avr-libc, arduino-core-avr"
)
def test_the_sketch_compiles_for_the_nano_within_budget(tmp_path):
    run = subprocess.run(
        [str(FIRMWARE / "build.sh")],
        capture_output=True,
        text=True,
        timeout=300,
        env={"PATH": "/usr/bin:/bin", "AIRSLED_FIRMWARE_BUILD": str(tmp_path / "nano")},
    )
    assert run.returncode == 0, run.stdout + run.stderr
    flash = int(re.search(r"flash\s+(\d+) bytes", run.stdout).group(1))
    ram = int(re.search(r"RAM\s+(\d+) bytes", run.stdout).group(1))
    assert flash <= 30720 * 3 // 4 and ram <= 2048 - 768
    assert (tmp_path / "nano" / "airsled.hex").stat().st_size > 0


@pytest.mark.skipif(
    shutil.which("avr-gcc") is None, reason="needs gcc-avr, avr-libc, arduino-core-avr"
)
def test_the_build_fails_on_a_core_warning_nobody_explained(tmp_path):
    empty = tmp_path / "known.txt"
    empty.write_text("# nothing explained\n")
    run = subprocess.run(
        [str(FIRMWARE / "build.sh")],
        capture_output=True,
        text=True,
        timeout=300,
        env={
            "PATH": "/usr/bin:/bin",
            "AIRSLED_FIRMWARE_BUILD": str(tmp_path / "nano"),
            "AIRSLED_KNOWN_WARNINGS": str(empty),
        },
    )
    assert run.returncode == 1
    assert "does not explain" in run.stderr and "new.cpp" in run.stderr


def test_max_frame_fits_the_firmware_decoder_buffer():
    h = (FIRMWARE / "airsled" / "protocol.h").read_text()
    assert "#define AIRSLED_MAX_PAYLOAD 32u" in h
    assert MAX_FRAME == 4 + 32 + 2
