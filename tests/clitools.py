"""What several test files share: the command line run in-process, as a user would call it."""

from __future__ import annotations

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
