"""Timing of the host's control loop on a physical rig: one record per step, summary, figure.

A step of :class:`~airsled.hardware.serial_rig.SerialRig` is: the learner computes an action
(*compute*: from the previous step's return to this call), the rig sends it, sleeps and spins
until the step's deadline (*wait*), then takes the readings. The *period* is the time between
two consecutive readings-taken instants; *jitter* is period minus the nominal period. An
*over-run* is a step called after its deadline had already passed (compute + send took longer
than the period): the schedule is then re-anchored at that instant, never caught up in a burst.

In a run directory (:class:`TimingRecorder`): a session's steps go to
``timing-STAMP.parts/part-NNNNN.parquet`` as it runs, one part per :meth:`TimingLog.flush`
(the rig flushes after every checkpoint, so a killed run keeps the timing of every episode it
checkpointed), with ``rig-STAMP.json`` (the rig and the summary so far) rewritten each time.
At the session's end the parts become one ``timing-STAMP.parquet`` and a figure; the parts a
killed session left are consolidated the same way when the run is resumed
(:func:`consolidate_parts`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "StepTiming",
    "TimingLog",
    "TimingRecorder",
    "consolidate_parts",
    "plot_timing",
    "run_quality",
]


@dataclass(frozen=True, slots=True)
class StepTiming:
    """One step of the control loop. Times in seconds on the host's monotonic clock."""

    step: int
    """Index of the step since the rig was opened (0-based)."""
    t: float
    """When the step's readings were taken, since the rig was opened."""
    period: float
    """Time since the previous step's readings were taken (the first: since the rig was ready)."""
    jitter: float
    """period - nominal period."""
    overrun: bool
    """The step was called after its deadline."""
    compute: float
    """Host time between the previous step's return and this call (the learner's work)."""
    send: float
    """Time to write the motor command."""
    wait: float
    """Time slept and spun until the deadline."""
    motor: int
    """Motor value sent (0-100)."""
    readings: int
    """Readings taken from the buffer this step."""
    valid: int
    """Of those, readings with the sensor in range."""
    missing: bool
    """No valid reading this step: the state was held."""
    seq: int
    """Sequence number of the newest reading (-1: none)."""
    device_time_us: int
    """Device time of the newest reading (-1: none)."""
    failsafe_trips: int
    """The device's failsafe trip counter from its newest STATUS (-1: none yet)."""


class TimingLog:
    """The records of one rig session; ``columns()`` is what goes into the run directory."""

    def __init__(self, nominal_period: float) -> None:
        self.nominal_period = nominal_period
        self.records: list[StepTiming] = []
        self.recorder: TimingRecorder | None = None
        """Where :meth:`flush` writes (None: nowhere)."""

    def append(self, record: StepTiming) -> None:
        self.records.append(record)

    def flush(self) -> None:
        """Write the steps not yet written to the recorder, if there is one."""
        if self.recorder is not None:
            self.recorder.flush(self)

    def __len__(self) -> int:
        return len(self.records)

    def columns(self) -> dict[str, list[Any]]:
        """Column name -> values, one entry per step (e.g. for ``pyarrow.table``)."""
        names = [f.name for f in fields(StepTiming)]
        return {name: [getattr(r, name) for r in self.records] for name in names}

    def rows(self) -> list[dict[str, Any]]:
        return [asdict(r) for r in self.records]

    def summary(self) -> dict[str, float | int]:
        """Percentiles of compute time and jitter, over-runs and missing steps.

        The first step's period is left out of the period and jitter statistics: it runs from
        the rig's opening, not from a previous step.
        """
        n = len(self.records)
        out: dict[str, float | int] = {
            "steps": n,
            "nominal_period_s": self.nominal_period,
            "overruns": sum(r.overrun for r in self.records),
            "missing_steps": sum(r.missing for r in self.records),
        }
        # starved: no reading at all arrived (the device or the link fell behind), as opposed
        # to readings that all had the sensor out of range
        out["starved_steps"] = sum(r.readings == 0 for r in self.records)
        bad = sum(r.missing or r.overrun for r in self.records)
        out["bad_steps"] = bad
        out["bad_step_share"] = bad / n if n else 0.0
        if n == 0:
            return out
        compute = np.array([r.compute for r in self.records if math.isfinite(r.compute)])
        later = self.records[1:]
        period = np.array([r.period for r in later]) if later else np.array([math.nan])
        jitter = np.abs(np.array([r.jitter for r in later])) if later else np.array([math.nan])
        jitter = jitter[np.isfinite(jitter)]  # a stepped device's steps have none
        for name, values in (("compute", compute), ("abs_jitter", jitter)):
            if values.size == 0:
                values = np.array([math.nan])
            out[f"{name}_p50_s"] = float(np.percentile(values, 50))
            out[f"{name}_p99_s"] = float(np.percentile(values, 99))
            out[f"{name}_max_s"] = float(np.max(values))
        out["period_mean_s"] = float(np.mean(period))
        out["period_min_s"] = float(np.min(period))
        out["period_max_s"] = float(np.max(period))
        return out


class TimingRecorder:
    """Writes one rig session's timing into a run directory as it goes (module docstring).

    ``info``: called for the rig's identity and counters each time ``rig-STAMP.json`` is
    written. ``stamp``: the session's name (default: the local time, ``YYYYmmdd-HHMMSS``; a
    resumed run adds a session, never overwrites one)."""

    def __init__(self, target: Path, info: Any = None, stamp: str | None = None) -> None:
        import time

        self.target = Path(target)
        base = stamp or time.strftime("%Y%m%d-%H%M%S")
        stamp, n = base, 1
        while self._taken(stamp):
            n += 1
            stamp = f"{base}-{n}"
        self.stamp = stamp
        self.parts = self.target / f"timing-{stamp}.parts"
        self.info = info
        self.written = 0
        self._part = 0

    def _taken(self, stamp: str) -> bool:
        t = self.target
        return (t / f"rig-{stamp}.json").exists() or any(t.glob(f"timing-{stamp}.*"))

    @property
    def parquet(self) -> Path:
        return self.target / f"timing-{self.stamp}.parquet"

    @property
    def json_path(self) -> Path:
        return self.target / f"rig-{self.stamp}.json"

    @property
    def figure(self) -> Path:
        return self.target / "figures" / f"timing-{self.stamp}.png"

    def flush(self, log: TimingLog) -> None:
        """Write the steps since the last flush as the next part, and the summary so far."""
        from airsled.config import atomic_write_bytes

        new = log.records[self.written :]
        if new:
            self.parts.mkdir(parents=True, exist_ok=True)
            path = self.parts / f"part-{self._part:05d}.parquet"
            atomic_write_bytes(path, _parquet_bytes(_columns(new)))
            self._part += 1
            self.written += len(new)
        self._write_json(log, complete=False)

    def finish(self, log: TimingLog) -> Path:
        """The session's end: one parquet of all its steps, the JSON, the figure; the parts
        are removed. Returns the parquet's path."""
        import shutil

        from airsled.config import atomic_write_bytes

        atomic_write_bytes(self.parquet, _parquet_bytes(log.columns()))
        self._write_json(log, complete=True)
        plot_timing(log, self.figure)
        shutil.rmtree(self.parts, ignore_errors=True)
        return self.parquet

    def _write_json(self, log: TimingLog, complete: bool) -> None:

        from airsled.config import atomic_write_text

        doc = {
            "rig": self.info() if callable(self.info) else self.info,
            "timing": log.summary(),
            "complete": complete,
        }
        atomic_write_text(self.json_path, _dumps(doc))


def _json_default(value: Any) -> Any:
    return str(value)


def _finite(value: Any) -> Any:
    """NaN and infinities as null: strict JSON (a stepped device's steps have no jitter)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _dumps(doc: Any) -> str:
    import json

    return json.dumps(_finite(doc), indent=1, default=_json_default, allow_nan=False)


def _columns(records: list[StepTiming]) -> dict[str, list[Any]]:
    names = [f.name for f in fields(StepTiming)]
    return {name: [getattr(r, name) for r in records] for name in names}


def _parquet_bytes(columns: dict[str, list[Any]]) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(columns), sink)
    return sink.getvalue().to_pybytes()


def consolidate_parts(target: Path) -> list[Path]:
    """Turn the parts a killed session left in ``target`` (``timing-STAMP.parts/``) into its
    ``timing-STAMP.parquet`` and figure, and mark its ``rig-STAMP.json`` as what was kept.
    Returns the parquet files written."""
    import json
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    from airsled.config import atomic_write_bytes, atomic_write_text

    written = []
    for parts in sorted(Path(target).glob("timing-*.parts")):
        stamp = parts.name[len("timing-") : -len(".parts")]
        files = sorted(parts.glob("part-*.parquet"))
        tables = []
        for f in files:
            try:
                tables.append(pq.read_table(f))
            except (OSError, pa.ArrowInvalid):
                continue  # a part cut short by the kill: its steps are lost
        if tables:
            table = pa.concat_tables(tables)
            out = Path(target) / f"timing-{stamp}.parquet"
            sink = pa.BufferOutputStream()
            pq.write_table(table, sink)
            atomic_write_bytes(out, sink.getvalue().to_pybytes())
            written.append(out)
            log = TimingLog(math.nan)
            cols = table.to_pydict()
            log.records = [
                StepTiming(**dict(zip(cols, row, strict=True)))
                for row in zip(*cols.values(), strict=True)
            ]
            rig_json = Path(target) / f"rig-{stamp}.json"
            try:
                doc = json.loads(rig_json.read_text())
                log.nominal_period = float(doc["timing"]["nominal_period_s"])
            except (OSError, ValueError, KeyError, TypeError):
                doc = {"rig": None}
            doc["timing"] = log.summary()
            doc["complete"] = False
            doc["note"] = "the session was killed; the steps up to its last checkpoint were kept"
            atomic_write_text(rig_json, _dumps(doc))
            if math.isfinite(log.nominal_period):
                plot_timing(log, Path(target) / "figures" / f"timing-{stamp}.png")
        shutil.rmtree(parts, ignore_errors=True)
    return written


def run_quality(target: Path, max_share: float) -> dict[str, Any]:
    """The missing and over-run steps of every rig session of the run directory ``target``
    (its ``rig-*.json``) against ``max_share``; ``degraded`` is True above it."""
    import json

    steps = bad = missing = overruns = sessions = 0
    for path in sorted(Path(target).glob("rig-*.json")):
        try:
            t = json.loads(path.read_text())["timing"]
            n, m, o = int(t["steps"]), int(t["missing_steps"]), int(t["overruns"])
            b = int(t.get("bad_steps", m + o))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        sessions += 1
        steps, bad, missing, overruns = steps + n, bad + b, missing + m, overruns + o
    share = bad / steps if steps else 0.0
    return {
        "sessions": sessions,
        "steps": steps,
        "missing_steps": missing,
        "overruns": overruns,
        "bad_step_share": share,
        "max_bad_step_share": max_share,
        "degraded": share > max_share,
    }


def plot_timing(log: TimingLog, path: str | Path, title: str = "Control loop timing") -> Path:
    """Draw the loop's period, jitter histogram and compute time per step; save to ``path``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    recs = log.records
    steps = np.array([r.step for r in recs])
    period_ms = np.array([r.period for r in recs]) * 1e3
    jitter_ms = np.array([r.jitter for r in recs[1:]]) * 1e3
    jitter_ms = jitter_ms[np.isfinite(jitter_ms)]  # a stepped device has no deadline
    compute_ms = np.array([r.compute for r in recs]) * 1e3
    overrun = np.array([r.overrun for r in recs], dtype=bool)
    missing = np.array([r.missing for r in recs], dtype=bool)
    nominal_ms = log.nominal_period * 1e3

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), constrained_layout=True)
    ax = axes[0]
    ax.plot(steps, period_ms, lw=0.6, color="tab:blue", label="period")
    if nominal_ms > 0:
        ax.axhline(nominal_ms, color="k", lw=0.8, ls="--", label=f"nominal {nominal_ms:g} ms")
    if overrun.any():
        ax.plot(steps[overrun], period_ms[overrun], "rx", label="over-run")
    if missing.any():
        ax.plot(
            steps[missing],
            period_ms[missing],
            "o",
            mfc="none",
            color="tab:orange",
            label="no valid reading",
        )
    ax.set_xlabel("step")
    ax.set_ylabel("period (ms)")
    ax.legend(loc="upper right", fontsize="small")

    ax = axes[1]
    if jitter_ms.size:
        ax.hist(jitter_ms, bins=60, color="tab:blue")
        p99 = float(np.percentile(np.abs(jitter_ms), 99))
        ax.axvline(p99, color="r", lw=0.8, ls="--", label=f"|jitter| p99 {p99:.3f} ms")
        ax.axvline(-p99, color="r", lw=0.8, ls="--")
        ax.legend(loc="upper right", fontsize="small")
    else:
        ax.text(
            0.5, 0.5, "stepped device: no deadline, no jitter", ha="center", transform=ax.transAxes
        )
    ax.set_xlabel("jitter: period - nominal (ms)")
    ax.set_ylabel("steps")

    ax = axes[2]
    ax.plot(steps, compute_ms, lw=0.6, color="tab:green")
    finite = compute_ms[np.isfinite(compute_ms)]
    if finite.size:
        p99 = float(np.percentile(finite, 99))
        ax.axhline(p99, color="r", lw=0.8, ls="--", label=f"p99 {p99:.3f} ms")
        ax.legend(loc="upper right", fontsize="small")
    ax.set_xlabel("step")
    ax.set_ylabel("host compute (ms)")

    s = log.summary()
    fig.suptitle(f"{title}: {s['steps']} steps, {s['overruns']} over-runs")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
