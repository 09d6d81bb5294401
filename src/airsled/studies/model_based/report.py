"""The model-based study's report: STUDY.md, study.json, runs.csv, runs.jsonl and the learning
curves figure (docs/model_based.md). Everything here is a function of the study's records
(:func:`airsled.studies.model_based.study.run_one`), so the report can be redrawn from
``runs.jsonl`` without rerunning anything."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from airsled.studies.model_based.study import (
    MODEL_FREE,
    WITHIN,
    Case,
    at_episode,
)

__all__ = ["LABELS", "plot_curves", "write_report", "write_runs"]

#: the names on the tables and the figure (the paper's, docs/model_based.md's)
LABELS = {
    "a2c-plan": "*plan* (A2C)",
    "a2c-dyna": "*Dyna* (A2C)",
    "pid-on-plan": "PID tuned on *plan*'s last model",
    "lqr-on-plan": "LQR on *plan*'s last model",
    **{
        f"{algo}-{variant}": f"{name} {vname}"
        for algo, name in (("a2c", "A2C"), ("a2c-lambda", "A2C(λ)"), ("ppo", "PPO"))
        for variant, vname in (("base", "base"), ("offpac", "Off-PAC"), ("er", "ER"))
    },
}
_MODEL_FREE_KEYS = [f"{a}-{v}" for a, v in MODEL_FREE]
_ALGO_COLORS = {"a2c": "tab:blue", "a2c-lambda": "tab:orange", "ppo": "tab:green"}
_VARIANT_STYLES = {"base": "-", "offpac": ":", "er": "--"}
_TITLES = {
    "ideal": "ideal model (Table 1's settings)",
    "realistic": "realistic model (model-free: the rig study's settings)",
    "ripple": "ideal model + the track's ripple (a force no profile has)",
}
CSV_COLUMNS = (
    "case", "algo", "variant", "seed", "episodes", "selection", "alpha", "final", "reached",
    "pid", "lqr", "fit_s_median", "wall_s", "cpu_s",
)  # fmt: skip


def _num(v: float | None, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}g}" if abs(v) >= 10 else f"{v:.3f}"


def _label(key: str) -> str:
    return LABELS.get(key, key)


# --------------------------------------------------------------------------------------
# Files of every run
# --------------------------------------------------------------------------------------
def write_runs(out: Path, results: Sequence[Mapping[str, Any]]) -> None:
    """``runs.jsonl`` (every record, its learning curve included) and ``runs.csv`` (one row per
    run: its last control test, when it reached WITHIN × the ceiling, PID and LQR)."""
    from airsled.io import atomic_write_text

    lines = "".join(json.dumps(r, sort_keys=True) + "\n" for r in results)
    atomic_write_text(out / "runs.jsonl", lines)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in results:
        fits = [s for s in r.get("fit_s", ()) if math.isfinite(s)]
        fit = sorted(fits)[len(fits) // 2] if fits else None
        row = {**r, "fit_s_median": fit}
        w.writerow(["" if row.get(c) is None else row.get(c) for c in CSV_COLUMNS])
    atomic_write_text(out / "runs.csv", buf.getvalue())


# --------------------------------------------------------------------------------------
# The figure
# --------------------------------------------------------------------------------------
def plot_curves(
    summary: Mapping[str, Mapping[str, Any]], cases: Mapping[str, Case], path: Path
) -> Path:
    """The learning curves: per case one panel, per variant the median control test (§5,
    Fig. 6) over training seeds at every control test, with its 95 % bootstrap CI as a band;
    the WITHIN × ceiling line dashed. The y axis is symmetric-log (the rewards span −5 to −300).
    """
    from matplotlib.figure import Figure

    from airsled.io import make_folder, save_figure

    names = [c for c in cases if c in summary]
    fig = Figure(figsize=(5.2 * len(names), 5.6), layout="constrained")
    axes = fig.subplots(1, len(names), squeeze=False, sharey=True)[0]
    for ax, name in zip(axes, names, strict=True):
        rows = summary[name]
        keys = [k for k in ("a2c-plan", "a2c-dyna") if k in rows]
        keys += [k for k in _MODEL_FREE_KEYS if k in rows]
        for key in keys:
            c = rows[key]["curve"]
            if key == "a2c-plan":
                color, style, width = "black", "-", 2.2
            elif key == "a2c-dyna":
                color, style, width = "tab:red", "-", 2.0
            else:
                algo, _, variant = key.rpartition("-")
                color, style, width = _ALGO_COLORS[algo], _VARIANT_STYLES[variant], 1.3
            label = _label(key).replace("*", "")
            ax.plot(c["episodes"], c["median"], color=color, ls=style, lw=width, label=label)
            ax.fill_between(c["episodes"], c["low"], c["high"], color=color, alpha=0.12, lw=0)
        case = cases[name]
        ax.axhline(WITHIN * case.ceiling, color="gray", ls="--", lw=1.0,
                   label=f"{WITHIN} × the panel's ceiling")  # fmt: skip
        ax.set_yscale("symlog", linthresh=10.0)
        ax.set_title(_TITLES.get(name, name), fontsize=10.5)
        ax.set_xlabel("Episodes run")
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=9)
    axes[0].set_ylabel("Control test, median over seeds (combined reward)")
    fullest = max(axes, key=lambda ax: len(ax.get_legend_handles_labels()[1]))
    handles, labels = fullest.get_legend_handles_labels()  # every variant of any panel
    fig.legend(handles, labels, loc="outside lower center", fontsize=8, ncol=7, frameon=False)
    make_folder(path.parent)
    return save_figure(fig, path, dpi=130, format="png")


# --------------------------------------------------------------------------------------
# STUDY.md
# --------------------------------------------------------------------------------------
def _reached(row: Mapping[str, Any]) -> str:
    if "reached" not in row:
        return ""
    if not row["reached"]:
        return f"0 of {row['n']}"
    return f"{row['reached']} of {row['n']}; {row['reached_median_episodes']:g}"


def _ci(row: Mapping[str, Any], bold: bool = False) -> str:
    m = _num(row["median"])
    m = f"**{m}**" if bold else m
    return f"{m} [{_num(row['low'])}, {_num(row['high'])}]"


def _best_model_free(rows: Mapping[str, Any]) -> str | None:
    keys = [k for k in _MODEL_FREE_KEYS if k in rows]
    return max(keys, key=lambda k: rows[k]["median"]) if keys else None


def _table_model_based(rows: Mapping[str, Any], case: Case, plan_ep: int) -> list[str]:
    lines = [
        f"| deployed after {plan_ep} episodes | median [95 % CI] | min | max | reached "
        f"{WITHIN} × ceiling (runs; median episodes) | fit + plan s (median / max) |",
        "|---|---|---|---|---|---|",
    ]
    for key in ("a2c-plan", "pid-on-plan", "lqr-on-plan", "a2c-dyna"):
        if key not in rows:
            continue
        r = rows[key]
        fit = r.get("fit_s")
        fit_text = f"{fit['median']:.2f} / {fit['max']:.2f}" if fit else ""
        lines.append(
            f"| {_label(key)} | {_ci(r, key == 'a2c-plan')} | {_num(r['min'])} | "
            f"{_num(r['max'])} | {_reached(r)} | {fit_text} |"
        )
    return lines


def _table_model_free(rows: Mapping[str, Any], episodes: int, plan_ep: int) -> list[str]:
    lines = [
        f"| learner | median after {episodes} episodes [95 % CI] | min | max | reached "
        f"{WITHIN} × ceiling (runs; median episodes) | median after {plan_ep} episodes |",
        "|---|---|---|---|---|---|",
    ]
    best = _best_model_free(rows)
    for key in _MODEL_FREE_KEYS:
        if key not in rows:
            continue
        r = rows[key]
        lines.append(
            f"| {_label(key)} | {_ci(r, key == best)} | {_num(r['min'])} | {_num(r['max'])} | "
            f"{_reached(r)} | {_num(at_episode(r, plan_ep))} |"
        )
    return lines


def _findings(doc: Mapping[str, Any], cases: Mapping[str, Case]) -> list[str]:
    """Sentences read off the numbers (each says which numbers it compares)."""
    summary = doc["summary"]
    plan_ep, episodes = doc["plan_episodes"], doc["episodes"]
    out = []
    for name, rows in summary.items():
        plan, dyna = rows.get("a2c-plan"), rows.get("a2c-dyna")
        best = _best_model_free(rows)
        if plan is None or best is None:
            continue
        b = rows[best]
        at_plan = at_episode(b, plan_ep)
        if plan["high"] < b["low"]:
            verdict = "below"
        elif plan["low"] > b["high"]:
            verdict = "above"
        else:
            verdict = "within the CI of"
        text = (
            f"- **{name}**: *plan* scores {_num(plan['median'])} after {plan_ep} episodes; the "
            f"best model-free variant, {_label(best)}, {_num(b['median'])} after {episodes} "
            f"(its median after {plan_ep}: {_num(at_plan)}); *plan*'s CI lies {verdict} its CI. "
        )
        if plan.get("reached") is not None and b.get("reached") is not None:
            text += (
                f"{WITHIN} × the ceiling ({WITHIN * cases[name].ceiling:.2f}): *plan* "
                f"{_reached(plan) or '–'} (runs; median episodes), {_label(best)} "
                f"{_reached(b)}. "
            )
        if dyna is not None:
            text += f"*Dyna*: {_num(dyna['median'])} after {plan_ep} episodes."
        out.append(text.rstrip())
    if "ripple" in summary and "ideal" in summary:
        r, i = summary["ripple"], summary["ideal"]
        if "a2c-plan" in r and "a2c-plan" in i:
            cost = i["a2c-plan"]["median"] - r["a2c-plan"]["median"]
            out.append(
                f"- **What the ripple costs *plan***: {_num(i['a2c-plan']['median'])} without "
                f"it, {_num(r['a2c-plan']['median'])} with it (a loss of {cost:.3f}); the "
                "identified model has no field for it, so the fit absorbs what it can into the "
                'thrust curve and the gravity (their medians in "The fitted models").'
            )
        bi, br = _best_model_free(i), _best_model_free(r)
        if bi is not None and br is not None:
            out.append(
                f"- **What the ripple costs the model-free learners**: the best "
                f"{_num(i[bi]['median'])} ({_label(bi)}) without it, {_num(r[br]['median'])} "
                f"({_label(br)}) with it, after {episodes} episodes."
            )
    return out


def _run_seconds(summary: Mapping[str, Mapping[str, Any]]) -> str:
    parts = []
    for name, rows in summary.items():
        for key in ("a2c-plan", "a2c-dyna", "a2c-base"):
            if key in rows:
                parts.append(f"{name} {_label(key).replace('*', '')} {rows[key]['wall_s']:.2f}")
    return "; ".join(parts)


def _flatness(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """How much *plan*'s and *Dyna*'s median curves move after their first model."""
    out = []
    for key in ("a2c-plan", "a2c-dyna"):
        moves = []
        for name, rows in summary.items():
            if key not in rows:
                continue
            medians = rows[key]["curve"]["median"][1:]  # from the first model on
            if len(medians) > 1:
                moves.append(f"{name} {max(medians) - min(medians):.3g}")
        if moves:
            out.append(
                f"{_label(key).split(' (')[0]}'s median moves after its first model by at "
                f"most {', '.join(moves)} (the range of its medians from episode 2 on)"
            )
    return ("; ".join(out) + ".") if out else ""


def _fitted(results: Sequence[Mapping[str, Any]], case: str, realistic: bool) -> str:
    import statistics

    fits = [
        r["model"] for r in results if r["case"] == case and r["variant"] == "plan" and "model" in r
    ]
    if not fits:
        return "no model identified"
    parts = []
    for k in ("thrust_a_max", "thrust_tau", "gravity"):
        parts.append(f"{k} {statistics.median(m[k] for m in fits):.4g}")
    if realistic:  # the ideal model has no latency to fit
        lat = sorted({int(m["latency_steps"]) for m in fits})
        parts.append(f"latency_steps {', '.join(map(str, lat))}")
    return ", ".join(parts)


def render(
    doc: Mapping[str, Any], results: Sequence[Mapping[str, Any]], cases: Mapping[str, Case]
) -> str:
    """STUDY.md's text."""
    summary = doc["summary"]
    plan_ep, episodes = doc["plan_episodes"], doc["episodes"]
    seeds = doc["seeds_text"]
    lines = [
        "# Model-based exploration beside the paper's model-free variants",
        "",
        f"`{doc['command']}`",
        "",
        f"airsled {doc['version']}, {doc['written']}; {len(results)} runs in "
        f"{doc['wall_s'] / 60:.1f} min on {doc['machine']}. Training seeds {seeds} "
        f"({len(doc['seeds'])} per variant and case). What it is and how it was run: "
        "docs/model_based.md.",
        "",
    ]
    if doc["quick"]:
        lines += [
            "**A --quick run: a check of the machinery with few seeds and episodes, not a "
            "result.**",
            "",
        ]
    lines += [
        f"*plan* and *Dyna* (A2C, Table 1's α) ran **{plan_ep} episodes**; the paper's nine "
        f"model-free variants **{episodes} episodes**. The control test (paper §5, Fig. 6; "
        "rig-noise seed 0, as `airsled control-test` runs it) of what each run deploys was "
        "run before the first episode, after every exploration episode and at the end; the "
        "tables give the median over training seeds of the last one with its 95 % bootstrap "
        f"CI, and how many runs reached {WITHIN} × the ceiling at some control test and after "
        "how many episodes (the median over the runs that did). PID and LQR are tuned on each "
        "*plan* run's last model (docs/control.md) and tested once.",
        "",
        "![learning curves](figures/learning_curves.png)",
        "",
    ]
    if plan_ep < episodes:
        lines += [
            f"Why {plan_ep} episodes for *plan* and *Dyna*: each exploration episode fits and "
            "plans a model (the seconds are in the tables), which makes a model-based run "
            "far longer than a compiled model-free one (median seconds per run: "
            f"{_run_seconds(summary)}). {_flatness(summary)}",
            "",
        ]
    lines += ["## What it says", "", *_findings(doc, cases), ""]
    for name in doc["cases"]:
        if name not in summary:
            continue
        case, rows = cases[name], summary[name]
        title = {
            "ideal": "The ideal model (the paper's simulator)",
            "realistic": "The realistic model",
            "ripple": "A force no profile can represent: the track's ripple",
        }[name]
        lines += [f"## {title}", ""]
        if case.ripple.on:
            lines += [
                f"The ideal model with the track's ripple, {case.ripple.describe()} "
                "(airsled/studies/model_based/ripple.py: an air track on supports every "
                f"{case.ripple.wavelength:g} m sags between them, so the incline's pull "
                "varies along it; assumed, not in the paper). The identified model is a rig "
                "profile: a thrust curve and one gravity; nothing in it varies along the "
                "track, so no fit can represent the ripple. The ceiling the tables measure "
                f"against is {case.ceiling}: {case.ceiling_note}.",
                "",
            ]
        else:
            lines += [f"Ceiling {case.ceiling}: {case.ceiling_note}.", ""]
        lines += _table_model_based(rows, case, plan_ep)
        lines += [
            "",
            "The fitted models of *plan* (medians over runs): "
            f"{_fitted(results, name, case.model == 'realistic')}.",
            "",
            f"The paper's model-free variants ({case.settings}):",
            "",
        ]
        lines += _table_model_free(rows, episodes, plan_ep)
        lines.append("")
    lines += [
        "## Files",
        "",
        "- `runs.csv`: one row per run (its last control test, the episode it first reached "
        f"{WITHIN} × the ceiling, PID and LQR on *plan*'s model, seconds);",
        "- `runs.jsonl`: every run's record with its learning curve;",
        "- `study.json`: the command, the summary (medians, CIs and curves);",
        "- `figures/learning_curves.png`.",
        "",
    ]
    return "\n".join(lines)


def write_report(
    out: Path,
    doc: Mapping[str, Any],
    results: Sequence[Mapping[str, Any]],
    cases: Mapping[str, Case],
) -> None:
    """Every file of the study into ``out``: study.json, runs.*, the figure, STUDY.md."""
    from airsled.io import atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "study.json", json.dumps(doc, indent=1, sort_keys=True))
    write_runs(out, results)
    plot_curves(doc["summary"], {c: cases[c] for c in doc["cases"]}, out / "figures" /
                "learning_curves.png")  # fmt: skip
    atomic_write_text(out / "STUDY.md", render(doc, results, cases))
