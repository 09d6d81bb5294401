"""What several test files share: the command line run in-process or in a subprocess, as a user
would call it, and a virtual rig in a process of its own."""

from __future__ import annotations

import subprocess
import sys

from airsled.cli import main


def exit_code(*args: str) -> int:
    """Run ``airsled ARGS`` in this process; its exit code (0 when it returns)."""
    try:
        main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``airsled ARGS`` in this process: (exit code, stdout, stderr)."""
    code = exit_code(*args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def cli_argv(*args: str) -> list[str]:
    """The argument list that runs ``airsled ARGS`` in a subprocess of this interpreter."""
    return [sys.executable, "-c", "from airsled.cli import main; main()", *args]


class VirtualRigProcess:
    """``airsled virtual-rig --speed 0`` (stepped: the device waits for each command, so a busy
    machine loses no step) in its own process; ``path`` is its serial port."""

    def __init__(self, *args: str, duration: float = 120, preexec_fn=None) -> None:
        self.proc = subprocess.Popen(
            cli_argv("virtual-rig", "--speed", "0", "--seed", "1", "--duration", str(duration),
                     *args),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=preexec_fn,
        )  # fmt: skip
        line = self.proc.stdout.readline().strip()
        assert line.startswith("/dev/"), self.proc.stderr.read()
        self.path = line

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
