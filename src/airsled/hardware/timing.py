"""Timing of the host's control loop on a physical rig: one record per step, summary, figure.

A step of :class:`~airsled.hardware.serial_rig.SerialRig` is: the learner computes an action
(*compute*: from the previous step's return to this call), the rig sends it, sleeps and spins
until the step's deadline (*wait*), then takes the readings. The *period* is the time between
two consecutive readings-taken instants; *jitter* is period minus the nominal period. An
*over-run* is a step called after its deadline had already passed (compute + send took longer
than the period): the schedule is then re-anchored at that instant, never caught up in a burst.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["StepTiming", "TimingLog", "plot_timing"]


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

    def append(self, record: StepTiming) -> None:
        self.records.append(record)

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
        if n == 0:
            return out
        compute = np.array([r.compute for r in self.records if math.isfinite(r.compute)])
        later = self.records[1:]
        period = np.array([r.period for r in later]) if later else np.array([math.nan])
        jitter = np.abs(np.array([r.jitter for r in later])) if later else np.array([math.nan])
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
    compute_ms = np.array([r.compute for r in recs]) * 1e3
    overrun = np.array([r.overrun for r in recs], dtype=bool)
    missing = np.array([r.missing for r in recs], dtype=bool)
    nominal_ms = log.nominal_period * 1e3

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), constrained_layout=True)
    ax = axes[0]
    ax.plot(steps, period_ms, lw=0.6, color="tab:blue", label="period")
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
