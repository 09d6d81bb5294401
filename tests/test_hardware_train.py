"""`airsled train --rig serial:...` end to end over the virtual rig's pseudo-terminal:
the same scheme and run directory as in simulation, and faults (disconnect, Ctrl-C) that stop
the run safely, checkpoint it and let it resume with nothing lost."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from clitools import VirtualRigProcess, cli_argv

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the virtual rig needs a Linux pty")

SMALL = "[scheme]\nn_episodes = 7\ntrain_steps = 100\nexplore_steps = 50\n"


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def test_train_on_the_virtual_rig_writes_the_same_run_directory(tmp_path, config):
    rig = VirtualRigProcess()
    try:
        out = tmp_path / "run"
        proc = subprocess.run(
            cli_argv(
                "train",
                "--config",
                str(config),
                "--algo",
                "ppo",
                "--variant",
                "offpac",
                "--seeds",
                "0",
                "--selection",
                "deterministic",
                "--rig",
                f"serial:{rig.path}",
                "--out",
                str(out),
            ),
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        rig.stop()
    assert proc.returncode == 0, proc.stderr
    for name in ("config.toml", "episodes.parquet", "metrics.json", "weights/ppo-offpac-seed0.npz"):
        assert (out / name).exists(), name
    assert list(out.glob("timing-*.parquet")) and list(out.glob("figures/timing-*.png"))
    table = pq.read_table(out / "episodes.parquet").to_pydict()
    assert table["episode"] == list(range(7))
    # no reset on hardware either: each episode starts where the previous one ended, give or
    # take the sensor's noise, worst near the top end (~2 cm; the stepped device stands still
    # during the checkpoint between them)
    for i in range(1, 7):
        assert abs(table["start_x"][i] - table["end_x"][i - 1]) < 0.1
    timing = pq.read_table(next(out.glob("timing-*.parquet"))).to_pydict()
    assert len(timing["period"]) == 4 * 100 + 3 * 50
    assert "rig timing:" in proc.stderr


def test_disconnect_stops_safely_checkpoints_and_resumes_with_nothing_lost(tmp_path, config):
    out = tmp_path / "run"
    args = ("train", "--config", str(config), "--algo", "a2c", "--seeds", "0")
    rig = VirtualRigProcess("--disconnect-after", "25")  # rig seconds: mid-run (the run is ~36 s)
    try:
        first = subprocess.run(
            cli_argv(*args, "--rig", f"serial:{rig.path}", "--out", str(out)),
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        rig.stop()
    assert first.returncode == 3, first.stderr
    assert "Motor set safe" in first.stderr and "--resume" in first.stderr
    ckpt = out / "checkpoints" / "a2c-base-seed0.ckpt"
    assert ckpt.exists()
    assert not (out / "episodes.parquet").exists()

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
    table = pq.read_table(out / "episodes.parquet").to_pydict()
    assert table["episode"] == list(range(7))
    assert len(list(out.glob("timing-*.parquet"))) >= 1


def test_ctrl_c_sets_the_motor_safe_and_checkpoints(tmp_path, config):
    out = tmp_path / "run"
    rig = VirtualRigProcess()
    try:
        proc = subprocess.Popen(
            cli_argv(
                "train",
                "--config",
                str(config),
                "--seeds",
                "0",
                "--rig",
                f"serial:{rig.path}",
                "--out",
                str(out),
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 60
        while not (out / "checkpoints" / "a2c-base-seed0.ckpt").exists():
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    finally:
        rig.stop()
    assert proc.returncode == 3, stderr
    assert "interrupted by Ctrl-C" in stderr and "Motor set safe" in stderr
    assert "Traceback" not in stderr
