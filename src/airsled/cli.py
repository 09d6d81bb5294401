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

from airsled.cli_common import UserError, err, fail, out
from airsled.cli_options import (
    AlgoOption,
    EpisodesOption,
    ModelOption,
    RigProfileOption,
    VariantOption,
)
from airsled.train_run import (
    check_new_dir,
    diverged_message,
    make_run_dir,
    print_interrupted,
    print_table,
    run_grid_with_progress,
    write_rig_timing,
)

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Autonomous pseudo-episodic actor-critic learning on an inclined air track "
    "(Haughn et al. 2022).",
)


# The commands that live in their own modules, by name: (module, attribute). Each module imports
# only typer at its top, but importing them all costs start-up time that a command's own --help
# or run does not need: main() mounts only the command named on its command line, and every one
# of them for the top-level help (or a name it does not know).
_SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "reproduce": ("airsled.experiments.reproduce_command", "reproduce"),
    "virtual-rig": ("airsled.hardware.virtual_rig_cli", "virtual_rig_command"),
    "rig-fit": ("airsled.experiments.rigfit_command", "rig_fit_command"),
    "tune": ("airsled.tune.cli", "tune_command"),
    "readings": ("airsled.experiments.readings_command", "readings_command"),
    "calibrate": ("airsled.calibration.cli", "app"),
}


def _command_named(argv: list[str] | None) -> str | None:
    """The command an argument list names: its first word (the top level has no options but
    --help, and ``airsled --help train`` is the top-level help, which lists every command)."""
    return argv[0] if argv and not argv[0].startswith("-") else None


def _mount_subcommands(argv: list[str] | None = None) -> None:
    """Mount the commands of :data:`_SUBCOMMANDS` that ``argv`` needs (all of them for None)."""
    import importlib

    core = {c.name or c.callback.__name__.replace("_", "-") for c in app.registered_commands}
    name = _command_named(argv) if argv is not None else None
    if name in core:
        return
    wanted = [name] if name in _SUBCOMMANDS else list(_SUBCOMMANDS)
    mounted = core | {g.name for g in app.registered_groups}
    for command in wanted:
        if command in mounted:
            continue
        module, attribute = _SUBCOMMANDS[command]
        target = getattr(importlib.import_module(module), attribute)
        if command == "calibrate":
            app.add_typer(
                target,
                name="calibrate",
                help="Fit a rig profile to a real rig's own measurements (paper §3.3, Fig. 2).",
            )
        else:
            app.command(command)(target)


_ARGV: list[str] = sys.argv[1:]  # the arguments of this invocation (main(argv) sets them)


# ----------------------------------------------------------------------------- helpers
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
    import math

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


def _check_rig_spec(spec: str | None) -> None:
    if spec is None or spec == "sim":
        return
    from airsled.hardware.rigs import RIGS

    kind, colon, address = spec.partition(":")
    if kind not in RIGS or not colon:
        kinds = " or ".join(f"'{k}:{'PORT' if k == 'serial' else 'ADDRESS'}'" for k in RIGS)
        fail(f"--rig must be 'sim' or {kinds} (e.g. serial:/dev/ttyUSB0), got {spec!r}")
    if not address.strip():
        fail(f"--rig {kind}: needs a port after the colon, e.g. serial:/dev/ttyUSB0")


def _open_rig(spec: str | None, profile: Any) -> Any:
    _check_rig_spec(spec)
    if spec is None or spec == "sim":
        return None
    from airsled.hardware.rigs import open_rig

    return open_rig(spec, profile)


# ----------------------------------------------------------------------------- train
@app.command()
def train(
    out_dir: Annotated[Path | None, typer.Option("--out", help="New run directory.")] = None,
    algo: AlgoOption = None,
    variant: VariantOption = None,
    selection: Annotated[
        str | None,
        typer.Option(help="stochastic (sample pi) or deterministic (epsilon-greedy, eq. 12)."),
    ] = None,
    seeds: Annotated[str | None, typer.Option(help="Seeds, e.g. 0-9 or 0,3,7.")] = None,
    episodes: EpisodesOption = None,
    model: ModelOption = None,
    alpha: Annotated[float | None, typer.Option(help="Common learning rate α.")] = None,
    config_file: Annotated[
        Path | None,
        typer.Option(
            "--config", help="TOML file: the flags' keys plus \\[agent], \\[scheme], \\[rig]."
        ),
    ] = None,
    rig_profile: RigProfileOption = None,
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
    yes: Annotated[
        bool,
        typer.Option(
            "--yes",
            help="Start even when the size estimate passes a limit (2 GiB of disk, 4 GiB of "
            "memory or 12 h).",
        ),
    ] = False,
    tensorboard: Annotated[
        Path | None,
        typer.Option(
            help="Also write TensorBoard event files here, one run per algorithm × variant × "
            "seed (needs the tensorboard extra); watch with tensorboard --logdir DIR."
        ),
    ] = None,
    live: Annotated[
        bool,
        typer.Option(
            help="With --rig: a full-terminal live view of the sled, the episode, the test "
            "returns and the loop's timing (needs a terminal)."
        ),
    ] = False,
) -> None:
    """Train agents with the pseudo-episodic scheme and write a run directory."""
    from airsled.config import profile_warnings

    t0 = time.perf_counter()
    if resume is not None:
        from airsled.experiments import rundir  # pyarrow: after the flags' checks

        if out_dir is not None and out_dir != resume:
            fail("--resume DIR continues DIR; do not give a different --out")
        if overwrite:
            fail(f"--resume continues {resume} and --overwrite would replace it; drop one of them")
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
            if v is not None and not (isinstance(v, list | tuple) and not v)
        ]
        if given:
            fail(f"--resume takes its settings from {resume}/config.toml; drop {given[0]}")
        if not resume.is_dir():
            fail(f"{resume}: no such run directory to resume")
        config = rundir.read_config(resume)
        target = resume
    else:
        if out_dir is None:
            fail("--out DIR is required (a new directory for the run's results)")
        config = _build_config(
            config_file, algo, variant, selection, seeds, episodes, model, alpha, loop, rig_profile
        )
        check_new_dir(out_dir, overwrite)
        target = out_dir
    if jobs < 0:
        fail(f"--jobs must be >= 0 (0 = all cores), got {jobs}")
    if checkpoint_every is not None and checkpoint_every < 0:
        fail(f"--checkpoint-every must be >= 0, got {checkpoint_every}")
    _check_rig_spec(rig)
    if live and (rig is None or rig == "sim"):
        fail("--live shows a rig run: give --rig serial:PORT (a physical rig or a virtual-rig)")
    if live and not err.is_terminal:
        err.print(
            "airsled: --live needs a terminal (stderr is not one); running without the live view",
            soft_wrap=True,
            markup=False,
        )
        live = False
    if tensorboard is not None:
        from airsled.tensorboard import check_logdir

        check_logdir(tensorboard)
    from airsled.experiments import rundir  # the heavy imports (pyarrow, numba) after the checks
    from airsled.experiments.runner import Diverged, Interrupted, estimate

    if rig is not None and rig != "sim":
        from airsled.progress import warm_kernels

        warm_kernels(config, err, loop="python")  # before the rig opens: its clock runs then
    n_jobs = jobs or os.cpu_count() or 1
    size = estimate(
        config, physical=rig not in (None, "sim"), trajectories=trajectories, jobs=n_jobs
    )
    over = size.over_limits()
    if over and not yes:
        fail(
            f"this run would take {size.describe()} ({', '.join(over)}); check --seeds and "
            "--episodes, or pass --yes to start it anyway"
        )

    physical = None
    created: Path | None = None  # the top folder this command created (removed on failure)
    replaced: Path | None = None  # an --overwrite'n run, set aside until this one succeeds
    ok = False
    try:
        if resume is None:
            command = shlex.join(["airsled", *_ARGV])
            created, replaced = make_run_dir(out_dir, config, command)
        try:  # a failure removes what make_run_dir made
            physical = _open_rig(rig, config.rig)
        except OSError as exc:  # a device error, not a file one
            from airsled.rig import RigError

            raise RigError(f"{rig}: {exc.strerror or exc}") from None
        if checkpoint_every is None:
            checkpoint_every = 1 if physical is not None else 0
        if created is not None and created != out_dir.absolute():
            err.print(f"airsled: created the missing folder(s) {created} for --out", soft_wrap=True,
                      markup=False)  # fmt: skip
        if over or size.seconds > 60:  # only once all can start: an error stays one line
            err.print(f"airsled: estimate: {size.describe()}", soft_wrap=True, markup=False)
        for warning in profile_warnings(config.rig):
            err.print(f"airsled: warning: {warning}", soft_wrap=True, markup=False)
        if physical is not None:
            physical.record_to(target)  # timing written per checkpoint: a kill keeps it
        try:
            runs = run_grid_with_progress(
                config,
                target,
                jobs=n_jobs,
                resume=resume is not None,
                checkpoint_every=checkpoint_every,
                rig=physical,
                trajectories=trajectories,
                tensorboard=tensorboard,
                live=live,
            )
        except Interrupted as exc:
            ok = True  # what was checkpointed stays: it is what --resume continues
            print_interrupted(exc, target, physical is not None, rig)
            raise typer.Exit(3) from None
        except Diverged as exc:
            if exc.runs:
                rundir.write_results(
                    target, config, exc.runs, trajectories=trajectories, diverged=exc.failures
                )
                ok = True
            fail(diverged_message(exc, config, target))
        finally:
            if physical is not None:
                physical.safe()
                write_rig_timing(physical, target)
        doc = rundir.write_results(target, config, runs, trajectories=trajectories)
        ok = True
    except OSError as exc:
        name = exc.filename or target
        kept = "" if resume is not None else "; nothing was kept"
        fail(f"{name}: cannot write ({exc.strerror or exc}){kept}")
    finally:
        if physical is not None:
            physical.close()
        if not ok and created is not None:
            rundir.remove_tree(created)
        if replaced is not None:
            if ok:
                rundir.remove_tree(replaced)
            else:  # a failed --overwrite leaves the previous run as it was
                rundir.remove_tree(out_dir)
                try:
                    replaced.rename(out_dir)
                except OSError:
                    err.print(f"airsled: the previous run is in {replaced}", markup=False)
    print_table(doc)
    out.print(f"wrote {target} in {time.perf_counter() - t0:.1f} s")
    if rig not in (None, "sim"):
        from airsled.hardware.serial_rig import flag_run_quality

        degraded = flag_run_quality(physical, target)
        if degraded:
            err.print(f"airsled: rig error: {degraded}", soft_wrap=True, markup=False)
            raise typer.Exit(3)


# ----------------------------------------------------------------------------- report
@app.command()
def report(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by airsled train.")],
    paper: Annotated[bool, typer.Option(help="Show the paper's Table 2 beside ours.")] = False,
) -> None:
    """Print a Table 2-like summary of a run directory and redraw its figures."""
    import json

    from airsled.config import atomic_write_text

    if not run_dir.is_dir():
        fail(f"{run_dir}: no such run directory")
    from airsled.experiments import rundir

    table = rundir.read_episodes(run_dir)
    doc = rundir.compute_metrics(table)
    problem = rundir.metrics_problem(run_dir, doc)
    if problem:  # metrics.json is derived from episodes.parquet: rebuild it, and say so
        old = run_dir / "metrics.json"
        if old.exists():
            try:  # keep what train recorded beside the metrics (the diverged runs)
                previous = json.loads(old.read_text())
                if isinstance(previous, dict) and isinstance(previous.get("diverged"), list):
                    doc["diverged"] = previous["diverged"]
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                pass
        try:
            atomic_write_text(old, json.dumps(doc, indent=1))
        except OSError as exc:
            fail(f"{old}: cannot write ({exc.strerror}); metrics.json stays {problem}")
        err.print(
            f"airsled: {old} was {problem}; rebuilt it from episodes.parquet",
            soft_wrap=True,
            markup=False,
        )
    try:
        paths = rundir.draw_figures(run_dir, doc)
    except OSError as exc:
        fail(f"{exc.filename or run_dir / 'figures'}: cannot write ({exc.strerror})")
    print_table(doc, paper=paper)
    for p in paths:
        out.print(f"figure: {p}")


# ----------------------------------------------------------------------------- control test
#: the longest control test: 10^6 steps (about 14 simulated hours) take ~56 MB per start
MAX_CONTROL_STEPS = 1_000_000


@app.command("control-test")
def control_test(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by airsled train.")],
    steps: Annotated[int, typer.Option(help="Steps per start (paper: 400 = 20 s).")] = 400,
) -> None:
    """Run the paper's control test (Fig. 6) on every variant's learned policies."""
    if not run_dir.is_dir():
        fail(f"{run_dir}: no such run directory")
    if not 0 < steps <= MAX_CONTROL_STEPS:
        fail(f"--steps must be in 1..{MAX_CONTROL_STEPS:,} (paper: 400 = 20 s), got {steps}")
    from airsled.experiments import rundir
    from airsled.experiments.control import control_test_dir
    from airsled.experiments.runner import grid
    from airsled.progress import progress_bar

    n_policies = len(grid(rundir.read_config(run_dir)))
    try:
        with progress_bar(err) as progress:  # a bar over the policies (a large grid takes a while)
            task = progress.add_task("control tests", total=n_policies)
            result = control_test_dir(
                run_dir, steps=steps, on_policy=lambda spec: progress.advance(task)
            )
    except OSError as exc:
        fail(f"{exc.filename or run_dir}: cannot write ({exc.strerror})")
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
    from rich.markup import escape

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
            out.print(f"\n[bold]{escape(title)}[/bold]")
            for r in rows:
                out.print(
                    f"  {r['name']:<22} {r['default']!r:<20} {r['unit']:<12} {r['source']}",
                    markup=False,
                )


# ----------------------------------------------------------------------------- entry point
# The exceptions that are the user's to fix (exit 2) or the rig's (exit 3), by module and name:
# main() looks them up only in modules already imported (an exception of a module never
# imported cannot have been raised), so that the command line imports none of them up front.
_USER_ERRORS = (
    ("airsled.config", "ConfigError"),
    ("airsled.experiments.checkpoint", "CheckpointError"),
    ("airsled.experiments.rundir", "RunDirError"),
    ("airsled.params", "ParameterError"),
    ("airsled.learners.registry", "RegistryError"),
    ("airsled.learners.spaces", "UnsupportedSpace"),
    ("airsled.hardware.simavr", "FirmwareRigError"),
    ("airsled.tensorboard", "TensorBoardError"),
)
_RIG_ERRORS = (("airsled.rig.base", "RigError"),)


def _is_one_of(exc: BaseException, names: tuple[tuple[str, str], ...]) -> bool:
    for module, name in names:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(exc, cls):
            return True
    return False


def main(argv: list[str] | None = None) -> None:
    """Console entry point: user errors become one line and exit code 2."""
    global _ARGV
    _ARGV = list(argv) if argv is not None else sys.argv[1:]
    _mount_subcommands(_ARGV)
    try:
        # without standalone mode, click returns the code of a typer.Exit instead of raising
        code = app(args=argv, prog_name="airsled", standalone_mode=False)
        if isinstance(code, int) and code != 0:
            sys.exit(code)
    except UserError as exc:
        err.print(f"airsled: error: {exc}", soft_wrap=True, markup=False)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except OSError as exc:  # a file the command could not read or write (disk full, a folder)
        where = f"{exc.filename}: " if exc.filename else ""
        device = type(exc).__module__.split(".")[0] == "serial"  # pyserial's errors are OSErrors
        kind = "rig error" if device else "error"
        err.print(f"airsled: {kind}: {where}{exc.strerror or exc}", soft_wrap=True, markup=False)
        sys.exit(3 if device else 2)
    except typer.Abort:
        err.print("airsled: aborted")
        sys.exit(130)
    except Exception as exc:
        if _is_one_of(exc, _USER_ERRORS):
            err.print(f"airsled: error: {exc}", soft_wrap=True, markup=False)
            sys.exit(2)
        if _is_one_of(exc, _RIG_ERRORS):
            err.print(f"airsled: rig error: {exc}", soft_wrap=True, markup=False)
            sys.exit(3)
        # a NUL byte in a path: os.stat and open refuse it (typer checks an existing path's
        # argument with os.stat before any command code runs)
        if isinstance(exc, ValueError) and "null byte" in str(exc):
            err.print(
                "airsled: error: an argument contains a NUL byte (\\x00), which no file name "
                "can hold; remove it",
                soft_wrap=True,
                markup=False,
            )
            sys.exit(2)
        # click's (or typer's vendored click's) usage errors: bad option names, types, counts
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            err.print(f"airsled: error: {exc.format_message()}", soft_wrap=True, markup=False)
            sys.exit(2)
        raise


if __name__ == "__main__":
    main()
