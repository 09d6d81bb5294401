"""Progress where it is due: bars and labelled phases on a terminal (a pseudo-terminal here),
and plain lines without a single control character when the output is piped."""

from __future__ import annotations

import fcntl
import io
import os
import pty
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest
from rich.console import Console

from airsled.progress import COMPILING, LOADING, phase
from clitools import cli_argv

SRC = Path(__file__).resolve().parents[1] / "src"
CONTROL = ("\x1b", "\r", "\x08")

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals: Linux")


def _env(**extra: str) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env.update(TERM="xterm-256color", COLUMNS="120", **extra)
    for name in ("NO_COLOR", "FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE"):
        env.pop(name, None)
    return env


def in_pty(cmd: list[str], cwd: Path, timeout: float = 300) -> tuple[int, str]:
    """Run with stdin, stdout and stderr on a 120x40 pseudo-terminal; returns all it wrote."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, cwd=cwd, env=_env())
    os.close(slave)
    chunks: list[bytes] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
    code = proc.wait(timeout=30)
    os.close(master)
    return code, b"".join(chunks).decode("utf-8", errors="replace")


def piped(cmd: list[str], cwd: Path, timeout: float = 300) -> tuple[int, str, str]:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=_env(), timeout=timeout)
    return proc.returncode, proc.stdout, proc.stderr


TRAIN = ("train", "--algo", "a2c", "--variant", "base", "--seeds", "0-1", "--episodes", "9")


def test_train_and_control_test_show_bars_and_the_kernel_phase_on_a_terminal(tmp_path) -> None:
    code, out = in_pty(cli_argv(*TRAIN, "--out", "run"), tmp_path)
    assert code == 0, out
    assert "\x1b[" in out  # rich drew (and redrew) on the terminal
    assert "episodes" in out and "runs" in out
    assert LOADING in out or COMPILING in out  # the kernels' phase, labelled
    code, out = in_pty(cli_argv("control-test", "run"), tmp_path)
    assert code == 0, out
    assert "control tests" in out and "\x1b[" in out


def test_piped_output_has_no_control_characters(tmp_path) -> None:
    code, out, err = piped(cli_argv(*TRAIN, "--out", "run"), tmp_path)
    assert code == 0, err
    for ch in CONTROL:
        assert ch not in out + err, repr(ch)
    assert "wrote run" in out
    assert "episodes" not in err  # no bar when piped
    code, out, err = piped(cli_argv("control-test", "run"), tmp_path)
    assert code == 0, err
    for ch in CONTROL:
        assert ch not in out + err, repr(ch)


def test_a_phase_is_a_plain_line_when_piped_and_a_spinner_on_a_terminal() -> None:
    buf = io.StringIO()
    with phase(COMPILING, Console(file=buf, force_terminal=False)):
        pass
    assert buf.getvalue() == f"{COMPILING} ...\n"
    buf = io.StringIO()
    with phase(LOADING, Console(file=buf, force_terminal=False), announce=False):
        pass
    assert buf.getvalue() == ""
    buf = io.StringIO()
    with phase(COMPILING, Console(file=buf, force_terminal=True, width=80)):
        time.sleep(0.3)
    text = buf.getvalue()
    assert "\x1b[" in text and COMPILING in text and "done in" in text


def test_an_empty_numba_cache_counts_as_cold(tmp_path) -> None:
    code = (
        "from airsled.progress import kernels_cold\n"
        "print(kernels_cold('compiled'), kernels_cold('python'))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=_env(NUMBA_CACHE_DIR=str(tmp_path / "empty-cache")),
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "True"]


def test_calibrate_on_a_large_file_is_a_labelled_phase(tmp_path) -> None:
    from airsled.calibration.cli import LARGE_INPUT_BYTES
    from airsled.calibration.data import make_synthetic_forces, write_forces_csv
    from airsled.params import RigProfile

    samples = make_synthetic_forces(RigProfile(), seconds=6.0, seed=1)
    write_forces_csv(samples, tmp_path / "forces.csv")
    assert (tmp_path / "forces.csv").stat().st_size >= LARGE_INPUT_BYTES
    args = ("calibrate", "thrust", "forces.csv", "--out", "rig.toml")
    code, out, err = piped(cli_argv(*args), tmp_path)
    assert code == 0, err
    assert "reading and fitting forces.csv ..." in err
    for ch in CONTROL:
        assert ch not in out + err, repr(ch)
    code, out = in_pty(cli_argv(*args, "--overwrite"), tmp_path)  # rig.toml exists now
    assert code == 0, out
    assert "reading and fitting forces.csv" in out and "done in" in out
