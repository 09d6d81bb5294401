"""A reproduction's files beside REPORT.md: its figures (png) and tables (csv, json) and the
marker ``reproduce.toml``. :mod:`airsled.studies.reproduce.report` renders REPORT.md itself;
both read finished results (:class:`~airsled.studies.reproduce.report.Reproduction`).
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w

from airsled import __version__
from airsled.experiments import judge as judge_mod
from airsled.experiments.claims import (
    Key,
    key_label,
)
from airsled.io import atomic_write_text
from airsled.metrics import (
    PAPER_TABLE2,
    variant_label,
)
from airsled.studies.plan import (
    MARKER,
    Ceiling,
)
from airsled.studies.reproduce.report import early_of, variant_summaries
from airsled.studies.reproduce.study import Reproduction
from airsled.studies.tables import shrink_png, write_csv

__all__ = ["write_figures", "write_marker", "write_tables"]


def _control_panels(
    control: Mapping[Key, Mapping[str, Any]], ceiling: Ceiling
) -> dict[Any, dict[str, Any]]:
    panels: dict[Any, dict[str, Any]] = {}
    for key, entry in control.items():
        best = entry["best"]
        panels[key] = {
            s: {
                "x": best[s]["x"],
                "reward": best[s]["reward"],
                "settling_time": best[s]["settling_time"],
            }
            for s in ("x0=0.2", "x0=1.0")
        }
    panels["Optimal (DP, ideal model)"] = {
        s: {
            "x": ceiling.trajectories[s],
            "reward": ceiling.values[f"reward_{s[3:]}"],
            "settling_time": ceiling.settling[s],
        }
        for s in ("x0=0.2", "x0=1.0")
    }
    return panels


def write_figures(rep: Reproduction, root: Path) -> None:
    from airsled.experiments.figures import plot_control_test, plot_selection

    figs = root / "figures"
    figs.mkdir()
    for name, fig in (("simulation", "fig3_simulation.png"), ("rig", "fig5_rig.png")):
        # write_results drew the study's learning curves (Fig. 3 / Fig. 5 layout) with a title
        shutil.copyfile(root / "studies" / name / "figures" / "learning_curves.png", figs / fig)
        rep.figures[name] = f"figures/{fig}"
    sel = {
        mode: rep.studies[f"selection-{mode}"].returns[("ppo", "base")]
        for mode in ("stochastic", "deterministic")
    }
    rig_cfg = rep.studies["rig"].study.config
    plot_selection(
        sel,
        figs / "fig4_selection.png",
        title=f"Fig. 4: PPO action selection ({rig_cfg.rig.model} model, "
        f"α = {rig_cfg.agent.alpha:g}, {len(rig_cfg.seeds)} seeds)",
    )
    rep.figures["selection"] = "figures/fig4_selection.png"
    for name in ("rig", "simulation"):
        res = rep.studies[name]
        cfg = res.study.config
        path = figs / f"fig6_control_{name}.png"
        plot_control_test(
            _control_panels(res.control, rep.ceilings[name]),
            path,
            target=cfg.rig.target,
            dt=cfg.rig.dt,
            title=f"Fig. 6: control tests of the {name} study's best seeds ({cfg.rig.model} "
            "model); last panel: the optimal controller of the ideal model",
        )
        rep.figures[f"control-{name}"] = f"figures/{path.name}"
    for png in sorted(figs.glob("*.png")):
        shrink_png(png)


def write_tables(rep: Reproduction, root: Path) -> None:
    tdir = root / "tables"
    tdir.mkdir()
    paper = {(r.algorithm, r.variant): r for r in PAPER_TABLE2}
    header = [
        "algorithm", "variant", "label", "max_avg_reward", "max_avg_ci_low", "max_avg_ci_high",
        "ttbm", "sigma4_first", "sigma4_total", "early_return", "final_return", "final_ci_low",
        "final_ci_high", "n_seeds", "n_tests", "pinned_share",
    ]  # fmt: skip
    for name in ("simulation", "rig"):
        rows = []
        for a, var, s in variant_summaries(rep.studies[name]):
            row = [
                a, var, variant_label(a, var), s["max_avg_reward"], *s["max_avg_reward_ci"],
                s["ttbm"], s["sigma4_first"], s["sigma4_total"], early_of(s), s["final_mean"],
                *s["final_ci"], s["n_seeds"], s["n_tests"],
                rep.studies[name].pinned.get((a, var), math.nan),
            ]  # fmt: skip
            if name == "rig":
                p = paper.get((a, var))
                row += [p.max_avg_reward, p.ttbm, p.sigma4_first, p.sigma4_total] if p else [""] * 4
            rows.append(row)
        extra = ["paper_max_avg_reward", "paper_ttbm", "paper_sigma4_first", "paper_sigma4_total"]
        write_csv(tdir / f"table2_{name}.csv", header + (extra if name == "rig" else []), rows)
        rep.tables[f"table2-{name}"] = f"tables/table2_{name}.csv"

    rows = []
    for mode in ("stochastic", "deterministic"):
        s = rep.studies[f"selection-{mode}"].doc["variants"]["ppo"]["base"]
        rows.append(
            [mode, s["max_avg_reward"], *s["max_avg_reward_ci"], early_of(s), s["final_mean"],
             *s["final_ci"], s["n_seeds"]]
        )  # fmt: skip
    write_csv(
        tdir / "selection.csv",
        ["selection", "max_avg_reward", "max_avg_ci_low", "max_avg_ci_high", "early_return",
         "final_return", "final_ci_low", "final_ci_high", "n_seeds"],
        rows,
    )  # fmt: skip
    rep.tables["selection"] = "tables/selection.csv"

    real = rep.realistic_ceiling
    for name in ("rig", "simulation"):
        ceiling = rep.ceilings[name].values["combined"]
        # the realistic model's own ceiling beside the ideal one (docs/control.md)
        with_real = real is not None and rep.studies[name].study.config.rig.model == "realistic"
        rows = []
        for (a, var), e in rep.studies[name].control.items():
            b = e["best"]
            rows.append(
                [a, var, variant_label(a, var), e["best_seed"], b["x0=0.2"]["reward"],
                 b["x0=1.0"]["reward"], b["combined"], b["combined"] / ceiling,
                 b["x0=0.2"]["settling_time"], b["x0=1.0"]["settling_time"]]
                + ([b["combined"] / real["median"]] if with_real else [])
            )  # fmt: skip
        write_csv(
            tdir / f"control_{name}.csv",
            ["algorithm", "variant", "label", "best_seed", "reward_0.2", "reward_1.0",
             "combined", "ratio_to_ceiling", "settling_0.2_s", "settling_1.0_s"]
            + (["ratio_to_realistic_ceiling"] if with_real else []),
            rows,
        )  # fmt: skip
        rep.tables[f"control-{name}"] = f"tables/control_{name}.csv"
    if real is not None:
        write_csv(
            tdir / "realistic_ceiling.csv",
            ["median", "ci_low", "ci_high", "median_0.2", "median_1.0", "min", "max",
             "n_seeds", "grid"],
            [[real["median"], *real["ci"], real["median_x0=0.2"], real["median_x0=1.0"],
              real["min"], real["max"], real["n_seeds"], real["grid"]]],
        )  # fmt: skip
        rep.tables["realistic-ceiling"] = "tables/realistic_ceiling.csv"

    rows = []
    for name, c in rep.ceilings.items():
        v = c.values
        rows.append(
            [name, v["reward_0.2"], v["reward_1.0"], v["combined"], v["predicted_0.2"],
             v["predicted_1.0"], v["gap_0.2"], v["gap_1.0"], c.settling["x0=0.2"],
             c.settling["x0=1.0"], v["nx"], v["nv"], v["horizon"], v["solve_seconds"]]
        )  # fmt: skip
    write_csv(
        tdir / "ceiling.csv",
        ["for_study", "reward_0.2", "reward_1.0", "combined", "predicted_0.2", "predicted_1.0",
         "gap_0.2", "gap_1.0", "settling_0.2_s", "settling_1.0_s", "nx", "nv", "horizon",
         "solve_s"],
        rows,
    )  # fmt: skip
    rep.tables["ceiling"] = "tables/ceiling.csv"

    rows = []
    paper, powered = rep.judgements()
    powered_by_id = powered.by_id()
    for c in paper.claims:
        pw = powered_by_id[c.spec.id]
        for p, q in zip(c.parts, pw.parts, strict=True):
            values = "; ".join(f"{key_label(k)}={v:.4g}" for k, v in p.values.items())
            rows.append(
                [c.spec.id, c.spec.study, c.spec.text, p.comparison.label, p.comparison.measure,
                 p.comparison.formula(), values, p.margin, p.low, p.high, p.verdict, c.verdict,
                 paper.seeds.get(c.spec.study, ""), judge_mod.resolvable_margin(p),
                 powered.seeds.get(c.spec.study, ""), q.margin, q.low, q.high, q.verdict,
                 pw.verdict, judge_mod.resolvable_margin(q)]
            )  # fmt: skip
    write_csv(
        tdir / "claims.csv",
        ["id", "study", "claim", "part", "measure", "margin", "values", "margin_point",
         "ci_low", "ci_high", "part_verdict", "claim_verdict", "n_seeds", "resolvable_margin",
         "powered_n_seeds", "powered_margin_point", "powered_ci_low", "powered_ci_high",
         "powered_part_verdict", "powered_claim_verdict", "powered_resolvable_margin"],
        rows,
    )  # fmt: skip
    rep.tables["claims"] = "tables/claims.csv"
    claims_doc = {
        "airsled_version": __version__,
        "n_seeds": paper.seeds,
        "powered_n_seeds": powered.seeds,
        "resolvable_margin": "half the width of the part's 95 % CI at that seed count: the "
        "smallest margin the CI can resolve",
        "claims": judge_mod.claims_document(paper, powered),
    }
    atomic_write_text(tdir / "claims.json", json.dumps(claims_doc, indent=1, ensure_ascii=False))
    rep.tables["claims-json"] = "tables/claims.json"

    rows = []
    for name, res in rep.studies.items():
        test_every = res.study.config.scheme.test_every
        for a, var, s in variant_summaries(res):
            for i, (m, sd, lo, hi) in enumerate(
                zip(s["mean"], s["std"], s["ci_low"], s["ci_high"], strict=True)
            ):
                rows.append([name, a, var, i, i * test_every, m, sd, lo, hi])
    write_csv(
        tdir / "curves.csv",
        ["study", "algorithm", "variant", "test_index", "episode", "mean", "std", "ci_low",
         "ci_high"],
        rows,
    )  # fmt: skip
    rep.tables["curves"] = "tables/curves.csv"


def write_marker(rep: Reproduction, root: Path) -> None:
    o = rep.options
    doc = {
        "airsled_version": __version__,
        "command": rep.command,
        "started": rep.started,
        "wall_s": round(rep.wall_s, 2),
        "options": {
            "quick": o.quick,
            "seeds": o.seeds if o.seeds is not None else "default",
            "episodes": o.n_episodes,
            "jobs": o.n_jobs,
            "rig_profile": str(o.rig_profile) if o.rig_profile else "",
            "sim_selection": o.sim_selection,
            "powered_seeds": o.n_powered,
            "settings": {k: v for k, v in o.settings},
        },
        "verdicts": {c.spec.id: c.verdict for c in rep.claims},
        "powered_verdicts": rep.judgements()[1].verdicts(),
        "timings_s": {k: round(v, 3) for k, v in rep.timings.items()},
    }
    atomic_write_text(root / MARKER, tomli_w.dumps(doc))
