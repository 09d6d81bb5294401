"""Rendering ``airsled readings``: READINGS.md, its tables (csv + json) and figures.

The helpers (Markdown tables, csv writing, PNG shrinking, Fig. 3's layout) are those of
:mod:`airsled.studies.reproduce.report` and :mod:`airsled.experiments.figures`.
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from airsled import __version__
from airsled.experiments import claims as claims_mod
from airsled.experiments import judge as judge_mod
from airsled.experiments.claims import DOES_NOT_HOLD, HOLDS, INCONCLUSIVE, ClaimResult, Key
from airsled.io import atomic_write_bytes, atomic_write_text
from airsled.metrics import PAPER_TABLE2, SIGMA_THRESHOLD, STD_DDOF, variant_label
from airsled.params import ALGORITHMS, VARIANTS
from airsled.studies.plan import PIN_V_TOL, PIN_X_TOL, RIG_SEEDS, SIM_SEEDS
from airsled.studies.readings.study import (
    BEST_RULE,
    MARKER,
    ReadingsStudy,
    VariantResult,
    machine_line,
)
from airsled.studies.tables import md_table, shrink_png, write_csv

__all__ = ["READINGS_SECTIONS", "write_all", "render"]

#: READINGS.md's sections, in order (tests/test_readings.py checks them).
READINGS_SECTIONS = (
    "## Summary",
    "## The readings",
    "## Per reading",
    "## Consequential readings",
    "## Claims × readings",
    "## Table 2 per reading",
    "## The best combination",
    "## Files",
    "## Timing",
)
_SHORT = {HOLDS: "holds", DOES_NOT_HOLD: "fails", INCONCLUSIVE: "?"}


def _f(x: Any, digits: int = 2, signed: bool = False) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:+.{digits}f}" if signed else f"{x:.{digits}f}"


def _pair(row: Mapping[str, Any], study: str) -> str:
    return f"{_pct(row.get(f'{study}_pinned_bottom'))} / {_pct(row.get(f'{study}_pinned_top'))}"


def _pct(x: Any) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.0%}"


def _deciding(claim: ClaimResult) -> judge_mod.PartResult:
    """The part that decides the claim's verdict: of the parts with the claim's verdict, the
    one with the lowest CI bound (the upper bound for a claim that does not hold)."""
    parts = [p for p in claim.parts if p.verdict == claim.verdict] or list(claim.parts)
    if claim.verdict == DOES_NOT_HOLD:
        return min(parts, key=lambda p: p.high)
    return min(parts, key=lambda p: p.low if math.isfinite(p.low) else -math.inf)


def _cell(claim: ClaimResult) -> str:
    p = _deciding(claim)
    tag = {HOLDS: "**holds**", DOES_NOT_HOLD: "**fails**", INCONCLUSIVE: "?"}[claim.verdict]
    part = f" ({p.comparison.label})" if len(claim.parts) > 1 else ""
    ci = f"[{_f(p.low, signed=True)}, {_f(p.high, signed=True)}]"
    return f"{tag} {_f(p.margin, signed=True)} {ci}{part}"


# --------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------
def _summaries(returns: Mapping[Key, np.ndarray]) -> dict[str, dict[str, dict[str, Any]]]:
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for (a, v), r in returns.items():
        mean = r.mean(axis=0)
        out.setdefault(a, {})[v] = {
            "mean": mean.tolist(),
            "std": r.std(axis=0, ddof=STD_DDOF).tolist(),
            "max_avg_reward": float(mean.max()),
            "threshold": SIGMA_THRESHOLD,
        }
    return out


def _differs(a: VariantResult, b: VariantResult, study: str) -> bool:
    ra, rb = a.studies.get(study), b.studies.get(study)
    if ra is None or rb is None or not ra.returns:
        return False
    return any(not np.array_equal(ra.returns[k], rb.returns.get(k)) for k in ra.returns)


def fig3_pair(default: VariantResult, other: VariantResult, figs: Path) -> Path:
    """Fig. 3's layout (the simulation study) under the default (top) and under ``other``;
    Fig. 5's (the rig study) when ``other`` leaves the simulation study's runs unchanged."""
    from PIL import Image

    from airsled.experiments.figures import plot_learning_curves

    pngs = []
    # a reading that leaves the simulation study's runs as they are (one of the realistic model
    # only, or one that resolves to the same kernel parameters there) is shown on the rig study
    has_rig = bool(other.studies.get("rig") and other.studies["rig"].returns)
    name = "rig" if has_rig and not _differs(default, other, "simulation") else "simulation"
    fig = "Fig. 3" if name == "simulation" else "Fig. 5"
    slug = "".join(c if c.isalnum() else "_" for c in other.variant.label)
    path = figs / f"{'fig3' if name == 'simulation' else 'fig5'}_{slug}.png"
    tmp = figs
    for i, res in enumerate((default, other)):
        data = res.studies.get(name)
        n = len(next(iter(data.returns.values())))
        label = "default" if res is default else res.variant.label
        p = plot_learning_curves(
            _summaries(data.returns),
            tmp / f"part{i}.png",
            title=f"{fig} ({name} study, {n} seeds) under {label}",
        )
        pngs.append(p)
    images = [Image.open(p).convert("RGB") for p in pngs]
    w = max(im.width for im in images)
    canvas = Image.new("RGB", (w, sum(im.height for im in images)), "white")
    y = 0
    for im in images:
        canvas.paste(im, (0, y))
        y += im.height
    buf = io.BytesIO()
    canvas.save(buf, format="PNG", dpi=(130, 130))
    atomic_write_bytes(path, buf.getvalue())
    for p in pngs:
        p.unlink()
    shrink_png(path)
    return path


# --------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------
def _summary_rows(study: ReadingsStudy) -> list[dict[str, Any]]:
    rows = []
    for label, res in study.results.items():
        row = res.summary()
        row["consequential"] = label in study.consequential
        row["claims_changed"] = ",".join(study.consequential.get(label, []))
        rows.append(row)
    return rows


def _matrix_rows(study: ReadingsStudy) -> list[dict[str, Any]]:
    rows = []
    for label, res in study.results.items():
        for judgement in (res.paper, res.powered):
            for c in judgement.claims:
                for p in c.parts:
                    rows.append(
                        {
                            "variant": label,
                            "count": judgement.label,
                            "n_seeds": judgement.seeds[c.spec.study],
                            "claim": c.spec.id,
                            "claim_verdict": c.verdict,
                            "part": p.comparison.label,
                            "margin": _num(p.margin),
                            "ci_low": _num(p.low),
                            "ci_high": _num(p.high),
                            "resolvable_margin": _num(judge_mod.resolvable_margin(p)),
                            "part_verdict": p.verdict,
                        }
                    )
    return rows


def _table2_rows(study: ReadingsStudy) -> list[dict[str, Any]]:
    paper = {(r.algorithm, r.variant): r for r in PAPER_TABLE2}
    rows = []
    for label, res in study.results.items():
        for key in _keys(res.table2):
            t = res.table2[key]
            p = paper.get(key)
            rows.append(
                {
                    "variant": label,
                    "algorithm": key[0],
                    "algo_variant": key[1],
                    "label": variant_label(*key),
                    "max_avg_paper_count": t["max_avg"],
                    "ttbm_paper_count": t["ttbm"],
                    "groups": t["groups"],
                    "group_size": t["group_size"],
                    "max_avg_all_seeds": t["max_avg_all"],
                    "ttbm_all_seeds": t["ttbm_all"],
                    "paper_max_avg": p.max_avg_reward if p else None,
                    "paper_ttbm": p.ttbm if p else None,
                }
            )
    return rows


def _keys(table: Mapping[Key, Any]) -> list[Key]:
    return [(a, v) for a in ALGORITHMS for v in VARIANTS if (a, v) in table]


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _write(tdir: Path, name: str, rows: Sequence[Mapping[str, Any]], meta: dict) -> None:
    header = list(rows[0]) if rows else []
    write_csv(tdir / f"{name}.csv", header, [[r[h] for h in header] for r in rows])
    doc = {"airsled_version": __version__, **meta, "rows": list(rows)}
    atomic_write_text(tdir / f"{name}.json", json.dumps(doc, indent=1, ensure_ascii=False))


# --------------------------------------------------------------------------------------
# READINGS.md
# --------------------------------------------------------------------------------------
def render(study: ReadingsStudy, summary: Sequence[Mapping[str, Any]]) -> str:
    o = study.options
    plan = study.plan
    default = study.results["default"]
    n = len(o.run_seeds)
    L: list[str] = ["# Which readings of the paper reproduce it", ""]
    if o.quick or n < 30 or o.n_episodes < 101:
        L += [
            f"> **This is a reduced run** ({'--quick: ' if o.quick else ''}{n} seeds per "
            f"variant, {o.n_episodes} episodes per run; the study needs at least 30 seeds and "
            "101 episodes). Its numbers check the machinery, not the paper.",
            "",
        ]
    counts = judge_mod.verdict_counts(default.powered)
    L += [
        "The paper's studies (airsled.studies.plan) run under the default readings and "
        "under each reading changed one at a time, then under the best combination found by a "
        "rule fixed before the runs. Every claim is judged by the fixed rules of "
        "`airsled.experiments.claims` at the powered count of seeds and at the paper's count "
        "(the first seeds of the same runs).",
        "",
        "## Summary",
        "",
        f"- Command: `{study.command}`",
        f"- {machine_line(o)}",
        f"- Started {study.started}; wall time {study.wall_s:.1f} s",
        f"- {n} seeds per variant in every study (paper: {SIM_SEEDS} simulation, {RIG_SEEDS} "
        f"rig; those counts are the *paper* columns), {o.n_episodes} episodes per run; studies: "
        f"{', '.join(o.studies)}"
        + (" (with the selection study's stochastic arm)" if "rig" in o.studies else ""),
        "- Baseline: the defaults"
        + (f" with {', '.join(f'{k} = {v!r}' for k, v in o.settings)}" if o.settings else "")
        + f"; its claims at {n} seeds: {counts[HOLDS]} hold, {counts[DOES_NOT_HOLD]} do not "
        f"hold, {counts[INCONCLUSIVE]} inconclusive",
        f"- Variants run: {len(study.results)} ({len(plan.readings)} readings"
        + (f"; skipped, not in this build: {', '.join(plan.skipped)}" if plan.skipped else "")
        + ")",
        "- Consequential (change at least one claim's verdict at the powered count): "
        + (", ".join(f"`{v}`" for v in study.consequential) or "none"),
    ]
    if study.best is not None:
        b = study.results["best"]
        bc = judge_mod.verdict_counts(b.powered)
        L.append(
            f"- Best combination: `{study.best.value}`; claims {bc[HOLDS]} hold, "
            f"{bc[DOES_NOT_HOLD]} do not hold, {bc[INCONCLUSIVE]} inconclusive; Table-2 RMSE "
            f"{_f(b.distance.get('rmse_max_avg'))} "
            f"(default {_f(default.distance.get('rmse_max_avg'))})"
        )
    elif "rig" in o.studies:
        L.append("- Best combination: the default (no alternative is closer to Table 2)")
    L += [""]

    # ---- registry
    L += ["## The readings", ""]
    rows = []
    for r in plan.readings:
        rows.append(
            [
                f"`{r.name}`",
                ", ".join(f"`{k}`" for k in r.keys),
                "; ".join(
                    f"**{a.value}**: {a.meaning}"
                    + (" (default)" if a.value == plan.defaults[r.name] else "")
                    for a in r.alternatives
                ),
                ", ".join(r.models),
                "all" if r.algos == ALGORITHMS else ", ".join(r.algos),
                r.paper,
            ]
        )
    for name, why in plan.skipped.items():
        rows.append([f"`{name}`", "", f"not run: {why}", "", "", ""])
    L += md_table(
        ["Reading", "Keys", "Alternatives", "Models", "Algorithms", "The paper"], rows, "llllll"
    )
    L += [
        "",
        "A reading changes only the runs it can change: one for the realistic model only reuses "
        "the default's simulation study, one for PPO only reuses the default's A2C and A2C(λ) "
        "runs.",
        "",
    ]

    # ---- per reading
    L += [
        "## Per reading",
        "",
        f"Claims at {n} seeds (the paper's counts in parentheses). Table-2 distance: the rig "
        "study's nine max avg. rewards and TTBMs against the paper's, each the mean over "
        f"disjoint groups of the paper's {RIG_SEEDS} seeds; RMSE and Spearman's ρ (rank "
        "agreement, 1 = the paper's order). *Pinned*: the share of test episodes that end "
        f"pinned at an end (true position within {PIN_X_TOL * 100:g} cm of an end, not moving "
        f"away from it faster than {PIN_V_TOL:g} m/s), at the bottom end (x = 0) and at the "
        "top end. Final / max "
        "avg.: means over the nine variants of the final "
        f"return and the max avg. reward at {n} seeds. *Min gain*: the simulation study's "
        "smallest final return minus test-episode-0 return over the nine variants (≥ 20 is "
        "the project's bar for 'every variant learns', docs/readings.md).",
        "",
    ]
    rows = []
    for s in summary:
        rows.append(
            [
                f"`{s['variant']}`" + (" ⚑" if s["consequential"] else ""),
                f"{s['powered_holds']} / {s['powered_does_not_hold']} / "
                f"{s['powered_inconclusive']} ({s['paper_holds']} / {s['paper_does_not_hold']} / "
                f"{s['paper_inconclusive']})",
                _f(s.get("rmse_max_avg")),
                _f(s.get("rmse_ttbm"), 1),
                _f(s.get("spearman_max_avg")),
                _f(s.get("spearman_ttbm")),
                _pair(s, "simulation"),
                _pair(s, "rig"),
                f"{_f(s.get('simulation_final_return'), 1)} / {_f(s.get('simulation_max_avg'), 1)}",
                f"{_f(s.get('rig_final_return'), 1)} / {_f(s.get('rig_max_avg'), 1)}",
                _f(s.get("simulation_min_gain"), 1),
            ]
        )
    L += md_table(
        ["Variant", "holds / fails / ?", "RMSE max avg.", "RMSE TTBM", "ρ max avg.", "ρ TTBM",
         "Pinned bottom / top (sim)", "Pinned bottom / top (rig)", "Sim final / max avg.",
         "Rig final / max avg.", "Min gain (sim)"],
        rows,
    )  # fmt: skip
    L += ["", "⚑ consequential.", ""]

    # ---- consequential
    L += ["## Consequential readings", ""]
    if not study.consequential:
        L += ["No reading changes a claim's verdict at the powered count.", ""]
    base_v = default.powered.by_id()
    for label, changed in study.consequential.items():
        res = study.results[label].powered.by_id()
        moves = ", ".join(
            f"{c} {_SHORT[base_v[c].verdict]} → {_SHORT[res[c].verdict]}" for c in changed
        )
        L += [f"- `{label}`: {moves}"]
        if label in study.figures:
            L += ["", f"  ![Fig. 3 under {label}]({study.figures[label]})", ""]
    L += [""]

    # ---- matrix
    labels = list(study.results)
    L += [
        "## Claims × readings",
        "",
        f"At {n} seeds. Each cell: the verdict, then the margin and its 95 % CI of the part "
        "that decides it (of the parts with the claim's verdict, the one with the lowest CI "
        "bound, or the lowest upper bound for *fails*; named for multi-part claims). "
        "**holds**: CI above 0; **fails**: does not hold, CI below 0; ?: inconclusive. Every "
        "part at both counts, with its resolvable margin, is in `tables/matrix.csv`.",
        "",
    ]
    ids = [c.spec.id for c in default.powered.claims]
    by_label = {lab: study.results[lab].powered.by_id() for lab in labels}
    rows = [[cid, *(_cell(by_label[lab][cid]) for lab in labels)] for cid in ids]
    L += md_table(["Claim", *(f"`{lab}`" for lab in labels)], rows, "l" * (len(labels) + 1))
    L += ["", "At the paper's seed counts (the first seeds of the same runs):", ""]
    by_label_p = {lab: study.results[lab].paper.by_id() for lab in labels}
    rows = [[cid, *(_SHORT[by_label_p[lab][cid].verdict] for lab in labels)] for cid in ids]
    L += md_table(["Claim", *(f"`{lab}`" for lab in labels)], rows, "l" * (len(labels) + 1))
    L += [""]

    # ---- table 2
    L += ["## Table 2 per reading", ""]
    if default.table2:
        keys = _keys(default.table2)
        paper = {(r.algorithm, r.variant): r for r in PAPER_TABLE2}
        rows = [["*paper*", *(f"{paper[k].max_avg_reward:.2f}" for k in keys), ""]]
        for lab in labels:
            t = study.results[lab].table2
            rows.append(
                [f"`{lab}`", *(_f(t[k]["max_avg"]) for k in keys),
                 _f(study.results[lab].distance.get("rmse_max_avg"))]
            )  # fmt: skip
        L += [
            f"Max avg. reward of the rig study, the mean over disjoint groups of {RIG_SEEDS} "
            "seeds (TTBMs and the all-seed values are in `tables/table2.csv`).",
            "",
        ]
        L += md_table(["Variant", *(variant_label(*k) for k in keys), "RMSE"], rows)
    else:
        L += ["The rig study was not run (--studies)."]
    L += [""]

    # ---- best
    L += ["## The best combination", "", f"Rule (fixed before the runs): {BEST_RULE}", ""]
    if study.chosen:
        rows = [
            [
                f"`{r}`",
                str(plan.defaults.get(r)),
                str(v),
                "yes" if v != plan.defaults.get(r) else "",
            ]
            for r, v in study.chosen.items()
        ]
        L += md_table(["Reading", "Default", "Chosen", "Changed"], rows, "llll")
        L += [""]
        if study.best is None:
            L += ["Every reading keeps its default, so the best combination is the default.", ""]
        else:
            L += [f"Run as the variant `best` ({study.best.value}); its row is above.", ""]
    else:
        L += ["Not chosen: the rule needs the rig study (--studies).", ""]

    # ---- files / timing
    L += [
        "## Files",
        "",
        "- `tables/summary.csv`, `tables/summary.json`: the per-reading table",
        "- `tables/matrix.csv`, `tables/matrix.json`: every variant × claim × part at both counts",
        "- `tables/table2.csv`, `tables/table2.json`: the rig study's Table 2 per variant",
    ]
    L += [f"- `{p}`" for p in study.figures.values()]
    L += [f"- `{MARKER}`: options, command, version, verdicts", "", "## Timing", ""]
    L += md_table(
        ["Stage", "Seconds"],
        [[k, f"{v:.2f}"] for k, v in study.timings.items()]
        + [["**wall time**", f"**{study.wall_s:.2f}**"]],
    )
    L += [""]
    return "\n".join(L)


def write_all(study: ReadingsStudy, root: Path, t0: float) -> None:
    """Figures, tables, READINGS.md and the marker into ``root`` (the staging folder)."""
    figs = root / "figures"
    figs.mkdir()
    tdir = root / "tables"
    tdir.mkdir()
    default = study.results["default"]
    # one figure per consequential variant
    for label in study.consequential:
        res = study.results[label]
        path = fig3_pair(default, res, figs)
        study.figures[label] = f"figures/{path.name}"
    summary = _summary_rows(study)
    meta = {"command": study.command, "n_seeds": len(study.options.run_seeds)}
    _write(tdir, "summary", summary, {**meta, "best_rule": BEST_RULE, "chosen": study.chosen})
    _write(tdir, "matrix", _matrix_rows(study), meta)
    _write(tdir, "table2", _table2_rows(study), meta)
    study.wall_s = time.perf_counter() - t0
    atomic_write_text(root / "READINGS.md", render(study, summary))
    doc = {
        "airsled_version": __version__,
        "command": study.command,
        "started": study.started,
        "wall_s": round(study.wall_s, 2),
        "seeds": len(study.options.run_seeds),
        "episodes": study.options.n_episodes,
        "variants": list(study.results),
        "consequential": list(study.consequential),
        "best": study.best.value if study.best else "default",
        "verdicts": {lab: r.powered.verdicts() for lab, r in study.results.items()},
        "timings_s": {k: round(v, 3) for k, v in study.timings.items()},
    }
    atomic_write_text(root / MARKER, tomli_w.dumps(doc))


_ = claims_mod
