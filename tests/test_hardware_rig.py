"""End to end over a pseudo-terminal: SerialRig (the host) against the virtual rig (the Nano).

The virtual rig runs in a thread of this process, except in the test that shows a second
process can open it. It runs stepped (``speed=0``: one control period per MOTOR command, the host
waiting for each), so that what these tests see does not depend on how busy the machine is; the
tests of what needs the wall clock (the failsafe, a noisy line, the advertised period) run it at
--speed 10 (a 5 ms step) and tolerate missing steps. No assertion here is about timing: the
loop's timing is measured by benchmarks/bench_hardware_loop.py.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
import tty

import pytest
import serial

from airsled.hardware import SerialRig, open_rig, parse_rig_spec, plot_timing
from airsled.hardware.protocol import Hello, HelloRequest
from airsled.hardware.virtual_rig import Faults, VirtualRig, main
from airsled.params import RigProfile
from airsled.rig import Rig, RigError

SPEED = 10.0
"""The speed of the tests that need the wall clock."""
STEPPED = 0.0
TOLERANT = 10**6
"""max_missing_steps for the real-time tests: a busy machine may starve steps of readings."""
TOP = 10  # action index of motor 100
OFF = 0


@pytest.fixture
def virtual_rig():
    """Factory: start a virtual rig in a thread; all are stopped at teardown."""
    started: list[VirtualRig] = []

    def make(**kw) -> VirtualRig:
        kw.setdefault("speed", STEPPED)
        kw.setdefault("seed", 0)
        rig = VirtualRig(**kw).start()
        started.append(rig)
        return rig

    yield make
    for rig in started:
        rig.stop()


def wait_for(predicate, timeout: float = 2.0) -> bool:
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()


def test_a_real_time_device_sets_the_period(virtual_rig):
    vr = virtual_rig(speed=SPEED)
    with SerialRig(vr.path, max_missing_steps=TOLERANT) as rig:
        assert not rig.stepped
        assert rig.period == pytest.approx(0.05 / SPEED)  # follows the advertised period
        assert rig.speed == pytest.approx(SPEED)
        for _ in range(20):
            x, v = rig.step(TOP)
            assert math.isfinite(x) and math.isfinite(v)
        assert len(rig.timing) == 20 and rig.info()["speed"] == pytest.approx(SPEED)


def test_serial_rig_runs_steps_against_the_virtual_rig(virtual_rig):
    vr = virtual_rig()
    with SerialRig(vr.path) as rig:
        assert isinstance(rig, Rig)
        assert rig.hello.reason == Hello.BOOT and rig.hello.protocol_version == 1
        assert rig.stepped and rig.period == 0 and rig.hello.control_period_us == 0
        x0, v0 = rig.observe()
        assert abs(x0) < 0.005 and v0 == 0.0  # at rest at the bottom end (start_x)
        for _ in range(40):
            x, v = rig.step(TOP)  # full thrust pushes the sled up-track
            assert math.isfinite(x) and math.isfinite(v)
        x_true, _ = vr.true_state()
        assert x_true > 0.1 and x > 0.05
        assert abs(x - x_true) < 0.1  # measured through the sensor chain, with its lag
        assert vr.commanded_motor == 100
        records = rig.timing.records
        assert len(records) == 40 and all(r.motor == 100 for r in records)
        # stepped: every step gets its period's 2 or 3 pair readings, however busy the machine
        assert all(r.readings in (2, 3) and not r.missing for r in records)
        assert sum(r.readings for r in records) == 100  # 5 samples a step, 2 per reading
        info = rig.info()
        assert info["link"]["crc_errors"] == 0 and info["device"] == "airsled"
    assert wait_for(lambda: vr.commanded_motor == 0)  # close() set the motor safe


def test_velocity_is_the_change_of_position_over_the_physical_step(virtual_rig):
    vr = virtual_rig()
    with SerialRig(vr.path) as rig:
        xs, vs = [rig.observe()[0]], []
        for _ in range(30):
            x, v = rig.step(TOP)
            xs.append(x)
            vs.append(v)
        for k in range(30):
            if not rig.timing.records[k].missing and not rig.timing.records[k - 1].missing:
                assert vs[k] == pytest.approx((xs[k + 1] - xs[k]) / rig.profile.dt)


def test_failsafe_cuts_the_motor_when_the_host_falls_silent(virtual_rig):
    vr = virtual_rig(speed=SPEED)  # the failsafe is the device's wall clock
    with SerialRig(vr.path, max_missing_steps=TOLERANT) as rig:
        for _ in range(10):
            rig.step(TOP)
        link = rig.link
        assert wait_for(lambda: link.status is not None and not link.status.failsafe)
        # the host stops sending for longer than the (sped-up) 250 ms timeout
        assert link.wait(lambda: link.status.failsafe and link.status.failsafe_trips == 1, 2.0)
        assert link.status.motor == 0 and vr.commanded_motor == 0 and vr.failsafe
        assert wait_for(lambda: vr.motor_applied == 0.0)
        rig.rearm()  # a deliberate pause: the next step restarts the schedule
        rig.step(TOP)  # a valid command releases the failsafe
        assert link.wait(lambda: not link.status.failsafe, 2.0)
        assert link.status.failsafe_trips == 1
        assert not rig.timing.records[-1].overrun


def test_a_reboot_stops_the_run_with_a_clear_error_and_the_motor_safe(virtual_rig):
    vr = virtual_rig(faults=Faults(reboot_after=1.0))
    rig = SerialRig(vr.path)
    with pytest.raises(RigError, match="reset during the run") as err:
        for _ in range(1000):
            rig.step(TOP)
    assert "\n" not in str(err.value)
    assert wait_for(lambda: vr.running and vr.commanded_motor == 0)
    rig.close()


def test_a_disconnect_stops_the_run_with_a_clear_error(virtual_rig):
    vr = virtual_rig(faults=Faults(disconnect_after=1.0))
    rig = SerialRig(vr.path)
    with pytest.raises(RigError, match="serial link .* lost") as err:
        for _ in range(1000):
            rig.step(TOP)
    assert "\n" not in str(err.value)
    assert vr.stopped_because == "disconnect"
    rig.safe()  # never raises, even with the line dead
    rig.close()
    with pytest.raises(RigError, match="closed"):
        rig.step(OFF)


def test_a_sensor_dropout_stops_the_run_once_too_many_readings_are_missing(virtual_rig):
    vr = virtual_rig(faults=Faults(dropout_after=1.0, dropout_for=5.0))
    rig = SerialRig(vr.path, max_missing_steps=3)
    held = []
    with pytest.raises(RigError, match="too many missing readings.*4 steps in a row") as err:
        for _ in range(1000):
            held.append(rig.step(TOP))
    assert "out of sensor range" in str(err.value)
    # the missing steps held the last state before the error
    # the trailing run of missing steps (a loaded machine may have starved a step of readings
    # earlier on, which is a missing step too, but not part of this run)
    records = rig.timing.records
    assert not any(r.missing for r in records[:-3])  # stepped: no reading is ever starved
    missing = records[-3:]
    assert all(r.missing and r.readings > 0 and r.valid == 0 for r in missing)
    assert held[-1] == held[-2] == held[-3]
    assert wait_for(lambda: vr.commanded_motor == 0)  # set safe before raising
    rig.close()


def test_a_noisy_line_loses_frames_but_not_the_run(virtual_rig):
    # real time: a stepped device would wait for a lost command
    vr = virtual_rig(faults=Faults(byte_drop=0.005, byte_corrupt=0.005), seed=3, speed=SPEED)
    with SerialRig(vr.path, max_missing_steps=TOLERANT) as rig:
        for k in range(150):
            rig.step(TOP if k % 20 < 10 else OFF)
        link = rig.link.stats()
        assert link["crc_errors"] + link["readings_lost"] > 0
        assert vr.stats["bytes_corrupted_in"] + vr.stats["bytes_dropped_in"] > 0
        assert wait_for(lambda: vr.rx_errors > 0 or vr.stats["bytes_dropped_in"] > 0)


def test_hello_request_is_answered_and_is_not_a_reset(virtual_rig):
    vr = virtual_rig()
    with SerialRig(vr.path) as rig:
        rig.step(OFF)
        rig.link.send(HelloRequest().encode())
        assert rig.link.wait(lambda: rig.link.hello.reason == Hello.REQUESTED, 2.0)
        rig.step(OFF)  # no RigError: only a boot banner means a reset
        assert rig.link.ping(1.0) is not None


def test_no_banner_is_a_clear_error():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with pytest.raises(RigError, match="no banner from the device on .* within 0.3 s"):
            SerialRig(os.ttyname(slave), banner_timeout=0.3)
    finally:
        os.close(slave)
        os.close(master)


def test_a_missing_port_is_a_clear_error():
    with pytest.raises(RigError, match="cannot open serial port /dev/airsled-none"):
        SerialRig("/dev/airsled-none")


def test_place_is_impossible_on_a_physical_rig(virtual_rig):
    vr = virtual_rig()
    with SerialRig(vr.path) as rig, pytest.raises(NotImplementedError, match="cannot place"):
        rig.place(0.6)


def test_rig_specs():
    assert parse_rig_spec("serial:/dev/ttyUSB0") == ("/dev/ttyUSB0", {})
    assert parse_rig_spec("serial:COM3?max_missing_steps=10&banner_timeout=5") == (
        "COM3",
        {"max_missing_steps": 10, "banner_timeout": 5.0},
    )
    for bad in ("sim", "serial:", "tcp:host:1", "serial:/dev/x?speed=3", "serial:/dev/x?baud=fast"):
        with pytest.raises(ValueError):
            parse_rig_spec(bad)


def test_open_rig_and_the_timing_record(virtual_rig, tmp_path):
    vr = virtual_rig()
    rig = open_rig(f"serial:{vr.path}?max_missing_steps=8", RigProfile())
    try:
        assert rig.max_missing_steps == 8
        for k in range(25):
            rig.step(k % 11)
        cols = rig.timing.columns()
        assert set(cols) >= {"period", "jitter", "overrun", "compute", "missing", "seq"}
        assert all(len(v) == 25 for v in cols.values())
        assert math.isnan(cols["compute"][0])  # the first step has no previous one
        assert cols["motor"][:11] == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
        summary = rig.timing.summary()
        assert summary["steps"] == 25 and "abs_jitter_p99_s" in summary
        png = plot_timing(rig.timing, tmp_path / "timing.png")
        assert png.stat().st_size > 1000
    finally:
        rig.close()


def test_a_second_process_opens_the_virtual_rig_with_pyserial():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "airsled.hardware.virtual_rig",
            "--speed",
            "0",
            "--seed",
            "1",
            "--duration",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), proc.stderr.read()
        port = serial.Serial(path, 115200, timeout=0.02)
        with SerialRig(port) as rig:
            for _ in range(20):
                rig.step(TOP)
            assert rig.hello.name == "airsled"
            assert len(rig.timing) == 20
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_virtual_rig_cli_rejects_bad_options(capsys):
    with pytest.raises(SystemExit):
        main(["--byte-drop", "2"])
    assert "probability" in capsys.readouterr().err


def test_realtime_priority_is_taken_or_refused_with_a_warning(virtual_rig, recwarn):
    vr = virtual_rig()
    rig = SerialRig(vr.path, realtime_priority=5)
    try:
        if rig.realtime:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
        else:
            assert any("real-time priority 5 refused" in str(w.message) for w in recwarn)
        rig.step(OFF)
        assert rig.info()["realtime"] == rig.realtime
    finally:
        rig.close()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # restored


def _imports(path) -> set[str]:
    """Every module a source file imports, at load time or inside a function."""
    import ast

    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return names


def test_no_module_of_hardware_imports_one_that_imports_it_back():
    """firmware_rig -> virtual_rig -> virtual_rig_cli -> firmware_rig was a circle; what the
    modules share lives in modules that import none of them (device_options, plant,
    device_pty)."""
    from pathlib import Path

    import airsled.hardware

    folder = Path(airsled.hardware.__file__).parent
    modules = {f"airsled.hardware.{p.stem}": p for p in folder.glob("*.py") if p.stem != "__init__"}
    graph = {name: _imports(path) & set(modules) - {name} for name, path in modules.items()}

    def reaches(start: str, goal: str) -> list[str] | None:
        paths, seen = [[start]], {start}
        while paths:
            path = paths.pop()
            for nxt in graph[path[-1]]:
                if nxt == goal:
                    return [*path, nxt]
                if nxt not in seen:
                    seen.add(nxt)
                    paths.append([*path, nxt])
        return None

    circles = [c for name in graph if (c := reaches(name, name))]
    assert not circles, " -> ".join(circles[0])
    # the names users import from virtual_rig (README, docs, tests) are still there
    from airsled.hardware.virtual_rig import (  # noqa: F401
        Faults,
        VirtualRig,
        main,
        rig_tick,
        run_virtual_rig,
        serve,
        virtual_rig_command,
    )
