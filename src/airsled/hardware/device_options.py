"""What the two emulated devices' commands share (``airsled virtual-rig`` and its ``--firmware``
form, :mod:`~airsled.hardware.virtual_rig_cli` and :mod:`~airsled.hardware.firmware_rig`): the
checks of their options and the way an option is declared. Import-light (typer and the standard
library only), so that ``airsled virtual-rig --help`` starts at once.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import typer

__all__ = ["check_link", "check_speed", "option"]


def check_speed(speed: float) -> None:
    """Raise ValueError unless ``speed`` is a finite K > 0, or 0 (the stepped mode)."""
    if not (speed == 0 or 0 < speed < math.inf):
        raise ValueError(
            f"speed must be a finite number > 0 (physical time per wall-clock time), or 0 for "
            f"the stepped mode (one control period per MOTOR command), got {speed}"
        )


def check_link(link: str | os.PathLike[str] | None) -> None:
    """Raise ValueError unless ``link`` can become a symbolic link to the device: its folder
    exists and it is free (or a symbolic link already, which is replaced)."""
    if link is None:
        return
    path = Path(link)
    if not path.parent.is_dir():
        raise ValueError(f"--link {link}: the folder {path.parent} does not exist; create it")
    if path.exists() and not path.is_symlink() or path.is_dir():
        raise ValueError(
            f"--link {link}: a file is already there; give a new path (an existing symbolic "
            "link is replaced)"
        )
    if not os.access(path.parent, os.W_OK):
        raise ValueError(f"--link {link}: cannot write in {path.parent}; choose another folder")


def option(help_text: str) -> Any:
    """A command-line option with its help text (typer's, the name from the parameter)."""
    return typer.Option(help=help_text)
