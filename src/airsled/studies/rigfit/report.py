"""The outputs of ``airsled rig-fit``: tables, ``fit.json``, figures, the fitted profile and
``RIGFIT.md`` (the study itself is :mod:`airsled.studies.rigfit.study`)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from airsled import __version__
from airsled.config import save_profile
from airsled.io import atomic_write_text, save_figure
from airsled.metrics import variant_label
from airsled.params import ALGORITHMS, VARIANTS
from airsled.studies.options import PAPER_EPISODES
from airsled.studies.rigfit.fit import PAPER_SEEDS, Point, rmse
from airsled.studies.rigfit.study import (
    DEFAULT_FIT_SEEDS,
    DEFAULT_SEEDS,
    LABEL,
    MARKER,
    PROFILE_NAME,
    Study,
)

KEYS = [(a, v) for a in ALGORITHMS for v in VARIANTS]
LABELS = [variant_label(a, v) for a, v in KEYS]
_DPI = 100


def _csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([_cell(v) for v in row])
    atomic_write_text(path, buf.getvalue())


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(v) else round(float(v), 4)
    return v


def _summary(study: Study) -> dict[str, Any]:
    """The headline numbers of the fit."""
    best = study.result.best.stats
    resid = best.expected - study.paper
    default_resid = study.default.expected - study.paper
    floor = float(np.sqrt(np.mean(best.spread**2)))
    from scipy.stats import spearmanr

    rho = spearmanr(best.expected, study.paper).statistic
    rho_default = spearmanr(study.default.expected, study.paper).statistic
    return {
        "rmse_default": rmse(study.default.expected, study.paper),
        "rmse_fitted": study.result.best.objective,
        "seed_noise_rmse": floor,
        "bias_default": float(default_resid.mean()),
        "bias_fitted": float(resid.mean()),
        "pattern_rmse_fitted": float(np.sqrt(np.mean((resid - resid.mean()) ** 2))),
        "spearman_fitted": float(rho),
        "spearman_default": float(rho_default),
    }


def _stats_json(stats: Any) -> dict[str, Any]:
    return {
        "expected_5seed_max_avg": [round(float(x), 4) for x in stats.expected],
        "spread_5seed_max_avg": [round(float(x), 4) for x in stats.spread],
        "full_max_avg": [round(float(x), 4) for x in stats.full],
        "ttbm_5seed_median": [float(x) for x in stats.ttbm],
        "n_seeds": stats.n_seeds,
    }


def _point_json(p: Point) -> dict[str, Any]:
    return {
        "values": p.values,
        "stage": p.stage,
        "n_seeds": p.n_seeds,
        "rmse": round(p.objective, 4),
        **_stats_json(p.stats),
    }


def write_outputs(study: Study, root: Path) -> None:
    """Tables, fit.json, figures, the fitted profile and the marker, into ``root``."""
    (root / "tables").mkdir()
    (root / "figures").mkdir()
    res = study.result
    # the profile -----------------------------------------------------------------
    save_profile(
        res.profile,
        root / PROFILE_NAME,
        source=f"{LABEL}: `{study.command}` (airsled {__version__}); fitted "
        f"{', '.join(f'{k} = {v:g}' for k, v in res.best.values.items())} to the paper's "
        f"Table 2 max avg. rewards, RMSE {res.best.objective:.2f} (docs/rig-fit.md)",
    )
    # tables ------------------------------------------------------------------------
    sens_rows = []
    for s in study.sensitivity:
        for i, label in enumerate([*LABELS, "mean of nine"]):
            sens_rows.append([s.name, s.default, s.value, label, s.delta[i], s.low[i], s.high[i]])
    _csv(
        root / "tables" / "sensitivity.csv",
        ["parameter", "default", "value", "variant", "delta_max_avg", "ci_low", "ci_high"],
        sens_rows,
    )
    names = list(res.grid_names)
    _csv(
        root / "tables" / "fit_grid.csv",
        [*names, "n_seeds", "rmse", *[f"max_avg {lab}" for lab in LABELS]],
        [
            [*(p.values[n] for n in names), p.n_seeds, p.objective, *p.stats.expected]
            for p in res.grid
        ],
    )
    best = res.best.stats
    _csv(
        root / "tables" / "table2.csv",
        [
            "variant",
            "paper_max_avg",
            "default_max_avg",
            "fitted_max_avg",
            "residual",
            "spread_5seed",
            "paper_ttbm",
            "default_ttbm",
            "fitted_ttbm",
            "fitted_full_max_avg",
            "surface_max_avg",
        ],
        [
            [
                LABELS[i],
                study.paper[i],
                study.default.expected[i],
                best.expected[i],
                best.expected[i] - study.paper[i],
                best.spread[i],
                study.paper_ttbm[i],
                study.default.ttbm[i],
                best.ttbm[i],
                best.full[i],
                res.predicted[i],
            ]
            for i in range(9)
        ],
    )
    doc = {
        "label": LABEL,
        "command": study.command,
        "airsled_version": __version__,
        "readings": study.setting.readings,
        "paper_max_avg": list(map(float, study.paper)),
        "variants": LABELS,
        "default": _stats_json(study.default),
        "sensitivity": [
            {
                "parameter": s.name,
                "default": s.default,
                "value": s.value,
                "delta": [round(float(x), 4) for x in s.delta],
                "ci_low": [round(float(x), 4) for x in s.low],
                "ci_high": [round(float(x), 4) for x in s.high],
                **_stats_json(s.stats),
            }
            for s in study.sensitivity
        ],
        "grid": [_point_json(p) for p in res.grid],
        "fit": {
            **_point_json(res.confirm),
            "surface_max_avg": [round(float(x), 4) for x in res.predicted],
            "surface_rmse": round(res.predicted_objective, 4),
            "surface_degree": res.degree,
            "surface_rms_about_grid": round(res.surface_rms, 4),
            "intervals_95": res.intervals,
            "integer_shares": {k: {str(v): w for v, w in d.items()} for k, d in res.shares.items()},
            "n_bootstrap": res.n_boot,
        },
        "summary": _summary(study),
    }
    atomic_write_text(root / "fit.json", json.dumps(doc, indent=1))
    _figures(study, root / "figures")
    o = study.options
    marker = {
        "airsled_version": __version__,
        "command": study.command,
        "label": LABEL,
        "options": {
            "quick": o.quick,
            "seeds": len(o.run_seeds),
            "fit_seeds": len(o.grid_seeds),
            "episodes": o.n_episodes,
            "jobs": o.n_jobs,
            "rig_profile": str(o.rig_profile) if o.rig_profile else "",
            "sets": [f"{k}={v}" for k, v in o.settings],
            "fit": list(o.fit),
        },
        "fitted": res.best.values,
        "timings_s": {k: round(v, 2) for k, v in study.timings.items()},
    }
    atomic_write_text(root / MARKER, tomli_w.dumps(marker))


# --------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------
def _figures(study: Study, folder: Path) -> None:
    from matplotlib.figure import Figure

    if study.sensitivity:
        fig = Figure(figsize=(8, 0.45 * len(study.sensitivity) + 1.6), layout="constrained")
        ax = fig.add_subplot()
        y = np.arange(len(study.sensitivity))[::-1]
        for yi, s in zip(y, study.sensitivity, strict=True):
            ax.barh(yi, s.delta[-1], color="tab:blue" if s.delta[-1] >= 0 else "tab:red")
            ax.errorbar(
                s.delta[-1],
                yi,
                xerr=[[max(0.0, s.delta[-1] - s.low[-1])], [max(0.0, s.high[-1] - s.delta[-1])]],
                color="k",
                capsize=3,
            )
            ax.scatter(s.delta[:9], np.full(9, yi), s=10, color="0.3", zorder=3)
        ax.set_yticks(y, [f"{s.name} = {s.value} (default {s.default})" for s in study.sensitivity])
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlabel(
            "Δ expected 5-seed max avg. reward from the default profile\n"
            "(bar: mean of the nine variants with its 95 % CI; dots: each variant)",
            fontsize=8,
        )
        ax.set_title("Sensitivity of Table 2 to the realistic model's assumed values", fontsize=10)
        save_figure(fig, folder / "sensitivity.png", dpi=_DPI)

    res = study.result
    best = res.best.stats
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(1, 3, width_ratios=[1, 1.2, 1])
    lo = min(study.paper.min(), study.default.expected.min(), best.expected.min()) - 3
    ax1.plot([lo, 0], [lo, 0], color="0.5", lw=0.8, ls="--")
    ax1.errorbar(
        study.paper,
        study.default.expected,
        yerr=study.default.spread,
        fmt="o",
        color="0.6",
        label="default profile",
    )
    ax1.errorbar(
        study.paper, best.expected, yerr=best.spread, fmt="o", color="tab:red", label="fitted"
    )
    ax1.set_xlabel("paper's max avg. reward (Table 2)")
    ax1.set_ylabel("model's expected 5-seed max avg. reward")
    ax1.set_title("Table 2: model vs paper (bars: ±1 5-seed spread)", fontsize=9)
    ax1.legend(fontsize=8)
    x = np.arange(9)
    ax2.bar(x - 0.2, study.default.expected - study.paper, 0.4, color="0.6", label="default")
    ax2.bar(x + 0.2, best.expected - study.paper, 0.4, color="tab:red", label="fitted")
    ax2.errorbar(x + 0.2, best.expected - study.paper, yerr=best.spread, fmt="none", color="k")
    ax2.axhline(0, color="k", lw=0.8)
    ax2.set_xticks(x, LABELS, rotation=60, ha="right", fontsize=7)
    ax2.set_ylabel("residual: model − paper")
    ax2.set_title(f"Residuals ({LABEL.lower()})", fontsize=8)
    ax2.legend(fontsize=8)
    _grid_panel(ax3, res)
    save_figure(fig, folder / "fit.png", dpi=_DPI)


def _grid_panel(ax: Any, res: Any) -> None:
    names = list(res.grid_names)
    cont = [n for n in names if len({p.values[n] for p in res.grid}) > 1]
    if len(cont) >= 2:
        a, b = cont[0], cont[1]
        xs = sorted({p.values[a] for p in res.grid})
        ys = sorted({p.values[b] for p in res.grid})
        z = np.full((len(ys), len(xs)), np.inf)
        for p in res.grid:  # the best over every other parameter
            i, j = ys.index(p.values[b]), xs.index(p.values[a])
            z[i, j] = min(z[i, j], p.objective)
        im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis_r")
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.figure.colorbar(im, ax=ax, label="RMSE to the paper (min over the rest)")
        bx = np.interp(res.best.values[a], xs, range(len(xs)))
        by = np.interp(res.best.values[b], ys, range(len(ys)))
        ax.plot(bx, by, "*", color="tab:red", ms=12)
        ax.set_title("Grid RMSE to the paper (star: the fit)", fontsize=9)
    elif cont:
        a = cont[0]
        xs = sorted({p.values[a] for p in res.grid})
        ys = [min(p.objective for p in res.grid if p.values[a] == v) for v in xs]
        ax.plot(xs, ys, "o-")
        ax.plot(res.best.values[a], res.best.objective, "*", color="tab:red", ms=12)
        ax.set_xlabel(a)
        ax.set_ylabel("RMSE to the paper")
        ax.set_title("Grid RMSE (star: the model at the fit)", fontsize=9)
    else:
        ax.axis("off")


# --------------------------------------------------------------------------------------
# RIGFIT.md
# --------------------------------------------------------------------------------------
def _f(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float | np.floating) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


def _ttbm(x: Any, n_tests: float) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    return "–" if x >= n_tests else f"{x:g}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _grid_text(res: Any) -> str:
    parts = []
    for n in res.grid_names:
        values = sorted({p.values[n] for p in res.grid})
        parts.append(f"`{n}` ∈ {{{', '.join(f'{v:g}' for v in values)}}}")
    return " × ".join(parts)


def _range(res: Any, name: str) -> tuple[float, float]:
    values = [p.values[name] for p in res.grid]
    return min(values), max(values)


def write_report(study: Study, root: Path) -> None:
    atomic_write_text(root / "RIGFIT.md", render(study))


def render(study: Study) -> str:
    o = study.options
    res = study.result
    best = res.best
    s = _summary(study)
    n_tests = study.default_returns.shape[2]
    setting = study.setting
    lines = [
        "# The `realistic` model against the paper's rig (`airsled rig-fit`)",
        "",
        f"**The fitted values below are {LABEL}.** They are the values of the model's "
        "unmeasured parameters that bring its rig study closest to the paper's Table 2; a "
        "calibration on a physical rig (`airsled calibrate`) measures, this does not.",
        "",
        f"Command: `{study.command}` (airsled {__version__}); wall time {study.wall_s:.0f} s, "
        f"{study.runs} runs of {o.n_episodes} episodes; one "
        f"evaluation of the rig study ({9 * len(o.run_seeds)} runs, {len(o.run_seeds)} seeds) took "
        f"{study.eval_seconds:.1f} s.",
    ]
    if o.reduced:
        lines += [
            "",
            f"**Reduced run** ({'--quick: ' if o.quick else ''}{len(o.run_seeds)} seeds, "
            f"{len(o.grid_seeds)} per grid point, {o.n_episodes} episodes per run; the full study "
            f"has {DEFAULT_SEEDS}, {DEFAULT_FIT_SEEDS} and {PAPER_EPISODES}): not for conclusions.",
        ]
    lines += [
        "",
        "## Setting",
        "",
        f"- The rig study of `airsled reproduce`: the nine variants, deterministic ε-greedy "
        f"selection, α = {setting.agent.alpha:g} (α_rig), {o.n_episodes} episodes, "
        f"`realistic` model, base profile "
        + (f"`{o.rig_profile}`" if o.rig_profile else "the built-in defaults")
        + ".",
        "- Readings given with `--set`: "
        + (
            ", ".join(f"`{k} = {v!r}`" for k, v in setting.readings.items())
            if setting.readings
            else "none (today's defaults)"
        )
        + ".",
        f"- Table 2's max avg. reward is the maximum over test episodes of a mean over "
        f"{PAPER_SEEDS} seeds. The model's value is the same statistic averaged over "
        f"{PAPER_SEEDS}-seed subsets of its seeds (*expected 5-seed max avg.*); the spread "
        f"of that statistic over subsets is the seed noise a {PAPER_SEEDS}-seed Table 2 has "
        "by chance. Every profile runs on the same seeds (common random numbers).",
        "",
        "## Sensitivity: one assumed value at a time",
        "",
    ]
    if study.sensitivity:
        lines += [
            f"{len(o.run_seeds)} seeds per variant; Δ = change of the expected 5-seed max avg. "
            "reward from the default profile (positive = better, nearer the paper); 95 % CI from a "
            "paired bootstrap over seeds. *Variants moved* counts the variants whose own CI "
            "excludes 0.",
            "",
            "![sensitivity](figures/sensitivity.png)",
            "",
        ]
        rows = []
        for sv in study.sensitivity:
            moved = int(np.sum((sv.low[:9] > 0) | (sv.high[:9] < 0)))
            rows.append(
                [
                    f"`{sv.name}`",
                    str(sv.default),
                    str(sv.value),
                    f"{sv.delta[-1]:+.2f} [{sv.low[-1]:+.2f}, {sv.high[-1]:+.2f}]",
                    f"{sv.delta[:9].min():+.1f} … {sv.delta[:9].max():+.1f}",
                    f"{moved} / 9",
                    _f(rmse(sv.stats.expected, study.paper)),
                ]
            )
        lines += _table(
            [
                "parameter",
                "default",
                "value",
                "Δ mean of nine [95 % CI]",
                "Δ per variant",
                "variants moved",
                "RMSE to paper",
            ],
            rows,
        )
        lines += [
            "",
            f"Default profile: RMSE to the paper {s['rmse_default']:.2f}, mean residual "
            f"{s['bias_default']:+.2f}.",
        ]
    else:
        lines += ["Not run (`--no-sensitivity`)."]
    if study.skipped:
        lines += [
            "",
            "Not in this profile or without effect under its readings, so not varied: "
            + ", ".join(f"`{n}`" for n in study.skipped)
            + ".",
        ]
    # the fit -----------------------------------------------------------------------
    names = list(res.grid_names)
    lines += [
        "",
        f"## The fit ({LABEL})",
        "",
        "Objective: RMSE over the nine variants of (model's expected 5-seed max avg. reward − "
        f"paper's). 1. The grid {_grid_text(res)} ({len(res.grid)} points, {len(o.grid_seeds)} "
        "seeds each, the same seeds everywhere). 2. A response surface: each variant's value "
        f"as a polynomial of degree {res.degree} in "
        + (", ".join(f"`{n}`" for n in res.continuous) or "nothing continuous")
        + " (scaled to the grid's range), one per value of the integer parameters, fitted by "
        "least squares to the grid; it smooths the seed noise, which a point-by-point search "
        "would chase (a changed parameter changes every trajectory, so common random numbers "
        f"do not make the objective smooth). The grid's values scatter about it by "
        f"{res.surface_rms:.2f} (RMS). 3. The fit: the surface's minimum of the RMSE inside "
        f"the grid's range. 4. Its uncertainty: steps 2-3 on the grid's seeds resampled with "
        f"replacement ({res.n_boot} times). 5. The model run at the fitted values on "
        f"{len(o.run_seeds)} seeds: the residuals below are this run's, not the surface's.",
        "",
        "![fit](figures/fit.png)",
        "",
        "**Fitted values** (" + LABEL + "):",
        "",
    ]
    rows = []
    for n in names:
        lo, hi = _range(res, n)
        if n in res.intervals:
            spread = "{:g} – {:g}".format(*res.intervals[n])
        else:
            spread = ", ".join(f"{v:g}: {100 * w:.0f} %" for v, w in res.shares[n].items())
        rows.append(
            [
                f"`{n}`",
                f"{getattr(setting.profile, n):g}",
                f"{best.values[n]:g}",
                spread,
                f"{lo:g} – {hi:g}",
                "yes" if best.values[n] in (lo, hi) else "no",
            ]
        )
    lines += _table(
        [
            "parameter",
            "default",
            "fitted",
            "95 % bootstrap interval (integers: share of resamples)",
            "grid range",
            "at the range's edge",
        ],
        rows,
    )
    lines += [
        "",
        f"RMSE to the paper: the model at the fit {s['rmse_fitted']:.2f} (the surface "
        f"predicted {res.predicted_objective:.2f}; default profile {s['rmse_default']:.2f}); "
        f"the seed noise alone would give {s['seed_noise_rmse']:.2f} (root mean square of the "
        f"5-seed spread). Mean residual (level) {s['bias_fitted']:+.2f}, pattern RMSE after "
        f"removing it {s['pattern_rmse_fitted']:.2f}; Spearman rank correlation of the nine "
        f"with the paper's {s['spearman_fitted']:+.2f} (default {s['spearman_default']:+.2f}).",
        "",
        "### Table 2: paper, default and fitted model",
        "",
        "Max avg. reward: the model's expected 5-seed value ± its 5-seed spread; TTBM: the "
        "median over 5-seed subsets (test-episode index, – = never).",
        "",
    ]
    rows = []
    bs = best.stats
    for i in range(9):
        z = (bs.expected[i] - study.paper[i]) / bs.spread[i] if bs.spread[i] > 0 else math.nan
        rows.append(
            [
                LABELS[i],
                _f(study.paper[i]),
                f"{_f(study.default.expected[i])} ± {_f(study.default.spread[i])}",
                f"{_f(bs.expected[i])} ± {_f(bs.spread[i])}",
                f"{bs.expected[i] - study.paper[i]:+.2f}",
                _f(z, 1),
                _ttbm(study.paper_ttbm[i], math.inf),
                _ttbm(study.default.ttbm[i], n_tests),
                _ttbm(bs.ttbm[i], n_tests),
            ]
        )
    lines += _table(
        [
            "Algorithm",
            "paper",
            "default",
            "fitted",
            "residual",
            "residual / spread",
            "TTBM paper",
            "default",
            "fitted",
        ],
        rows,
    )
    # identifiability ---------------------------------------------------------------
    top = sorted(res.grid, key=lambda p: p.objective)[:8]
    lines += [
        "",
        "### Identifiability and seed noise",
        "",
        f"The bootstrap intervals above say how well the {len(o.grid_seeds)}-seed grid pins each "
        "value down. The grid's best points, each at its own seeds (a single point's RMSE "
        "carries its seed noise, which the surface averages out):",
        "",
    ]
    lines += _table(
        [*(f"`{n}`" for n in names), "RMSE"],
        [[*(f"{p.values[n]:g}" for n in names), _f(p.objective)] for p in top],
    )
    lines += [
        "",
        "A parameter is pinned down only where the RMSE rises clearly away from its fitted "
        "value by more than the seed noise; `tables/fit_grid.csv` has every grid point.",
        "",
        "## Files",
        "",
        f"- `{PROFILE_NAME}`: the fitted rig profile (`airsled train --rig-profile "
        f"{PROFILE_NAME} --model realistic`, `airsled reproduce --rig-profile {PROFILE_NAME}`).",
        "- `tables/sensitivity.csv`, `tables/fit_grid.csv`, "
        "`tables/table2.csv`, `fit.json`: every number above.",
        "- `figures/sensitivity.png`, `figures/fit.png`.",
        "",
        "## Timing",
        "",
    ]
    lines += _table(
        ["stage", "s"],
        [[k, f"{v:.1f}"] for k, v in study.timings.items()] + [["total", f"{study.wall_s:.1f}"]],
    )
    return "\n".join(lines) + "\n"
