"""Command-line options that several commands declare alike (``train`` and ``tune``).

Only typer is imported here, so that each command's module can use these without importing
another command's module.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = ["AlgoOption", "EpisodesOption", "ModelOption", "RigProfileOption", "VariantOption"]

AlgoOption = Annotated[
    list[str] | None, typer.Option("--algo", help="a2c, a2c-lambda, ppo or all (repeatable).")
]
VariantOption = Annotated[
    list[str] | None, typer.Option("--variant", help="base, offpac, er or all (repeatable).")
]
EpisodesOption = Annotated[int | None, typer.Option(help="Episodes per run (paper: 101).")]
ModelOption = Annotated[str | None, typer.Option(help="Rig model: ideal or realistic.")]
RigProfileOption = Annotated[
    Path | None,
    typer.Option("--rig-profile", help="Rig profile TOML (airsled calibrate writes one)."),
]
