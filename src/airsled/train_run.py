"""What ``airsled train`` does around the learning itself: the run directory (created, and an
``--overwrite``'n one set aside until the new run succeeds), the grid run with its progress bars,
live view or TensorBoard logs, and the lines it prints when a run finishes, is interrupted or
diverges. ``airsled.cli`` holds the command's options and its order of steps.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from airsled.cli_common import err, fail, out

if TYPE_CHECKING:
    from rich.progress import Progress

__all__ = [
    "check_new_dir",
    "diverged_message",
    "learning_lines",
    "make_run_dir",
    "print_interrupted",
    "print_table",
    "run_grid_with_progress",
    "write_rig_timing",
]


def check_new_dir(path: Path, overwrite: bool) -> None:
    """Refuse (one line, exit 2) an ``--out`` that exists without ``--overwrite``, one that is
    not an airsled run directory, or one whose nearest existing parent cannot be written."""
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


def _progress(disable: bool = False) -> Progress:
    """The shared progress bar on stderr (airsled.progress.progress_bar; off when piped)."""
    from airsled.progress import progress_bar

    return progress_bar(err, disable=disable)


def run_grid_with_progress(
    config: Any,
    out_dir: Path | None,
    *,
    jobs: int,
    resume: bool,
    checkpoint_every: int,
    rig: Any = None,
    trajectories: bool = False,
    steps: bool = False,
    description: str = "",
    tensorboard: Path | None = None,
    live: bool = False,
) -> dict:
    """Execute a grid with two progress bars (runs, episodes); returns the finished runs.

    ``tensorboard``: a folder checked by :func:`airsled.tensorboard.check_logdir`; each run's
    episodes (and, on a rig, its step timing) go there as TensorBoard event files.
    ``live``: on a rig, the full-terminal live view (:mod:`airsled.hardware.live`) instead of
    the bars. ``steps``: log every step in ``out_dir/steps`` (:mod:`airsled.experiments.steplog`).
    """
    import contextlib

    from airsled.experiments.runner import execute, grid
    from airsled.progress import warm_kernels

    specs = grid(config)
    n_ep = config.scheme.n_episodes
    warm_kernels(config, err, loop="python" if rig is not None else None)
    view: Any = contextlib.nullcontext()
    tracker = None
    if live and rig is not None:
        from airsled.hardware.live import GridTracker, LiveRig, LiveView

        info = rig.info() if hasattr(rig, "info") else {}
        view = LiveView(
            profile=rig.profile,
            scheme=config.scheme,
            title=f"airsled train · {out_dir}",
            device=f"{info.get('port', '')} {info.get('device', '')} "
            f"firmware {info.get('firmware_version', '?')}".strip(),
        )
        rig = LiveRig(rig, view)
        tracker = GridTracker(view, specs, config.scheme, rig, resume=resume)
    board = None
    if tensorboard is not None:
        from airsled.tensorboard import GridLogger

        board = GridLogger(tensorboard, config)
    timing = getattr(rig, "timing", None)
    seen = [len(timing) if timing is not None else 0]  # the rig's steps logged so far
    with view, _progress(disable=tracker is not None) as progress:
        runs_task = progress.add_task(f"{description}runs", total=len(specs))
        ep_task = progress.add_task(f"{description}episodes", total=len(specs) * n_ep)

        def on_episode(spec: Any, rec: Any) -> None:
            progress.advance(ep_task)
            if rec.episode == n_ep - 1:
                progress.advance(runs_task)
            if tracker is not None:
                tracker.on_episode(spec, rec)
            if board is not None:
                steps = None
                if timing is not None:
                    steps = timing.records[seen[0] :]
                    seen[0] = len(timing.records)
                board.episode(spec, rec, steps)

        try:
            runs = execute(
                config,
                out_dir,
                jobs=jobs,
                checkpoint_every=checkpoint_every,
                resume=resume,
                rig=rig,
                record_trajectories=trajectories,
                on_episode=on_episode,
                steps=steps,
            )
        finally:
            if board is not None:
                board.close()
        progress.update(runs_task, completed=len(specs))
        progress.update(ep_task, completed=len(specs) * n_ep)
    return runs


def make_run_dir(out_dir: Path, config: Any, command: str) -> tuple[Path | None, Path | None]:
    """Create ``out_dir`` (and any missing parents, said so) with its config.toml.

    Returns the top folder it created (a failure removes it again; None when ``out_dir`` is
    replaced) and, for ``--overwrite``, the previous run directory renamed aside: the caller
    deletes it once the new run succeeds and renames it back when it fails.
    """
    from airsled import __version__
    from airsled.config import save_config
    from airsled.experiments import rundir

    absolute = out_dir.absolute()
    top = absolute
    while not top.parent.exists():
        top = top.parent
    replaced = None
    existed = out_dir.exists()
    try:
        if existed:  # --overwrite of an airsled run directory
            aside = absolute.parent / f".{absolute.name}.replaced-{os.getpid()}"
            out_dir.rename(aside)
            replaced = aside  # only once the rename succeeded: the except below restores it
        out_dir.mkdir(parents=True)
        save_config(
            config,
            out_dir / "config.toml",
            airsled_version=__version__,
            command=command,
        )
    except OSError as exc:
        if replaced is not None:
            rundir.remove_tree(out_dir)
            if replaced.exists():
                replaced.rename(out_dir)
        elif not existed and top.exists():
            rundir.remove_tree(top)
        fail(f"cannot create {out_dir} ({exc.strerror or exc}); choose a writable --out")
    return (None if replaced is not None else top), replaced


def print_interrupted(exc: Any, target: Path, on_rig: bool, rig: str | None) -> None:
    """Say truthfully what an interrupted run kept."""
    kept = exc.kept
    finished = sum(1 for n in kept.values() if n >= exc.n_episodes)
    if kept:
        n = sum(kept.values())
        what = (
            f"{n} completed episode{'s' * (n != 1)} ({len(kept)} of {exc.n_runs} runs, "
            f"{finished} of them finished) are checkpointed in {target / 'checkpoints'}"
        )
    else:
        what = f"no episode was completed, so nothing was checkpointed in {target}"
    motor = "Motor set safe; " if on_rig else ""
    resume_rig = f" --rig {rig}" if on_rig else ""
    err.print(
        f"airsled: stopped: {exc}. {motor}{what}. Resume with: "
        f"airsled train --resume {target}{resume_rig}",
        soft_wrap=True,
        markup=False,
    )


def diverged_message(exc: Any, config: Any, target: Path) -> str:
    runs = ", ".join(f"{f.label} at episode {f.episode} ({f.what})" for f in exc.failures)
    kept = (
        f"the other {len(exc.runs)} runs' results are in {target} (metrics.json lists the "
        "diverged runs)"
        if exc.runs
        else "no run finished, so nothing was kept"
    )
    return (
        f"{len(exc.failures)} run(s) diverged: {runs}; lower the learning rate (alpha = "
        f"{config.agent.alpha:g}) or check the [agent] and [rig] numbers; {kept}"
    )


def write_rig_timing(rig: Any, target: Path) -> None:
    """A physical rig's step timing (period, jitter, over-runs, compute) and its identity."""
    if rig.timing.recorder is None:
        rig.record_to(target)
    rig.timing.recorder.finish(rig.timing)  # the session's parts become timing-STAMP.parquet
    s = rig.timing.summary()
    if s["steps"]:
        err.print(
            f"rig timing: {s['steps']} steps, compute p99 {1e3 * s['compute_p99_s']:.2f} ms, "
            + (
                "stepped device (no deadline), "
                if getattr(rig, "stepped", False)
                else f"|jitter| p99 {1e3 * s['abs_jitter_p99_s']:.2f} ms, "
            )
            + f"over-runs {s['overruns']}, "
            f"missing {s['missing_steps']}",
            soft_wrap=True,
            markup=False,
        )


def print_table(doc: dict, paper: bool = False) -> None:
    from airsled import metrics

    rows = metrics.table2(doc["variants"])
    out.print(metrics.format_table2(rows, paper=metrics.PAPER_TABLE2 if paper else None))
    out.print(learning_lines(doc["variants"]))


def learning_lines(variants: dict) -> str:
    """Whether each variant learned: its mean test return (over seeds) untrained, at test
    episode 0, and at the end, the mean of the last tests (metrics' ``final_k``)."""
    from airsled.metrics import variant_label

    lines = ["Test return (mean over seeds): untrained (episode 0) -> final (last tests)"]
    width = max(len(variant_label(a, v)) for a, vs in variants.items() for v in vs)
    for algo, vs in variants.items():
        for variant, m in vs.items():
            first, final = m["mean"][0], m["final_mean"]
            lines.append(
                f"  {variant_label(algo, variant).ljust(width)}  {first:8.2f} -> {final:8.2f}"
                f"  ({final - first:+.2f})"
            )
    return "\n".join(lines)
