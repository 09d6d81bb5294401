"""The hardware half of the hostile pass over the rig commands (docs/performance.md): what it
found, kept fixed.

* a SIGKILLed rig run keeps the timing of every episode it checkpointed, and a resume keeps it;
* one host per serial port ("PORT is in use by PID N", exit 3), and a run with too many missing
  or over-run steps says so and exits 3 with its results flagged;
* ``virtual-rig`` rejects bad speeds, links and firmware files in one line (exit 2), stops on
  SIGINT even as a background job, and exits 3 when the firmware crashes;
* the stepped virtual rig (``--speed 0``) gives the same readings however busy the machine is;
* the rig line reports what it sees: a lost reply is asked for again and a lost command sent
  again (counted, and the steps are those of a clean line), a bad line fails the run with the
  protocol's counts and is told apart from a bad sensor, a second virtual rig on a link keeps
  it, and a bad rig option is one line.

The rigs run stepped (``--speed 0``), so nothing here depends on the machine being idle.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import serial

from airsled.cli import main as airsled_main
from airsled.config import load_config
from airsled.hardware import SerialRig
from airsled.hardware.device_pty import DevicePty
from airsled.hardware.port_lock import PortInUse, lock_path
from airsled.hardware.protocol import SYNC0, SYNC1, Hello, MsgType
from airsled.hardware.simavr import FirmwareRigError, check_avr_elf
from airsled.hardware.timing import consolidate_parts
from airsled.hardware.virtual_rig import Faults, VirtualRig
from airsled.rig import RigError
from clitools import VirtualRigProcess, cli_argv, run_cli

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the virtual rig needs a Linux pty")

SMALL = "[scheme]\nn_episodes = 7\ntrain_steps = 100\nexplore_steps = 50\n"
STEPS = 4 * 100 + 3 * 50
REPO = Path(__file__).resolve().parents[1]


def strict_json(path: Path) -> dict:
    def refuse(token: str) -> None:
        raise AssertionError(f"{path} holds {token}: not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


@pytest.fixture
def stepped_rig():
    started: list[VirtualRig] = []

    def make(**kw) -> VirtualRig:
        kw.setdefault("seed", 0)
        rig = VirtualRig(speed=0, **kw).start()
        started.append(rig)
        return rig

    yield make
    for rig in started:
        rig.stop()


# -- item 2: timing survives a SIGKILL --------------------------------------------------------
def test_a_sigkilled_rig_run_keeps_the_timing_of_its_checkpointed_episodes(tmp_path, config):
    out = tmp_path / "run"
    rig = VirtualRigProcess()
    try:
        proc = subprocess.Popen(
            cli_argv(
                "train", "--config", str(config), "--seeds", "0", "--algo", "a2c",
                "--rig", f"serial:{rig.path}", "--out", str(out),
            ),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        deadline = time.monotonic() + 90
        while len(list(out.glob("timing-*.parts/part-*.parquet"))) < 3:
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            time.sleep(0.01)
        proc.kill()  # SIGKILL: no handler runs, nothing is finished
        proc.wait(10)
    finally:
        rig.stop()
    (parts,) = out.glob("timing-*.parts")
    stamp = parts.name[len("timing-") : -len(".parts")]
    kept = sum(pq.read_table(p).num_rows for p in parts.glob("part-*.parquet"))
    assert kept >= 100 + 50 + 100  # at least the three episodes flushed so far
    doc = strict_json(out / f"rig-{stamp}.json")
    assert doc["complete"] is False and doc["timing"]["steps"] >= kept - 100

    rig = VirtualRigProcess()
    try:
        second = subprocess.run(
            cli_argv("train", "--resume", str(out), "--rig", f"serial:{rig.path}"),
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        rig.stop()
    assert second.returncode == 0, second.stderr
    assert not list(out.glob("timing-*.parts")), "the parts were not consolidated"
    killed = pq.read_table(out / f"timing-{stamp}.parquet")
    assert killed.num_rows >= kept  # the killed session's timing is still there
    sessions = sorted(out.glob("timing-*.parquet"))
    assert len(sessions) == 2 and (out / "figures" / f"timing-{stamp}.png").exists()
    total = sum(pq.read_table(p).num_rows for p in sessions)
    # every step of the run is timed; at most the episode under way at the kill twice
    assert STEPS <= total <= STEPS + 100
    assert pq.read_table(out / "episodes.parquet").to_pydict()["episode"] == list(range(7))
    for path in out.glob("rig-*.json"):
        strict_json(path)  # no NaN: a stepped device's steps have no jitter
    quality = json.loads((out / "metrics.json").read_text())["rig_quality"]
    assert quality["sessions"] == 2 and quality["steps"] == total and not quality["degraded"]
    assert tomllib.loads((out / "config.toml").read_text())["rig_quality"] == quality


def test_consolidate_skips_a_part_cut_short(tmp_path):
    parts = tmp_path / "timing-20260101-000000.parts"
    parts.mkdir()
    (parts / "part-00000.parquet").write_bytes(b"PAR1 cut short")
    assert consolidate_parts(tmp_path) == []
    assert not parts.exists()


# -- item 3: one host per port; a degraded run is not clean ----------------------------------
def test_a_second_host_on_the_port_fails_at_once_naming_the_pid(stepped_rig, tmp_path):
    vr = stepped_rig()
    link = tmp_path / "rig-link"
    link.symlink_to(vr.path)
    with SerialRig(vr.path) as first:
        first.step(0)
        for name in (vr.path, str(link)):  # the same device by another name too
            t0 = time.perf_counter()
            with pytest.raises(PortInUse, match=f"is in use by PID {os.getpid()}") as err:
                SerialRig(name)
            assert "\n" not in str(err.value) and time.perf_counter() - t0 < 2.0
        first.step(0)  # the first host is untouched
        assert not first.timing.records[-1].missing
    with SerialRig(vr.path) as again:  # closing freed the port
        again.step(0)


def test_a_port_held_exclusively_by_another_program_is_named(stepped_rig):
    vr = stepped_rig()
    other = serial.Serial(vr.path, 115200, timeout=0.02, exclusive=True)
    try:
        with pytest.raises(PortInUse, match=f"is in use by PID {os.getpid()}"):
            SerialRig(vr.path)
    finally:
        other.close()
    assert not lock_path(vr.path).read_text().strip()  # the refused host left no PID behind


def test_a_second_airsled_train_on_a_busy_port_exits_3_in_one_line(tmp_path, config):
    rig = VirtualRigProcess()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from airsled.hardware import SerialRig; "
            f"r = SerialRig({rig.path!r}); print('open', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "open"
        out = tmp_path / "run"
        proc = subprocess.run(
            cli_argv(
                "train", "--config", str(config), "--rig", f"serial:{rig.path}", "--out", str(out)
            ),
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        holder.kill()
        holder.wait()
        rig.stop()
    assert proc.returncode == 3, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"is in use by PID {holder.pid}" in lines[0], proc.stderr
    assert not out.exists()  # nothing written


def test_a_run_with_too_many_missing_steps_says_so_and_exits_3(tmp_path, config):
    out = tmp_path / "run"
    # sensor dropouts of one step (50 ms), often: the run goes on (5 in a row would stop it),
    # but far more than 1 step in 100 is held
    rig = VirtualRigProcess("--dropout-prob", "0.02", "--dropout-for", "0.05")
    try:
        proc = subprocess.run(
            cli_argv(
                "train", "--config", str(config), "--seeds", "0", "--algo", "a2c",
                "--rig", f"serial:{rig.path}?max_missing_steps=50", "--out", str(out),
            ),
            capture_output=True,
            text=True,
            timeout=120,
        )  # fmt: skip
    finally:
        rig.stop()
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    closing = proc.stderr.strip().splitlines()[-1]
    assert "rig run is degraded" in closing and "max_bad_step_share 1%" in closing
    quality = json.loads((out / "metrics.json").read_text())["rig_quality"]
    assert quality["degraded"] and quality["missing_steps"] > 0.01 * quality["steps"]
    assert quality["max_bad_step_share"] == 0.01
    assert (out / "episodes.parquet").exists()  # the results are kept, flagged
    assert tomllib.loads((out / "config.toml").read_text())["rig_quality"] == quality
    load_config(out / "config.toml")  # the record does not stop the config from being reused


# -- item 7 and the tracebacks: virtual-rig's options ----------------------------------------
def _avr_elf_header(machine: int = 83) -> bytes:
    head = bytearray(52)
    head[:7] = b"\x7fELF\x01\x01\x01"
    head[16:18] = (2).to_bytes(2, "little")  # ET_EXEC
    head[18:20] = machine.to_bytes(2, "little")
    return bytes(head)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--speed", "inf"], "speed must be a finite number"),
        (["--speed", "nan"], "speed must be a finite number"),
        (["--speed", "-1"], "speed must be a finite number"),
        (["--boot-delay", "inf"], "boot-delay"),
        (["--duration", "0"], "--duration must be > 0"),
        (["--disconnect-after", "nan"], "disconnect_after must be a finite"),
        (["--link", "/proc/nope/x"], "does not exist"),
        (["--link", "/proc/nope"], "cannot create the link /proc/nope"),
        (["--link", "EXISTING"], "a file is already there"),
        (["--firmware", "README.md"], "is not an ELF file"),
        (["--firmware", "HEX"], "Intel HEX"),
        (["--firmware", sys.executable], "another machine"),
        (["--firmware", "FAKE_AVR", "--byte-drop", "0.1"], "fault injection"),
    ],
)
def test_virtual_rig_rejects_bad_options_in_one_line(args, message, tmp_path, capsys):
    existing = tmp_path / "existing.txt"
    existing.write_text("keep me")
    hex_file = tmp_path / "airsled.hex"
    hex_file.write_text(":100000000C945C000C946E000C946E000C946E00CA\n")
    fake = tmp_path / "fake.elf"
    fake.write_bytes(_avr_elf_header())
    subst = {
        "EXISTING": str(existing),
        "HEX": str(hex_file),
        "FAKE_AVR": str(fake),
        "README.md": str(REPO / "README.md"),
    }
    with pytest.raises(SystemExit) as exit_:
        airsled_main(["virtual-rig", *(subst.get(a, a) for a in args)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert existing.read_text() == "keep me"


def test_check_avr_elf():
    check_avr_elf_ok = _avr_elf_header()
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"airsled-avr-{os.getpid()}.elf"
    path.write_bytes(check_avr_elf_ok)
    try:
        check_avr_elf(path)  # passes
    finally:
        path.unlink()
    for bad, why in ((Path("/nonexistent.elf"), "no firmware ELF"), (REPO, "is a folder")):
        with pytest.raises(FirmwareRigError, match=why):
            check_avr_elf(bad)


def test_sigint_stops_a_background_virtual_rig(tmp_path):
    # a non-interactive shell starts `cmd &` with SIGINT ignored: the rig must still stop
    rig = VirtualRigProcess(preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    rig.proc.send_signal(signal.SIGINT)
    try:
        rig.proc.wait(15)
    finally:
        rig.stop()
    stderr = rig.proc.stderr.read()
    assert rig.proc.returncode == 0 and "stopped: interrupted" in stderr, stderr
    assert "Traceback" not in stderr


CRASH_C = "int main(void) { ((void (*)(void))0x7ff0)(); for (;;) {} }\n"


@pytest.mark.skipif(
    shutil.which("avr-gcc") is None or shutil.which("cc") is None,
    reason="needs avr-gcc (gcc-avr) and a C compiler for the simavr harness",
)
def test_a_crashing_firmware_exits_3(tmp_path):
    from airsled.hardware.simavr import simavr_missing

    if simavr_missing():
        pytest.skip(f"simavr: {simavr_missing()}")
    src = tmp_path / "crash.c"
    src.write_text(CRASH_C)
    elf = tmp_path / "crash.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", "-o", str(elf), str(src)], check=True)
    proc = subprocess.run(
        cli_argv("virtual-rig", "--firmware", str(elf), "--duration", "20"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 3, proc.stderr
    assert "firmware" in proc.stderr and "Traceback" not in proc.stderr


# -- the stepped device: what a test sees does not depend on the machine ---------------------
def test_the_stepped_rig_gives_the_same_readings_in_any_run(stepped_rig):
    actions = [10, 10, 0, 5, 10, 3, 0, 0, 7, 10] * 6

    def session() -> list[tuple[float, float]]:
        with SerialRig(stepped_rig(seed=7).path) as rig:
            seen = [rig.step(a) for a in actions]
            assert not any(r.missing or r.overrun for r in rig.timing.records)
            return seen

    assert session() == session()


def test_stepped_faults_happen_at_the_same_step(stepped_rig):
    def steps_until_disconnect() -> int:
        rig = SerialRig(stepped_rig(faults=Faults(disconnect_after=2.0)).path)
        try:
            with pytest.raises(Exception, match="serial link .* lost"):
                for _ in range(1000):
                    rig.step(10)
            return len(rig.timing)
        finally:
            rig.close()

    first = steps_until_disconnect()
    assert first == steps_until_disconnect() and 20 < first < 40  # (2 s - boot) / 50 ms


def test_a_stepped_device_that_missed_a_reopen_still_gives_the_host_its_state(stepped_rig):
    """Found under load: a close and a reopen between two of the device's looks at the port
    left a stepped device unreset; it answered the host's banner request, but its clock stood
    still, so it sent no reading, and the host gave up after 2 s."""
    vr = stepped_rig()

    def missed() -> None:  # the device sees neither the close nor the reopen
        vr.pty.is_open = True  # (a read in the gap finds EIO and would say closed)

    with SerialRig(vr.path) as first:
        first.step(0)
        vr.pty.watch = missed
    boots = vr.boots
    with SerialRig(vr.path) as again:
        assert again.hello.reason == Hello.REQUESTED  # no reset: the banner it asked for
        assert math.isfinite(again.observe()[0])
        again.step(0)
        assert not again.timing.records[-1].missing
    assert vr.boots == boots


# -- the rig line reports what it sees ------------------------------------------------------
# Found by a hostile pass: a stepped rig that drops 1 % of bytes trained 9 steps in 150 s (each
# lost PONG cost the whole step timeout, and the step went on as if answered), and a noisy line
# was reported as "check the IR sensor on A0". The devices below lose chosen frames, so what
# is lost does not depend on chance or on the machine's load.
MOTOR_HEAD = bytes([SYNC0, SYNC1, 1, MsgType.MOTOR])


class LosesReplies(VirtualRig):
    """A stepped virtual rig that loses on the line its PONG number n for every n in ``lose``
    (or every one, ``lose_all``), counted from the first MOTOR command on: the host's opening
    is left alone, however many PINGs a slow machine makes it send."""

    def __init__(self, lose=(), lose_all=False, **kw) -> None:
        super().__init__(speed=0, **kw)
        self.lose, self.lose_all, self.pongs, self.commanded = set(lose), lose_all, 0, False

    def _command_motor(self, value: float, wall: float) -> None:
        self.commanded = True
        super()._command_motor(value, wall)

    def _send(self, frame: bytes) -> None:
        if frame[3] == MsgType.PONG and self.commanded:
            n, self.pongs = self.pongs, self.pongs + 1
            if self.lose_all or n in self.lose:
                return
        super()._send(frame)


class LosesCommands(VirtualRig):
    """A stepped virtual rig that never gets the host's MOTOR command number n, n in ``lose``."""

    def __init__(self, lose=(), **kw) -> None:
        super().__init__(speed=0, **kw)
        self.lose, self.motors = set(lose), 0

    def _line_faults(self, data: bytes, direction: str) -> bytes:
        at = data.find(MOTOR_HEAD) if direction == "in" else -1
        if at >= 0:
            n, self.motors = self.motors, self.motors + 1
            if n in self.lose:
                data = data[:at] + data[at + len(MOTOR_HEAD) + 3 :]
        return super()._line_faults(data, direction)


class LosesReadings(VirtualRig):
    """A stepped virtual rig that loses its first ``lose`` READING frames on the line."""

    def __init__(self, lose: int, **kw) -> None:
        super().__init__(speed=0, **kw)
        self.lose = lose

    def _send(self, frame: bytes) -> None:
        if frame[3] == MsgType.READING and self.lose > 0:
            self.lose -= 1
            return
        super()._send(frame)


ACTIONS = [10, 10, 0, 5, 10, 3, 0, 7] * 3


@pytest.fixture
def started():
    rigs: list[VirtualRig] = []

    def start(rig: VirtualRig) -> VirtualRig:
        rigs.append(rig.start())
        return rig

    yield start
    for rig in rigs:
        rig.stop()


def _session(device: VirtualRig, **kw) -> tuple[list[tuple[float, float]], dict]:
    with SerialRig(device.path, reply_timeout=0.05, **kw) as rig:
        seen = [rig.step(a) for a in ACTIONS]
        assert not any(r.missing for r in rig.timing.records)
        return seen, rig.link.stats()


def test_a_lost_reply_is_asked_for_again_and_the_step_is_the_same(started):
    clean, clean_counts = _session(started(VirtualRig(speed=0, seed=3)))
    lossy, counts = _session(started(LosesReplies(lose={0, 3, 4, 8}, seed=3)))
    assert lossy == clean  # a PING asked again never runs a second period
    assert clean_counts["replies_lost"] == 0
    assert counts["replies_lost"] >= 4 and counts["commands_resent"] == 0


def test_a_lost_command_is_sent_again_and_the_step_is_the_same(started):
    clean, _ = _session(started(VirtualRig(speed=0, seed=3)))
    lossy, counts = _session(started(LosesCommands(lose={0, 3, 4}, seed=3)))
    assert lossy == clean  # the device's clock showed the lost MOTORs: each ran once
    assert counts["commands_resent"] == 3


def test_a_device_that_stops_answering_stops_the_run_with_the_line_counts(started):
    device = started(LosesReplies(lose_all=True, seed=3))
    with (
        SerialRig(device.path, step_timeout=0.5, reply_timeout=0.05) as rig,
        pytest.raises(RigError) as err,
    ):
        rig.step(10)
    message = str(err.value)
    assert "did not answer step 0 within 0.5 s" in message and "\n" not in message
    assert "replies asked for again" in message and "failed the CRC" in message


def test_lost_opening_readings_are_made_up_by_one_more_period(started):
    device = started(LosesReadings(3, seed=3))
    with SerialRig(device.path) as rig:
        assert math.isfinite(rig.observe()[0])
        rig.step(10)
        assert not rig.timing.records[-1].missing


def test_a_noisy_line_is_named_as_the_cause_not_the_sensor(started):
    device = started(VirtualRig(speed=0, seed=3, faults=Faults(byte_corrupt=0.3)))
    with pytest.raises(RigError) as err:
        SerialRig(device.path)
    message = str(err.value)
    assert "serial line damages or loses frames" in message and "failed the CRC" in message
    assert "IR sensor" not in message


def test_a_sensor_out_of_range_is_named_as_the_cause_not_the_line(started):
    faults = Faults(dropout_after=0.0, dropout_for=1e6)  # the sensor reads 0 V from the start
    device = started(VirtualRig(speed=0, seed=3, faults=faults))
    with pytest.raises(RigError) as err:
        SerialRig(device.path)
    message = str(err.value)
    assert "out of the sensor's range: check the IR sensor on A0" in message
    assert "serial line" not in message


@pytest.mark.parametrize(
    "faults", [["--byte-drop", "0.02"], ["--byte-corrupt", "0.02", "--byte-drop", "0.02"]]
)
def test_a_bad_line_fails_the_run_with_the_protocols_counts(tmp_path, config, faults):
    """The run finishes (no step waits out a lost reply) and exits 3 with what the line did."""
    out = tmp_path / "run"
    rig = VirtualRigProcess(*faults, duration=300)
    spec = f"serial:{rig.path}?reply_timeout=0.05&banner_timeout=10&max_missing_steps=50"
    try:
        proc = subprocess.run(
            cli_argv("train", "--config", str(config), "--seeds", "0", "--rig", spec,
                     "--out", str(out)),
            capture_output=True,
            text=True,
            timeout=600,
        )  # fmt: skip
    finally:
        rig.stop()
    assert proc.returncode == 3 and "Traceback" not in proc.stderr, proc.stderr
    closing = proc.stderr.strip().splitlines()[-1]
    assert "failed the CRC" in closing and "readings lost" in closing, closing
    assert "IR sensor" not in closing
    if "degraded" in closing:  # it ran to the end: the results are kept, flagged
        assert "replies asked for again" in closing
        assert json.loads((out / "metrics.json").read_text())["rig_quality"]["degraded"]


def test_a_second_virtual_rig_on_a_link_keeps_it_when_the_first_stops(tmp_path):
    link = tmp_path / "rig"
    first = DevicePty(link)
    second = DevicePty(link)  # the documented rule: an existing link is replaced
    assert os.readlink(link) == second.path
    first.close()  # the first exits: the link is the second's, and stays
    assert os.readlink(link) == second.path
    second.close()
    assert not link.is_symlink()


@pytest.mark.parametrize(
    "option, message",
    [
        ("step_timeout=nan", "must be in [0.001, 3600]"),
        ("reply_timeout=0", "must be in [0.001, 3600]"),
        ("baud=fast", "is not a int"),
        ("realtime_priority=100", "must be in [1, 99]"),
        ("bogus=1", "unknown rig option 'bogus'"),
        ("novalue", "options are KEY=VALUE"),
    ],
)
def test_a_bad_rig_option_is_one_line_exit_2(tmp_path, capsys, option, message):
    out = tmp_path / "run"
    code, _, err = run_cli(
        capsys, "train", "--seeds", "0", "--episodes", "1", "--rig",
        f"serial:/dev/null?{option}", "--out", str(out),
    )  # fmt: skip
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
