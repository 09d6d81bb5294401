"""``airsled readings`` and the powered verdicts of ``airsled reproduce`` (docs/readings.md).

The study's command end to end (--quick), the golden numbers of today's ``stop`` reading, the
powered-verdict logic and the pinned share on constructed data, the best-combination rule, and
bad input (one line, exit 2, nothing written).
"""

from __future__ import annotations

import csv
import json
import math
import re
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from airsled.experiments import claims as C
from airsled.experiments import judge as J
from airsled.params import ALGORITHMS, VARIANTS
from airsled.studies import plan as S
from airsled.studies import registry as REG
from airsled.studies.readings import study as RD
from airsled.studies.readings.report import READINGS_SECTIONS
from clitools import exit_code, run_cli

GOLDEN = Path(__file__).parent / "data" / "golden_quick_stop.json"
ALL_CLAIMS = C.simulation_claims() + C.selection_claims() + C.rig_claims()


# --------------------------------------------------------------------------------------
# End to end: airsled readings --quick
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick_study(tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("readings") / "readings"
    assert exit_code(*["readings", "--quick", "--out", str(out)]) == 0
    return out, (out / "READINGS.md").read_text()


def test_quick_study_stage_times_are_durations_within_the_wall_time(quick_study) -> None:
    import tomllib

    out, _ = quick_study
    doc = tomllib.loads((out / "readings.toml").read_text())
    times = doc["timings_s"]
    assert any(k.startswith("training: ") for k in times)
    assert all(0.0 <= t <= doc["wall_s"] + 1e-6 for t in times.values()), times


def test_quick_study_writes_every_section_table_and_figure(quick_study) -> None:
    out, text = quick_study
    positions = [text.find(f"\n{s}\n") for s in READINGS_SECTIONS]
    assert -1 not in positions, positions
    assert positions == sorted(positions)
    assert "This is a reduced run" in text and "`airsled readings --out" in text
    for name in ("summary", "matrix", "table2"):
        assert (out / "tables" / f"{name}.csv").stat().st_size > 0
        json.loads((out / "tables" / f"{name}.json").read_text())
    marker = tomllib.loads((out / RD.MARKER).read_text())
    labels = marker["variants"]
    assert labels[0] == "default" and len(labels) >= 3
    # one figure per consequential variant, linked relatively
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(marker["consequential"])
    for link in links:
        assert not Path(link).is_absolute() and (out / link).stat().st_size > 1000
    assert not list(out.parent.glob(".*.partial"))


def test_quick_matrix_has_every_claim_part_for_every_variant_at_both_counts(quick_study) -> None:
    out, text = quick_study
    labels = tomllib.loads((out / RD.MARKER).read_text())["variants"]
    with (out / "tables" / "matrix.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    n_parts = sum(len(s.parts) for s in ALL_CLAIMS)
    assert len(rows) == len(labels) * 2 * n_parts
    for r in rows:
        assert r["claim_verdict"] in C.VERDICTS and r["part_verdict"] in C.VERDICTS
        assert r["count"] in ("paper", "powered")
        assert math.isfinite(float(r["margin"]))
    # the Markdown matrix: one row per claim, one column per variant, each cell verdict+CI
    head = text.split("## Claims × readings", 1)[1]
    for spec in ALL_CLAIMS:
        row = re.search(rf"^\| {re.escape(spec.id)} \|(.+)$", head, re.M)
        assert row, spec.id
        cells = [c.strip() for c in row.group(1).strip(" |").split("|")]
        assert len(cells) == len(labels)
        for cell in cells:
            assert re.match(r"(\*\*holds\*\*|\*\*fails\*\*|\?) [+-]\d+\.\d\d \[", cell), cell


def test_quick_summary_has_distance_pinned_and_returns_per_variant(quick_study) -> None:
    out, _ = quick_study
    doc = json.loads((out / "tables" / "summary.json").read_text())
    assert doc["best_rule"] == RD.BEST_RULE
    for row in doc["rows"]:
        for key in ("rmse_max_avg", "rmse_ttbm", "simulation_pinned_share", "rig_pinned_share",
                    "simulation_final_return", "rig_max_avg", "powered_holds"):  # fmt: skip
            assert row[key] is not None, (row["variant"], key)
        assert 0.0 <= row["rig_pinned_share"] <= 1.0
        both = row["rig_pinned_bottom"] + row["rig_pinned_top"]
        assert both == pytest.approx(row["rig_pinned_share"])
    t2 = json.loads((out / "tables" / "table2.json").read_text())["rows"]
    assert {r["variant"] for r in t2} == {r["variant"] for r in doc["rows"]}
    assert all(r["paper_max_avg"] is not None for r in t2)


def test_an_existing_out_is_never_replaced_silently(quick_study, tmp_path, capsys) -> None:
    out, text = quick_study
    code, _, err = run_cli(capsys, "readings", "--quick", "--out", str(out))
    assert code == 2 and "already exists" in err and len(err.strip().splitlines()) == 1
    assert "\x1b" not in err  # piped: no control characters
    assert (out / "READINGS.md").read_text() == text
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    code, _, err = run_cli(capsys, "readings", "--quick", "--out", str(foreign), "--overwrite")
    assert code == 2 and "not written by airsled readings" in err
    assert (foreign / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--only", "rig.no_such_reading"], "unknown reading 'rig.no_such_reading'"),
        (["--only", "agent.episode_end=sideways"], "choose from terminal, bootstrap"),
        (["--only", "rig.velocity_estimate", "--studies", "simulation"], "realistic model only"),
        (["--set", "agent.episode_end=sideways"], "episode_end"),
        (["--set", "agent.no_such_key=1"], "unknown setting 'agent.no_such_key'"),
        (["--set", "episode_end"], "KEY=VALUE"),
        (["--set", "rig.restitution=1.5"], "rig.restitution: restitution must be in (0, 1]"),
        (["--set", "rig.speed_limit=-1"], "rig.speed_limit: speed_limit must be in (0, 100]"),
        (["--set", "rig.track_ends=wall"], "track_ends must be one of stop, bounce, clip"),
        (["--studies", "table2"], "choose from simulation, rig"),
        (["--n-seeds", "1"], "--n-seeds"),
        (["--episodes", "3"], "--episodes"),
    ],
)
def test_bad_input_gives_one_line_and_exit_2_and_writes_nothing(
    tmp_path, capsys, flags, message
) -> None:
    out = tmp_path / "r"
    code, _, err = run_cli(capsys, "readings", "--quick", "--out", str(out), *flags)
    assert code == 2, err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_bad_setting_names_the_key_and_the_allowed_values() -> None:
    with pytest.raises(S.ReproduceError, match=r"agent\.episode_end.*terminal, bootstrap"):
        S.apply_settings(REG._base_config("ideal"), (("agent.episode_end", "sideways"),))


# --------------------------------------------------------------------------------------
# Golden: today's readings still give today's numbers
# --------------------------------------------------------------------------------------
def test_todays_readings_give_the_golden_verdicts_and_margins(tmp_path) -> None:
    """``reproduce --quick`` under TODAY's readings (the 'stop' track ends and the rest as
    before the readings study) reproduces the numbers recorded before the split, part by part."""
    from airsled.studies.reproduce.study import reproduce

    golden = json.loads(GOLDEN.read_text())["claims"]
    options = S.Options(quick=True, n_powered_seeds=0, settings=REG.today_settings())
    rep = reproduce(tmp_path / "r", options)
    got = {c.spec.id: c for c in rep.claims}
    assert [c["id"] for c in golden] == list(got)
    for g in golden:
        c = got[g["id"]]
        assert c.verdict == g["verdict"], g["id"]
        for gp, p in zip(g["parts"], c.parts, strict=True):
            assert p.comparison.label == gp["part"]
            assert p.margin == pytest.approx(gp["point"], abs=1e-9), (g["id"], gp["part"])
            assert p.low == pytest.approx(gp["ci_low"], abs=1e-9)
            assert p.high == pytest.approx(gp["ci_high"], abs=1e-9)
            assert p.verdict == gp["verdict"]


# --------------------------------------------------------------------------------------
# Powered verdicts on constructed data
# --------------------------------------------------------------------------------------
def _curves(effect: float, n: int, seed: int) -> dict[C.Key, np.ndarray]:
    """Test returns of the nine variants, Off-PAC ``effect`` above the others; each seed's
    level varies with std 10 (so the CI of a difference of means narrows as 1/sqrt(n))."""
    rng = np.random.default_rng(seed)
    out = {}
    for a in ALGORITHMS:
        for v in VARIANTS:
            shift = effect if v == "offpac" else 0.0
            seed_level = 10.0 * rng.standard_normal((n, 1))  # seeds differ, tests alike
            out[(a, v)] = -40.0 + shift + seed_level + rng.standard_normal((n, 26))
    return out


def _data(effect: float, n: int = 30) -> J.ClaimData:
    sim = _curves(effect, n, 1)
    rig = _curves(0.0, n, 2)
    rng = np.random.default_rng(3)
    control = {k: np.column_stack([rng.normal(-20, 3, n), rng.uniform(2, 20, (n, 2))])
               for k in rig}  # fmt: skip
    sel = {
        ("ppo", "stochastic"): rig[("ppo", "base")],
        ("ppo", "deterministic"): sim[("ppo", "er")],
    }
    return J.ClaimData(sim, sel, rig, control)


@pytest.fixture(scope="module")
def judged() -> tuple[J.ClaimData, J.Judgement, J.Judgement]:
    data = _data(8.0)
    paper, powered = J.judge_counts(
        data, {"simulation": 5, "selection": 5, "rig": 5}, data.n_seeds()
    )
    return data, paper, powered


def test_paper_count_verdicts_are_those_of_the_first_seeds(judged) -> None:
    data, paper, powered = judged
    assert paper.seeds == {"simulation": 5, "selection": 5, "rig": 5}
    assert powered.seeds == {"simulation": 30, "selection": 30, "rig": 30}
    sim1 = C.evaluate(C.simulation_claims()[0], J.first_seeds(data.simulation, 5))
    assert paper.by_id()["SIM-1"].parts == sim1.parts
    assert [c.spec.id for c in powered.claims] == [s.id for s in ALL_CLAIMS]


def test_a_small_effect_is_inconclusive_at_the_papers_count_and_holds_when_powered(
    judged,
) -> None:
    _, paper, powered = judged
    # SIM-1 (Off-PAC's early return above the base's): a true margin of 8, seeds' std 10
    assert paper.by_id()["SIM-1"].verdict == C.INCONCLUSIVE
    assert powered.by_id()["SIM-1"].verdict == C.HOLDS
    for p5, p30 in zip(paper.by_id()["SIM-1"].parts, powered.by_id()["SIM-1"].parts, strict=True):
        r5, r30 = J.resolvable_margin(p5), J.resolvable_margin(p30)
        assert r5 == pytest.approx((p5.high - p5.low) / 2)
        assert r30 < r5 / 1.5  # about sqrt(30 / 5) = 2.4 times narrower
        assert r30 < 8.0 < r5  # the effect lies between the two counts' resolution


def test_judging_a_subset_of_studies_uses_the_same_rules(judged) -> None:
    data, _, powered = judged
    sub = J.judge(data, {"simulation": 30}, "powered", ("simulation",))
    assert [c.spec.id for c in sub.claims] == ["SIM-1", "SIM-2", "SIM-3", "SIM-4"]
    for c in sub.claims:
        assert c.parts == powered.by_id()[c.spec.id].parts


def test_equal_counts_are_judged_once_and_the_document_has_both() -> None:
    data = _data(3.0, n=5)
    counts = {"simulation": 5, "selection": 5, "rig": 5}
    paper, powered = J.judge_counts(data, counts, counts)
    assert powered.claims is paper.claims
    doc = J.claims_document(paper, powered)
    assert len(doc) == len(ALL_CLAIMS)
    for d in doc:
        assert d["powered"]["n_seeds"] == 5 and d["powered"]["verdict"] in C.VERDICTS
        assert all("resolvable_margin" in p for p in d["parts"])
    assert math.isnan(J.resolvable_margin(
        C.PartResult(C.simulation_claims()[0].parts[0], {}, 1.0, math.nan, math.nan,
                     C.INCONCLUSIVE)))  # fmt: skip


# --------------------------------------------------------------------------------------
# Pinned share
# --------------------------------------------------------------------------------------
def test_is_pinned_needs_an_end_and_no_motion_away_from_it() -> None:
    L = 1.2
    cases = [  # (x, v, pinned)
        (0.0, 0.0, True), (1.2, 0.0, True), (1.195, 0.01, True), (0.005, -0.04, True),
        (1.2, 0.9, True),  # clip: x held at the top, the velocity into the end kept
        (0.0, -1.0, True),  # ... and at the bottom
        (0.6, 0.0, False),  # mid-track at rest
        (1.2, -0.3, False),  # leaving the top end (a bounce)
        (0.0, 0.2, False),  # leaving the bottom end
        (0.02, 0.0, False), (1.18, 0.0, False),  # outside the 1 cm zone
    ]  # fmt: skip
    x, v, want = (np.array(c) for c in zip(*cases, strict=True))
    assert S.is_pinned(x, v, L).tolist() == want.tolist()
    assert S.PIN_X_TOL == 0.01 and S.PIN_V_TOL == 0.05


def _record(kind: str, x: float, v: float, true: tuple[float, float] | None = None):
    return SimpleNamespace(
        kind=kind, end_x=x, end_v=v, end_true_x=None if true is None else true[0],
        end_true_v=None if true is None else true[1], ret=0.0,
    )  # fmt: skip


def test_pinned_share_counts_test_episodes_of_every_seed_on_the_true_state() -> None:
    profile = SimpleNamespace(track_length=1.2)
    from airsled.experiments.runner import RunSpec

    spec = lambda seed: RunSpec("a2c", "base", seed)  # noqa: E731
    runs = {
        spec(0): SimpleNamespace(profile=profile, records=[
            _record("test", 1.2, 0.0),  # pinned at the top
            _record("train", 1.2, 0.0),  # not a test episode
            _record("test", 0.6, 0.0),
        ]),
        spec(1): SimpleNamespace(profile=profile, records=[
            # the observation says the middle, the true state is at rest at the bottom
            _record("test", 0.6, 0.1, true=(0.0, 0.0)),
            _record("test", 1.2, 0.0, true=(1.1, 0.0)),  # and the reverse
            _record("test", 0.0, 0.5, true=(0.0, 0.5)),  # leaving the bottom end
        ]),
    }  # fmt: skip
    assert S.pinned_share(runs) == {("a2c", "base"): pytest.approx(2 / 5)}


def test_episode_records_carry_the_true_end_state_of_a_simulated_rig() -> None:
    from airsled.params import RigProfile, SchemeParams
    from airsled.scheme import Run

    run = Run(
        "a2c", "base", scheme=SchemeParams(n_episodes=2), profile=RigProfile(model="realistic")
    )
    run.run()
    rec = run.records[-1]
    assert (rec.end_true_x, rec.end_true_v) == run.rig.true_state()
    assert rec.end_true_x != rec.end_x  # the realistic model observes with noise


# --------------------------------------------------------------------------------------
# The registry, the variants and the best-combination rule
# --------------------------------------------------------------------------------------
def test_registry_names_keys_alternatives_and_models() -> None:
    reg = REG.registry()
    assert list(reg)[:2] == ["rig.track_ends", "agent.episode_end"]
    assert reg["rig.track_ends"].values == ("stop", "bounce", "bounce-e0.5", "clip")
    assert reg["rig.rig_restitution"].models == ("realistic",)
    assert "rig.restitution" in reg["rig.track_ends"].keys
    assert reg["rig.velocity_estimate"].models == ("realistic",)
    assert reg["agent.ppo_epochs"].algos == ("ppo",)
    assert (
        dict(reg["agent.critic_step"].alternative("fixed").settings)["agent.critic_alpha"] == 0.01
    )
    for r in REG.REGISTRY:
        for key in r.keys:
            assert key.split(".")[0] in S.SECTIONS
    assert {k for k, _ in REG.TODAY} == {
        k for r in REG.REGISTRY for k, _ in r.alternatives[0].settings
    }


def test_a_ppo_only_reading_reuses_the_defaults_other_runs() -> None:
    runner = RD._Runner(RD.ReadingsOptions(quick=True), lambda d, u: None)
    alt = next(a for a in REG.registry()["agent.ppo_epochs"].alternatives if a.value == "10")
    variant = RD._variant(REG.registry()["agent.ppo_epochs"], alt)
    base = {(name, cfg.algos[0]): key for key, name, cfg in runner.jobs(RD.Variant("default", ""))}
    for key, name, cfg in runner.jobs(variant):
        same = key == base[(name, cfg.algos[0])]
        assert same == (cfg.algos[0] != "ppo"), (name, cfg.algos)


@pytest.mark.parametrize("n", [2, 3, 7, 30])
def test_every_study_runs_the_asked_number_of_seeds(n) -> None:
    runner = RD._Runner(RD.ReadingsOptions(n_seeds=n), lambda d, u: None)
    assert {name: len(s.config.seeds) for name, s in runner.baseline.items()} == {
        "simulation": n, "selection-stochastic": n, "rig": n}  # fmt: skip


def test_settings_with_the_same_kernel_parameters_share_their_runs() -> None:
    runner = RD._Runner(RD.ReadingsOptions(quick=True), lambda d, u: None)
    reading = REG.registry()["agent.critic_step"]
    variant = RD._variant(reading, reading.alternative("fixed"))
    base = {(name, cfg.algos[0]): key for key, name, cfg in runner.jobs(RD.Variant("default", ""))}
    for key, name, cfg in runner.jobs(variant):
        # simulation: α = 0.01 is the fixed critic rate already; rig: α_rig = 1e-3 is not
        assert (key == base[(name, cfg.algos[0])]) == (name == "simulation"), name


def _result(label: str, reading: str, value: str, rmse: float) -> RD.VariantResult:
    v = RD.Variant(reading, value) if label != "default" else RD.Variant("default", "")
    empty = J.Judgement("powered", {}, [])
    return RD.VariantResult(v, {}, empty, empty, {}, {"rmse_max_avg": rmse})


def test_best_rule_takes_the_lowest_table2_rmse_per_reading_and_keeps_ties_default() -> None:
    reg = REG.registry()
    readings = (reg["agent.episode_end"], reg["agent.ppo_epochs"], reg["agent.replay_critic"])
    variants = (
        RD.Variant("default", ""),
        RD.Variant("agent.episode_end", "bootstrap"),
        RD.Variant("agent.ppo_epochs", "1"),
        RD.Variant("agent.ppo_epochs", "10"),
        RD.Variant("agent.replay_critic", "true"),
    )
    plan = RD.Plan(
        readings, {"agent.episode_end": "terminal", "agent.ppo_epochs": "4",
                   "agent.replay_critic": "false"}, variants, {},
    )  # fmt: skip
    results = {
        "default": _result("default", "", "", 10.0),
        "agent.episode_end=bootstrap": _result("x", "agent.episode_end", "bootstrap", 8.0),
        "agent.ppo_epochs=1": _result("x", "agent.ppo_epochs", "1", 9.0),
        "agent.ppo_epochs=10": _result("x", "agent.ppo_epochs", "10", 7.5),
        "agent.replay_critic=true": _result("x", "agent.replay_critic", "true", 10.0 - 1e-4),
    }
    chosen = RD.best_choice(plan, results)
    assert chosen == {"agent.episode_end": "bootstrap", "agent.ppo_epochs": "10",
                      "agent.replay_critic": "false"}  # fmt: skip
    best = RD.best_variant(plan, chosen)
    assert best is not None and best.value == "agent.episode_end=bootstrap + agent.ppo_epochs=10"
    assert dict(best.settings_for("ideal")) == {"agent.episode_end": "bootstrap",
                                                "agent.ppo_epochs": 10}  # fmt: skip
    keep = {k: plan.defaults[k] for k in chosen}
    assert RD.best_variant(plan, keep) is None


def test_table2_distance_is_zero_on_the_papers_table_and_ranks_agree() -> None:
    from airsled.metrics import PAPER_TABLE2

    table = {(r.algorithm, r.variant): {"max_avg": r.max_avg_reward, "ttbm": float(r.ttbm)}
             for r in PAPER_TABLE2}  # fmt: skip
    d = RD.table2_distance(table)
    assert d["rmse_max_avg"] == 0.0 and d["rmse_ttbm"] == 0.0
    assert d["spearman_max_avg"] == pytest.approx(1.0)
    worse = {k: {"max_avg": v["max_avg"] - 3.0, "ttbm": v["ttbm"]} for k, v in table.items()}
    assert RD.table2_distance(worse)["rmse_max_avg"] == pytest.approx(3.0)


def test_table2_groups_average_the_papers_count_over_disjoint_seed_groups() -> None:
    rng = np.random.default_rng(0)
    returns = {(a, v): rng.normal(-20, 5, (30, 26)) for a in ALGORITHMS for v in VARIANTS}
    t = RD.table2_groups(returns)
    r = returns[("a2c", "er")]
    groups = [C.max_avg(r[i * 5 : (i + 1) * 5][np.newaxis])[0] for i in range(6)]
    assert t[("a2c", "er")]["max_avg"] == pytest.approx(np.mean(groups))
    assert t[("a2c", "er")]["groups"] == 6 and t[("a2c", "er")]["group_size"] == 5
    assert t[("a2c", "er")]["max_avg_all"] == pytest.approx(C.max_avg(r[np.newaxis])[0])
    # max of a mean over 5 seeds is biased upward against the mean over 30
    assert t[("a2c", "er")]["max_avg"] > t[("a2c", "er")]["max_avg_all"]


def test_one_side_only_judges_its_own_claims(tmp_path, capsys) -> None:
    out = tmp_path / "r"
    code, stdout, err = run_cli(
        capsys, "readings", "--studies", "rig", "--only", "rig.velocity_estimate=true",
        "--n-seeds", "2", "--episodes", "5", "--out", str(out),
    )  # fmt: skip
    assert code == 0, err
    rows = list(csv.DictReader((out / "tables" / "matrix.csv").open()))
    assert {r["variant"] for r in rows} <= {"default", "rig.velocity_estimate=true", "best"}
    assert {r["claim"][:3] for r in rows} == {"SEL", "RIG"}
    summary = json.loads((out / "tables" / "summary.json").read_text())
    assert all(r["rmse_max_avg"] is not None for r in summary["rows"])
    assert "simulation_pinned_share" not in summary["rows"][0]
