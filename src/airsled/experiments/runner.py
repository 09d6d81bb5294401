"""Grids of runs (algorithms × variants × seeds) with parallel seeds, checkpoints and resume.

Each run owns its random streams, so a run gives the same episodes alone, in a thread pool
beside others, or through the Python-driven loop. The compiled episode kernels release the GIL,
so a thread pool runs seeds on all cores without copying anything between processes.

A physical rig is one device: its runs go one after another on the same rig, step by step, with
a checkpoint after every episode.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airsled.config import RunConfig
from airsled.experiments.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from airsled.rig import Rig, RigError
from airsled.scheme import EpisodeAborted, EpisodeRecord, Run


class Interrupted(RuntimeError):
    """The grid stopped early (Ctrl-C or a rig fault); checkpoints hold what was completed."""


@dataclass(frozen=True)
class RunSpec:
    algo: str
    variant: str
    seed: int

    @property
    def label(self) -> str:
        return f"{self.algo}-{self.variant}-seed{self.seed}"


def grid(config: RunConfig) -> list[RunSpec]:
    return [RunSpec(a, v, s) for a in config.algos for v in config.variants for s in config.seeds]


def checkpoint_path(out: Path, spec: RunSpec) -> Path:
    return out / "checkpoints" / f"{spec.label}.ckpt"


def make_run(
    config: RunConfig, spec: RunSpec, rig: Rig | None = None, record_trajectories: bool = False
) -> Run:
    return Run(
        spec.algo,
        spec.variant,
        config.selection,
        spec.seed,
        agent=config.agent,
        scheme=config.scheme,
        profile=config.rig,
        rig=rig,
        loop=config.loop,
        record_trajectories=record_trajectories,
    )


class _Stop:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.reason = ""

    def __call__(self) -> bool:
        return self.event.is_set()

    def set(self, reason: str) -> None:
        if not self.event.is_set():
            self.reason = reason
            self.event.set()


def execute(
    config: RunConfig,
    out: Path | None = None,
    *,
    jobs: int = 1,
    checkpoint_every: int = 0,
    resume: bool = False,
    rig: Rig | None = None,
    record_trajectories: bool = False,
    on_episode: Callable[[RunSpec, EpisodeRecord], None] | None = None,
) -> dict[RunSpec, Run]:
    """Run every (algo, variant, seed) of ``config``; returns the finished runs.

    ``out``: the run directory for checkpoints (``out/checkpoints``); every finished run is
    checkpointed there, and with ``checkpoint_every = k > 0`` also after every k-th episode.
    ``resume``: continue from the checkpoints already in ``out``. ``rig``: a physical rig (runs
    go one at a time on it). Raises :class:`Interrupted` after Ctrl-C or a :class:`RigError`,
    with the motor made safe and the completed episodes checkpointed.
    """
    specs = grid(config)
    stop = _Stop()
    runs: dict[RunSpec, Run] = {}
    if out is not None:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)

    # Verify every checkpoint before anything runs: a bad one stops the resume untouched.
    saved: dict[RunSpec, dict[str, Any]] = {}
    if resume and out is not None:
        for spec in specs:
            path = checkpoint_path(out, spec)
            if path.exists():
                state, meta = load_checkpoint(path)
                if meta.get("label") != spec.label:
                    raise CheckpointError(
                        f"{path}: belongs to run {meta.get('label')!r}, not {spec.label!r}"
                    )
                saved[spec] = state

    def one(spec: RunSpec) -> Run:
        run = make_run(config, spec, rig=rig, record_trajectories=record_trajectories)
        run.should_stop = stop
        if spec in saved:
            run.set_state(saved[spec])
        runs[spec] = run
        meta = {"label": spec.label}
        while not run.done:
            if stop():
                raise Interrupted(stop.reason)
            try:
                rec = run.run_episode()
            except EpisodeAborted:
                raise Interrupted(stop.reason) from None
            if on_episode is not None:
                on_episode(spec, rec)
            if out is not None and (
                run.done or (checkpoint_every and run.episode % checkpoint_every == 0)
            ):
                save_checkpoint(checkpoint_path(out, spec), run.get_state(), meta)
                if hasattr(rig, "rearm"):
                    rig.rearm()  # the checkpoint's pause is not a control-loop over-run
        return run

    def fault(reason: str) -> None:
        stop.set(reason)
        if rig is not None:
            # the rig may be gone already; then the device's own failsafe stops the motor
            with contextlib.suppress(Exception):
                rig.safe()

    # Ctrl-C sets the stop flag, which the step loop polls (a physical rig: within one step) and
    # the episode loop checks between episodes: the run then stops at a known point, never in a
    # finaliser or halfway through a checkpoint write. A second Ctrl-C interrupts at once.
    previous = None
    if threading.current_thread() is threading.main_thread():

        def on_sigint(signum: int, frame: Any) -> None:
            if stop():
                raise KeyboardInterrupt
            stop.set("interrupted by Ctrl-C")

        previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        if rig is not None or jobs <= 1:
            for spec in specs:
                one(spec)
        else:
            with ThreadPoolExecutor(max_workers=jobs) as pool:
                futures = [pool.submit(one, spec) for spec in specs]
                try:
                    done, _ = wait(futures, return_when=FIRST_EXCEPTION)
                    for f in done:
                        f.result()
                except BaseException:
                    stop.set(stop.reason or "interrupted")
                    for f in futures:
                        f.cancel()
                    raise
    except KeyboardInterrupt:
        fault("interrupted by Ctrl-C")
        raise Interrupted(stop.reason) from None
    except RigError as exc:
        fault(str(exc))
        raise Interrupted(str(exc)) from None
    except Interrupted:
        fault(stop.reason or "interrupted")
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    return {spec: runs[spec] for spec in specs}
