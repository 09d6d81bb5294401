"""A study's runs in worker processes: one run per task, results in the order of the inputs.

The studies whose runs are separate processes' work (``airsled generalize``,
``airsled model-based``) share this pool. Each worker is a fresh interpreter (*spawn*: no
thread state of the parent, numba's or torch's, is inherited across a fork) with one thread
for every numerical library, since the runs are the parallelism; a worker whose command was
killed exits within a second or two instead of finishing its run alone. Each run seeds
everything it draws from, so its result does not depend on which worker ran it or when.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

__all__ = ["OnResult", "run_in_processes", "worker_init"]

S = TypeVar("S")
R = TypeVar("R")

#: ``on_result(result, done, total)``: called in the parent as each run finishes
OnResult = Callable[[Any, int, int], None]

#: the numerical libraries' thread counts that each worker sets to one
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def worker_init(parent: int | None = None) -> None:
    """Set up a worker (or this process, for a single job): one thread per numerical library;
    with ``parent`` (the parent's pid), a watcher that exits the worker once the parent is
    gone."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    if parent is not None:
        import threading

        threading.Thread(target=_exit_with, args=(parent,), daemon=True).start()


def _exit_with(parent: int) -> None:
    """A worker whose command was killed exits within a second or two instead of finishing
    its run alone (a run can take minutes)."""
    import time

    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


def run_in_processes(
    fn: Callable[[S], R],
    items: Sequence[S],
    jobs: int = 0,
    *,
    on_result: OnResult | None = None,
) -> list[R]:
    """``[fn(item) for item in items]`` in ``jobs`` worker processes (0: one per core; 1: in
    this process, one after another), in the order of ``items`` whatever order the runs finish
    in. ``fn`` and the items must pickle (a module-level function). When a run raises, the runs
    still queued do not start, and its exception is raised here once those already running
    have ended; so is a KeyboardInterrupt."""
    import concurrent.futures as cf
    import multiprocessing

    n = max(1, min(jobs or os.cpu_count() or 1, len(items)))
    results: list[Any] = [None] * len(items)
    if n == 1:
        worker_init()
        for i, item in enumerate(items):
            results[i] = fn(item)
            if on_result is not None:
                on_result(results[i], i + 1, len(items))
        return results
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(
        n, mp_context=context, initializer=worker_init, initargs=(os.getpid(),)
    ) as pool:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        try:
            for done, future in enumerate(cf.as_completed(futures), start=1):
                i = futures[future]
                results[i] = future.result()
                if on_result is not None:
                    on_result(results[i], done, len(items))
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return results
