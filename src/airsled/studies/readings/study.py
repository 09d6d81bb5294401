"""``airsled readings``: which readings of the paper its results depend on (docs/readings.md).

Where the paper is ambiguous, airsled makes the reading a named option (docs/algorithms.md).
:data:`~airsled.studies.registry.REGISTRY` lists those readings: each is a name,
the config key(s) it sets, its alternatives and the rig models it applies to. The study runs
the paper's studies (:mod:`airsled.studies.plan`: the simulation study, the rig study
and the selection study's stochastic arm) under the default and under each reading changed one
at a time, judges every claim on each (:mod:`airsled.experiments.judge`, the fixed rules of
:mod:`airsled.experiments.claims`), measures each variant's distance to the paper's Table 2,
and then runs the best combination found by :data:`BEST_RULE`, a rule fixed here before any
run.

Runs are shared wherever a reading cannot change them: a reading that applies only to the
realistic model (``rig.velocity_estimate``) reuses the default's simulation study, one that
applies only to PPO (``agent.ppo_epochs``) reuses the default's A2C and A2C(λ) runs, and runs
whose settings resolve to the same kernel parameters are shared (``agent.critic_step = fixed``
in the simulation study, where α is already the fixed 0.01). Each run is
trained once, its test returns, pinned share and (rig study) control test taken, and dropped.

Output (``DIR``)::

    READINGS.md               the study: matrix, distances, consequential readings, best
    readings.toml             the options, command, version and wall time of this study
    figures/fig3_*.png        per consequential reading: Fig. 3 under the default and under it
                              (fig5_*.png: Fig. 5, when the simulation study is unchanged)
    tables/summary.{csv,json} per variant: verdict counts, Table-2 distance, pinned, returns
    tables/matrix.{csv,json}  per variant x claim x part, at the paper's and the powered count
    tables/table2.{csv,json}  per variant x algorithm x variant: the rig study's Table 2
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from airsled import __version__
from airsled.config import RunConfig
from airsled.experiments import claims as claims_mod
from airsled.experiments import judge as judge_mod
from airsled.experiments.claims import DOES_NOT_HOLD, HOLDS, INCONCLUSIVE, Key
from airsled.experiments.judge import ClaimData, Judgement
from airsled.metrics import PAPER_TABLE2, variant_label
from airsled.params import ALGORITHMS
from airsled.studies import plan as studies_mod
from airsled.studies.options import QUICK_EPISODES, QUICK_SEEDS, StudyOptions
from airsled.studies.plan import (
    RIG_SEEDS,
    SIM_SEEDS,
    Options,
    ReproduceError,
    Study,
)
from airsled.studies.registry import (
    REGISTRY,
    TODAY,
    Alternative,
    Reading,
    _base_config,
    registry,
    supported,
)

__all__ = [
    "MARKER",
    "DEFAULT_OUT",
    "READINGS_SEEDS",
    "QUICK_SEEDS",
    "QUICK_EPISODES",
    "STUDY_CHOICES",
    "BEST_RULE",
    "Alternative",
    "Reading",
    "REGISTRY",
    "TODAY",
    "ReadingsOptions",
    "Variant",
    "VariantResult",
    "plan_variants",
    "table2_distance",
    "best_choice",
    "readings_study",
]

MARKER = "readings.toml"  # marks a directory as written by airsled readings
DEFAULT_OUT = Path("readings")
READINGS_SEEDS = (
    30  # seeds per variant in every study (project choice: at least 30, docs/readings.md)
)
STUDY_CHOICES = ("simulation", "rig")  # --studies; "rig" brings the selection study's arm
#: The studies of plan_studies that the readings study runs (the selection study's
#: deterministic arm is the rig study's PPO base: the same runs).
_RUN_STUDIES = {"simulation": ("simulation",), "rig": ("selection-stochastic", "rig")}
_CLAIM_STUDIES = {"simulation": ("simulation",), "rig": ("selection", "rig")}

BEST_RULE = (
    "For each reading, the alternative (the default included) whose rig study is closest to "
    "the paper's Table 2: the lowest RMSE over the nine max avg. rewards, each the mean over "
    "disjoint groups of the paper's 5 seeds; a tie (within 0.005) keeps the default. The best "
    "combination sets every reading to its chosen alternative at once. The rule reads no claim "
    "verdict, so no reading is chosen to make a claim hold."
)
TIE = 0.005  # RMSE difference (reward units) below which the default is kept


# --------------------------------------------------------------------------------------
# Options and variants
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReadingsOptions(StudyOptions):
    """The flags of ``airsled readings``: the shared ones (every study runs the same seeds, by
    default 0-29, ``--quick`` 0-2), the readings to run and the studies to run them on."""

    only: tuple[str, ...] = ()  # NAME or NAME=VALUE
    studies: tuple[str, ...] = STUDY_CHOICES

    name: ClassVar[str] = "readings"
    min_seeds: ClassVar[int] = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        bad = [s for s in self.studies if s not in STUDY_CHOICES]
        if bad or not self.studies:
            raise ReproduceError(
                f"unknown --studies {','.join(bad) or '(none)'}; choose from "
                f"{', '.join(STUDY_CHOICES)} (comma-separated)"
            )

    @property
    def run_seeds(self) -> tuple[int, ...]:
        """The seeds of every variant in every study."""
        return self.seed_list(READINGS_SEEDS)

    def study_options(self) -> Options:
        """The options of the studies: every study runs :attr:`run_seeds`, and the paper's
        counts are their first seeds (judge_counts)."""
        return Options(
            quick=self.quick,
            seeds=self.run_seeds,
            episodes=self.n_episodes,
            jobs=self.jobs,
            rig_profile=self.rig_profile,
            settings=self.settings,
        )

    def command(self, out: Path) -> str:
        own: list[str] = []
        if tuple(self.studies) != STUDY_CHOICES:
            own += ["--studies", ",".join(self.studies)]
        for o in self.only:
            own += ["--only", o]
        return self.command_line(out, *own)


@dataclass(frozen=True)
class Variant:
    """The baseline with one reading (or the best combination) changed."""

    reading: str  # "default", a reading's name, or "best"
    value: str  # the alternative ("" for the default; "+"-joined for the best combination)
    settings_by_model: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    algos: tuple[str, ...] = ALGORITHMS

    @property
    def label(self) -> str:
        if self.reading in ("default", "best"):
            return self.reading
        return f"{self.reading}={self.value}"

    def settings_for(self, model: str) -> tuple[tuple[str, Any], ...]:
        return dict(self.settings_by_model).get(model, ())


def _variant(reading: Reading, alt: Alternative) -> Variant:
    return Variant(
        reading.name,
        alt.value,
        tuple((m, alt.settings) for m in reading.models),
        reading.algos,
    )


def _current_value(reading: Reading, options: ReadingsOptions) -> str | None:
    """The alternative the baseline already is (None: none of them)."""
    model = reading.models[-1]
    cfg = studies_mod.apply_settings(_base_config(model), options.settings)
    sections = {"rig": cfg.rig, "agent": cfg.agent, "scheme": cfg.scheme}
    for alt in reading.alternatives:
        if all(
            hasattr(sections[k.split(".")[0]], k.split(".")[1])
            and getattr(sections[k.split(".")[0]], k.split(".")[1]) == v
            for k, v in alt.settings
        ):
            return alt.value
    return None


@dataclass(frozen=True)
class Plan:
    """What a readings study runs: the one-at-a-time variants and the readings skipped."""

    readings: tuple[Reading, ...]
    defaults: dict[str, str | None]  # reading -> the baseline's alternative
    variants: tuple[Variant, ...]  # one-at-a-time (the default first)
    skipped: dict[str, str]  # reading -> why not run (not in this build)
    usable: frozenset[tuple[str, str]] = frozenset()  # (reading, value) this build accepts


def plan_variants(options: ReadingsOptions) -> Plan:
    """Check --only / --set / --studies and list the variants; raises ReproduceError."""
    reg = registry()
    models = {"ideal" if s == "simulation" else "realistic" for s in options.studies}
    for k, v in options.settings:  # a bad --set fails here, naming the key
        studies_mod.apply_settings(_base_config("realistic"), ((k, v),))
    wanted: dict[str, str | None] = {}
    for item in options.only:
        name, eq, value = item.partition("=")
        if name not in reg:
            raise ReproduceError(
                f"unknown reading {name!r} in --only; choose from {', '.join(reg)}"
            )
        reading = reg[name]
        if eq:
            reading.alternative(value)  # raises naming the allowed values
        if not models & set(reading.models):
            raise ReproduceError(
                f"reading {name} applies to the {' and '.join(reading.models)} model only, and "
                f"--studies {','.join(options.studies)} runs the {' and '.join(sorted(models))} "
                "model; add the rig study to --studies or drop it from --only"
            )
        wanted[name] = value if eq else None
    chosen = [reg[n] for n in wanted] if wanted else [r for r in REGISTRY if models & set(r.models)]
    skipped: dict[str, str] = {}
    defaults: dict[str, str | None] = {}
    variants = [Variant("default", "")]
    readings = []
    accepted: set[tuple[str, str]] = set()
    for reading in chosen:
        model = sorted(models & set(reading.models))[-1]
        usable = [a for a in reading.alternatives if supported(a.settings, model)]
        accepted |= {(reading.name, a.value) for a in usable}
        value = wanted.get(reading.name)
        if value is not None and reading.alternative(value) not in usable:
            keys = ", ".join(k for k, _ in reading.alternative(value).settings)
            raise ReproduceError(
                f"reading {reading.name}={value} needs {keys} with that value, which this build "
                "of airsled does not have"
            )
        if len(usable) < 2 and value is None:
            why = "this build has no option for it" if not usable else "this build has one value"
            if wanted:
                raise ReproduceError(
                    f"reading {reading.name} cannot run: {why} (it needs {', '.join(reading.keys)})"
                )
            skipped[reading.name] = why
            continue
        readings.append(reading)
        current = _current_value(reading, options)
        defaults[reading.name] = current
        for alt in usable:
            if alt.value == current or (value is not None and alt.value != value):
                continue
            variants.append(_variant(reading, alt))
    return Plan(tuple(readings), defaults, tuple(variants), skipped, frozenset(accepted))


# --------------------------------------------------------------------------------------
# Measures of a variant
# --------------------------------------------------------------------------------------
def table2_groups(returns: Mapping[Key, np.ndarray], group: int = RIG_SEEDS) -> dict[Key, dict]:
    """Table 2's max avg. reward and TTBM per variant at the paper's seed count: each the mean
    over disjoint groups of ``group`` consecutive seeds (all seeds as one group when fewer),
    and over all seeds at once (``*_all``). TTBM never reached counts as n_tests."""
    out: dict[Key, dict] = {}
    for key, r in returns.items():
        n = r.shape[0]
        g = max(1, n // group)
        size = group if n >= group else n
        grouped = r[: g * size].reshape(g, size, r.shape[1])
        base = returns.get((key[0], "base"))
        if base is None:
            continue
        bgrouped = base[: g * size].reshape(g, size, base.shape[1])
        ttbm = claims_mod.ttbm_censored(grouped, None if key[1] == "base" else bgrouped)
        ttbm_all = claims_mod.ttbm_censored(
            r[np.newaxis], None if key[1] == "base" else base[np.newaxis]
        )
        out[key] = {
            "max_avg": float(claims_mod.max_avg(grouped).mean()),
            "ttbm": float(ttbm.mean()),
            "max_avg_all": float(claims_mod.max_avg(r[np.newaxis])[0]),
            "ttbm_all": float(ttbm_all[0]),
            "groups": int(g),
            "group_size": int(size),
        }
    return out


def table2_distance(table: Mapping[Key, Mapping[str, float]]) -> dict[str, float]:
    """RMSE and Spearman rank correlation of our Table 2 against the paper's (nine rows)."""
    from scipy import stats

    paper = {(r.algorithm, r.variant): r for r in PAPER_TABLE2}
    keys = [k for k in paper if k in table]
    out: dict[str, float] = {"n": float(len(keys))}
    for measure, attr in (("max_avg", "max_avg_reward"), ("ttbm", "ttbm")):
        ours = np.array([table[k][measure] for k in keys], dtype=float)
        ref = np.array([float(getattr(paper[k], attr)) for k in keys], dtype=float)
        out[f"rmse_{measure}"] = float(np.sqrt(np.mean((ours - ref) ** 2))) if keys else math.nan
        if len(keys) >= 3 and np.ptp(ours) > 0 and np.ptp(ref) > 0:
            out[f"spearman_{measure}"] = float(stats.spearmanr(ours, ref).statistic)
        else:
            out[f"spearman_{measure}"] = math.nan
    return out


@dataclass
class StudyData:
    """One study of one variant: per-seed test returns, pinned counts, control rows."""

    returns: dict[Key, np.ndarray] = field(default_factory=dict)
    #: test episodes ending pinned: (at the bottom end, at the top end, test episodes)
    pinned: dict[Key, tuple[int, int, int]] = field(default_factory=dict)
    control: dict[Key, np.ndarray] = field(default_factory=dict)

    def merge(self, other: StudyData) -> None:
        self.returns.update(other.returns)
        self.pinned.update(other.pinned)
        self.control.update(other.control)

    def pinned_share(self, end: str = "both") -> float:
        """Share of the test episodes that end pinned at ``end``: "bottom", "top" or "both"."""
        total = sum(t for *_, t in self.pinned.values())
        bottom = sum(b for b, _, _ in self.pinned.values())
        top = sum(t for _, t, _ in self.pinned.values())
        n = {"bottom": bottom, "top": top, "both": bottom + top}[end]
        return n / total if total else math.nan


@dataclass
class VariantResult:
    """Everything the report says about one variant."""

    variant: Variant
    studies: dict[str, StudyData]
    paper: Judgement
    powered: Judgement
    table2: dict[Key, dict]
    distance: dict[str, float]

    def summary(self) -> dict[str, Any]:
        """The variant's row of the per-reading table (JSON-ready)."""
        row: dict[str, Any] = {"variant": self.variant.label, "reading": self.variant.reading,
                               "value": self.variant.value}  # fmt: skip
        for label, j in (("powered", self.powered), ("paper", self.paper)):
            c = judge_mod.verdict_counts(j)
            row[f"{label}_holds"] = c[HOLDS]
            row[f"{label}_does_not_hold"] = c[DOES_NOT_HOLD]
            row[f"{label}_inconclusive"] = c[INCONCLUSIVE]
        row.update({k: _finite(v) for k, v in self.distance.items()})
        for name, data in self.studies.items():
            if not data.returns:
                continue
            finals = [claims_mod.final_return(r[np.newaxis])[0] for r in data.returns.values()]
            maxes = [claims_mod.max_avg(r[np.newaxis])[0] for r in data.returns.values()]
            row[f"{name}_pinned_share"] = _finite(data.pinned_share())
            row[f"{name}_pinned_bottom"] = _finite(data.pinned_share("bottom"))
            row[f"{name}_pinned_top"] = _finite(data.pinned_share("top"))
            row[f"{name}_final_return"] = _finite(float(np.mean(finals)))
            row[f"{name}_max_avg"] = _finite(float(np.mean(maxes)))
            if name == "simulation":
                gains = [
                    claims_mod.final_return(r[np.newaxis])[0] - r[:, 0].mean()
                    for r in data.returns.values()
                ]
                row["simulation_min_gain"] = _finite(float(np.min(gains)))
        return row


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def best_choice(plan: Plan, results: Mapping[str, VariantResult]) -> dict[str, str | None]:
    """:data:`BEST_RULE`: per reading, the alternative with the lowest Table-2 RMSE of max avg.

    ``results`` by variant label (``"default"`` and ``"NAME=VALUE"``). Returns reading ->
    chosen value (the baseline's value where it is kept; None when the baseline is none of the
    alternatives and it is kept)."""
    default = results["default"].distance.get("rmse_max_avg", math.nan)
    chosen: dict[str, str | None] = {}
    for reading in plan.readings:
        best_value, best = plan.defaults[reading.name], default
        for v in plan.variants:
            if v.reading != reading.name:
                continue
            rmse = results[v.label].distance.get("rmse_max_avg", math.nan)
            if math.isfinite(rmse) and (not math.isfinite(best) or rmse < best - TIE):
                best_value, best = v.value, rmse
        chosen[reading.name] = best_value
    return chosen


def best_variant(plan: Plan, chosen: Mapping[str, str | None]) -> Variant | None:
    """The combination of the chosen alternatives (None: every reading keeps its default)."""
    changed = [
        (r, r.alternative(chosen[r.name]))
        for r in plan.readings
        if chosen[r.name] is not None and chosen[r.name] != plan.defaults[r.name]
    ]
    if not changed:
        return None
    by_model: dict[str, list[tuple[str, Any]]] = {}
    for reading, alt in changed:
        for m in reading.models:
            by_model.setdefault(m, []).extend(alt.settings)
    return Variant(
        "best",
        " + ".join(f"{r.name}={a.value}" for r, a in changed),
        tuple((m, tuple(s)) for m, s in by_model.items()),
        ALGORITHMS,
    )


# --------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------
Progress = Callable[[str, float], None]


def _run_key(name: str, cfg: RunConfig) -> tuple[Any, ...]:
    """What a group of runs (one algorithm) depends on: the agent only through its kernel
    parameters (and initial weights), so two settings that resolve to the same kernel
    parameters (critic_step = fixed with critic_alpha = α) share their runs."""
    (algo,) = cfg.algos
    kernel = tuple(cfg.agent.kernel_params(algo, v, cfg.selection) for v in cfg.variants)
    return (name, algo, cfg.variants, cfg.selection, cfg.seeds, kernel, cfg.agent.init_weight,
            cfg.scheme, cfg.rig, cfg.loop)  # fmt: skip


class _Runner:
    """Trains each distinct (study, algorithm, config) once and keeps only what is measured."""

    def __init__(self, options: ReadingsOptions, progress: Progress) -> None:
        self.options = options
        self.study_options = options.study_options()
        self.progress = progress
        self.cache: dict[Any, StudyData] = {}
        self.baseline = self._plan(Variant("default", ""))
        self.timings: dict[str, float] = {}

    def _plan(self, variant: Variant) -> dict[str, Study]:
        studies = studies_mod.plan_studies(self.study_options, variant.settings_for)
        run = {n for s in self.options.studies for n in _RUN_STUDIES[s]}
        return {s.name: s for s in studies if s.name in run}

    def jobs(self, variant: Variant) -> list[tuple[Any, str, RunConfig]]:
        """(cache key, study name, config of one algorithm) for every run group of a variant."""
        out = []
        for name, study in self._plan(variant).items():
            base = self.baseline[name].config
            for algo in study.config.algos:
                cfg = study.config if algo in variant.algos else base
                cfg = dataclasses.replace(cfg, algos=(algo,))
                out.append((_run_key(name, cfg), name, cfg))
        return out

    def units(self, variant: Variant) -> float:
        """Training episodes a variant still needs (0 when every run group is cached)."""
        seen, total = set(), 0.0
        for key, _, cfg in self.jobs(variant):
            if key in self.cache or key in seen:
                continue
            seen.add(key)
            n = len(cfg.algos) * len(cfg.variants) * len(cfg.seeds)
            total += (
                n * cfg.scheme.n_episodes * (1.0 + CONTROL_WEIGHT * (cfg.rig.model == "realistic"))
            )
        return total

    def run(self, variant: Variant) -> dict[str, StudyData]:
        from airsled.experiments.control import CONTROL_STEPS, control_test_runs
        from airsled.experiments.runner import execute

        out: dict[str, StudyData] = {}
        for key, name, cfg in self.jobs(variant):
            if key not in self.cache:
                label = f"training: {variant.label} ({name}, {cfg.algos[0]})"
                started = time.perf_counter()

                def on_episode(spec: Any, rec: Any, label: str = label) -> None:
                    self.progress(label, 1.0)

                runs = execute(cfg, None, jobs=self.study_options.n_jobs, on_episode=on_episode)
                data = StudyData(returns=studies_mod.test_returns(runs))
                for spec, r in runs.items():
                    recs = [x for x in r.records if x.kind == "test"]
                    xs = [x.end_x if x.end_true_x is None else x.end_true_x for x in recs]
                    vs = [x.end_v if x.end_true_v is None else x.end_true_v for x in recs]
                    pinned = studies_mod.is_pinned(xs, vs, r.profile.track_length)
                    top = pinned & (np.asarray(xs, dtype=float) > r.profile.track_length / 2)
                    n_bottom, n_top, n = data.pinned.get((spec.algo, spec.variant), (0, 0, 0))
                    data.pinned[(spec.algo, spec.variant)] = (
                        n_bottom + int(pinned.sum() - top.sum()),
                        n_top + int(top.sum()),
                        n + len(recs),
                    )
                if name == "rig":
                    self.progress(f"control tests: {variant.label} ({cfg.algos[0]})", 0.0)
                    weights = {spec: {"theta": r.state.theta} for spec, r in runs.items()}
                    control = control_test_runs(cfg, weights)
                    data.control = studies_mod.control_rows(control, CONTROL_STEPS * cfg.rig.dt)
                    self.progress(
                        f"control tests: {variant.label}",
                        len(runs) * cfg.scheme.n_episodes * CONTROL_WEIGHT,
                    )
                del runs
                self.cache[key] = data
                self.timings[label] = time.perf_counter() - started
            out.setdefault(name, StudyData()).merge(self.cache[key])
        return out


CONTROL_WEIGHT = 0.15  # progress units of a run's control test per training episode


def _claim_data(studies: Mapping[str, StudyData]) -> ClaimData:
    sim = studies.get("simulation", StudyData())
    rig = studies.get("rig", StudyData())
    sel_s = studies.get("selection-stochastic", StudyData())
    selection: dict[Key, np.ndarray] = {}
    if rig.returns:
        selection = {
            ("ppo", "stochastic"): sel_s.returns[("ppo", "base")],
            ("ppo", "deterministic"): rig.returns[("ppo", "base")],
        }
    return ClaimData(sim.returns, selection, rig.returns, rig.control)


def evaluate_variant(
    variant: Variant, studies: dict[str, StudyData], options: ReadingsOptions
) -> VariantResult:
    """Judge every claim of the studies run at the paper's counts and at n_seeds."""
    claim_studies = tuple(c for s in options.studies for c in _CLAIM_STUDIES[s])
    claim_studies = tuple(s for s in judge_mod.STUDIES if s in claim_studies)
    data = _claim_data(studies)
    n = data.n_seeds(claim_studies)
    paper_n = {"simulation": SIM_SEEDS, "selection": RIG_SEEDS, "rig": RIG_SEEDS}
    paper = {s: min(paper_n[s], n[s]) for s in claim_studies}
    jobs = options.study_options().n_jobs
    at_paper, powered = judge_mod.judge_counts(data, paper, n, claim_studies, jobs)
    rig = studies.get("rig")
    table2 = table2_groups(rig.returns) if rig is not None and rig.returns else {}
    distance = table2_distance(table2) if table2 else {}
    return VariantResult(variant, studies, at_paper, powered, table2, distance)


@dataclass
class ReadingsStudy:
    """A finished readings study."""

    options: ReadingsOptions
    out: Path
    command: str
    plan: Plan
    results: dict[str, VariantResult] = field(default_factory=dict)  # by variant label
    chosen: dict[str, str | None] = field(default_factory=dict)
    best: Variant | None = None
    consequential: dict[str, list[str]] = field(default_factory=dict)  # label -> claims changed
    figures: dict[str, str] = field(default_factory=dict)  # label -> path relative to DIR
    timings: dict[str, float] = field(default_factory=dict)
    started: str = ""
    wall_s: float = math.nan


def consequential(results: Mapping[str, VariantResult]) -> dict[str, list[str]]:
    """Variant label -> the claims whose powered verdict differs from the default's."""
    base = results["default"].powered.verdicts()
    out = {}
    for label, res in results.items():
        if label == "default":
            continue
        changed = [cid for cid, v in res.powered.verdicts().items() if base.get(cid) != v]
        if changed:
            out[label] = changed
    return out


def warm_up(progress: Progress) -> float:
    """Compile the numba kernels (cached after the first run on a machine); seconds taken."""
    from airsled.params import RigProfile, SchemeParams
    from airsled.scheme import Run, run_control_test

    t = time.perf_counter()
    progress("compiling kernels, first run only", 0.0)
    run = Run("a2c", "base", scheme=SchemeParams(n_episodes=2), profile=RigProfile())
    run.run()
    run_control_test(run.state.theta, RigProfile(), steps=2)
    return time.perf_counter() - t


def readings_study(
    out: Path,
    options: ReadingsOptions,
    *,
    progress: Progress | None = None,
    set_total: Callable[[float], None] | None = None,
) -> ReadingsStudy:
    """Run the readings study; its report (:mod:`airsled.studies.readings.report`) writes DIR.

    ``out``: the folder the report goes to (the study's command line names it)."""
    progress = progress or (lambda d, u: None)
    set_total = set_total or (lambda total: None)
    plan = plan_variants(options)
    study = ReadingsStudy(
        options, out, options.command(out), plan,
        started=datetime.now(UTC).isoformat(timespec="seconds"),
    )  # fmt: skip
    study.timings["compiling kernels, first run only"] = warm_up(progress)
    runner = _Runner(options, progress)
    claims_units = CLAIMS_UNITS * len(options.run_seeds)
    set_total(sum(runner.units(v) for v in plan.variants) + claims_units * len(plan.variants))
    for variant in plan.variants:
        data = runner.run(variant)
        t = time.perf_counter()
        progress(f"claims: {variant.label}", 0.0)
        study.results[variant.label] = evaluate_variant(variant, data, options)
        study.timings[f"claims: {variant.label}"] = time.perf_counter() - t
        progress(f"claims: {variant.label}", claims_units)
    if "rig" in options.studies:
        study.chosen = best_choice(plan, study.results)
        study.best = best_variant(plan, study.chosen)
    if study.best is not None:
        units = runner.units(study.best) + claims_units
        set_total(sum(runner.units(v) for v in plan.variants) + units)
        data = runner.run(study.best)
        progress("claims: best", 0.0)
        study.results["best"] = evaluate_variant(study.best, data, options)
        progress("claims: best", claims_units)
    study.timings.update(runner.timings)
    study.consequential = consequential(study.results)
    return study


CLAIMS_UNITS = 60.0  # progress units of one variant's claims per seed


def machine_line(options: ReadingsOptions) -> str:
    n_jobs = options.jobs or os.cpu_count() or 1
    return (
        f"airsled {__version__}; Python {platform.python_version()}, numpy {np.__version__}; "
        f"{os.cpu_count()} CPU cores, {n_jobs} parallel runs"
    )


def variant_name(key: Key) -> str:
    return variant_label(*key)
