"""What every command of the ``airsled`` command line shares: its two consoles and the one way
to stop with a user error (:func:`fail`, which ``main()`` prints as one line and exit code 2).

Only rich's console is imported here, so that any command's module can use it cheaply.
"""

from __future__ import annotations

from typing import NoReturn

from rich.console import Console

__all__ = ["UserError", "err", "fail", "out"]

err = Console(stderr=True, highlight=False)
out = Console(highlight=False)


class UserError(Exception):
    """Raised for anything the user can fix; main() prints it as one line and exits 2."""


def fail(message: str) -> NoReturn:
    raise UserError(message)
