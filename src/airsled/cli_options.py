"""Command-line options that several commands declare alike (``train`` and ``tune``).

Only typer is imported here, so that each command's module can use these without importing
another command's module.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from airsled.learners.registry import learner_names, variant_names

__all__ = ["AlgoOption", "EpisodesOption", "ModelOption", "RigProfileOption", "VariantOption"]

AlgoOption = Annotated[
    list[str] | None,
    typer.Option(
        "--algo",
        help=f"{', '.join(learner_names())} or all (the paper's A2C, A2C(λ), PPO); repeatable. "
        "docs/extending.md adds one.",
    ),
]
VariantOption = Annotated[
    list[str] | None,
    typer.Option(
        "--variant",
        help=f"{', '.join(variant_names())} or all (exploration-episode update; repeatable).",
    ),
]
EpisodesOption = Annotated[int | None, typer.Option(help="Episodes per run (paper: 101).")]
ModelOption = Annotated[str | None, typer.Option(help="Rig model: ideal or realistic.")]
RigProfileOption = Annotated[
    Path | None,
    typer.Option("--rig-profile", help="Rig profile TOML (airsled calibrate writes one)."),
]
