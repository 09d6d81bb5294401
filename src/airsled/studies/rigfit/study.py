"""``airsled rig-fit``: how the ``realistic`` model's assumed values move Table 2, and a fit of
the unmeasured ones to the paper's published Table 2.

The rig study of ``airsled reproduce`` (Fig. 5, Table 2: the nine variants, deterministic
ε-greedy selection, α = ``AgentParams.alpha_rig``, 101 episodes) runs on the ``realistic``
model, whose sensor noise, wires and latency are assumptions (docs/algorithms.md; ``params.py``
sources "assumed"). This command measures them against Table 2 in three stages:

``sensitivity``  each assumed value changed alone to a low and a high value around the default
                 (:data:`FACTORS`), every variant on the same seeds (common random numbers), the
                 change of each max avg. reward with a paired bootstrap CI over seeds.
``fit``          a grid over the fitted parameters (:data:`FIT_GRID`, fewer seeds per point),
                 a quadratic response surface of each variant's max avg. reward over it, and
                 the surface's least-squares optimum against the paper's nine (simulation-based
                 least squares); a bootstrap over seeds for its uncertainty; the model run at
                 the fitted values on the full seed set for the residuals.

The objective is the RMSE over the nine variants between the model's *expected 5-seed* max avg.
reward and the paper's: Table 2 is the maximum of a mean over 5 seeds, a statistic biased
upward at 5 seeds, so the model's value is the mean of that same statistic over many 5-seed
subsets of its seeds. The result is FITTED TO THE PAPER'S PUBLISHED RESULTS, NOT MEASURED.

Output (``DIR``)::

    RIGFIT.md                 the report (method, sensitivity, fit, residuals, caveats)
    rigfit.toml               the options, command, version, readings and wall time
    paper-rig-fitted.toml     the fitted rig profile (``--rig-profile`` accepts it)
    fit.json                  every number of the report
    tables/*.csv              sensitivity, grid, Table 2 (paper, default, fitted)
    figures/*.png             sensitivity bars; fitted vs paper with residuals; grid objective

The command (:mod:`airsled.studies.rigfit.command`) runs the study, then its report, in a
staging folder beside ``DIR``, renamed into place at the end.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

from airsled.config import ConfigError
from airsled.studies.options import (
    PAPER_EPISODES,
    QUICK_SEEDS,
    StudyError,
    StudyOptions,
    parse_settings,
    parse_value,
    seeds_text,
)
from airsled.studies.rigfit.fit import (
    PAPER_SEEDS,
    FitResult,
    Progress,
    RigFitError,
    Table2Stats,
    _check_grid,
    fit,
    paired_delta_ci,
    paper_table2,
    rmse,
    seed_subsets,
    table2_stats,
)

__all__ = [
    "FACTORS",
    "FIT_GRID",
    "QUICK_FIT_GRID",
    "PAPER_SEEDS",
    "RigFitError",
    "Options",
    "Evaluator",
    "Table2Stats",
    "table2_stats",
    "seed_subsets",
    "fit",
    "rig_fit",
]

DEFAULT_SEEDS = 20  # seeds of the sensitivity stage and the fit's check
DEFAULT_FIT_SEEDS = 6  # seeds of each grid point
MARKER = "rigfit.toml"  # the options, command, readings and wall time of a rig-fit
PROFILE_NAME = "paper-rig-fitted.toml"
LABEL = "FITTED TO THE PAPER'S PUBLISHED RESULTS, NOT MEASURED"

#: One-at-a-time sensitivity: (RigProfile field, alternative values). Low = the effect off,
#: high = about 3x the default (wire_zone: +-50 %); None = every other choice of a named option.
#: A field the profile lacks is skipped.
FACTORS: tuple[tuple[str, tuple[Any, ...] | None], ...] = (
    ("sensor_noise_std", (0.0, 0.02)),
    ("wire_accel", (0.0, 0.45)),
    ("wire_accel_std", (0.0, 0.15)),
    ("wire_zone", (0.10, 0.30)),
    ("latency_steps", (0,)),
    ("velocity_estimate", None),  # where the profile has it: every other choice
    ("rig_restitution", (0.25, 1.0)),  # only under track_ends = "bounce" (no effect otherwise)
)
#: Factors that matter only under one reading: (field, reading field, its value).
_ONLY_UNDER = {"rig_restitution": ("track_ends", "bounce")}

#: The grid of the fit (docs/rig-fit.md says why these). The response surface is quadratic in
#: the continuous ones, one per value of the integer ones; the fit stays inside the grid's range.
FIT_GRID: dict[str, tuple[float, ...]] = {
    "wire_accel": (0.0, 0.2, 0.4, 0.6),
    "wire_zone": (0.1, 0.2, 0.3, 0.4),
    "latency_steps": (0, 1),
}
QUICK_FIT_GRID: dict[str, tuple[float, ...]] = {"wire_accel": (0.0, 0.15, 0.3)}


# --------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------
def parse_set(item: str) -> tuple[str, str, Any]:
    """``section.key=value`` -> (section, key, value), in the grammar of every ``--set``
    (:func:`airsled.studies.options.parse_settings`; a bare key is ``rig.KEY``, deprecated)."""
    try:
        ((dotted, value),) = parse_settings([item])
    except StudyError as exc:
        raise RigFitError(str(exc)) from None
    section, _, key = dotted.partition(".")
    if section not in ("rig", "agent", "scheme"):
        raise RigFitError(f"--set {item!r}: the section must be rig, agent or scheme")
    return section, key, value


def parse_fit(item: str) -> tuple[str, tuple[float, ...]]:
    """``name=v1,v2,...`` -> (name, values) for the fit's grid."""
    name, sep, values = item.partition("=")
    name = name.strip()
    try:
        grid = tuple(_number(v) for v in values.split(","))
    except ValueError:
        grid = ()
    if not sep or not name or not grid:
        raise RigFitError(
            f"--fit {item!r}: write it as NAME=V1,V2,... with numbers, e.g. "
            "--fit wire_accel=0,0.15,0.3"
        )
    if len(set(grid)) != len(grid):
        raise RigFitError(f"--fit {item!r}: a value repeats")
    return name, grid


def _number(text: str) -> float:
    value = parse_value(text.strip())
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(text)
    return value


@dataclass(frozen=True)
class Options(StudyOptions):
    """The flags of ``airsled rig-fit``: the shared ones (the seeds of the sensitivity stage and
    of the fit's check, by default 0-19), the seeds of each grid point (``fit_seeds``,
    ``n_fit_seeds``: by default 0-5), the grid (``--fit``) and whether the sensitivity stage
    runs. ``settings``: the readings the fit assumes, as dotted keys (``rig.track_ends``)."""

    fit_seeds: tuple[int, ...] | None = None  # --fit-seeds: the seeds of every grid point
    n_fit_seeds: int | None = None  # --n-fit-seeds: seeds 0..N-1 of every grid point
    fit: tuple[str, ...] = ()  # the grid: name=v1,v2,... (replaces FIT_GRID)
    sensitivity: bool = True

    name: ClassVar[str] = "rig-fit"
    min_seeds: ClassVar[int] = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_fit_seeds is not None and self.n_fit_seeds < 2:
            raise RigFitError(f"--n-fit-seeds must be >= 2, got {self.n_fit_seeds}")
        if self.fit_seeds is not None and len(self.fit_seeds) < 2:
            raise RigFitError(f"--fit-seeds must give at least 2 seeds, got {len(self.fit_seeds)}")
        if self.fit_seeds is not None and self.n_fit_seeds is not None:
            raise RigFitError("give --fit-seeds or --n-fit-seeds, not both")

    @property
    def run_seeds(self) -> tuple[int, ...]:
        """The seeds of the sensitivity stage and of the fit's check."""
        return self.seed_list(DEFAULT_SEEDS)

    @property
    def grid_seeds(self) -> tuple[int, ...]:
        """The seeds of every point of the fit's grid."""
        if self.fit_seeds is not None:
            return self.fit_seeds
        n = self.n_fit_seeds
        return tuple(
            range(n if n is not None else QUICK_SEEDS if self.quick else DEFAULT_FIT_SEEDS)
        )

    @property
    def reduced(self) -> bool:
        return self.quick or self.n_episodes < PAPER_EPISODES or len(self.run_seeds) < 10

    def grid(self) -> dict[str, tuple[float, ...]]:
        if self.fit:
            out: dict[str, tuple[float, ...]] = {}
            for item in self.fit:
                name, values = parse_fit(item)
                if name in out:
                    raise RigFitError(f"--fit {name} is given twice")
                out[name] = values
            return out
        return dict(QUICK_FIT_GRID if self.quick else FIT_GRID)

    def command(self, out: Path) -> str:
        """The command line that reruns exactly this study."""
        own: list[str] = []
        if self.fit_seeds is not None:
            own += ["--fit-seeds", seeds_text(self.fit_seeds)]
        if self.n_fit_seeds is not None:
            own += ["--n-fit-seeds", str(self.n_fit_seeds)]
        for item in self.fit:
            own += ["--fit", item]
        if not self.sensitivity:
            own.append("--no-sensitivity")
        return self.command_line(out, *own)


@dataclass(frozen=True)
class Setting:
    """The rig study's fixed parts: the learner, the scheme and the base rig profile."""

    agent: Any  # AgentParams (alpha = alpha_rig)
    scheme: Any  # SchemeParams
    profile: Any  # RigProfile, model = realistic
    readings: dict[str, Any] = field(default_factory=dict)  # "section.key" -> value given


def build_setting(options: Options) -> Setting:
    """The rig study of ``airsled reproduce`` (α_rig, deterministic, realistic), with the
    readings of ``--set`` and the base profile of ``--rig-profile``."""
    from airsled.config import load_profile, params_from_dict, params_to_dict
    from airsled.params import AgentParams, RigProfile, SchemeParams

    profile = RigProfile() if options.rig_profile is None else load_profile(options.rig_profile)
    agent = AgentParams()
    agent = agent.replace(alpha=agent.alpha_rig)
    scheme = SchemeParams().replace(n_episodes=options.n_episodes)
    tables = {
        "rig": params_to_dict(profile),
        "agent": params_to_dict(agent),
        "scheme": params_to_dict(scheme),
    }
    readings: dict[str, Any] = {}
    for dotted, value in options.settings:
        section, _, key = dotted.partition(".")
        item = f"{dotted}={value}"
        if section not in tables:
            raise RigFitError(f"--set {item!r}: the section must be rig, agent or scheme")
        if key not in tables[section]:
            known = ", ".join(sorted(tables[section]))
            raise RigFitError(f"--set {item!r}: [{section}] has no key {key!r}; keys: {known}")
        if section == "rig" and key == "model":
            raise RigFitError("--set rig.model: the rig study always runs the realistic model")
        tables[section][key] = value
        readings[dotted] = value
    tables["rig"]["model"] = "realistic"
    try:
        profile = params_from_dict(RigProfile, tables["rig"], "rig")
        agent = params_from_dict(AgentParams, tables["agent"], "agent")
        scheme = params_from_dict(SchemeParams, tables["scheme"], "scheme")
    except ConfigError as exc:
        raise RigFitError(f"--set: {exc}") from None
    return Setting(agent, scheme, profile, readings)


# --------------------------------------------------------------------------------------
# Evaluating one profile: the rig study's nine variants, test returns
# --------------------------------------------------------------------------------------
class Evaluator:
    """Runs the rig study on a profile and caches the test returns by (profile, seeds).

    Every profile runs on the same seeds, so every comparison has common random numbers: the
    agent's and the rig's random streams start the same (``scheme.Run``).
    """

    def __init__(self, setting: Setting, jobs: int, progress: Progress | None = None) -> None:
        self.setting = setting
        self.jobs = jobs
        self.progress = progress or (lambda message: None)
        self.cache: dict[tuple[Any, tuple[int, ...]], Any] = {}
        self.runs = 0
        self.seconds = 0.0

    def returns(self, profile: Any, seeds: Sequence[int]) -> Any:
        """Test returns, shape (9 variants in the paper's order, seeds, test episodes)."""
        import numpy as np

        from airsled.config import RunConfig
        from airsled.experiments.runner import execute
        from airsled.params import ALGORITHMS, VARIANTS

        key = (profile, tuple(seeds))
        if key in self.cache:
            return self.cache[key]
        t = time.perf_counter()
        cfg = RunConfig(
            algos=ALGORITHMS,
            variants=VARIANTS,
            selection="deterministic",
            seeds=tuple(seeds),
            agent=self.setting.agent,
            scheme=self.setting.scheme,
            rig=profile,
        )
        runs = execute(cfg, None, jobs=self.jobs)
        rows = []
        for algo in ALGORITHMS:
            for var in VARIANTS:
                rows.append(
                    [runs[s].test_returns() for s in runs if s.algo == algo and s.variant == var]
                )
        arr = np.asarray(rows, dtype=float)
        self.cache[key] = arr
        self.runs += len(runs)
        self.seconds += time.perf_counter() - t
        return arr


# --------------------------------------------------------------------------------------
# The whole study
# --------------------------------------------------------------------------------------
@dataclass
class Sensitivity:
    name: str
    value: Any
    default: Any
    stats: Table2Stats
    delta: Any  # (10,) change of expected 5-seed max avg. (nine variants, their mean)
    low: Any
    high: Any


@dataclass
class Study:
    options: Options
    out: Path
    command: str
    setting: Setting
    paper: Any
    paper_ttbm: Any
    default: Table2Stats
    default_returns: Any
    sensitivity: list[Sensitivity]
    skipped: list[str]
    result: FitResult
    timings: dict[str, float]
    eval_seconds: float  # mean wall time of one evaluation at the full seed count
    wall_s: float = math.nan
    runs: int = 0


def sensitivity_plan(profile: Any) -> tuple[list[tuple[str, Any]], list[str]]:
    """The one-at-a-time changes of :data:`FACTORS` that apply to ``profile`` (a value equal to
    the profile's own is left out), and the factors the profile lacks or whose reading is not
    in force."""
    from airsled.params import ParameterError

    by_name = {f.name: f for f in fields(profile)}
    plan: list[tuple[str, Any]] = []
    skipped: list[str] = []
    for name, values in FACTORS:
        if name not in by_name:
            skipped.append(name)
            continue
        if name in _ONLY_UNDER:
            reading, value = _ONLY_UNDER[name]
            if getattr(profile, reading, None) != value:
                skipped.append(name)
                continue
        if values is None:
            values = tuple(by_name[name].metadata.get("choices", ()))
        for value in values:
            if value == getattr(profile, name):
                continue
            try:
                profile.replace(**{name: value})
            except ParameterError as exc:
                raise RigFitError(f"sensitivity {name} = {value!r}: {exc}") from None
            plan.append((name, value))
    return plan, skipped


def prepare(options: Options) -> tuple[Setting, dict[str, tuple[float, ...]]]:
    """Everything that can be wrong with the options, checked before anything runs."""
    setting = build_setting(options)
    grid = options.grid()
    _check_grid(grid, setting.profile)
    sensitivity_plan(setting.profile)
    return setting, grid


def rig_fit(out: Path, options: Options, progress: Progress | None = None) -> Study:
    """Run the three stages (module docstring); the report
    (:mod:`airsled.studies.rigfit.report`) writes DIR. ``out``: the folder the report goes to
    (the study's command line names it)."""
    progress = progress or (lambda message: None)
    setting, grid = prepare(options)
    evaluator = Evaluator(setting, options.n_jobs, progress)
    seeds = options.run_seeds
    grid_seeds = options.grid_seeds
    paper, paper_ttbm = paper_table2()
    timings: dict[str, float] = {}

    t = time.perf_counter()
    base = setting.profile
    default_returns = evaluator.returns(base, seeds)
    eval_seconds = time.perf_counter() - t
    default = table2_stats(default_returns)
    progress(f"default profile: {eval_seconds:.1f} s, RMSE {rmse(default.expected, paper):.2f}")
    sens: list[Sensitivity] = []
    plan, skipped = sensitivity_plan(base)
    if options.sensitivity:
        for name, value in plan:
            returns = evaluator.returns(base.replace(**{name: value}), seeds)
            delta, low, high = paired_delta_ci(default_returns, returns)
            stats = table2_stats(returns)
            sens.append(Sensitivity(name, value, getattr(base, name), stats, delta, low, high))
            progress(f"sensitivity {name} = {value}: Δ mean {delta[-1]:+.2f}")
    timings["sensitivity"] = time.perf_counter() - t

    t = time.perf_counter()
    result = fit(
        evaluator,
        base,
        grid,
        paper,
        grid_seeds=grid_seeds,
        seeds=seeds,
        progress=progress,
    )
    timings["fit"] = time.perf_counter() - t
    study = Study(
        options=options,
        out=out,
        command=options.command(out),
        setting=setting,
        paper=paper,
        paper_ttbm=paper_ttbm,
        default=default,
        default_returns=default_returns,
        sensitivity=sens,
        skipped=skipped,
        result=result,
        timings=timings,
        eval_seconds=eval_seconds,
        runs=evaluator.runs,
    )
    return study
