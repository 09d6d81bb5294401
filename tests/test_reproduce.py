"""``airsled reproduce`` (docs/reproduction.md): the paper's studies in one command, each claim
checked.

Two promises are specified here. The command regenerates everything the report promises (every
section, every figure and table, each study as an ``airsled train`` run directory, and every
claim with its numbers, CI and verdict). And no verdict is written by hand: every claim's rule
is driven through all three outcomes (holds, does not hold, inconclusive) on constructed data.
"""

from __future__ import annotations

import csv
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from airsled import metrics
from airsled.experiments import claims as C
from airsled.params import AgentParams
from airsled.studies.reproduce import study as R
from airsled.studies.reproduce.report import REPORT_SECTIONS
from clitools import exit_code, run_cli

ALL_CLAIMS = C.simulation_claims() + C.selection_claims() + C.rig_claims()


# --------------------------------------------------------------------------------------
# End to end: airsled reproduce --quick
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("repro") / "reproduction"
    assert exit_code(*["reproduce", "--quick", "--out", str(out)]) == 0
    return out, (out / "REPORT.md").read_text()


def test_quick_report_has_every_section_in_order_and_says_it_is_reduced(quick_run) -> None:
    _, report = quick_run
    positions = [report.find(f"\n{s}\n") for s in REPORT_SECTIONS]
    missing = [s for s in REPORT_SECTIONS if f"\n{s}\n" not in report]
    assert not missing, missing
    assert positions == sorted(positions)
    assert "This is a reduced run" in report and "--quick" in report
    assert "`airsled reproduce --out" in report and "--quick`" in report  # the exact command
    assert re.search(r"airsled \d+\.\d+", report)  # package version
    assert re.search(r"wall time \d+\.\d s", report)


def test_quick_report_states_every_claim_with_numbers_ci_and_verdict(quick_run) -> None:
    out, report = quick_run
    for spec in ALL_CLAIMS:
        head = re.search(rf"^### {spec.id}: (.+)$", report, re.M)
        assert head, f"claim {spec.id} missing from the report"
        assert head.group(1) in C.VERDICTS
        section = report[head.end() :].split("\n### ", 1)[0].split("\n## ", 1)[0]
        for part in spec.parts:
            row = re.search(rf"^\| {re.escape(part.label)} \|(.+)$", section, re.M)
            assert row, f"{spec.id}: no row for part {part.label}"
            cells = [c.strip() for c in row.group(1).split("|")]
            assert re.fullmatch(r"[+-]\d+\.\d\d", cells[1]), cells  # the margin
            assert re.fullmatch(r"\[[+-]\d+\.\d\d, [+-]\d+\.\d\d\]", cells[2]), cells  # its CI
            assert cells[3].strip("*") in C.VERDICTS
    with (out / "tables" / "claims.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["id"] for r in rows} == {s.id for s in ALL_CLAIMS}
    assert len(rows) == sum(len(s.parts) for s in ALL_CLAIMS)
    for r in rows:
        assert r["part_verdict"] in C.VERDICTS and r["claim_verdict"] in C.VERDICTS
        assert math.isfinite(float(r["margin_point"])) and r["values"]
        assert math.isfinite(float(r["ci_low"])) and math.isfinite(float(r["ci_high"]))


def test_quick_run_writes_figures_tables_and_train_format_studies(quick_run, capsys) -> None:
    out, report = quick_run
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert len(links) == 5  # Fig. 3, 4, 5 and Fig. 6 for the rig and simulation studies
    for link in links:
        assert not Path(link).is_absolute() and (out / link).stat().st_size > 1000
    for table in (
        "table2_rig",
        "table2_simulation",
        "selection",
        "control_rig",
        "control_simulation",
        "ceiling",
        "claims",
        "curves",
    ):
        assert (out / "tables" / f"{table}.csv").stat().st_size > 0, table
    for name in ("simulation", "selection-stochastic", "selection-deterministic", "rig"):
        study = out / "studies" / name
        for f in ("config.toml", "episodes.parquet", "metrics.json"):
            assert (study / f).exists(), f"{name}/{f}"
    # airsled report works on a study (the train format)
    code, stdout, _ = run_cli(capsys, "report", str(out / "studies" / "rig"), "--paper")
    assert code == 0 and "A2C(λ) Off-PAC" in stdout
    rig = tomllib.loads((out / "studies" / "rig" / "config.toml").read_text())
    assert rig["selection"] == "deterministic" and rig["rig"]["model"] == "realistic"
    assert rig["agent"]["alpha"] == AgentParams().alpha_rig
    doc = json.loads((out / "tables" / "claims.json").read_text())
    assert [c["id"] for c in doc["claims"]] == [s.id for s in ALL_CLAIMS]
    marker = tomllib.loads((out / R.MARKER).read_text())
    assert set(marker["verdicts"]) == {s.id for s in ALL_CLAIMS}
    assert not list(out.parent.glob(".*.partial"))  # the staging folder is gone


def test_an_existing_out_is_never_replaced_silently(quick_run, tmp_path, capsys) -> None:
    out, report = quick_run
    code, _, err = run_cli(capsys, "reproduce", "--quick", "--out", str(out))
    assert code == 2 and "already exists" in err and "--overwrite" in err
    assert (out / "REPORT.md").read_text() == report
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    code, _, err = run_cli(capsys, "reproduce", "--quick", "--out", str(foreign), "--overwrite")
    assert code == 2 and "not written by airsled reproduce" in err
    assert (foreign / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--n-seeds", "0"], "--n-seeds"),
        (["--seeds", "3-1"], "--seeds"),
        (["--episodes", "3"], "--episodes"),
        (["--jobs", "-1"], "--jobs"),
        (["--n-powered-seeds", "1"], "--n-powered-seeds"),
        (["--set", "rig.track_ends=wall"], "track_ends must be one of stop, bounce, clip"),
        (["--set", "agent.nope=1"], "unknown setting 'agent.nope'"),
        (["--sim-selection", "greedy"], "--sim-selection"),
        (["--rig-profile", "no/such/profile.toml"], "no such file"),
    ],
)
def test_bad_options_give_one_line_and_exit_2(tmp_path, capsys, flags, message) -> None:
    out = tmp_path / "r"
    code, _, err = run_cli(capsys, "reproduce", "--quick", "--out", str(out), *flags)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


# --------------------------------------------------------------------------------------
# The plan: the paper's settings for each study
# --------------------------------------------------------------------------------------
def test_full_plan_takes_the_papers_settings() -> None:
    studies = {s.name: s for s in R.plan_studies(R.Options())}
    agent = AgentParams()
    sim, rig = studies["simulation"].config, studies["rig"].config
    assert sim.selection == "stochastic" and sim.rig.model == "ideal"
    # every study runs the powered count; its first seeds are the paper's count
    assert sim.seeds == tuple(range(R.POWERED_SEEDS)) and sim.agent.alpha == agent.alpha
    assert studies["simulation"].n_paper == 10 and studies["rig"].n_paper == 5
    assert rig.selection == "deterministic" and rig.rig.model == "realistic"
    assert rig.seeds == tuple(range(R.POWERED_SEEDS)) and rig.agent.alpha == agent.alpha_rig
    assert len(rig.algos) * len(rig.variants) == 9 == len(sim.algos) * len(sim.variants)
    for mode in ("stochastic", "deterministic"):
        sel = studies[f"selection-{mode}"].config
        assert (sel.algos, sel.variants, sel.selection) == (("ppo",), ("base",), mode)
        assert (sel.rig, sel.agent, sel.seeds) == (rig.rig, rig.agent, rig.seeds)
    assert all(s.config.scheme.n_episodes == 101 for s in studies.values())
    assert not R.Options().reduced


def test_quick_and_overrides_shrink_every_study_and_are_in_the_command() -> None:
    quick = {s.name: s for s in R.plan_studies(R.Options(quick=True))}
    assert all(s.n_paper == 3 and s.config.scheme.n_episodes == 21 for s in quick.values())
    assert all(s.config.seeds == tuple(range(5)) for s in quick.values())  # powered: 5
    opts = R.Options(
        n_seeds=4,
        episodes=41,
        jobs=2,
        sim_selection="deterministic",
        n_powered_seeds=0,
        settings=(("agent.episode_end", "bootstrap"), ("agent.replay_critic", True)),
    )
    plan = {s.name: s.config for s in R.plan_studies(opts)}
    assert all(len(c.seeds) == 4 and c.scheme.n_episodes == 41 for c in plan.values())
    assert plan["simulation"].selection == "deterministic"
    assert all(c.agent.episode_end == "bootstrap" and c.agent.replay_critic for c in plan.values())
    assert opts.reduced and R.Options(quick=True).reduced
    assert opts.command(Path("out")) == (
        "airsled reproduce --out out --n-seeds 4 --episodes 41 --jobs 2 "
        "--set agent.episode_end=bootstrap --set agent.replay_critic=true "
        "--n-powered-seeds 0 --sim-selection deterministic"
    )
    listed = R.Options(seeds=(0, 3, 7), n_seeds=2)  # the seeds, the first 2 for the paper
    plan = {s.name: s for s in R.plan_studies(listed)}
    assert all(s.config.seeds == (0, 3, 7) and s.n_paper == 2 for s in plan.values())
    assert listed.command(Path("o")) == "airsled reproduce --out o --seeds 0,3,7 --n-seeds 2"


def test_each_study_names_the_train_command_that_reruns_it() -> None:
    rig = next(s for s in R.plan_studies(R.Options(n_powered_seeds=0)) if s.name == "rig")
    assert rig.train_command(Path("lab.toml")) == (
        "airsled train --algo all --variant all --selection deterministic --seeds 0-4 "
        "--episodes 101 --model realistic --alpha 0.001 --rig-profile lab.toml --out studies/rig"
    )


# --------------------------------------------------------------------------------------
# Verdict rules
# --------------------------------------------------------------------------------------
def test_verdict_follows_the_ci_of_the_margin() -> None:
    assert C.verdict_from_ci(0.1, 3.0) == C.HOLDS
    assert C.verdict_from_ci(-3.0, -0.1) == C.DOES_NOT_HOLD
    assert C.verdict_from_ci(-1.0, 1.0) == C.INCONCLUSIVE
    assert C.verdict_from_ci(0.0, 1.0) == C.INCONCLUSIVE  # touching 0 does not exclude it
    assert C.verdict_from_ci(math.nan, math.nan) == C.INCONCLUSIVE  # fewer than 2 seeds


def test_a_claim_holds_only_if_every_part_holds() -> None:
    H, F, I = C.HOLDS, C.DOES_NOT_HOLD, C.INCONCLUSIVE
    assert C.combine_verdicts([H, H, H]) == H
    assert C.combine_verdicts([H, I, H]) == I
    assert C.combine_verdicts([H, I, F]) == F
    with pytest.raises(ValueError):
        C.combine_verdicts([])


def test_bootstrap_margin_is_nan_below_two_seeds_and_the_point_when_constant() -> None:
    def diff(s: list[np.ndarray]) -> np.ndarray:
        return s[0].mean(axis=(-2, -1)) - s[1].mean(axis=(-2, -1))

    point, lo, hi = C.bootstrap_margin([np.ones((1, 3)), np.zeros((4, 3))], diff)
    assert point == 1.0 and math.isnan(lo) and math.isnan(hi)
    point, lo, hi = C.bootstrap_margin([np.ones((4, 3)), np.zeros((4, 3))], diff)
    assert (point, lo, hi) == (1.0, 1.0, 1.0)
    a = np.random.default_rng(0).normal(size=(6, 4))
    assert C.bootstrap_margin([a, a - 5.0], diff)[1] > 0  # a clear difference holds


def test_vectorised_measures_equal_the_papers_measures_in_metrics() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        r = rng.normal(-10, rng.uniform(1, 8), size=(5, 26)).cumsum(axis=1) / 5
        base = rng.normal(-12, 4, size=(5, 26))
        mean, std = metrics.curve(r)
        b = r[np.newaxis]
        assert C.max_avg(b)[0] == pytest.approx(metrics.max_avg_reward(mean))
        ttbm = metrics.ttbm(mean, metrics.max_avg_reward(base.mean(axis=0)))
        assert C.ttbm_censored(b, base[np.newaxis])[0] == (26 if ttbm is None else ttbm)
        assert C.ttbm_censored(b, None)[0] == metrics.ttbm(mean, None, is_base=True)
        first, total = metrics.sigma_below(std)
        assert C.sigma4_first(b)[0] == (26 if first is None else first)
        assert C.sigma4_total(b)[0] == total
        assert C.early_return(b)[0] == pytest.approx(r[:, 1:6].mean())
        assert C.final_return(b)[0] == pytest.approx(r[:, -metrics.FINAL_K :].mean())


# --------------------------------------------------------------------------------------
# Every claim's rule through all three outcomes, on constructed data
# --------------------------------------------------------------------------------------
N_SEEDS, N_TESTS = 5, 26
# Learning curves, per kind: (final level, time constant in test episodes, spread across seeds),
# mean(t) = level + (-60 - level) exp(-t / tau). For σ<4 "weak" spreads more widely (its std
# across 5 seeds stays far above 4); for TTBM hardly at all (a slow clean rise peaks at the end).
CURVES = {
    "default": {"strong": (-5.0, 1.5, 1.0), "weak": (-40.0, 12.0, 15.0), "mid": (-20.0, 5.0, 4.0)},
    "sigma": {"strong": (-5.0, 1.5, 1.0), "weak": (-40.0, 12.0, 30.0), "mid": (-20.0, 5.0, 4.0)},
    "ttbm": {"strong": (-5.0, 1.5, 1.0), "weak": (-40.0, 12.0, 0.5), "mid": (-20.0, 5.0, 4.0)},
}
# Control tests, per kind: (combined mean, its spread, settling mean, its spread)
CONTROLS = {"strong": (-6.0, 0.5, 3.0, 0.3), "weak": (-30.0, 3.0, 15.0, 1.0),
            "mid": (-15.0, 5.0, 8.0, 3.0)}  # fmt: skip
COLUMN = {"control_combined": 0, "settling_0.2": 1, "settling_1.0": 2}


def constructed(spec: C.ClaimSpec, outcome: str, seed: int = 1) -> dict[C.Key, np.ndarray]:
    """Data on which ``spec`` should come out as ``outcome``.

    holds: the favoured variants strong (fast, high, alike across seeds), the others weak;
    does not hold: the reverse; inconclusive: each favoured variant *ties* with the strongest
    other (the same seeds' data; for TTBM, the base's data raised by 0.01 at the base's best test
    episode, so that both reach the base's maximum at the same test), the rest weak.
    """
    kinds: dict[tuple[C.Key, int], str] = {}

    def assign(key: C.Key, column: int, kind: str) -> None:
        assert kinds.setdefault((key, column), kind) == kind, f"{spec.id}: conflicting roles"

    for part in spec.parts:
        column = COLUMN.get(part.measure, 0)
        for key in part.favoured:
            assign(key, column, {"holds": "strong", "does not hold": "weak"}.get(outcome, "mid"))
        for i, key in enumerate(part.others):
            if outcome == "inconclusive":
                assign(key, column, "mid" if i == 0 else "weak")
            else:
                assign(key, column, "weak" if outcome == "holds" else "strong")
    rng = np.random.default_rng(seed)
    keys = list(dict.fromkeys(k for k, _ in kinds))
    control = C.MEASURES[spec.measure].data == "control"
    family = {"ttbm": "ttbm", "sigma4_first": "sigma", "sigma4_total": "sigma"}
    curves = CURVES[family.get(spec.measure, "default")]
    data: dict[C.Key, np.ndarray] = {}
    for key in keys:
        if control:
            cols = []
            for column in range(3):
                mu, sd, s_mu, s_sd = CONTROLS[kinds.get((key, column), "mid")]
                if column == 0:
                    cols.append(mu + sd * rng.standard_normal(N_SEEDS))
                else:
                    cols.append(np.clip(s_mu + s_sd * rng.standard_normal(N_SEEDS), 0.05, 20.0))
            data[key] = np.column_stack(cols)
        else:
            level, tau, spread = curves[kinds[(key, 0)]]
            mean = level + (-60.0 - level) * np.exp(-np.arange(N_TESTS) / tau)
            data[key] = mean + spread * rng.standard_normal((N_SEEDS, N_TESTS))
    if outcome == "inconclusive":
        if control:  # one combined reward for all: every variant's best seed is the same seed
            for key in keys:
                data[key][:, 0] = data[keys[0]][:, 0]
        for part in spec.parts:
            favoured, other = part.favoured[0], part.others[0]
            if part.measure == "ttbm":
                base, variant = (favoured, other) if favoured[1] == "base" else (other, favoured)
                tie = data[base].copy()
                tie[:, np.argmax(tie.mean(axis=0))] += 0.01
                data[variant] = tie
                continue
            column = COLUMN.get(part.measure, 0)
            for key in part.favoured:
                if control:
                    data[key][:, column] = data[other][:, column]
                else:
                    data[key] = data[other].copy()
    return data


@pytest.mark.parametrize("outcome", C.VERDICTS)
@pytest.mark.parametrize("spec", ALL_CLAIMS, ids=lambda s: s.id)
def test_every_claim_rule_reaches_each_outcome_on_constructed_data(spec, outcome) -> None:
    result = C.evaluate(spec, constructed(spec, outcome))
    assert result.verdict == outcome, [(p.comparison.label, p.margin, p.low, p.high)
                                       for p in result.parts]  # fmt: skip
    assert all(p.verdict == outcome for p in result.parts)
    assert all(math.isfinite(x) for p in result.parts for x in (p.margin, p.low, p.high))


def test_every_claim_is_evaluated_once_per_run() -> None:
    ids = [s.id for s in ALL_CLAIMS]
    assert len(ids) == len(set(ids))
    assert {s.study for s in ALL_CLAIMS} == {"simulation", "selection", "rig"}
    # paper §3.3's simulation claims and Table 2's orderings are all there
    assert {"SIM-1", "SIM-2", "SIM-3", "SIM-4"} <= set(ids)
    assert {"RIG-1", "RIG-2", "RIG-3", "RIG-4", "RIG-5", "RIG-6", "RIG-10"} <= set(ids)
