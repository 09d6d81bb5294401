"""Command-line options that several commands declare alike (``train`` and ``tune``), and the
run configuration they build (:func:`build_config`).

Only typer is imported here, so that each command's module can use these without importing
another command's module.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from airsled.learners.registry import learner_names, variant_names

__all__ = [
    "AlgoOption",
    "EpisodesOption",
    "ModelOption",
    "RigProfileOption",
    "VariantOption",
    "SeedsOption",
    "JobsOption",
    "QuickOption",
    "StudySeedsOption",
    "NSeedsOption",
    "StudyEpisodesOption",
    "StudyRigProfileOption",
    "SetOption",
    "OverwriteOption",
    "build_config",
]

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
SeedsOption = Annotated[str | None, typer.Option(help="Seeds, e.g. 0-9 or 0,3,7.")]
JobsOption = Annotated[int, typer.Option(help="Parallel runs (default: all cores).")]

# ------------------------------------------------------------------ the study commands' flags
# (reproduce, readings, rig-fit: airsled.studies.options.StudyOptions checks them)
QuickOption = Annotated[
    bool,
    typer.Option(
        help="A reduced run for CI and tests, not for conclusions: 21 episodes per run, 3 seeds, "
        "the small grids; its report says what ran."
    ),
]
StudySeedsOption = Annotated[
    str | None, typer.Option("--seeds", help="The seeds of every study, e.g. 0-29 or 0,3,7.")
]
NSeedsOption = Annotated[
    int | None, typer.Option("--n-seeds", help="A number of seeds N: the same as --seeds 0-(N-1).")
]
StudyEpisodesOption = Annotated[
    int | None, typer.Option(help="Episodes per run in every study (paper: 101; --quick: 21).")
]
StudyRigProfileOption = Annotated[
    Path | None,
    typer.Option("--rig-profile", help="Rig profile TOML for the studies on the realistic model."),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="A parameter or reading with its section, KEY=VALUE, e.g. rig.track_ends=bounce "
        "(repeatable; airsled params lists the keys).",
    ),
]


OverwriteOption = Annotated[
    bool,
    typer.Option(
        help="Replace an existing --out that this command wrote, once the new one is complete."
    ),
]


def build_config(
    config_file: Path | None,
    algo: list[str] | None,
    variant: list[str] | None,
    selection: str | None,
    seeds: str | None,
    episodes: int | None,
    model: str | None,
    alpha: float | None,
    loop: str | None,
    rig_profile: Path | None,
) -> Any:
    """The run configuration the shared flags give (``train`` and ``tune``): ``--config`` (or
    the defaults), then ``--rig-profile``, then each flag; a bad value stops with one line."""
    import dataclasses
    import math

    from airsled.cli_common import fail
    from airsled.config import (
        RunConfig,
        load_config,
        load_profile,
        parse_choices,
        parse_seeds,
    )
    from airsled.learners import registry
    from airsled.params import ALGORITHMS, MODELS, VARIANTS

    cfg = load_config(config_file) if config_file is not None else RunConfig()
    rig = cfg.rig
    if rig_profile is not None:
        rig = dataclasses.replace(load_profile(rig_profile), model=rig.model)
    changes: dict[str, Any] = {}
    if algo:
        changes["algos"] = parse_choices(algo, registry.learner_names(), "algorithm", ALGORITHMS)
    if variant:
        changes["variants"] = parse_choices(variant, registry.variant_names(), "variant", VARIANTS)
    if selection is not None:
        changes["selection"] = selection
    if seeds is not None:
        changes["seeds"] = parse_seeds(seeds)
    if loop is not None:
        changes["loop"] = loop
    if episodes is not None:
        if episodes <= 0:
            fail(f"--episodes must be a positive number of episodes, got {episodes}")
        changes["scheme"] = cfg.scheme.replace(n_episodes=episodes)
    if alpha is not None:
        if not alpha > 0 or not math.isfinite(alpha):
            fail(f"--alpha must be a finite number > 0, got {alpha}")
        changes["agent"] = cfg.agent.replace(alpha=alpha)
    if model is not None:
        if model not in MODELS:
            fail(f"unknown --model {model!r}; choose from {', '.join(MODELS)}")
        rig = rig.replace(model=model)
    changes["rig"] = rig
    return dataclasses.replace(cfg, **changes)
