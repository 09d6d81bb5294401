"""Rendering a reproduction's REPORT.md (its figures, tables and marker are written by
:mod:`airsled.studies.reproduce.report_files`).

Shared by ``airsled reproduce`` and ``airsled readings`` (which reuses the table helpers).
Everything here reads finished results (:class:`Reproduction`); nothing trains.
"""

from __future__ import annotations

import math
import os
import platform
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from airsled import __version__
from airsled.experiments import claims as claims_mod
from airsled.experiments import judge as judge_mod
from airsled.experiments.claims import (
    DOES_NOT_HOLD,
    HOLDS,
    INCONCLUSIVE,
    PAPER_CONTROL_TEST,
    key_label,
)
from airsled.metrics import (
    CONFIDENCE,
    FINAL_K,
    N_RESAMPLES,
    PAPER_TABLE2,
    SIGMA_THRESHOLD,
    variant_label,
)
from airsled.studies.plan import (
    MARKER,
    PIN_V_TOL,
    PIN_X_TOL,
    RIG_SEEDS,
    SIM_SEEDS,
    Study,
    StudyResult,
    settings_line,
)
from airsled.studies.reproduce.study import Reproduction
from airsled.studies.tables import md_table

__all__ = [
    "REPORT_SECTIONS",
    "render_report",
]

SETTLE_NEVER = "–"

#: The report's sections, in order (``tests/test_reproduce.py`` checks each is present).
REPORT_SECTIONS = (
    "## Summary",
    "## Claims",
    "## Simulation study (Fig. 3)",
    "## Selection study (Fig. 4)",
    "## Rig study (Fig. 5, Table 2)",
    "## Control tests (Fig. 6)",
    "## The ceiling: optimal control of the ideal model",
    "## Readings",
    "## Files",
    "## Timing",
)


# --------------------------------------------------------------------------------------
# Shared by REPORT.md and the tables
# --------------------------------------------------------------------------------------
def variant_summaries(res: StudyResult) -> list[tuple[str, str, dict[str, Any]]]:
    """(algorithm, variant, its metrics summary) for every variant of a study's results."""
    v = res.doc["variants"]
    return [(a, var, v[a][var]) for a in v for var in v[a]]


def early_of(summary: Mapping[str, Any]) -> float:
    """A variant's early test return (the claims' early window) from its summary's mean curve."""
    return float(claims_mod.early_return(np.array([summary["mean"]])[np.newaxis, ...])[0])


# --------------------------------------------------------------------------------------
# REPORT.md
# --------------------------------------------------------------------------------------
def _f(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return SETTLE_NEVER
    if isinstance(x, int | np.integer):
        return str(x)
    return f"{x:.{digits}f}"


def _ci(pair: Sequence[Any], digits: int = 2) -> str:
    lo, hi = pair
    if lo is None or hi is None:
        return "[–]"
    return f"[{_f(lo, digits)}, {_f(hi, digits)}]"


def _signed(x: float, digits: int = 2) -> str:
    return SETTLE_NEVER if not math.isfinite(x) else f"{x:+.{digits}f}"


def _settle(t: float | None) -> str:
    return SETTLE_NEVER if t is None or not math.isfinite(t) else f"{t:.2f} s"


def _resolvable(part: Any) -> str:
    r = judge_mod.resolvable_margin(part)
    return SETTLE_NEVER if not math.isfinite(r) else f"±{r:.2f}"


def _verdict_md(v: str) -> str:
    return {HOLDS: "**holds**", DOES_NOT_HOLD: "**does not hold**", INCONCLUSIVE: "inconclusive"}[v]


def _measure_value(measure: str, value: float) -> str:
    m = claims_mod.MEASURES[measure]
    if m.unit == " tests":
        return f"{value:.0f}"
    if m.unit == " s":
        return f"{value:.2f} s"
    return f"{value:.2f}"


def _study_rows(res: StudyResult, paper: bool) -> list[list[str]]:
    ref = {(r.algorithm, r.variant): r for r in PAPER_TABLE2}
    rows = []
    for a, var, s in variant_summaries(res):
        row = [
            variant_label(a, var),
            f"{s['max_avg_reward']:.2f} {_ci(s['max_avg_reward_ci'])}",
        ]
        p = ref.get((a, var)) if paper else None
        if paper:
            row.append(f"{p.max_avg_reward:.2f}" if p else "·")
        row.append(_f(s["ttbm"]))
        if paper:
            row.append(_f(p.ttbm) if p else "·")
        row.append(f"{_f(s['sigma4_first'])} ({s['sigma4_total']})")
        if paper:
            row.append(f"{_f(p.sigma4_first)} ({p.sigma4_total})" if p else "·")
        row += [f"{early_of(s):.2f}", f"{s['final_mean']:.2f} {_ci(s['final_ci'])}"]
        pinned = res.pinned.get((a, var), math.nan)
        row.append(SETTLE_NEVER if not math.isfinite(pinned) else f"{pinned:.0%}")
        rows.append(row)
    return rows


def _study_header(paper: bool) -> list[str]:
    h = ["Algorithm", "Max avg. reward [95 % CI]"]
    if paper:
        h.append("paper")
    h.append("TTBM")
    if paper:
        h.append("paper")
    h.append("σ<4 (total)")
    if paper:
        h.append("paper")
    return [*h, "Early return (tests 1–5)", "Final return [95 % CI]", "Pinned"]


def _control_section(rep: Reproduction, name: str) -> list[str]:
    res = rep.studies[name]
    ceiling = rep.ceilings[name]
    comb = ceiling.values["combined"]
    model = res.study.config.rig.model
    # the realistic model's own ceiling, beside the ideal one (docs/control.md)
    real = rep.realistic_ceiling if model == "realistic" else None

    def real_ratio(reward: float) -> list[str]:
        return [] if real is None else [f"{reward / real['median']:.2f}"]

    lines = [
        f"![Fig. 6, {name} study]({rep.figures[f'control-{name}']})",
        "",
    ]
    rows = []
    for key, e in sorted(res.control.items(), key=lambda kv: -kv[1]["best"]["combined"]):
        b = e["best"]
        rows.append(
            [
                variant_label(*key),
                str(e["best_seed"]),
                f"{b['x0=0.2']['reward']:.2f}",
                f"{b['x0=1.0']['reward']:.2f}",
                f"{b['combined']:.2f}",
                f"{b['combined'] / comb:.2f}",
                *real_ratio(b["combined"]),
                _settle(b["x0=0.2"]["settling_time"]),
                _settle(b["x0=1.0"]["settling_time"]),
            ]
        )
    rows.append(
        [
            "*Optimal (DP, ideal model)*",
            "",
            f"{ceiling.values['reward_0.2']:.2f}",
            f"{ceiling.values['reward_1.0']:.2f}",
            f"{comb:.2f}",
            "1.00",
            *real_ratio(comb),
            _settle(ceiling.settling["x0=0.2"]),
            _settle(ceiling.settling["x0=1.0"]),
        ]
    )
    if real is not None:
        rows.append(
            [
                f"*Latency-aware DP on the true realistic model (median of {real['n_seeds']} "
                "noise seeds)*",
                "",
                f"{real['median_x0=0.2']:.2f}",
                f"{real['median_x0=1.0']:.2f}",
                f"{real['median']:.2f}",
                f"{real['median'] / comb:.2f}",
                "1.00",
                "",
                "",
            ]
        )
    if name == "rig":
        pbest = PAPER_CONTROL_TEST["best_combined"]
        rows.append(
            [
                "*Paper, best (PPO Off-PAC, physical rig)*",
                "",
                "",
                "",
                f"{pbest:.2f}",
                f"{pbest / comb:.2f}",
                *real_ratio(pbest),
                f"{PAPER_CONTROL_TEST['best_settling_0.2']:.2f} s (A2C(λ) Off-PAC)",
                f"{PAPER_CONTROL_TEST['best_settling_1.0']:.2f} s (A2C)",
            ]
        )
    header = ["Algorithm (best seed)", "seed", "x₀ = 0.2", "x₀ = 1.0", "Combined", "× ceiling"]
    if real is not None:
        header.append("× realistic ceiling")
    lines += md_table([*header, "Settling 0.2", "Settling 1.0"], rows)
    bound = (
        "the ceiling is the optimum of the *ideal* model, an optimistic bound for this "
        "realistic model"
        if model == "realistic"
        else "the ceiling is the optimum of this same (ideal) model"
    )
    if real is not None:
        bound += (
            f"; × realistic ceiling divides by the realistic model's own, {real['median']:.2f} "
            "(the latency-aware DP planned on its true mean dynamics, acting through its "
            "sensor chain with a Kalman estimator; docs/control.md)"
        )
    lines += [
        "",
        f"Sorted by combined reward. × ceiling = combined reward / optimal combined reward "
        f"(1 is optimal, 2 costs twice as much); {bound}. Settling: first time after which "
        "x stays within ±10 % of the target; – = never within 20 s.",
        "",
    ]
    return lines


def _named_readings(study: Study) -> str:
    """Each reading of the registry with its value in ``study``'s config (the rig study's:
    every reading applies to the realistic model)."""
    from airsled.studies.registry import REGISTRY

    c = study.config
    sections = {"rig": c.rig, "agent": c.agent, "scheme": c.scheme}
    out = []
    for r in REGISTRY:
        section, _, name = r.name.partition(".")
        if hasattr(sections[section], name):
            out.append(f"`{r.name}` = {getattr(sections[section], name)!r}")
    return ", ".join(out)


def render_report(rep: Reproduction) -> str:
    """REPORT.md: self-contained Markdown, figures linked relative to DIR."""
    o = rep.options
    sim, rig = rep.studies["simulation"], rep.studies["rig"]
    paper, powered = rep.judgements()
    counts = judge_mod.verdict_counts(paper)
    pcounts = judge_mod.verdict_counts(powered)
    seeds_text = ", ".join(f"{n} {s}" for s, n in paper.seeds.items())
    pseeds_text = ", ".join(f"{n} {s}" for s, n in powered.seeds.items())
    L: list[str] = ["# airsled reproduction report", ""]
    if o.reduced:
        L += [
            f"> **This is a reduced run** ({'--quick: ' if o.quick else ''}"
            f"{len(sim.study.config.seeds)} simulation and {len(rig.study.config.seeds)} rig "
            f"seeds run, the paper-count verdicts on the first {sim.study.n_paper} / "
            f"{rig.study.n_paper}, {o.n_episodes} episodes per run; the paper has {SIM_SEEDS} / "
            f"{RIG_SEEDS} seeds and 101 episodes). Its numbers and verdicts check the machinery, "
            "not the paper: run `airsled reproduce` for the full studies.",
            "",
        ]
    L += [
        "Haughn et al., *Autonomous Learning in a Pseudo-Episodic Physical Environment*, "
        "J Intell Robot Syst 104:32 (2022), regenerated in simulation by airsled. The paper's "
        "rig is physical; here its studies run on the `realistic` model of it "
        "(docs/algorithms.md). The paper's measures (§5, Table 2): **TTBM**, the number of "
        "test episodes a variant needs for its mean over seeds to surpass its base "
        "algorithm's max avg. reward; **σ<4**, the first test episode after which the std of "
        "the return across seeds stays below 4 to the end of training (in parentheses, how "
        "many test episodes have it below 4). docs/paper.md maps the paper to the code.",
        "",
        "## Summary",
        "",
        f"- Command: `{rep.command}`",
        f"- airsled {__version__}; Python {platform.python_version()}, numpy {np.__version__}; "
        f"{os.cpu_count()} CPU cores, {o.n_jobs} parallel runs",
        f"- Started {rep.started}; wall time {rep.wall_s:.1f} s",
        f"- Claims at the paper's seed counts ({seeds_text} seeds): {counts[HOLDS]} hold, "
        f"{counts[DOES_NOT_HOLD]} do not hold, {counts[INCONCLUSIVE]} inconclusive, of "
        f"{len(rep.claims)} (95 % bootstrap CIs over seeds)",
        f"- Claims at the powered seed counts ({pseeds_text} seeds, the same runs): "
        f"{pcounts[HOLDS]} hold, {pcounts[DOES_NOT_HOLD]} do not hold, "
        f"{pcounts[INCONCLUSIVE]} inconclusive",
    ]
    rc = rig.control
    best_rig = max(rc, key=lambda k: rc[k]["best"]["combined"])
    sc = sim.control
    best_sim = max(sc, key=lambda k: sc[k]["best"]["combined"])
    sim_ceiling = rep.ceilings["simulation"].values["combined"]
    L += [
        f"- Ceiling (optimal controller, ideal model): combined control-test reward "
        f"{rep.ceilings['simulation'].values['combined']:.2f}. Best learned: "
        f"{variant_label(*best_rig)} on the rig study, {rc[best_rig]['best']['combined']:.2f} "
        f"({rc[best_rig]['best']['combined'] / rep.ceilings['rig'].values['combined']:.2f}× "
        f"the ceiling; the paper's best, {PAPER_CONTROL_TEST['best_combined']:.2f}, is "
        f"{PAPER_CONTROL_TEST['best_combined'] / rep.ceilings['rig'].values['combined']:.2f}×); "
        f"{variant_label(*best_sim)} on the simulation study, "
        f"{sc[best_sim]['best']['combined']:.2f} "
        f"({sc[best_sim]['best']['combined'] / sim_ceiling:.2f}×)",
    ]
    if rep.realistic_ceiling is not None:
        real = rep.realistic_ceiling["median"]
        L += [
            f"- Realistic model's ceiling (latency-aware DP on its true mean dynamics, through "
            f"its sensor chain; docs/control.md): {real:.2f}. Best learned on the rig study: "
            f"{rc[best_rig]['best']['combined'] / real:.2f}× it; the paper's best: "
            f"{PAPER_CONTROL_TEST['best_combined'] / real:.2f}×",
        ]
    L += [
        "",
    ]
    rows = [
        [
            f"`{s.study.name}`",
            s.study.figure,
            settings_line(s.study),
            f"`{s.study.train_command(o.rig_profile)}`",
        ]
        for s in rep.studies.values()
    ]
    L += md_table(["Study", "Paper", "Settings", "Rerun alone with"], rows, "llll")
    L += [""]

    # ---- claims
    L += [
        "## Claims",
        "",
        "Each claim of the paper is a rule in `airsled.experiments.claims`. A part compares a "
        "measure of the *favoured* variant(s) (those the paper says are better) with the "
        "*others* as one signed **margin**, positive when the paper's ordering is seen. Its "
        f"{CONFIDENCE:.0%} CI is a bootstrap over seeds (BCa, {N_RESAMPLES} resamples, each "
        "variant's seeds resampled independently). A part **holds** if the CI lies above 0, "
        "**does not hold** if it lies below 0, and is *inconclusive* otherwise; a claim holds "
        "if all its parts hold and does not hold if any part does not. Never-events are "
        "censored to rank last (TTBM or σ<4 never reached = the number of test episodes; "
        "never settling = 20 s).",
        "",
        "Every claim is judged twice on the same runs: at the paper's seed count (the first "
        f"seeds of each study: {seeds_text}) and at the powered count ({pseeds_text}). The "
        "**power** of a part at a count is the smallest margin its CI can resolve there, ± half "
        "the CI's width: a true margin smaller than that leaves the CI around 0. At the powered "
        "count an *inconclusive* part with a small ± is a small effect, not a small sample.",
        "",
    ]
    pw_by_id = powered.by_id()
    L += md_table(
        ["ID", "Claim (paper's words)", "Source", "Verdict (paper's seeds)",
         "Verdict (powered)"],
        [[c.spec.id, c.spec.text, c.spec.source, _verdict_md(c.verdict),
          _verdict_md(pw_by_id[c.spec.id].verdict)] for c in rep.claims],
        "lllll",
    )  # fmt: skip
    L += [""]
    for c in rep.claims:
        generic = {p.formula(generic=True) for p in c.spec.parts}
        if len(c.spec.parts) > 1 and len(generic) == 1:
            margin = f"`{generic.pop()}` for each part"
        elif len(c.spec.parts) == 1:
            margin = f"`{c.spec.parts[0].formula()}`"
        else:
            margin = "; ".join(f"{p.label}: `{p.formula()}`" for p in c.spec.parts)
        described = "; ".join(claims_mod.MEASURES[k].description for k in c.spec.measures)
        L += [
            f"### {c.spec.id}: {c.verdict}",
            "",
            f"*{c.spec.text}* ({c.spec.source}; {c.spec.study} study)",
            "",
            f"Measure: {described}. Margin: {margin}.",
        ]
        if c.spec.note:
            L += ["", c.spec.note]
        L += [""]
        rows = []
        pw_parts = pw_by_id[c.spec.id].parts
        for p in c.parts:
            values = "; ".join(
                f"{key_label(k)} {_measure_value(p.comparison.measure, v)}"
                for k, v in p.values.items()
            )
            q = pw_parts[len(rows)]
            rows.append(
                [
                    p.comparison.label,
                    values,
                    _signed(p.margin),
                    f"[{_signed(p.low)}, {_signed(p.high)}]",
                    _verdict_md(p.verdict),
                    _resolvable(p),
                    _signed(q.margin),
                    f"[{_signed(q.low)}, {_signed(q.high)}]",
                    _verdict_md(q.verdict),
                    _resolvable(q),
                ]
            )
        n, pn = paper.seeds[c.spec.study], powered.seeds[c.spec.study]
        L += md_table(
            ["Part", f"Measured ({n} seeds)", "Margin", "95 % CI", "Verdict", "Power ±",
             f"Margin ({pn} seeds)", "95 % CI", "Verdict", "Power ±"],
            rows,
            "llrrlrrrlr",
        )  # fmt: skip
        L += [""]

    # ---- simulation
    L += [
        "## Simulation study (Fig. 3)",
        "",
        f"{settings_line(sim.study)}. Reading: {sim.study.reading}.",
        "",
        f"![Fig. 3]({rep.figures['simulation']})",
        "",
        "Top: mean test return over seeds (±1 std band), the base's max avg. reward dashed. "
        f"Bottom: std across seeds, σ = {SIGMA_THRESHOLD:g} dotted. *Pinned*: the share of "
        f"test episodes that end pinned at an end of the track (true position within "
        f"{PIN_X_TOL * 100:g} cm of an end, not moving away from it faster than "
        f"{PIN_V_TOL:g} m/s).",
        "",
    ]
    L += md_table(_study_header(False), _study_rows(sim, False))
    L += [
        "",
        "The paper gives no numbers for Fig. 3; its claims are SIM-1 to SIM-4 above.",
        "",
    ]

    # ---- selection
    sel = {m: rep.studies[f"selection-{m}"] for m in ("stochastic", "deterministic")}
    L += [
        "## Selection study (Fig. 4)",
        "",
        f"{settings_line(sel['stochastic'].study).replace('stochastic selection, ', '')}"
        f" per selection mode. Reading: {sel['stochastic'].study.reading}.",
        "",
        f"![Fig. 4]({rep.figures['selection']})",
        "",
        "Line: mean test return over seeds; band: min–max over seeds (as the paper's Fig. 4). "
        + (
            "The deterministic arm's runs are identical to the rig study's PPO base runs "
            "(checked: same settings, same seeds, same test returns)."
            if rep.selection_matches_rig
            else "The deterministic arm's test returns differ from the rig study's PPO base "
            "runs although their settings agree: the runs are not deterministic."
        ),
        "",
    ]
    rows = []
    for mode, res in sel.items():
        s = res.doc["variants"]["ppo"]["base"]
        rows.append(
            [
                f"PPO {mode}",
                f"{s['max_avg_reward']:.2f} {_ci(s['max_avg_reward_ci'])}",
                f"{early_of(s):.2f}",
                f"{s['final_mean']:.2f} {_ci(s['final_ci'])}",
            ]
        )
    L += md_table(
        ["Selection", "Max avg. reward [95 % CI]", "Early return (tests 1–5)",
         "Final return [95 % CI]"],
        rows,
    )  # fmt: skip
    L += [""]

    # ---- rig
    L += [
        "## Rig study (Fig. 5, Table 2)",
        "",
        f"{settings_line(rig.study)}. Reading: {rig.study.reading}.",
        "",
        f"![Fig. 5]({rep.figures['rig']})",
        "",
        "Top: mean test return over seeds (±1 std band), the base's max avg. reward dashed. "
        f"Bottom: std across seeds, σ = {SIGMA_THRESHOLD:g} dotted.",
        "",
        "Table 2, measured beside the paper's (paper: the physical rig, 5 seeds). TTBM and σ<4 "
        "are test-episode indices (0–25); – = never.",
        "",
    ]
    L += md_table(_study_header(True), _study_rows(rig, True))
    L += [""]

    # ---- control
    L += ["## Control tests (Fig. 6)", ""]
    L += [
        "Each variant's best seed (highest combined reward), greedy, no learning, 400 steps "
        "(20 s) from rest at x = 0.2 m and x = 1.0 m, on its study's own model.",
        "",
        "### Rig study (realistic model)",
        "",
    ]
    L += _control_section(rep, "rig")
    L += ["### Simulation study (ideal model)", ""]
    L += _control_section(rep, "simulation")

    # ---- ceiling
    L += ["## The ceiling: optimal control of the ideal model", ""]
    ceil_rows = []
    shared = rep.ceilings["rig"] is rep.ceilings["simulation"]
    for name, c in rep.ceilings.items():
        if shared and name == "rig":
            continue
        v = c.values
        ceil_rows.append(
            [
                "both studies" if shared else f"{name} study's rig, ideal model",
                f"{v['reward_0.2']:.4f}",
                f"{v['reward_1.0']:.4f}",
                f"{v['combined']:.4f}",
                f"{v['predicted_0.2'] + v['predicted_1.0']:.4f}",
                _settle(c.settling["x0=0.2"]),
                _settle(c.settling["x0=1.0"]),
                f"{int(v['nx'])} × {int(v['nv'])}",
                f"{v['solve_seconds']:.1f} s",
            ]
        )
    L += [
        "Finite-horizon dynamic programming over an (x, v) grid, 11 actions, 400 steps, "
        "γ = 1, the mean thrust (no noise), then the policy verified by simulating it "
        "(`airsled.experiments.optimal`, docs/optimal.md). The rewards below are the "
        "simulated ones; *DP predicted* is the grid's value at the starts (the gap is the "
        "grid's error).",
        "",
    ]
    L += md_table(
        ["Ceiling for", "x₀ = 0.2", "x₀ = 1.0", "Combined", "DP predicted", "Settling 0.2",
         "Settling 1.0", "Grid", "Solve"],
        ceil_rows,
    )  # fmt: skip
    L += [
        "",
        "The ceiling is exact for the `ideal` model (the simulation study's). For the rig "
        "study's `realistic` model it is an optimistic bound: that model adds IR-sensor noise "
        "and quantisation, the host's averaging, a one-step actuation latency and the wires' "
        "push near the ends, and a controller that sees the state only through them is not "
        "expected to reach the noise-free optimum (this is a reference, not a proof: the wires "
        "push toward the centre). Settling times count x after each step, as for the learned "
        "controllers.",
        "",
    ]
    if rep.realistic_ceiling is not None:
        r = rep.realistic_ceiling
        L += [
            "The realistic model's own ceiling is the latency-aware DP planned on its true "
            "mean dynamics (thrust, G, the wires' mean push, the padded ends; the pending "
            "action part of the state), acting on what the host measures through a Kalman "
            "estimator fitted on its sensor chain (`airsled.control`, docs/control.md): median "
            f"combined {r['median']:.4f} [95 % CI {r['ci'][0]:.4f}, {r['ci'][1]:.4f}] over "
            f"{r['n_seeds']} noise seeds (x₀ = 0.2: {r['median_x0=0.2']:.4f}, x₀ = 1.0: "
            f"{r['median_x0=1.0']:.4f}; grid {r['grid']} × {r['grid']}). It is the control "
            "test's reward of the *measured* position, as for the learned controllers.",
            "",
        ]

    # ---- readings
    n_tests = len(sim.study.config.scheme.test_episodes)
    every = sim.study.config.scheme.test_every
    e = claims_mod._early_slice(n_tests)
    early = f"{e.start}–{e.stop - 1}"
    early_ep = f"{e.start * every}–{(e.stop - 1) * every}"
    final_k = max(1, min(FINAL_K, n_tests))
    final_ep = f"{(n_tests - final_k) * every}–{(n_tests - 1) * every}"
    L += [
        "## Readings",
        "",
        "Where the paper is ambiguous, this reproduction reads it as follows "
        "(docs/reproduction.md gives the reasons):",
        "",
        f"- Simulation study: {sim.study.reading}.",
        f"- Rig study: {rig.study.reading}.",
        f"- Selection study: {sel['stochastic'].study.reading}.",
        f"- The named readings (docs/readings.md): {_named_readings(rig.study)}"
        + (
            f"; set by --set: {', '.join(f'{k} = {v!r}' for k, v in o.settings)}."
            if o.settings
            else "."
        ),
        "- Control tests: each variant's best seed is the one with the highest combined "
        'reward (the paper shows "the random seed of best performance"); the rig policies '
        "are tested on the realistic model, the simulation policies on the ideal model.",
        f"- Early learning: the mean test return over test episodes {early} (episodes "
        f"{early_ep}); final: the mean over the last {final_k} test episodes (episodes "
        f"{final_ep}); both averaged over seeds.",
        "- TTBM of a base is where it first reaches its own maximum (Table 2); TTBM and σ<4 are "
        "test-episode indices (0 = the untrained episode 0); std across seeds with ddof = 0.",
        "- 'Slightly below' (SIM-2) is tested as 'below'; 'much shorter training period' "
        "(SEL-1) as a higher early return.",
        "- CIs are per part at 95 %, without a correction for the number of claims.",
        "",
    ]

    # ---- files
    L += ["## Files", ""]
    L += [f"- `{p}`" for p in rep.figures.values()]
    L += [f"- `{p}`" for p in rep.tables.values()]
    L += [
        "- `studies/<name>/`: each study in the `airsled train` format (config.toml, "
        "episodes.parquet, metrics.json, weights/, figures/, control_test.json for rig and "
        "simulation); `airsled report studies/rig --paper` prints its Table 2.",
        f"- `{MARKER}`: the options, command, version and verdicts of this run.",
        "",
    ]

    # ---- timing
    L += ["## Timing", ""]
    L += md_table(
        ["Stage", "Seconds"],
        [[k, f"{v:.2f}"] for k, v in rep.timings.items()]
        + [["**wall time (command start to report)**", f"**{rep.wall_s:.2f}**"]],
    )
    L += [
        "",
        "Numba kernels compile once per machine (cached); a first run adds the compile time.",
        "",
    ]
    return "\n".join(L)
