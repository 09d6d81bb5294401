"""The ``airsled`` command line: train, report, control-test (and the commands of later issues).

Every user error (a bad flag value, a malformed config or file, an existing output directory)
ends in one line on stderr that names the problem and how to fix it, exit code 2, and nothing
written.
"""

from __future__ import annotations

import os
import shlex
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from airsled import __version__

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Autonomous pseudo-episodic actor-critic learning on an inclined air track "
    "(Haughn et al. 2022).",
)


def _mount_subcommands() -> None:
    if any(g.name == "calibrate" for g in app.registered_groups):
        return
    from airsled.calibration.cli import app as calibrate_app
    from airsled.experiments.readings_command import readings_command
    from airsled.hardware.virtual_rig import virtual_rig_command

    app.command("virtual-rig")(virtual_rig_command)
    app.command("readings")(readings_command)
    app.add_typer(
        calibrate_app,
        name="calibrate",
        help="Fit a rig profile to a real rig's own measurements (paper §3.3, Fig. 2).",
    )


err = Console(stderr=True, highlight=False)
out = Console(highlight=False)


class UserError(Exception):
    """Raised for anything the user can fix; main() prints it as one line and exits 2."""


def fail(message: str) -> None:
    raise UserError(message)


# ----------------------------------------------------------------------------- helpers
def _check_new_dir(path: Path, overwrite: bool) -> None:
    if path.exists():
        if not overwrite:
            fail(
                f"{path} already exists; choose another --out, continue it with "
                f"'airsled train --resume {path}', or pass --overwrite to replace it"
            )
        if not (path / "config.toml").exists():
            fail(f"{path} exists and is not an airsled run directory; refusing to replace it")
    probe = path.absolute().parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        fail(f"cannot write into {probe}; choose a writable --out")


def _progress() -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
        disable=not err.is_terminal,
    )


def run_grid_with_progress(
    config: Any,
    out_dir: Path | None,
    *,
    jobs: int,
    resume: bool,
    checkpoint_every: int,
    rig: Any = None,
    trajectories: bool = False,
    description: str = "",
) -> dict:
    """Execute a grid with two progress bars (runs, episodes); returns the finished runs."""
    from airsled.experiments.runner import execute, grid

    specs = grid(config)
    n_ep = config.scheme.n_episodes
    with _progress() as progress:
        runs_task = progress.add_task(f"{description}runs", total=len(specs))
        ep_task = progress.add_task(f"{description}episodes", total=len(specs) * n_ep)

        def on_episode(spec: Any, rec: Any) -> None:
            progress.advance(ep_task)
            if rec.episode == n_ep - 1:
                progress.advance(runs_task)

        runs = execute(
            config,
            out_dir,
            jobs=jobs,
            checkpoint_every=checkpoint_every,
            resume=resume,
            rig=rig,
            record_trajectories=trajectories,
            on_episode=on_episode,
        )
        progress.update(runs_task, completed=len(specs))
        progress.update(ep_task, completed=len(specs) * n_ep)
    return runs


def _build_config(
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
    import dataclasses

    from airsled.config import (
        RunConfig,
        load_config,
        load_profile,
        parse_choices,
        parse_seeds,
    )
    from airsled.params import ALGORITHMS, MODELS, VARIANTS

    cfg = load_config(config_file) if config_file is not None else RunConfig()
    rig = cfg.rig
    if rig_profile is not None:
        rig = dataclasses.replace(load_profile(rig_profile), model=rig.model)
    changes: dict[str, Any] = {}
    if algo:
        changes["algos"] = parse_choices(algo, ALGORITHMS, "algorithm")
    if variant:
        changes["variants"] = parse_choices(variant, VARIANTS, "variant")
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
        if not alpha > 0:
            fail(f"--alpha must be > 0, got {alpha}")
        changes["agent"] = cfg.agent.replace(alpha=alpha)
    if model is not None:
        if model not in MODELS:
            fail(f"unknown --model {model!r}; choose from {', '.join(MODELS)}")
        rig = rig.replace(model=model)
    changes["rig"] = rig
    return dataclasses.replace(cfg, **changes)


def _open_rig(spec: str | None, profile: Any) -> Any:
    if spec is None or spec == "sim":
        return None
    if not spec.startswith("serial:"):
        fail(f"--rig must be 'sim' or 'serial:PORT' (e.g. serial:/dev/ttyUSB0), got {spec!r}")
    from airsled.hardware.serial_rig import open_rig

    return open_rig(spec, profile)


# ----------------------------------------------------------------------------- train
@app.command()
def train(
    out_dir: Annotated[Path | None, typer.Option("--out", help="New run directory.")] = None,
    algo: Annotated[
        list[str] | None, typer.Option("--algo", help="a2c, a2c-lambda, ppo or all (repeatable).")
    ] = None,
    variant: Annotated[
        list[str] | None, typer.Option("--variant", help="base, offpac, er or all (repeatable).")
    ] = None,
    selection: Annotated[
        str | None,
        typer.Option(help="stochastic (sample pi) or deterministic (epsilon-greedy, eq. 12)."),
    ] = None,
    seeds: Annotated[str | None, typer.Option(help="Seeds, e.g. 0-9 or 0,3,7.")] = None,
    episodes: Annotated[int | None, typer.Option(help="Episodes per run (paper: 101).")] = None,
    model: Annotated[str | None, typer.Option(help="Rig model: ideal or realistic.")] = None,
    alpha: Annotated[float | None, typer.Option(help="Common learning rate α.")] = None,
    config_file: Annotated[
        Path | None,
        typer.Option("--config", help="TOML file: the flags' keys plus [agent], [scheme], [rig]."),
    ] = None,
    rig_profile: Annotated[
        Path | None,
        typer.Option("--rig-profile", help="Rig profile TOML (airsled calibrate writes one)."),
    ] = None,
    rig: Annotated[
        str | None,
        typer.Option(help="sim (default) or serial:PORT for a physical rig / virtual rig."),
    ] = None,
    jobs: Annotated[int, typer.Option(help="Parallel runs (default: all cores).")] = 0,
    loop: Annotated[
        str | None,
        typer.Option(
            help="compiled (default) or python (the step-by-step loop a physical rig uses)."
        ),
    ] = None,
    checkpoint_every: Annotated[
        int | None,
        typer.Option(
            help="Checkpoint every N episodes (default: 1 on a physical rig, else at the end).",
        ),
    ] = None,
    trajectories: Annotated[bool, typer.Option(help="Also record every step.")] = False,
    resume: Annotated[
        Path | None, typer.Option(help="Continue the run directory DIR from its checkpoints.")
    ] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out directory.")] = False,
) -> None:
    """Train agents with the pseudo-episodic scheme and write a run directory."""
    from airsled.config import save_config
    from airsled.experiments import rundir
    from airsled.experiments.runner import Interrupted

    t0 = time.perf_counter()
    if resume is not None:
        if out_dir is not None and out_dir != resume:
            fail("--resume DIR continues DIR; do not give a different --out")
        given = [
            n
            for n, v in (
                ("--algo", algo),
                ("--variant", variant),
                ("--seeds", seeds),
                ("--episodes", episodes),
                ("--model", model),
                ("--alpha", alpha),
                ("--config", config_file),
                ("--selection", selection),
                ("--rig-profile", rig_profile),
            )
            if v
        ]
        if given:
            fail(f"--resume takes its settings from {resume}/config.toml; drop {given[0]}")
        config = rundir.read_config(resume)
        target = resume
    else:
        if out_dir is None:
            fail("--out DIR is required (a new directory for the run's results)")
        config = _build_config(
            config_file, algo, variant, selection, seeds, episodes, model, alpha, loop, rig_profile
        )
        _check_new_dir(out_dir, overwrite)
        target = out_dir
    if jobs < 0:
        fail(f"--jobs must be >= 0 (0 = all cores), got {jobs}")
    if checkpoint_every is not None and checkpoint_every < 0:
        fail(f"--checkpoint-every must be >= 0, got {checkpoint_every}")
    physical = _open_rig(rig, config.rig)
    if checkpoint_every is None:
        checkpoint_every = 1 if physical is not None else 0
    n_jobs = jobs or os.cpu_count() or 1

    if resume is None:
        if out_dir.exists():
            rundir.remove_tree(out_dir)
        out_dir.mkdir(parents=True)
        save_config(
            config,
            out_dir / "config.toml",
            airsled_version=__version__,
            command=shlex.join(["airsled", *sys.argv[1:]]),
        )
    try:
        runs = run_grid_with_progress(
            config,
            target,
            jobs=n_jobs,
            resume=resume is not None,
            checkpoint_every=checkpoint_every,
            rig=physical,
            trajectories=trajectories,
        )
    except Interrupted as exc:
        resume_rig = f" --rig {rig}" if physical is not None else ""
        err.print(
            f"airsled: stopped: {exc}. Motor set safe; completed episodes are "
            f"checkpointed in {target}/checkpoints. Resume with: "
            f"airsled train --resume {target}{resume_rig}",
            soft_wrap=True,
        )
        raise typer.Exit(3) from None
    finally:
        if physical is not None:
            physical.safe()
            _write_rig_timing(physical, target)
            physical.close()
    doc = rundir.write_results(target, config, runs, trajectories=trajectories)
    _print_table(doc)
    out.print(f"wrote {target} in {time.perf_counter() - t0:.1f} s")


def _write_rig_timing(rig: Any, target: Path) -> None:
    """A physical rig's step timing (period, jitter, over-runs, compute) and its identity."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from airsled.config import atomic_write_text
    from airsled.hardware.timing import plot_timing

    stamp = time.strftime("%Y%m%d-%H%M%S")  # a resumed run adds a session, never overwrites
    pq.write_table(pa.table(rig.timing.columns()), target / f"timing-{stamp}.parquet")
    atomic_write_text(
        target / f"rig-{stamp}.json",
        json.dumps({"rig": rig.info(), "timing": rig.timing.summary()}, indent=1),
    )
    (target / "figures").mkdir(exist_ok=True)
    plot_timing(rig.timing, target / "figures" / f"timing-{stamp}.png")
    s = rig.timing.summary()
    if s["steps"]:
        err.print(
            f"rig timing: {s['steps']} steps, compute p99 {1e3 * s['compute_p99_s']:.2f} ms, "
            f"|jitter| p99 {1e3 * s['abs_jitter_p99_s']:.2f} ms, over-runs {s['overruns']}, "
            f"missing {s['missing_steps']}",
            soft_wrap=True,
            markup=False,
        )


def _print_table(doc: dict, paper: bool = False) -> None:
    from airsled import metrics

    rows = metrics.table2(doc["variants"])
    out.print(metrics.format_table2(rows, paper=metrics.PAPER_TABLE2 if paper else None))


# ----------------------------------------------------------------------------- report
@app.command()
def report(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by airsled train.")],
    paper: Annotated[bool, typer.Option(help="Show the paper's Table 2 beside ours.")] = False,
) -> None:
    """Print a Table 2-like summary of a run directory and redraw its figures."""
    import json

    from airsled.experiments import rundir

    if not run_dir.is_dir():
        fail(f"{run_dir}: no such run directory")
    table = rundir.read_episodes(run_dir)
    doc = rundir.compute_metrics(table)
    mpath = run_dir / "metrics.json"
    if mpath.exists():
        try:
            json.loads(mpath.read_text())
        except json.JSONDecodeError:
            fail(f"{mpath}: not valid JSON; delete it and rerun airsled report to rebuild it")
    paths = rundir.draw_figures(run_dir, doc)
    _print_table(doc, paper=paper)
    for p in paths:
        out.print(f"figure: {p}")


# ----------------------------------------------------------------------------- control test
@app.command("control-test")
def control_test(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by airsled train.")],
    steps: Annotated[int, typer.Option(help="Steps per start (paper: 400 = 20 s).")] = 400,
) -> None:
    """Run the paper's control test (Fig. 6) on every variant's learned policies."""
    from airsled.experiments.control import control_test_dir

    if not run_dir.is_dir():
        fail(f"{run_dir}: no such run directory")
    if steps <= 0:
        fail(f"--steps must be positive, got {steps}")
    result = control_test_dir(run_dir, steps=steps)
    out.print(result["table"])
    out.print(f"figure: {result['figure']}")


# ----------------------------------------------------------------------------- params
@app.command()
def params(
    markdown: Annotated[bool, typer.Option(help="Print Markdown tables (docs/parameters.md).")] = (
        False
    ),
) -> None:
    """List every parameter with its default, unit and source (paper section or SPEC default)."""
    from airsled.params import AgentParams, RigProfile, SchemeParams, describe

    sections = (
        ("Rig profile `[rig]`", RigProfile),
        ("Learner `[agent]`", AgentParams),
        ("Scheme `[scheme]`", SchemeParams),
    )
    for title, cls in sections:
        rows = describe(cls)
        if markdown:
            print(f"\n## {title}\n")
            print("| name | default | unit | source | meaning |\n|---|---|---|---|---|")
            for r in rows:
                print(
                    f"| `{r['name']}` | {r['default']!r} | {r['unit']} | {r['source']} | "
                    f"{r['doc']} |"
                )
        else:
            out.print(f"\n[bold]{title}[/bold]")
            for r in rows:
                out.print(
                    f"  {r['name']:<22} {r['default']!r:<20} {r['unit']:<12} {r['source']}",
                    markup=False,
                )


# ----------------------------------------------------------------------------- reproduce
@app.command()
def reproduce(
    out_dir: Annotated[
        Path, typer.Option("--out", help="New directory for REPORT.md, figures, tables, runs.")
    ] = Path("reproduction"),
    quick: Annotated[
        bool, typer.Option(help="Reduced run (3 seeds, 21 episodes) for CI; says so in the report.")
    ] = False,
    seeds: Annotated[
        int | None,
        typer.Option(help="Seeds 0..N-1 in every study (default: 10 simulation, 5 rig)."),
    ] = None,
    episodes: Annotated[
        int | None, typer.Option(help="Episodes per run in every study (paper: 101).")
    ] = None,
    powered_seeds: Annotated[
        int | None,
        typer.Option(
            help="Seeds of the powered verdicts in every study (default: 30; --quick: 5; "
            "0: only the paper's counts)."
        ),
    ] = None,
    jobs: Annotated[int, typer.Option(help="Parallel runs (default: all cores).")] = 0,
    rig_profile: Annotated[
        Path | None,
        typer.Option("--rig-profile", help="Rig profile TOML for the rig and selection studies."),
    ] = None,
    sim_selection: Annotated[
        str,
        typer.Option(
            help="Selection in the simulation study: stochastic (default) or "
            "deterministic (ε-greedy)."
        ),
    ] = "stochastic",
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="A reading or parameter for every study: KEY=VALUE with a dotted key, e.g. "
            "rig.track_ends=stop (repeatable; airsled readings lists the readings).",
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing --out written by airsled reproduce.")
    ] = False,
) -> None:
    """Regenerate the paper's studies, check each of its claims, and write DIR/REPORT.md."""
    from airsled.experiments import reproduce as rp
    from airsled.experiments.readings import parse_value
    from airsled.experiments.runner import Interrupted

    t0 = time.perf_counter()
    settings = []
    for item in set_ or []:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            fail(f"--set takes KEY=VALUE (e.g. rig.track_ends=stop), got {item!r}")
        settings.append((key.strip(), parse_value(value.strip())))
    try:
        options = rp.Options(
            quick=quick,
            seeds=seeds,
            episodes=episodes,
            jobs=jobs,
            rig_profile=rig_profile,
            sim_selection=sim_selection,
            overwrite=overwrite,
            powered_seeds=powered_seeds,
            settings=tuple(settings),
        )
        rp.check_out_dir(out_dir, overwrite)
        total = rp.total_units(rp.plan_studies(options))  # a bad --rig-profile fails here
    except rp.ReproduceError as exc:
        fail(str(exc))
    from rich.progress import TaskProgressColumn

    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TaskProgressColumn(),
        TimeElapsedColumn(),
        console=err,
        disable=not err.is_terminal,
    )
    with bar as progress:  # one bar over the whole job: training episodes, then the stages
        task = progress.add_task("reproduce", total=total)

        def advance(description: str, units: float) -> None:
            progress.update(task, advance=units, description=description)

        try:
            result = rp.reproduce(out_dir, options, progress=advance, started=t0)
        except rp.ReproduceError as exc:
            fail(str(exc))
        except Interrupted as exc:
            err.print(f"airsled: stopped: {exc}; {out_dir} was not written", soft_wrap=True)
            raise typer.Exit(3) from None
        progress.update(task, completed=total, description="done")
    for judgement in result.judgements():
        verdicts = [c.verdict for c in judgement.claims]
        seeds = "/".join(str(n) for n in judgement.seeds.values())
        out.print(
            f"claims at {judgement.label} seeds ({seeds} simulation/selection/rig): "
            f"{verdicts.count('holds')} hold, {verdicts.count('does not hold')} do not "
            f"hold, {verdicts.count('inconclusive')} inconclusive, of {len(verdicts)}"
            + (" (reduced run)" if options.reduced else "")
        )
    out.print(f"wrote {out_dir / 'REPORT.md'} in {result.wall_s:.1f} s")


# ----------------------------------------------------------------------------- entry point
def main(argv: list[str] | None = None) -> None:
    """Console entry point: user errors become one line and exit code 2."""
    from airsled.config import ConfigError
    from airsled.experiments.checkpoint import CheckpointError
    from airsled.experiments.rundir import RunDirError
    from airsled.hardware.firmware_rig import FirmwareRigError
    from airsled.params import ParameterError
    from airsled.rig import RigError

    _mount_subcommands()
    try:
        # without standalone mode, click returns the code of a typer.Exit instead of raising
        code = app(args=argv, prog_name="airsled", standalone_mode=False)
        if isinstance(code, int) and code != 0:
            sys.exit(code)
    except (
        UserError,
        ConfigError,
        CheckpointError,
        RunDirError,
        ParameterError,
        FirmwareRigError,
    ) as exc:
        err.print(f"airsled: error: {exc}", soft_wrap=True, markup=False)
        sys.exit(2)
    except RigError as exc:
        err.print(f"airsled: rig error: {exc}", soft_wrap=True, markup=False)
        sys.exit(3)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        err.print("airsled: aborted")
        sys.exit(130)
    except Exception as exc:
        # click's (or typer's vendored click's) usage errors: bad option names, types, counts
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            err.print(f"airsled: error: {exc.format_message()}", soft_wrap=True, markup=False)
            sys.exit(2)
        raise


if __name__ == "__main__":
    main()
