"""What every command of the ``airsled`` command line shares: its two consoles and the one way
to stop with a user error (:func:`fail`, which ``main()`` prints as one line and exit code 2),
and the two guards ``main()`` puts around every command: arguments that are not UTF-8 text are
refused before anything runs (:func:`check_text_arguments`), and a reader that closes stdout
early (``airsled params | head -1``) is no failure of the command (:func:`tolerate_closed_stdout`).

Nothing but the standard library is imported here until a console is first used.
"""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from rich.console import Console

__all__ = [
    "UserError",
    "check_text_arguments",
    "err",
    "fail",
    "out",
    "printable",
    "tolerate_closed_stdout",
]

#: the command line's two consoles, stderr's and stdout's. They are made on first use (rich's
#: console costs about 27 ms of start-up, which ``--help`` does not need): see __getattr__.
err: Console
out: Console


def _make_consoles() -> None:
    from rich.console import Console

    class _Console(Console):
        def on_broken_pipe(self) -> None:
            """rich's own answer to a closed pipe is exit code 1 (and stdout to /dev/null,
            whichever console it was); stdout's closed pipe never gets here
            (:func:`tolerate_closed_stdout`), and stderr's reaches ``main()`` as the error it
            is."""
            raise BrokenPipeError(errno.EPIPE, "the reader of stderr went away")

    globals().update(err=_Console(stderr=True, highlight=False), out=_Console(highlight=False))


def __getattr__(name: str) -> Any:
    """``err`` and ``out``, made when first asked for (PEP 562)."""
    if name in ("err", "out"):
        _make_consoles()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class UserError(Exception):
    """Raised for anything the user can fix; main() prints it as one line and exits 2."""


def fail(message: str) -> NoReturn:
    raise UserError(message)


# ----------------------------------------------------------------- arguments that are not text
def printable(text: str) -> str:
    """``text`` with the bytes that were not UTF-8 (Python's surrogate escapes, as in a file name
    of another encoding) written as ``\\xff``: a string any console and any UTF-8 file take."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def check_text_arguments(argv: Sequence[str]) -> None:
    """Refuse (:class:`UserError`) an argument that holds bytes which are not UTF-8, such as a
    path ``$'/tmp/bad\\xff'``. Every command records its command line and its paths in UTF-8
    files (``config.toml``, ``tune.toml``, the reports) and prints them, so such a name can be
    neither written nor shown: refusing it before the command runs leaves nothing behind."""
    for arg in argv:
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:
            shown = printable(arg) if len(arg) <= 200 else printable(arg[:200]) + "..."
            fail(
                f"the argument '{shown}' is not UTF-8 text (a name in another "
                "encoding): airsled records its arguments in UTF-8 files; rename it, or give "
                "a UTF-8 name"
            )


# ------------------------------------------------------------------ a reader that went away
class _ClosedPipeTolerant:
    """``stream`` as the command's stdout, except that a reader that has gone away (EPIPE) is
    not an error: its output is dropped from then on (the descriptor points at /dev/null, so
    the interpreter's last flush succeeds too) and the command goes on to its own end and exit
    code, as a run with results still to flag must. ``closed_pipe`` says whether it happened."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.closed_pipe = False

    def __getattr__(self, name: str) -> Any:  # encoding, isatty, fileno, ... of the stream
        return getattr(self._stream, name)

    def write(self, text: str) -> int:
        if not self.closed_pipe:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._drop()
        return len(text)

    def flush(self) -> None:
        if not self.closed_pipe:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._drop()

    def _drop(self) -> None:
        self.closed_pipe = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):  # not a real descriptor (a test's capture)
            pass


def tolerate_closed_stdout() -> Callable[[], None]:
    """Make ``sys.stdout`` tolerate a reader that closes the pipe early; returns the undo."""
    stream = sys.stdout
    if stream is None or isinstance(stream, _ClosedPipeTolerant):
        return lambda: None
    sys.stdout = _ClosedPipeTolerant(stream)

    def undo() -> None:
        sys.stdout = stream

    return undo
