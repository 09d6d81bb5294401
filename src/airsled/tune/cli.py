"""``airsled tune``: hyperparameter search with Optuna, from one laptop to many machines.

Mounted on the ``airsled`` app by one line in :func:`airsled.cli._mount_subcommands`. Optuna
(the ``tune`` extra) is imported only when the command runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from airsled.cli_options import (
    AlgoOption,
    EpisodesOption,
    ModelOption,
    RigProfileOption,
    VariantOption,
)


def command_line(ctx: typer.Context) -> str:
    """The command as given (the options from the command line, in their long form), with the
    password of ``--storage`` replaced by ``***``."""
    import shlex

    parts = ["airsled", ctx.info_name or "tune"]
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name)
        if source is None or source.name != "COMMANDLINE":
            continue
        value = ctx.params[p.name]
        if p.name == "storage" and value is not None:
            from airsled.tune.storage import masked_url

            value = masked_url(value)  # the command is shown and written: never a password
        opt = max(p.opts, key=len)
        if getattr(p, "is_flag", False) or isinstance(value, bool):
            secondary = getattr(p, "secondary_opts", [])
            if value:
                parts.append(opt)
            elif secondary:
                parts.append(max(secondary, key=len))
        elif isinstance(value, list | tuple):
            for v in value:
                parts += [opt, str(v)]
        else:
            parts += [opt, str(value)]
    return shlex.join(parts)


def tune_command(
    ctx: typer.Context,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Directory for the study file (embedded storage), best.toml and TUNING.md; "
            "an existing one continues.",
        ),
    ] = None,
    trials: Annotated[
        int | None, typer.Option(help="Trials this command runs (0: only write the report).")
    ] = None,
    timeout: Annotated[
        float | None, typer.Option(help="Stop starting trials after this many seconds.")
    ] = None,
    objective: Annotated[
        str, typer.Option(help="max-avg, final (mean of the last 5 tests), control or auc.")
    ] = "max-avg",
    aggregate: Annotated[
        str, typer.Option(help="Over a trial's seeds: median, mean or min.")
    ] = "median",
    across: Annotated[
        str, typer.Option(help="Over the variants of a trial: mean, min or median.")
    ] = "mean",
    space_file: Annotated[
        Path | None, typer.Option("--space", help="Search-space TOML (default: docs/tuning.md).")
    ] = None,
    study_name: Annotated[
        str, typer.Option("--study", help="Study name; the same name continues it.")
    ] = "airsled",
    storage: Annotated[
        str | None,
        typer.Option(
            help="postgresql://USER@HOST/DB for many workers (default: a file in --out); the "
            "password from PGPASSWORD or ~/.pgpass, as libpq reads it (one in the URL is never "
            "shown or written)."
        ),
    ] = None,
    jobs: Annotated[int, typer.Option(help="Trials at once on this machine (0 = all cores).")] = 0,
    parallel: Annotated[
        str,
        typer.Option(
            help="How --jobs trials run at once: threads, or worker processes (auto: processes "
            "with --storage, threads with the study file in --out)."
        ),
    ] = "auto",
    pruner: Annotated[str, typer.Option(help="median, halving or none.")] = "median",
    heldout_seeds: Annotated[
        str, typer.Option(help="Seeds of the held-out evaluation (never searched).")
    ] = "100-109",
    validate: Annotated[
        int,
        typer.Option(
            help="Re-score this many of the best trials, and the paper's settings, on "
            "--validation-seeds and report the best there (0: the best in-search trial)."
        ),
    ] = 5,
    validation_seeds: Annotated[
        str,
        typer.Option(help="Seeds that choose among the best trials (not searched, not held out)."),
    ] = "200-219",
    report: Annotated[
        bool, typer.Option(help="Write best.toml and TUNING.md (held-out evaluation) at the end.")
    ] = True,
    sampler_seed: Annotated[
        int | None,
        typer.Option(
            help="Seed of this command's TPE sampler (default: a new one for each command, "
            "recorded in tune.toml, the study and TUNING.md; give it to repeat a run)."
        ),
    ] = None,
    algo: AlgoOption = None,
    variant: VariantOption = None,
    selection: Annotated[
        str | None,
        typer.Option(help="The paper's selection for the baseline: stochastic or deterministic."),
    ] = None,
    seeds: Annotated[str | None, typer.Option(help="Search seeds of every trial, e.g. 0-9.")] = (
        None
    ),
    episodes: EpisodesOption = None,
    model: ModelOption = None,
    alpha: Annotated[float | None, typer.Option(help="α of the baseline configuration.")] = None,
    config_file: Annotated[
        Path | None,
        typer.Option("--config", help="Baseline config TOML (as airsled train --config)."),
    ] = None,
    rig_profile: RigProfileOption = None,
    heartbeat: Annotated[
        int, typer.Option(help="Seconds between a running trial's heartbeats (--storage).")
    ] = 10,
    grace: Annotated[
        int,
        typer.Option(help="Seconds without a heartbeat before a trial is failed and retried."),
    ] = 30,
    tensorboard: Annotated[
        Path | None,
        typer.Option(
            help="Also log every trial's runs for TensorBoard here: one run per trial × algorithm "
            "× variant × seed (needs the tensorboard extra); watch with tensorboard --logdir DIR."
        ),
    ] = None,
    overwrite: Annotated[bool, typer.Option(help="Start the tune directory --out afresh.")] = False,
) -> None:
    """Search the learner's hyperparameters with Optuna; report the best on held-out seeds.

    The flags and --config set the baseline (the paper's settings by default), which is the
    first trial of a new study and the comparison of the held-out evaluation; --space sets what
    varies.
    """
    from airsled.tune.run import tune

    tune(
        command_line(ctx),
        out_dir=out_dir,
        trials=trials,
        timeout=timeout,
        objective=objective,
        aggregate=aggregate,
        across=across,
        space_file=space_file,
        study_name=study_name,
        storage=storage,
        jobs=jobs,
        parallel=parallel,
        pruner=pruner,
        heldout_seeds=heldout_seeds,
        validate=validate,
        validation_seeds=validation_seeds,
        report=report,
        sampler_seed=sampler_seed,
        algo=algo,
        variant=variant,
        selection=selection,
        seeds=seeds,
        episodes=episodes,
        model=model,
        alpha=alpha,
        config_file=config_file,
        rig_profile=rig_profile,
        heartbeat=heartbeat,
        grace=grace,
        tensorboard=tensorboard,
        overwrite=overwrite,
    )
