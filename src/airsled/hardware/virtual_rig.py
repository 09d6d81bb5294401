"""The virtual rig: ``airsled virtual-rig`` as a module, and the names its users import.

``python -m airsled.hardware.virtual_rig [OPTIONS]`` runs the same command as ``airsled
virtual-rig`` (:func:`main`). The parts live where the package's modules share them without
importing each other: the emulated Nano in :mod:`~airsled.hardware.virtual_nano`
(:class:`VirtualRig`, :class:`Faults`), the rig model at its pins in
:mod:`~airsled.hardware.plant` (:func:`rig_tick`, which the firmware in simavr runs too),
serving a device in :mod:`~airsled.hardware.device_pty` (:func:`serve`), and the command's
options in :mod:`~airsled.hardware.virtual_rig_cli`. No module of the package imports this one.
"""

from __future__ import annotations

from collections.abc import Sequence

import typer

from airsled.hardware.device_pty import serve
from airsled.hardware.plant import rig_tick
from airsled.hardware.virtual_nano import Faults, VirtualRig, run_virtual_rig
from airsled.hardware.virtual_rig_cli import virtual_rig_command

__all__ = [
    "Faults",
    "VirtualRig",
    "main",
    "rig_tick",
    "run_virtual_rig",
    "serve",
    "virtual_rig_command",
]


def main(argv: Sequence[str] | None = None) -> None:
    """python -m airsled.hardware.virtual_rig [OPTIONS]: the same command as airsled
    virtual-rig (see :func:`virtual_rig_command`)."""
    app = typer.Typer(add_completion=False, rich_markup_mode=None)  # plain help, as airsled.cli
    app.command()(virtual_rig_command)
    app(
        args=None if argv is None else list(argv),
        prog_name="python -m airsled.hardware.virtual_rig",
    )


if __name__ == "__main__":
    main()
