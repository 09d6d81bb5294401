"""TensorBoard event files for runs of the scheme (``--tensorboard DIR``; docs/performance.md).

One TensorBoard run (a folder of event files) per algorithm × variant × seed, named like the
run's checkpoint (``ppo-er-seed3``; under ``STUDY/`` for ``airsled reproduce``). Each holds:

* ``return/train``, ``return/test``, ``return/explore``: every episode's return, at step =
  episode number (the learning curve is ``return/test``);
* ``safety/overrides``: the safety zone's forced actions in each exploration episode;
* ``ppo/clips`` (PPO only) and ``sled/end_x``, where each episode left the sled;
* on a rig, the step timing of each episode: ``timing/period_ms_mean``,
  ``timing/abs_jitter_ms_p99``, ``timing/abs_jitter_ms_max``, ``timing/overruns``,
  ``timing/missing_readings``;
* the run's config as hyperparameters (TensorBoard's HParams plugin) with the metrics
  ``metric/max_test_return``, ``metric/last_test_return`` and ``metric/mean_test_return``, so
  that runs compare side by side in the HPARAMS tab.

The writer is tensorboardX (no TensorFlow, no torch), an optional extra:
``pip install 'airsled[tensorboard]'``. Watch a run with ``tensorboard --logdir DIR``.

API for any command (train, reproduce, tune)::

    logdir = check_logdir(path)           # before anything is written; raises TensorBoardError
    log = RunLogger(logdir, "ppo-er-seed0", hparams_of(config, spec))
    log.episode(record)                   # an EpisodeRecord (or its .row() dict)
    log.timing(step_timings)              # optional, on a rig: the episode's StepTiming records
    log.close()                           # writes the hparams with the metrics
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import tempfile
import threading
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "INSTALL_HINT",
    "GridLogger",
    "RunLogger",
    "TensorBoardError",
    "check_logdir",
    "episode_timing",
    "hparams_of",
]

INSTALL_HINT = "pip install 'airsled[tensorboard]' (or pip install 'tensorboardX>=2.6,<3')"


class TensorBoardError(ValueError):
    """``--tensorboard DIR`` cannot be used (not a folder, not writable, tensorboardX missing)."""


def check_logdir(path: str | os.PathLike[str], flag: str = "--tensorboard") -> Path:
    """Check that event files can go under ``path``; writes nothing. Returns the path.

    ``path`` may exist (a folder: new runs go beside the old ones) or not (it is created when
    the first run starts). Writability is probed by creating and removing a temporary file in
    the folder or its nearest existing parent (``os.access`` says yes to root everywhere).
    """
    if importlib.util.find_spec("tensorboardX") is None:
        raise TensorBoardError(f"{flag} needs tensorboardX, which is not installed: {INSTALL_HINT}")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise TensorBoardError(
            f"{flag} {path}: is a file, not a folder; give a folder for the logs"
        )
    probe = path.absolute()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise TensorBoardError(f"{flag} {path}: {probe} is a file, not a folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".airsled-probe-", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise TensorBoardError(
            f"{flag} {path}: cannot write into {probe} ({exc.strerror or exc}); "
            "choose a writable folder"
        ) from None
    return path


def _flat(prefix: str, obj: Any, out: dict[str, Any]) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, bool | int | float | str):
            out[f"{prefix}{f.name}"] = value
        elif value is None:
            out[f"{prefix}{f.name}"] = "none"
        elif isinstance(value, tuple | list):
            out[f"{prefix}{f.name}"] = ",".join(f"{v:g}" if isinstance(v, float) else str(v)
                                                for v in value)  # fmt: skip


def hparams_of(config: Any, algo: str, variant: str, seed: int, **extra: Any) -> dict[str, Any]:
    """The hyperparameters of one run: its algorithm, variant, seed, selection, loop, and every
    field of the config's ``[agent]``, ``[scheme]`` and ``[rig]`` (as ``agent.alpha`` etc.)."""
    hp: dict[str, Any] = {
        "algo": algo,
        "variant": variant,
        "seed": int(seed),
        "selection": config.selection,
        "loop": config.loop,
    }
    for name in ("agent", "scheme", "rig"):
        _flat(f"{name}.", getattr(config, name), hp)
    hp.update(extra)
    return hp


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    k = (len(s) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def episode_timing(records: Iterable[Any]) -> dict[str, float]:
    """Step timing of one episode on a rig, from its StepTiming records (see
    :mod:`airsled.hardware.timing`): mean period, |jitter| p99 and max (ms), over-runs and
    steps without a valid reading. A step right after a pause (the first of a session or after
    a checkpoint) has no previous step: its period is left out, as in ``TimingLog.summary``."""
    recs = list(records)
    periods = [r.period for r in recs if r.step > 0 and math.isfinite(r.period)]
    jitter = [abs(r.jitter) for r in recs if r.step > 0 and math.isfinite(r.jitter)]
    return {
        "timing/period_ms_mean": 1e3 * sum(periods) / len(periods) if periods else math.nan,
        "timing/abs_jitter_ms_p99": 1e3 * _percentile(jitter, 99),
        "timing/abs_jitter_ms_max": 1e3 * max(jitter) if jitter else math.nan,
        "timing/overruns": float(sum(bool(r.overrun) for r in recs)),
        "timing/missing_readings": float(sum(bool(r.missing) for r in recs)),
    }


class RunLogger:
    """The event files of one run (one TensorBoard run under ``logdir/run_name``)."""

    def __init__(self, logdir: str | os.PathLike[str], run_name: str, hparams: Mapping[str, Any]):
        try:
            from tensorboardX import SummaryWriter
        except ImportError:  # pragma: no cover - check_logdir says so first
            raise TensorBoardError(f"--tensorboard needs tensorboardX: {INSTALL_HINT}") from None
        self.path = Path(logdir) / run_name
        self.hparams = dict(hparams)
        # max_queue: tensorboardX's default of 10 events makes every add_scalar wait on its
        # writer thread; 1000 halves the cost of a logged run (docs/performance.md). The events
        # still reach the file every flush_secs, for TensorBoard to show while a run goes on.
        self.writer = SummaryWriter(logdir=str(self.path), flush_secs=5, max_queue=1000)
        self.tests: list[float] = []
        self._last = -1
        self._closed = False

    def episode(self, record: Any) -> None:
        """Log one episode: its return by kind, the safety overrides, PPO clips, where it ended.
        ``record``: an :class:`~airsled.scheme.EpisodeRecord` or its ``row()``."""
        row = record.row() if hasattr(record, "row") else dict(record)
        e = int(row["episode"])
        kind = row["kind"]
        w = self.writer
        w.add_scalar(f"return/{kind}", float(row["return"]), e)
        if kind == "test":
            self.tests.append(float(row["return"]))
        if kind == "explore":
            w.add_scalar("safety/overrides", float(row["safety_overrides"]), e)
        if self.hparams.get("algo") == "ppo" and kind != "explore":
            w.add_scalar("ppo/clips", float(row["ppo_clips"]), e)
        w.add_scalar("sled/end_x", float(row["end_x"]), e)
        self._last = e

    def timing(self, step_records: Iterable[Any], episode: int | None = None) -> None:
        """Log a rig episode's step timing (at the last logged episode unless given)."""
        e = self._last if episode is None else episode
        for tag, value in episode_timing(step_records).items():
            if math.isfinite(value):
                self.writer.add_scalar(tag, value, e)

    def metrics(self) -> dict[str, float]:
        t = self.tests
        if not t:
            return {}
        return {
            "metric/max_test_return": max(t),
            "metric/last_test_return": t[-1],
            "metric/mean_test_return": sum(t) / len(t),
        }

    def close(self, metrics: Mapping[str, float] | None = None) -> None:
        """Write the hyperparameters (HParams plugin) with ``metrics`` (default: the test
        returns' max, last and mean), flush and close. Idempotent."""
        if self._closed:
            return
        self._closed = True
        from tensorboardX.summary import hparams as hparams_summary

        values = dict(self.metrics() if metrics is None else metrics)
        exp, ssi, sei = hparams_summary(self.hparams, values)
        fw = self.writer._get_file_writer()
        for summary in (exp, ssi, sei):
            fw.add_summary(summary)
        step = max(self._last, 0)
        for tag, value in values.items():
            self.writer.add_scalar(tag, float(value), step)
        self.writer.close()


class GridLogger:
    """A RunLogger per run of a grid, made on each run's first episode and closed after its last;
    thread-safe (the grid's runs call it from their pool threads)."""

    def __init__(self, logdir: str | os.PathLike[str], config: Any, prefix: str = "") -> None:
        self.logdir = Path(logdir)
        self.config = config
        self.prefix = prefix
        self.runs: dict[str, RunLogger] = {}
        self._lock = threading.Lock()

    def _run(self, spec: Any) -> RunLogger:
        name = f"{self.prefix}{spec.label}"
        with self._lock:
            log = self.runs.get(name)
            if log is None:
                log = RunLogger(
                    self.logdir, name, hparams_of(self.config, spec.algo, spec.variant, spec.seed)
                )
                self.runs[name] = log
            return log

    def episode(self, spec: Any, record: Any, step_records: Iterable[Any] | None = None) -> None:
        log = self._run(spec)
        log.episode(record)
        if step_records is not None:
            log.timing(step_records)
        # a run's last episode closes its writer (and that writer's thread) at once: a grid of
        # hundreds of runs would otherwise keep hundreds of writer threads waking up
        if log._last >= self.config.scheme.n_episodes - 1:
            with self._lock:
                log.close()

    def close(self) -> None:
        with self._lock:
            for log in self.runs.values():
                log.close()
