"""Where the study's runs execute: local processes (default) or an existing Ray cluster.

Both call the same :func:`~airsled.studies.generalize.runs.train_one` on the same
:class:`~airsled.studies.generalize.runs.RunSpec` and get the same per-run results (each run
seeds everything it draws from, with one torch thread). Results come back in the order of the
specs whatever order the runs finish in.
"""

from __future__ import annotations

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


def run_local(
    specs: Sequence[RunSpec], jobs: int = 0, *, on_result: OnResult | None = None
) -> list[dict[str, Any]]:
    """Run ``specs`` in ``jobs`` worker processes (0: one per core; 1: in this process);
    :func:`airsled.experiments.processes.run_in_processes`."""
    from airsled.experiments.processes import run_in_processes

    return run_in_processes(train_one, specs, jobs, on_result=on_result)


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
