"""What several test files share: the command line run in-process, as a user would call it."""

from __future__ import annotations

from airsled.cli import main


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``airsled ARGS`` in this process: (exit code, stdout, stderr)."""
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err
