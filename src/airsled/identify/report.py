"""What ``airsled identify`` shows and writes: the table of values, the residual figures, the
prediction figure and the JSON record.

Figures are drawn on bare :class:`matplotlib.figure.Figure` objects (the Agg canvas, as in
:mod:`airsled.experiments.figures`) and returned as PNG bytes, so that the command writes every
file only once all of them exist.
"""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from airsled.identify.estimate import LABEL, IdentifiedProfile
from airsled.identify.fit import physics_of
from airsled.params import RigProfile

__all__ = ["format_table", "prediction_figure", "report_json", "residual_figure"]

_DPI = 130


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, dpi=_DPI, format="png")
    return buf.getvalue()


def _fmt(value: float) -> str:
    if not math.isfinite(value):
        return "–"
    return f"{value:.4g}"


def format_table(result: IdentifiedProfile, truth: RigProfile | None = None) -> str:
    """The identified values: base, identified, 95 % interval, and the truth of a simulated run
    with the error in %."""
    head = ["value", "unit", "base", "identified", "95 % interval"]
    if truth is not None:
        head += ["truth", "error"]
    rows = [head]
    for e in result.estimates.values():
        interval = "held" if e.held else f"{_fmt(e.low)} … {_fmt(e.high)}"
        if e.name == "latency_steps" and not e.held:
            interval = e.note
        row = [e.field, e.unit, _fmt(e.base), _fmt(e.value), interval]
        if truth is not None:
            t = float(getattr(truth, e.field))
            err = "" if t == 0 else f"{100 * (e.value - t) / abs(t):+.1f} %"
            row += [_fmt(t), err]
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    notes = [
        f"  {LABEL.get(e.name, e.name)}: {e.note}"
        for e in result.estimates.values()
        if e.note and e.note not in ("held",) and e.name != "latency_steps"
    ]
    return "\n".join(lines + notes)


def residual_figure(result: IdentifiedProfile, episode: int | None = None) -> bytes:
    """Four panels: residuals against position, against the applied motor value, and over one
    episode (measured, predicted, and the model's true position of a simulated run)."""
    fit, w, s = result.fit, result.windows, result.structure
    resid_mm = 1e3 * fit.raw
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    axes = fig.subplots(2, 2)
    ax = axes[0, 0]
    ax.scatter(w.measured.ravel(), resid_mm.ravel(), s=2, alpha=0.3, color="tab:blue")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("measured position x (m)")
    ax.set_ylabel("measured − predicted (mm)")
    ax.set_title("Residuals along the track")
    ax = axes[0, 1]
    lat = result.fit.physics.latency if s.realistic else 0
    lead = w.actions.shape[1] - 1 - w.measured.shape[1]
    applied = w.actions[:, 1 - lat : 1 - lat + lead + w.measured.shape[1]][:, lead:]
    motors = sorted(set(applied.ravel().astype(int)))
    data = [resid_mm[applied == m] for m in motors]
    ax.boxplot(data, showfliers=False)
    ax.set_xticks(range(1, len(motors) + 1), [f"{m * s.motor_step:g}" for m in motors])
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("motor value applied in the step")
    ax.set_ylabel("measured − predicted (mm)")
    ax.set_title("Residuals by motor value (thrust curve)")
    e = episode if episode is not None else _busiest_episode(result)
    ep = result.episodes[e]
    ax = axes[1, 0]
    t = np.arange(len(ep)) * s.dt
    ax.plot(t, ep.x_next, ".", ms=2.5, color="0.5", label="measured")
    if ep.true_x_next is not None:
        ax.plot(t, ep.true_x_next, color="tab:green", lw=0.8, label="true (simulator)")
    first = True
    for i in np.flatnonzero(w.episode == e):
        steps = w.start[i] + lead + np.arange(w.measured.shape[1])
        pred = w.measured[i] - fit.raw[i]
        ax.plot(t[steps], pred, color="tab:red", lw=1.0, label="fit" if first else None)
        first = False
    ax.set_xlabel(f"time in episode {ep.episode} ({ep.kind or 'episode'}) (s)")
    ax.set_ylabel("position after the step (m)")
    ax.set_title("One episode: measured and fitted")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1, 1]
    sel = w.episode == e
    ax.plot(
        (w.start[sel, None] + lead + np.arange(w.measured.shape[1])).ravel() * s.dt,
        resid_mm[sel].ravel(),
        ".",
        ms=3,
        color="tab:blue",
    )
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("time in the episode (s)")
    ax.set_ylabel("measured − predicted (mm)")
    ax.set_title("Its residuals")
    fig.suptitle(
        f"airsled identify: residuals of the fit ({result.diagnostics['episodes']} episodes, "
        f"{result.diagnostics['measurements_fitted']} measurements)"
    )
    return _png(fig)


def _busiest_episode(result: IdentifiedProfile) -> int:
    """The episode whose measured positions span the most of the track."""
    spans = [float(np.ptp(ep.x_next)) for ep in result.episodes]
    return int(np.argmax(spans))


def prediction_figure(
    result: IdentifiedProfile,
    validation: dict[str, Any] | None,
    default: RigProfile,
    truth: RigProfile | None = None,
) -> bytes:
    """Two panels: the k-step-ahead RMS error on held-out episodes of the identified profile
    against the default (and base) profile's, and the net acceleration a(m) - G of each
    profile over the motor values, the identified one with its 95 % bootstrap band."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax_pred, ax_thrust = fig.subplots(1, 2)
    styles = {"identified": "tab:red", "default": "tab:blue", "base": "tab:purple"}
    if validation:
        for name in ("identified", "default", "base"):
            if name in validation:
                p = validation[name]
                ax_pred.plot(
                    p.horizons, 1e3 * p.rmse, "o-", color=styles[name], label=f"{name} profile"
                )
        ax_pred.set_title(f"Held-out prediction ({validation['folds']}-fold by episode)")
        ax_pred.legend(fontsize=8)
    else:
        ax_pred.text(0.5, 0.5, "no held-out episodes", ha="center", transform=ax_pred.transAxes)
    ax_pred.set_xlabel("steps ahead k (0.05 s each)")
    ax_pred.set_ylabel("RMS error of the measured x (mm)")
    motors = np.linspace(0.0, result.profile.motor_max, 101)

    boot = result.bootstrap_values
    if all(k in boot for k in ("thrust_a_max", "thrust_tau", "gravity")):
        a, t, g = boot["thrust_a_max"], boot["thrust_tau"], boot["gravity"]
        ok = np.isfinite(a) & np.isfinite(t) & np.isfinite(g)
        curves = a[ok, None] * (1.0 - np.exp(-motors[None, :] / t[ok, None])) - g[ok, None]
        lo, hi = np.percentile(curves, [2.5, 97.5], axis=0)
        ax_thrust.fill_between(motors, lo, hi, color="tab:red", alpha=0.25, lw=0)
    for name, profile, color in (
        ("identified", result.profile, "tab:red"),
        ("default", default, "tab:blue"),
        ("truth (the simulator's)", truth, "tab:green"),
    ):
        if profile is None:
            continue
        phys = physics_of(profile)
        curve = phys.thrust_a_max * (1.0 - np.exp(-motors / phys.thrust_tau)) - phys.gravity
        style = "-" if name == "identified" else "--"
        ax_thrust.plot(motors, curve, color=color, lw=1.2, ls=style, label=name)
    ax_thrust.axhline(0, color="k", lw=0.8)
    ax_thrust.set_xlabel("motor value m")
    ax_thrust.set_ylabel("a(m) − G (m/s²)")
    ax_thrust.set_title("Net acceleration off the ends (95 % bootstrap band)")
    ax_thrust.legend(fontsize=8)
    return _png(fig)


def report_json(
    result: IdentifiedProfile,
    validation: dict[str, Any] | None,
    truth: RigProfile | None,
    source: dict[str, Any],
) -> str:
    doc: dict[str, Any] = {"source": source, **result.to_dict()}
    if validation:
        doc["held_out_prediction"] = {
            k: (v.to_dict() if hasattr(v, "to_dict") else v) for k, v in validation.items()
        }
    if truth is not None:
        doc["truth"] = {e.field: float(getattr(truth, e.field)) for e in result.estimates.values()}
    return json.dumps(doc, indent=1, allow_nan=False, default=_default)


def _default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(type(v).__name__)
