"""The tune directory ``--out``: continued when it is one, replaced only by a complete study.

``airsled tune --out T --overwrite`` on an existing tune directory builds the new study (its
journal, ``tune.toml``, the report) in a staging folder beside ``T``, ``.T.airsled-tune-new-PID``,
and puts it in ``T``'s place only once the command has finished: a run that fails, is stopped
or is killed leaves the old study (``TUNING.md``, the held-out runs, ``study.journal``) as it
was. A staging folder left by a killed command is removed by the next command on ``T``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

__all__ = ["MARKER", "check_out", "recover", "replace", "stage"]

MARKER = "tune.toml"  # marks a directory written by airsled tune
_STAGE = re.compile(r"^\.(?P<name>.+)\.airsled-tune-(?P<kind>new|old)-(?P<pid>\d+)$")


def check_out(out_dir: Path, overwrite: bool) -> bool:
    """True when ``out_dir`` is an existing tune directory to continue; a user error when it is
    anything else, or cannot be written."""
    from airsled.cli_common import fail

    if not out_dir.exists():
        probe = out_dir.absolute().parent
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir() or not os.access(probe, os.W_OK):
            fail(f"cannot write into {probe}; choose a writable --out")
        return False
    if not (out_dir / MARKER).exists():
        fail(
            f"{out_dir} exists and is not an airsled tune directory; choose another --out "
            "(a tune directory is continued, anything else is never replaced)"
        )
    return not overwrite


def _sibling(out_dir: Path, kind: str, pid: int) -> Path:
    return out_dir.with_name(f".{out_dir.name}.airsled-tune-{kind}-{pid}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def recover(out_dir: Path) -> None:
    """Tidy what a killed ``--overwrite`` left beside ``out_dir``: its staging folder goes, and
    the old study goes back into place if the command died between the two renames of
    :func:`replace`."""
    from airsled.experiments import rundir

    parent = out_dir.absolute().parent
    if not parent.is_dir():
        return
    for entry in parent.iterdir():
        m = _STAGE.match(entry.name)
        if m is None or m["name"] != out_dir.name or _alive(int(m["pid"])):
            continue
        if m["kind"] == "old" and not out_dir.exists():
            os.rename(entry, out_dir)
        else:
            rundir.remove_tree(entry)


def stage(out_dir: Path) -> Path:
    """A new, empty staging folder for the study that replaces ``out_dir``."""
    path = _sibling(out_dir, "new", os.getpid())
    path.mkdir()
    return path


def replace(out_dir: Path, staged: Path) -> None:
    """Put the finished study ``staged`` in ``out_dir``'s place, then delete the old one."""
    from airsled.experiments import rundir

    old = _sibling(out_dir, "old", os.getpid())
    os.rename(out_dir, old)
    os.rename(staged, out_dir)
    rundir.remove_tree(old)


def discard(staged: Path) -> None:
    """Delete the staging folder of a study that did not finish."""
    from airsled.experiments import rundir

    rundir.remove_tree(staged)
