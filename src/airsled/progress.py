"""Progress on the terminal, shared by every long command: bars, labelled phases, and the
one-time compilation of the numba kernels shown as a phase of its own.

On a terminal the bars and spinners are rich's; when the output is piped or redirected they are
off and nothing but plain lines is written (no control characters, no colour). Use::

    from airsled.progress import phase, progress_bar

    with progress_bar(console) as bar:  # console: rich Console (stderr), or None
        task = bar.add_task("episodes", total=n)
        bar.advance(task)

    with phase("fitting the thrust curve", console):
        ...

:func:`warm_kernels` runs a tiny run of the scheme so that the kernels are compiled (first run
only, ~20 s) or loaded from numba's cache before the first bar appears, under a labelled phase:
"compiling kernels, first run only" when the cache is cold, "loading compiled kernels" when not.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from rich.console import Console

if TYPE_CHECKING:
    from rich.progress import Progress

__all__ = ["COMPILING", "LOADING", "kernels_cold", "phase", "progress_bar", "warm_kernels"]

COMPILING = "compiling kernels, first run only"
LOADING = "loading compiled kernels"

_stderr: Console | None = None
_warmed: set[tuple[str, str, str]] = set()  # (loop, algo, variant) compiled or loaded here


def stderr_console() -> Console:
    """The shared rich console on stderr (colour and control codes only on a terminal)."""
    global _stderr
    if _stderr is None:
        _stderr = Console(stderr=True, highlight=False)
    return _stderr


def progress_bar(
    console: Console | None = None, *, percent: bool = False, disable: bool = False
) -> Progress:
    """A rich Progress: description, bar, done/total (or percent), elapsed time.

    Disabled (prints nothing) when ``console`` is not a terminal, or with ``disable`` (e.g.
    while another live display, such as the rig's live view, holds the terminal).
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeElapsedColumn,
    )

    console = console or stderr_console()
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TaskProgressColumn() if percent else MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=False,
        disable=disable or not console.is_terminal,
    )


@contextlib.contextmanager
def phase(label: str, console: Console | None = None, *, announce: bool = True) -> Iterator[None]:
    """A labelled phase without a count: a spinner with ``label`` on a terminal, then one line
    saying how long it took; when piped, one plain line ``label ...`` first (if ``announce``).
    """
    console = console or stderr_console()
    start = time.perf_counter()
    if console.is_terminal:
        with console.status(f"[bold]{label}[/bold] ..."):
            yield
        console.print(f"{label}: done in {time.perf_counter() - start:.1f} s", markup=False)
    else:
        if announce:
            console.print(f"{label} ...", markup=False, soft_wrap=True)
        yield


def _python_loop_kernels() -> list[Any]:
    from airsled.learners import kernels as lk
    from airsled.rig import kernels

    return [lk.record_act, lk.record_learn, lk.record_explore_action, lk.record_learn_explore,
            kernels.step, kernels.reward]  # fmt: skip


def kernels_cold(loop: str = "compiled") -> bool:
    """Whether numba's cache lacks (or holds stale) compiled code for the scheme's kernels, so
    that the first run compiles them. An unreadable cache counts as cold."""
    from airsled import scheme

    dispatchers = [scheme.episode_kernel] if loop == "compiled" else _python_loop_kernels()
    for disp in dispatchers:
        try:
            # numba's own index of the cache: empty when missing or older than the source
            if not disp._cache._cache_file._load_index():  # type: ignore[union-attr]
                return True
        except Exception:
            return True
    return False


def warm_kernels(config: Any, console: Console | None = None, *, loop: str | None = None) -> float:
    """Compile (or load) the kernels a grid of ``config`` runs, as a labelled phase, by a run of
    two episodes of two steps of every (algorithm, variant) on a simulated rig (each learner
    and exploration-episode update has kernels of its own). Returns the seconds it took (0 when
    this process has done it already)."""
    from airsled.params import SchemeParams
    from airsled.scheme import Run

    loop = loop or config.loop
    pairs = [(a, v) for a in config.algos for v in config.variants]
    todo = [(a, v) for a, v in pairs if (loop, a, v) not in _warmed]
    if not todo:  # already compiled or loaded in this process
        return 0.0
    cold = kernels_cold(loop)
    start = time.perf_counter()
    with phase(COMPILING if cold else LOADING, console, announce=cold):
        for algo, variant in todo:
            Run(
                algo,
                variant,
                config.selection,
                agent=config.agent,
                scheme=SchemeParams(n_episodes=2, train_steps=2, explore_steps=2),
                profile=config.rig,
                loop=loop,
                learner_params=config.learner_params(algo),
            ).run()
            _warmed.add((loop, algo, variant))
    return time.perf_counter() - start
