"""The ``airsled`` command line: train, report, control-test.

Every user error (a bad flag value, a malformed config or file, an existing output directory)
ends in one line on stderr that names the problem and how to fix it, exit code 2, and nothing
written.
"""

from __future__ import annotations

import io
import os
import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from airsled import cli_common
from airsled.cli_common import UserError, check_text_arguments, fail, tolerate_closed_stdout
from airsled.cli_options import (
    AlgoOption,
    EpisodesOption,
    ModelOption,
    RigProfileOption,
    VariantOption,
    build_config,
)

#: -h as well as --help, on every command (click hands it down to each command's context)
HELP_OPTIONS = {"help_option_names": ["-h", "--help"]}

app = typer.Typer(
    add_completion=False,
    rich_markup_mode=None,  # plain help: typer's rich help alone costs 0.1 s of start-up
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings=HELP_OPTIONS,
    help="Autonomous pseudo-episodic actor-critic learning on an inclined air track "
    "(Haughn et al. 2022).",
)


def _version(value: bool) -> None:
    if value:
        from airsled import __version__

        cli_common.out.print(f"airsled {__version__}", markup=False)
        raise typer.Exit()


@app.callback()
def _top(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Autonomous pseudo-episodic actor-critic learning on an inclined air track (Haughn et
    al. 2022)."""


#: Spellings of earlier releases that still work for this one: (command, old) -> new. Each
#: use prints a one-line notice (the others, such as a bare count to --seeds, are read where
#: their values are: airsled.studies.options).
OLD_SPELLINGS: dict[tuple[str, str], str] = {
    ("calibrate", "-o"): "--out",
}


def modernise(argv: list[str]) -> list[str]:
    """``argv`` with each old spelling of :data:`OLD_SPELLINGS` replaced, and said so."""
    command = _command_named(argv)
    new = list(argv)
    for i, arg in enumerate(argv):
        for (cmd, old), now in OLD_SPELLINGS.items():
            if cmd != command:
                continue
            if arg == old or (arg.startswith(old) and not old.startswith("--")):
                rest = arg[len(old) :].lstrip("=")
                new[i : i + 1] = [now, rest] if rest else [now]
                cli_common.err.print(
                    f"airsled: warning: {old} is deprecated and will stop working in the next "
                    f"release; write {now}",
                    soft_wrap=True,
                    markup=False,
                )
    return new


# The commands that live in their own modules, by name: (module, attribute). Each module imports
# only typer at its top, but importing them all costs start-up time that a command's own --help
# or run does not need: main() mounts only the command named on its command line, and every one
# of them for the top-level help (or a name it does not know).
_SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "reproduce": ("airsled.studies.reproduce.command", "reproduce"),
    "virtual-rig": ("airsled.hardware.virtual_rig_cli", "virtual_rig_command"),
    "rig-fit": ("airsled.studies.rigfit.command", "rig_fit_command"),
    "tune": ("airsled.tune.cli", "tune_command"),
    "readings": ("airsled.studies.readings.command", "readings_command"),
    "calibrate": ("airsled.calibration.cli", "app"),
    "generalize": ("airsled.studies.generalize.command", "generalize_command"),
    "identify": ("airsled.identify.command", "identify_command"),
    "model-based": ("airsled.studies.model_based.command", "model_based_command"),
}


def _command_named(argv: list[str] | None) -> str | None:
    """The command an argument list names: its first word (the top level has no options but
    --help, and ``airsled --help train`` is the top-level help, which lists every command)."""
    return argv[0] if argv and not argv[0].startswith("-") else None


def _mount_subcommands(argv: list[str] | None = None) -> None:
    """Mount the commands of :data:`_SUBCOMMANDS` that ``argv`` needs (all of them for None)."""
    import importlib

    if argv and argv[0] == "--version":
        return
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
        typer.Option("--config", help="TOML file: the flags' keys plus [agent], [scheme], [rig]."),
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
    steps: Annotated[
        bool | None,
        typer.Option(
            "--steps/--no-steps",
            help="Log every step of every episode to DIR/steps.parquet (seed, episode, kind, "
            "step, measured and on a simulator true x and v, action, reward): what airsled "
            "identify fits. Default: on with --rig serial:PORT, off in simulation; a resumed "
            "run keeps its own setting.",
        ),
    ] = None,
    trajectories: Annotated[
        bool, typer.Option(help="Same as --steps (its former name).", hidden=True)
    ] = False,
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
    from airsled.train_run import TrainRequest, print_table
    from airsled.train_run import train as run_train

    if resume is not None:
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
    elif out_dir is None:
        fail("--out DIR is required (a new directory for the run's results)")
    else:
        config = build_config(
            config_file, algo, variant, selection, seeds, episodes, model, alpha, loop, rig_profile
        )
        from airsled.experiments.outdir import TRAIN, check_new

        check_new(out_dir, TRAIN, overwrite,
                  hint=f"continue it with 'airsled train --resume {out_dir}'")  # fmt: skip
    from airsled.config import check_jobs

    check_jobs(jobs)
    if checkpoint_every is not None and checkpoint_every < 0:
        fail(f"--checkpoint-every must be >= 0, got {checkpoint_every}")
    _check_rig_spec(rig)
    if live and (rig is None or rig == "sim"):
        fail("--live shows a rig run: give --rig serial:PORT (a physical rig or a virtual-rig)")
    if live and not cli_common.err.is_terminal:
        cli_common.err.print(
            "airsled: --live needs a terminal (stderr is not one); running without the live view",
            soft_wrap=True,
            markup=False,
        )
        live = False
    if tensorboard is not None:
        from airsled.tensorboard import check_logdir

        check_logdir(tensorboard)
    if resume is not None:
        from airsled.experiments import rundir  # pyarrow: after the flags' checks

        config = rundir.read_config(resume)
    result = run_train(
        TrainRequest(
            config=config,
            target=resume if resume is not None else out_dir,  # type: ignore[arg-type]
            command=shlex.join(["airsled", *_ARGV]),
            resume=resume is not None,
            overwrite=overwrite,
            rig=rig,
            jobs=jobs,
            checkpoint_every=checkpoint_every,
            steps=steps,
            trajectories=trajectories,
            yes=yes,
            tensorboard=tensorboard,
            live=live,
        )
    )
    print_table(result.doc)
    cli_common.out.print(f"wrote {result.target} in {result.seconds:.1f} s")
    if result.degraded:
        cli_common.err.print(f"airsled: rig error: {result.degraded}", soft_wrap=True, markup=False)
        raise typer.Exit(3)


# ----------------------------------------------------------------------------- report
@app.command()
def report(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by airsled train.")],
    paper: Annotated[bool, typer.Option(help="Show the paper's Table 2 beside ours.")] = False,
) -> None:
    """Print a Table 2-like summary of a run directory and redraw its figures."""
    if not run_dir.is_dir():
        fail(f"{run_dir}: no such run directory")
    from airsled.experiments import outdir, rundir
    from airsled.train_run import print_table

    with outdir.writing(run_dir, outdir.TRAIN, doing="airsled report", what="run directory"):
        doc, paths, rebuilt = rundir.redraw(run_dir)
    if rebuilt:
        cli_common.err.print(
            f"airsled: {run_dir / 'metrics.json'} was {rebuilt}; rebuilt it from episodes.parquet",
            soft_wrap=True,
            markup=False,
        )
    print_table(doc, paper=paper)
    for p in paths:
        cli_common.out.print(f"figure: {p}")


# ----------------------------------------------------------------------------- control test
#: the longest control test: 10^6 steps (about 14 simulated hours) take ~56 MB per start
MAX_CONTROL_STEPS = 1_000_000


@app.command(
    "control-test", short_help="Run the paper's control test (Fig. 6) on learned policies."
)
def control_test(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by airsled train.")],
    steps: Annotated[int, typer.Option(help="Steps per start (paper: 400 = 20 s).")] = 400,
) -> None:
    """Run the paper's control test (Fig. 6) on every variant's learned policies."""
    if not run_dir.is_dir():
        fail(f"{run_dir}: no such run directory")
    if not 0 < steps <= MAX_CONTROL_STEPS:
        fail(f"--steps must be in 1..{MAX_CONTROL_STEPS:,} (paper: 400 = 20 s), got {steps}")
    from airsled.experiments import outdir, rundir
    from airsled.experiments.control import control_test_dir
    from airsled.experiments.runner import grid
    from airsled.progress import progress_bar

    n_policies = len(grid(rundir.read_config(run_dir)))
    try:
        with (
            outdir.writing(run_dir, outdir.TRAIN, doing="airsled control-test"),
            progress_bar(
                cli_common.err
            ) as progress,  # a bar over the policies (a large grid takes a while)
        ):
            task = progress.add_task("control tests", total=n_policies)
            result = control_test_dir(
                run_dir, steps=steps, on_policy=lambda spec: progress.advance(task)
            )
    except OSError as exc:
        fail(f"{exc.filename or run_dir}: cannot write ({exc.strerror})")
    cli_common.out.print(result["table"])
    cli_common.out.print(f"figure: {result['figure']}")


# ----------------------------------------------------------------------------- params
@app.command()
def params(
    markdown: Annotated[bool, typer.Option(help="Print Markdown tables (docs/parameters.md).")] = (
        False
    ),
) -> None:
    """List every parameter with its default, unit, allowed range and source (paper section or
    project default)."""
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
            print("| name | default | unit | range | source | meaning |\n|---|---|---|---|---|---|")
            for r in rows:
                allowed = f"{r['range']}: {r['range_why']}" if r["range_why"] else r["range"]
                print(
                    f"| `{r['name']}` | {r['default']!r} | {r['unit']} | {allowed} | "
                    f"{r['source']} | {r['doc']} |"
                )
        else:
            cli_common.out.print(f"\n[bold]{escape(title)}[/bold]")
            for r in rows:
                cli_common.out.print(
                    f"  {r['name']:<22} {r['default']!r:<20} {r['unit']:<12} {r['range']:<16} "
                    f"{r['source']}",
                    markup=False,
                    soft_wrap=True,  # one line per parameter, however narrow the terminal
                )


# ----------------------------------------------------------------------------- entry point
# The exceptions that are the user's to fix (exit 2) or the rig's (exit 3), by module and name:
# main() looks them up only in modules already imported (an exception of a module never
# imported cannot have been raised), so that the command line imports none of them up front.
_USER_ERRORS = (
    ("airsled.config", "ConfigError"),
    ("airsled.experiments.checkpoint", "CheckpointError"),
    ("airsled.experiments.rundir", "RunDirError"),
    ("airsled.experiments.outdir", "OutDirError"),
    ("airsled.studies.options", "StudyError"),
    ("airsled.experiments.steplog", "StepLogError"),
    ("airsled.params", "ParameterError"),
    ("airsled.learners.registry", "RegistryError"),
    ("airsled.learners.spaces", "UnsupportedSpace"),
    ("airsled.hardware.simavr", "FirmwareRigError"),
    ("airsled.hardware.serial_rig", "RigSpecError"),
    ("airsled.tensorboard", "TensorBoardError"),
    ("airsled.pseudo_episodic.errors", "PseudoEpisodicError"),
    ("airsled.studies.generalize.study", "GeneralizeError"),
)
_RIG_ERRORS = (("airsled.rig.base", "RigError"),)
#: the exit code of a command whose stderr was closed: a Unix tool ended by SIGPIPE gives 141
_CUT_OFF = 128 + 13


def _quiet_stderr() -> None:
    """Point stderr at /dev/null, so that the interpreter's last flush of it finds no closed
    pipe either (a test's captured stderr has no descriptor and is left as it is)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stderr.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        pass


#: Another process holds what this one would write (exit 3, as a busy rig).
_BUSY_ERRORS = (("airsled.experiments.outdir", "FolderInUse"),)


def _is_one_of(exc: BaseException, names: tuple[tuple[str, str], ...]) -> bool:
    for module, name in names:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(exc, cls):
            return True
    return False


def main(argv: list[str] | None = None) -> None:
    """Console entry point: user errors become one line and exit code 2.

    A reader that closes stdout early (``airsled params | head -1``) is not an error: the
    command finishes and exits with its own code, its further output dropped."""
    global _ARGV
    _ARGV = modernise(list(argv) if argv is not None else sys.argv[1:])
    restore_stdout = tolerate_closed_stdout()
    try:
        _main(_ARGV)
    except BrokenPipeError:  # stderr's reader went away, even while an error was being told
        _quiet_stderr()
        sys.exit(_CUT_OFF)
    finally:
        sys.stdout.flush()  # the last of the output, while a closed pipe is still tolerated
        restore_stdout()


def _main(argv: list[str]) -> None:
    _mount_subcommands(argv)
    try:
        _run(argv)
    finally:  # an output folder a command left open: kept in place, or its staging discarded
        outdir = sys.modules.get("airsled.experiments.outdir")
        if outdir is not None:
            outdir.settle_all()


def _run(argv: list[str]) -> None:
    try:
        check_text_arguments(argv)
        # without standalone mode, click returns the code of a typer.Exit instead of raising
        code = app(args=argv, prog_name="airsled", standalone_mode=False)
        if isinstance(code, int) and code != 0:
            sys.exit(code)
    except UserError as exc:
        cli_common.err.print(f"airsled: error: {exc}", soft_wrap=True, markup=False)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except BrokenPipeError:  # stderr's reader went away: cut off, as SIGPIPE ends a Unix tool
        _quiet_stderr()
        sys.exit(_CUT_OFF)
    except OSError as exc:  # a file the command could not read or write (disk full, a folder)
        where = f"{exc.filename}: " if exc.filename else ""
        device = type(exc).__module__.split(".")[0] == "serial"  # pyserial's errors are OSErrors
        kind = "rig error" if device else "error"
        cli_common.err.print(
            f"airsled: {kind}: {where}{exc.strerror or exc}", soft_wrap=True, markup=False
        )
        sys.exit(3 if device else 2)
    except typer.Abort:
        cli_common.err.print("airsled: aborted")
        sys.exit(130)
    except Exception as exc:
        if _is_one_of(exc, _USER_ERRORS):
            cli_common.err.print(f"airsled: error: {exc}", soft_wrap=True, markup=False)
            sys.exit(2)
        if _is_one_of(exc, _BUSY_ERRORS):
            cli_common.err.print(f"airsled: error: {exc}", soft_wrap=True, markup=False)
            sys.exit(3)
        if _is_one_of(exc, _RIG_ERRORS):
            cli_common.err.print(f"airsled: rig error: {exc}", soft_wrap=True, markup=False)
            sys.exit(3)
        # a NUL byte in a path: os.stat and open refuse it (typer checks an existing path's
        # argument with os.stat before any command code runs)
        if isinstance(exc, ValueError) and "null byte" in str(exc):
            cli_common.err.print(
                "airsled: error: an argument contains a NUL byte (\\x00), which no file name "
                "can hold; remove it",
                soft_wrap=True,
                markup=False,
            )
            sys.exit(2)
        # click's (or typer's vendored click's) usage errors: bad option names, types, counts
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            cli_common.err.print(
                f"airsled: error: {exc.format_message()}", soft_wrap=True, markup=False
            )
            sys.exit(2)
        raise


if __name__ == "__main__":
    main()
