"""Where the study's runs execute: local processes (default) or an existing Ray cluster.

Both call the same :func:`~airsled.studies.generalize.runs.train_one` on the same
:class:`~airsled.studies.generalize.runs.RunSpec` and get the same per-run results (each run
seeds everything it draws from, with one torch thread). Results come back in the order of the
specs whatever order the runs finish in.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Sequence
from typing import Any

from airsled.studies.generalize.runs import RunSpec, train_one

__all__ = ["ClusterError", "RayMissing", "check_ray", "run_local", "run_ray"]

OnResult = Callable[[dict[str, Any], int, int], None]


class ClusterError(RuntimeError):
    """The Ray cluster cannot be reached, or lost a run: exit 3."""


class RayMissing(ValueError):
    """``--ray`` without Ray installed: exit 2."""


def _worker_init(parent: int | None = None) -> None:
    # One thread per process for every numerical library: the runs are the parallelism.
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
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


def run_local(
    specs: Sequence[RunSpec], jobs: int = 0, *, on_result: OnResult | None = None
) -> list[dict[str, Any]]:
    """Run ``specs`` in ``jobs`` worker processes (0: one per core; 1: in this process)."""
    import concurrent.futures as cf
    import multiprocessing

    n = jobs or os.cpu_count() or 1
    n = max(1, min(n, len(specs)))
    results: list[dict[str, Any] | None] = [None] * len(specs)
    if n == 1:
        _worker_init()
        for i, spec in enumerate(specs):
            results[i] = train_one(spec)
            if on_result is not None:
                on_result(results[i], sum(r is not None for r in results), len(specs))
        return results  # type: ignore[return-value]
    # spawn: a fresh interpreter per worker, so that no thread state of this process (numba,
    # torch) is inherited across fork
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(
        n, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
    ) as pool:
        futures = {pool.submit(train_one, spec): i for i, spec in enumerate(specs)}
        try:
            for done, future in enumerate(cf.as_completed(futures), start=1):
                i = futures[future]
                results[i] = future.result()
                if on_result is not None:
                    on_result(results[i], done, len(specs))
        except BaseException:
            for future in futures:
                future.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return results  # type: ignore[return-value]


def check_ray(address: str) -> Any:
    """Import Ray for ``--ray ADDRESS`` and check that the address answers; returns the
    module. Ray missing is a :class:`RayMissing`; an address that does not answer a
    :class:`ClusterError`."""
    try:
        import ray
    except ImportError:
        raise RayMissing(
            "--ray needs Ray, which is not installed: pip install 'airsled[ray]' (or run "
            "without --ray, on local processes)"
        ) from None
    host, port = _host_port(address)
    if host is not None and port is not None:
        try:
            with socket.create_connection((host, port), timeout=5):
                pass
        except OSError as exc:
            raise ClusterError(
                f"cannot reach the Ray cluster at {address} ({exc.strerror or exc}); start "
                "one there (ray start --head --port PORT) or check the address"
            ) from None
    return ray


def _host_port(address: str) -> tuple[str | None, int | None]:
    """``host:port`` of a Ray address (``ray://host:port`` too); (None, None) for ``auto``."""
    text = address.removeprefix("ray://")
    if text == "auto" or ":" not in text:
        return None, None
    host, _, port = text.rpartition(":")
    try:
        return host.strip("[]") or "127.0.0.1", int(port)
    except ValueError:
        raise ClusterError(
            f"--ray {address!r} is not an address like HOST:PORT, ray://HOST:PORT or auto"
        ) from None


def run_ray(
    specs: Sequence[RunSpec], address: str, *, on_result: OnResult | None = None
) -> list[dict[str, Any]]:
    """Run ``specs`` as Ray tasks (one CPU each) on the existing cluster at ``address``; the
    cluster's workers need airsled installed (the same version)."""
    import logging

    ray = check_ray(address)
    try:
        ray.init(
            address=address,
            logging_level=logging.ERROR,
            log_to_driver=False,
            ignore_reinit_error=True,
        )
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ClusterError(
            f"cannot connect to the Ray cluster at {address}: {str(exc).splitlines()[0]}"
        ) from None
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(train_one)
        refs = [remote.remote(spec) for spec in specs]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[dict[str, Any] | None] = [None] * len(specs)
        pending = list(refs)
        done = 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            ref = ready[0]
            try:
                value = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                cause = exc.cause if isinstance(exc.cause, BaseException) else None
                if cause is not None:
                    raise cause from None
                raise ClusterError(f"a run failed on the cluster: {exc}") from None
            except (ray.exceptions.RayError, ConnectionError) as exc:
                raise ClusterError(
                    f"the Ray cluster at {address} lost a run: {str(exc).splitlines()[0]}"
                ) from None
            results[index[ref]] = value
            done += 1
            if on_result is not None:
                on_result(value, done, len(specs))
        return results  # type: ignore[return-value]
    finally:
        ray.shutdown()  # the driver disconnects; the cluster keeps running
