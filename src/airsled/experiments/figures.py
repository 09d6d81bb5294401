"""The paper's figures from arrays and summaries: Fig. 3/5 (learning curves), Fig. 4 (action
selection), Fig. 6 (control test).

Every function draws on a bare :class:`matplotlib.figure.Figure` (the Agg canvas; pyplot and
its global backend are never touched, so importing this module changes nothing for a user's
interactive session), saves one PNG and returns its path. Inputs are what
:func:`airsled.metrics.summarise` returns or plain numpy arrays, so a figure can be redrawn
from ``metrics.json`` without rerunning anything. Names on the figures are the paper's
(:data:`airsled.metrics.ALGORITHM_LABELS`, :data:`~airsled.metrics.VARIANT_LABELS`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike

from airsled.io import make_folder, save_figure
from airsled.metrics import (
    ALGORITHM_LABELS,
    SETTLING_BAND,
    SIGMA_THRESHOLD,
    VARIANT_LABELS,
    settling_time,
    variant_label,
)
from airsled.params import ALGORITHMS, SELECTIONS, VARIANTS, RigProfile

__all__ = [
    "VARIANT_COLORS",
    "SELECTION_COLORS",
    "plot_learning_curves",
    "plot_selection",
    "plot_control_test",
]

#: One colour per variant, the same on every figure.
VARIANT_COLORS: dict[str, str] = {"base": "tab:blue", "offpac": "tab:orange", "er": "tab:green"}
SELECTION_COLORS: dict[str, str] = {"stochastic": "tab:purple", "deterministic": "tab:blue"}
_SELECTION_LABELS = {"stochastic": "stochastic", "deterministic": "deterministic (ε-greedy)"}
_START_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
_DPI = 130
_DASH = "–"

Summary = Mapping[str, Any]


def _order(keys: Any, known: tuple[str, ...]) -> list[str]:
    keys = list(keys)
    return [k for k in known if k in keys] + [k for k in keys if k not in known]


def _floats(values: Any) -> np.ndarray:
    """A list from ``metrics.json`` (None for nan) as a float array."""
    return np.array([math.nan if v is None else v for v in values], dtype=float)


def _save(fig: Figure, path: str | PathLike[str]) -> Path:
    """The figure as a PNG, written atomically (never through a symlink at ``path``)."""
    out = Path(path)
    make_folder(out.parent)
    return save_figure(fig, out, dpi=_DPI, format="png")


def _base_max(variants: Mapping[str, Summary]) -> float | None:
    if "base" in variants:
        return float(variants["base"]["max_avg_reward"])
    for s in variants.values():
        if s.get("base_max_avg_reward") is not None:
            return float(s["base_max_avg_reward"])
    return None


# --------------------------------------------------------------------------------------
# Fig. 3 (simulation) and Fig. 5 (rig)
# --------------------------------------------------------------------------------------
def plot_learning_curves(
    summaries_by_algo: Mapping[str, Mapping[str, Summary]],
    path: str | PathLike[str],
    *,
    title: str | None = None,
    band: str = "std",
    threshold: float | None = None,
) -> Path:
    """Learning curves per base algorithm, like the paper's Fig. 3 and Fig. 5.

    ``summaries_by_algo`` is :func:`airsled.metrics.summarise`'s ``{algorithm: {variant:
    summary}}`` (each summary needs ``mean``, ``std`` and, for ``band="ci"``, ``ci_low`` /
    ``ci_high``). One column per algorithm present, in the paper's order; in each, every
    variant present. Top row: mean test return over seeds with a shaded band (``"std"``: ±1
    std as in the paper; ``"ci"``: the bootstrap CI of the mean; ``"none"``) and the base's
    max avg. reward as a black dashed line (Fig. 5). Bottom row: std across seeds per test
    episode and the σ = ``threshold`` red dotted line (default: the summaries' own, else 4).
    x axis: test-episode index (0..25 for episodes 0, 4, ..., 100).
    """
    if band not in ("std", "ci", "none"):
        raise ValueError(f"band must be 'std', 'ci' or 'none', got {band!r}")
    algos = [a for a in _order(summaries_by_algo, ALGORITHMS) if summaries_by_algo[a]]
    if not algos:
        raise ValueError("plot_learning_curves needs at least one algorithm with a variant")
    ncols = len(algos)
    fig = Figure(figsize=(4.4 * ncols, 6.6), layout="constrained")
    axes = fig.subplots(2, ncols, squeeze=False, sharex=True, height_ratios=(3, 2))
    for col, algo in enumerate(algos):
        variants = summaries_by_algo[algo]
        top, bottom = axes[0, col], axes[1, col]
        sigma = threshold
        for var in _order(variants, VARIANTS):
            s = variants[var]
            mean, std = _floats(s["mean"]), _floats(s["std"])
            x = np.arange(mean.size)
            color = VARIANT_COLORS.get(var)
            label = VARIANT_LABELS.get(var, var)
            top.plot(x, mean, color=color, lw=1.8, label=label)
            if band == "std":
                top.fill_between(x, mean - std, mean + std, color=color, alpha=0.18, lw=0)
            elif band == "ci":
                lo, hi = _floats(s["ci_low"]), _floats(s["ci_high"])
                top.fill_between(x, lo, hi, color=color, alpha=0.18, lw=0)
            bottom.plot(x, std, color=color, lw=1.6, marker="o", ms=2.5, label=label)
            if sigma is None and s.get("threshold") is not None:
                sigma = float(s["threshold"])
        base_max = _base_max(variants)
        if base_max is not None:
            top.axhline(base_max, color="black", ls="--", lw=1.1, label="base max avg.")
        sigma = SIGMA_THRESHOLD if sigma is None else sigma
        bottom.axhline(sigma, color="red", ls=":", lw=1.4, label=f"σ = {sigma:g}")
        top.set_title(ALGORITHM_LABELS.get(algo, algo), fontsize=12)
        bottom.set_xlabel("Test episode")
        bottom.set_ylim(bottom=0)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=9)
        top.legend(loc="lower right", fontsize=8.5, framealpha=0.85)
    axes[0, 0].set_ylabel("Mean test return")
    axes[1, 0].set_ylabel("Std of test return")
    axes[1, 0].legend(loc="upper right", fontsize=8.5, framealpha=0.85)
    if title:
        fig.suptitle(title, fontsize=13)
    return _save(fig, path)


# --------------------------------------------------------------------------------------
# Fig. 4
# --------------------------------------------------------------------------------------
def plot_selection(
    returns_by_selection: Mapping[str, ArrayLike],
    path: str | PathLike[str],
    *,
    algorithm: str = "ppo",
    title: str | None = None,
) -> Path:
    """Stochastic against deterministic (ε-greedy) action selection, like the paper's Fig. 4.

    ``returns_by_selection`` maps a selection mode (``"stochastic"``, ``"deterministic"``; see
    :data:`airsled.params.SELECTIONS`) to test returns of shape (n_seeds, n_tests). Each mode
    is drawn as its mean over seeds with a band spanning min..max over seeds ("The shaded area
    includes all reward values earned by each random seed"). Missing modes are skipped.
    """
    modes = _order(returns_by_selection, SELECTIONS)
    if not modes:
        raise ValueError("plot_selection needs at least one selection mode")
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.subplots()
    algo = ALGORITHM_LABELS.get(algorithm, algorithm)
    for mode in modes:
        r = np.atleast_2d(np.asarray(returns_by_selection[mode], dtype=float))
        x = np.arange(r.shape[1])
        color = SELECTION_COLORS.get(mode)
        ax.plot(
            x,
            r.mean(axis=0),
            color=color,
            lw=1.8,
            label=f"{_SELECTION_LABELS.get(mode, mode)} {algo} ({len(r)} seeds)",
        )
        ax.fill_between(x, r.min(axis=0), r.max(axis=0), color=color, alpha=0.2, lw=0)
    ax.set_xlabel("Test episode")
    ax.set_ylabel("Test return (line: mean, band: min–max over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=9)
    ax.set_title(title or f"Action selection: {algo}", fontsize=12)
    return _save(fig, path)


# --------------------------------------------------------------------------------------
# Fig. 6
# --------------------------------------------------------------------------------------
def _panel_title(key: Any) -> str:
    if isinstance(key, tuple) and len(key) == 2:
        return variant_label(*key)
    return str(key)


def _start_label(key: str) -> str:
    return key.replace("x0=", "x₀ = ") + (" m" if key.startswith("x0=") else "")


def _fmt_settle(t: float | None) -> str:
    return _DASH if t is None else f"{t:.2f} s"


def _control_panel(
    ax: Axes,
    starts: Mapping[str, Mapping[str, Any]],
    *,
    target: float,
    dt: float,
    band: float,
    track_length: float,
    colors: Mapping[str, str],
) -> None:
    ax.axhline(target, color="red", ls="--", lw=1.1)
    for edge in (1.0 - band, 1.0 + band):
        ax.axhline(target * edge, color="black", ls=":", lw=1.0)
    lines = []
    combined = 0.0
    for start, run in starts.items():
        x = np.asarray(run["x"], dtype=float)
        t = np.arange(x.size) * dt
        ax.plot(t, x, color=colors[start], lw=1.5, label=_start_label(start))
        settle = run.get("settling_time", settling_time(x, target, dt, band))
        reward = run.get("reward")
        if reward is not None:
            combined += float(reward)
        r_text = _DASH if reward is None else f"{float(reward):.2f}"
        lines.append(f"{_start_label(start)}: r = {r_text}, settles {_fmt_settle(settle)}")
    if len(starts) > 1:
        lines.append(f"combined r = {combined:.2f}")
    ax.text(
        0.98,
        0.03,
        "\n".join(lines),
        transform=ax.transAxes,
        ha="right",
        va="bottom",
        fontsize=8,
        bbox={"boxstyle": "round", "fc": "white", "ec": "0.7", "alpha": 0.9},
    )
    ax.set_ylim(0.0, track_length)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=9)


def plot_control_test(
    trajectories: Mapping[Any, Mapping[str, Mapping[str, Any]]],
    path: str | PathLike[str],
    *,
    target: float | None = None,
    dt: float | None = None,
    band: float = SETTLING_BAND,
    title: str | None = None,
    ncols: int = 3,
) -> Path:
    """Control test of each variant's best policy, like the paper's Fig. 6.

    ``trajectories`` maps a panel label (a string, or an ``(algorithm, variant)`` pair shown
    with the paper's name) to ``{"x0=0.2": {"x": positions, "reward": float, "settling_time":
    float | None}, "x0=1.0": {...}}``; ``x[k]`` is the position at time ``k * dt`` (20 s =
    400 steps, paper §5). A missing ``settling_time`` is computed with
    :func:`airsled.metrics.settling_time`; a missing start is simply not drawn. Each panel has
    the target (red dashed), the ±``band`` lines (black dotted) and, bottom right, each start's
    reward and settling time and their combined reward. ``target``, ``dt`` and the y range
    default to :class:`airsled.params.RigProfile`.
    """
    if not trajectories:
        raise ValueError("plot_control_test needs at least one variant")
    rig = RigProfile()
    target = rig.target if target is None else target
    dt = rig.dt if dt is None else dt
    n = len(trajectories)
    start_keys = list(dict.fromkeys(k for starts in trajectories.values() for k in starts))
    colors = {k: _START_COLORS[i % len(_START_COLORS)] for i, k in enumerate(start_keys)}
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(4.4 * ncols, 3.1 * nrows + 0.4), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    for ax, (key, starts) in zip(axes.flat, trajectories.items(), strict=False):
        _control_panel(
            ax,
            starts,
            target=target,
            dt=dt,
            band=band,
            track_length=rig.track_length,
            colors=colors,
        )
        ax.set_title(_panel_title(key), fontsize=11)
    for ax in axes[:, 0]:
        ax.set_ylabel("Position x (m)")
    for col in range(ncols):
        # the lowest drawn panel of each column carries the time axis
        rows_used = [r for r in range(nrows) if r * ncols + col < n]
        lowest = axes[rows_used[-1], col]
        lowest.set_xlabel("Time (s)")
        lowest.xaxis.set_tick_params(labelbottom=True)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    # one legend for all panels: every start, in the colour it has everywhere
    handles = [Line2D([], [], color=c, lw=1.5, label=_start_label(k)) for k, c in colors.items()]
    axes.flat[0].legend(handles=handles, loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=13)
    return _save(fig, path)
