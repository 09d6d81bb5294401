"""The output folder of a study command (reproduce, readings, rig-fit): import-light, so that
a bad ``--out`` is refused before any heavy library loads."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["check_out_dir"]


def check_out_dir(
    out: Path, overwrite: bool, marker: str, command: str, error: type[Exception]
) -> None:
    """Raise ``error`` unless ``out`` can be written: an existing DIR is replaced only with
    ``overwrite`` and only if ``command`` wrote it (it holds ``marker``)."""
    if out.exists():
        if not out.is_dir():
            raise error(f"{out} exists and is not a directory; choose another --out")
        if not overwrite:
            raise error(
                f"{out} already exists; choose another --out or pass --overwrite to replace it"
            )
        if any(out.iterdir()) and not (out / marker).exists():
            raise error(
                f"{out} exists and was not written by {command} (no {marker}); "
                "refusing to replace it"
            )
    probe = out.absolute().parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        raise error(f"cannot write into {probe}; choose a writable --out")
