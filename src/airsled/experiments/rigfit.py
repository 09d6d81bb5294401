"""``airsled rig-fit``: how the ``realistic`` model's assumed values move Table 2, and a fit of
the unmeasured ones to the paper's published Table 2.

The rig study of ``airsled reproduce`` (Fig. 5, Table 2: the nine variants, deterministic
ε-greedy selection, α = ``AgentParams.alpha_rig``, 101 episodes) runs on the ``realistic``
model, whose sensor noise, wires and latency are assumptions (SPEC §6, ``params.py``: sources
"assumed"). This command measures them against Table 2 in three stages:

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

Written into a staging folder beside ``DIR`` and renamed into place at the end.
"""

from __future__ import annotations

import math
import os
import shlex
import shutil
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from airsled.config import ConfigError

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

PAPER_SEEDS = 5  # paper §5: seeds 0-4 on the rig; Table 2 is a statistic of 5 seeds
DEFAULT_SEEDS = 20
DEFAULT_FIT_SEEDS = 6
QUICK_SEEDS = 3
QUICK_EPISODES = 21
MAX_SUBSETS = 1000  # 5-seed subsets drawn when there are more than this many
BOOTSTRAP = 400  # seed resamples for the CIs and the grid's bootstrap argmin
MARKER = "rigfit.toml"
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

Progress = Callable[[str], None]


class RigFitError(ConfigError):
    """An option of ``airsled rig-fit`` or its output directory is wrong."""


# --------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------
def _parse_value(text: str) -> Any:
    """A TOML value (``0.3``, ``1``, ``true``, ``"bounce"``), else the bare text as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_set(item: str) -> tuple[str, str, Any]:
    """``[section.]key=value`` -> (section, key, value); the section defaults to ``rig``."""
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not key or not value.strip():
        raise RigFitError(f"--set {item!r}: write it as KEY=VALUE, e.g. --set track_ends=bounce")
    section, dot, name = key.rpartition(".")
    if not dot:
        section, name = "rig", key
    if section not in ("rig", "agent", "scheme"):
        raise RigFitError(f"--set {item!r}: the section must be rig, agent or scheme")
    return section, name, _parse_value(value.strip())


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
    value = _parse_value(text.strip())
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(text)
    return value


@dataclass(frozen=True)
class Options:
    """The flags of ``airsled rig-fit``."""

    quick: bool = False
    seeds: int | None = None  # seeds 0..N-1 of the sensitivity stage and the fit's check
    fit_seeds: int | None = None  # seeds 0..N-1 of the coarse grid
    episodes: int | None = None
    jobs: int = 0
    rig_profile: Path | None = None
    sets: tuple[str, ...] = ()  # readings: [section.]key=value
    fit: tuple[str, ...] = ()  # the grid: name=v1,v2,... (replaces FIT_GRID)
    sensitivity: bool = True
    overwrite: bool = False

    def __post_init__(self) -> None:
        for name, least in (("seeds", 2), ("fit_seeds", 2), ("episodes", 5)):
            value = getattr(self, name)
            if value is not None and value < least:
                flag = "--" + name.replace("_", "-")
                raise RigFitError(f"{flag} must be >= {least}, got {value}")
        if self.jobs < 0:
            raise RigFitError(f"--jobs must be >= 0 (0 = all cores), got {self.jobs}")

    @property
    def n_seeds(self) -> int:
        if self.seeds is not None:
            return self.seeds
        return QUICK_SEEDS if self.quick else DEFAULT_SEEDS

    @property
    def n_fit_seeds(self) -> int:
        if self.fit_seeds is not None:
            return self.fit_seeds
        return QUICK_SEEDS if self.quick else DEFAULT_FIT_SEEDS

    @property
    def n_episodes(self) -> int:
        return self.episodes if self.episodes is not None else QUICK_EPISODES if self.quick else 101

    @property
    def n_jobs(self) -> int:
        return self.jobs or os.cpu_count() or 1

    @property
    def reduced(self) -> bool:
        return self.quick or self.n_episodes < 101 or self.n_seeds < 10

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
        args = ["airsled", "rig-fit", "--out", str(out)]
        if self.quick:
            args.append("--quick")
        for flag, value in (
            ("--seeds", self.seeds),
            ("--fit-seeds", self.fit_seeds),
            ("--episodes", self.episodes),
        ):
            if value is not None:
                args += [flag, str(value)]
        if self.jobs:
            args += ["--jobs", str(self.jobs)]
        if self.rig_profile is not None:
            args += ["--rig-profile", str(self.rig_profile)]
        for item in self.sets:
            args += ["--set", item]
        for item in self.fit:
            args += ["--fit", item]
        if not self.sensitivity:
            args.append("--no-sensitivity")
        if self.overwrite:
            args.append("--overwrite")
        return shlex.join(args)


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
    for item in options.sets:
        section, key, value = parse_set(item)
        if key not in tables[section]:
            known = ", ".join(sorted(tables[section]))
            raise RigFitError(f"--set {item!r}: [{section}] has no key {key!r}; keys: {known}")
        if section == "rig" and key == "model":
            raise RigFitError("--set model: the rig study always runs the realistic model")
        tables[section][key] = value
        readings[f"{section}.{key}"] = value
    tables["rig"]["model"] = "realistic"
    try:
        profile = params_from_dict(RigProfile, tables["rig"], "rig")
        agent = params_from_dict(AgentParams, tables["agent"], "agent")
        scheme = params_from_dict(SchemeParams, tables["scheme"], "scheme")
    except ConfigError as exc:
        raise RigFitError(f"--set: {exc}") from None
    return Setting(agent, scheme, profile, readings)


def _check_grid(grid: Mapping[str, Sequence[float]], profile: Any) -> None:
    from airsled.params import ParameterError

    names = {f.name: f for f in fields(profile)}
    for name, values in grid.items():
        if name not in names or isinstance(getattr(profile, name), str | bool):
            numeric = sorted(
                n for n in names if isinstance(getattr(profile, n), int | float) and n != "model"
            )
            raise RigFitError(
                f"--fit {name}: not a numeric [rig] parameter; choose from {', '.join(numeric)}"
            )
        for value in values:
            if isinstance(getattr(profile, name), int) and value != int(value):
                raise RigFitError(f"--fit {name}: {name} takes integers, got {value}")
            try:
                profile.replace(**{name: _cast(profile, name, value)})
            except ParameterError as exc:
                raise RigFitError(f"--fit {name}={value}: {exc}") from None


def _cast(profile: Any, name: str, value: Any) -> Any:
    default = getattr(profile, name)
    if isinstance(default, bool | str):
        return value
    if isinstance(default, int):
        return int(value)
    return float(value)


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
# Table 2 as the paper computed it: a statistic of 5 seeds
# --------------------------------------------------------------------------------------
def seed_subsets(n: int, k: int = PAPER_SEEDS, limit: int = MAX_SUBSETS, seed: int = 0) -> Any:
    """Index sets of ``min(k, n)`` seeds out of ``n``: all of them, or ``limit`` drawn."""
    import itertools

    import numpy as np

    k = min(k, n)
    if math.comb(n, k) <= limit:
        return np.array(list(itertools.combinations(range(n), k)), dtype=np.intp)
    rng = np.random.default_rng(seed)
    return np.array([np.sort(rng.choice(n, k, replace=False)) for _ in range(limit)])


@dataclass
class Table2Stats:
    """The model's Table 2 as 5-seed statistics, over subsets of its seeds."""

    expected: Any  # (9,) mean over subsets of the 5-seed max avg. reward (the fit's target)
    spread: Any  # (9,) std of the 5-seed max avg. over subsets (the paper's own seed noise)
    full: Any  # (9,) max avg. reward of the mean over all seeds
    ttbm: Any  # (9,) median over subsets of the 5-seed TTBM (n_tests = never)
    n_seeds: int


def _subset_max(returns: Any, subsets: Any) -> tuple[Any, Any]:
    means = returns[:, subsets, :].mean(axis=2)  # (9, K, T)
    return means, means.max(axis=2)


def table2_stats(returns: Any, subsets: Any | None = None) -> Table2Stats:
    """5-seed Table 2 statistics of test returns (9, seeds, tests); see :class:`Table2Stats`."""
    import numpy as np

    n = returns.shape[1]
    subsets = seed_subsets(n) if subsets is None else subsets
    means, best = _subset_max(returns, subsets)
    n_tests = returns.shape[2]
    ttbm = np.empty(9)
    for a in range(3):
        base = 3 * a
        ttbm[base] = np.median(np.argmax(means[base], axis=1))
        for v in (1, 2):
            above = means[base + v] > best[base][:, None]
            first = np.where(above.any(axis=1), np.argmax(above, axis=1), n_tests)
            ttbm[base + v] = np.median(first)
    return Table2Stats(
        expected=best.mean(axis=1),
        spread=best.std(axis=1),
        full=returns.mean(axis=1).max(axis=1),
        ttbm=ttbm,
        n_seeds=n,
    )


def paper_table2() -> tuple[Any, Any]:
    """The paper's Table 2: (max avg. rewards, TTBMs), in the order of ``table2_stats``."""
    import numpy as np

    from airsled.metrics import PAPER_TABLE2

    return (
        np.array([r.max_avg_reward for r in PAPER_TABLE2]),
        np.array([np.nan if r.ttbm is None else r.ttbm for r in PAPER_TABLE2], dtype=float),
    )


def rmse(model: Any, target: Any) -> float:
    import numpy as np

    return float(np.sqrt(np.mean((np.asarray(model) - np.asarray(target)) ** 2)))


def _expected_rows(returns: Any, subsets: Any) -> Any:
    return _subset_max(returns, subsets)[1].mean(axis=1)


def paired_delta_ci(
    base: Any, other: Any, n_boot: int = BOOTSTRAP, seed: int = 0, n_subsets: int = 60
) -> tuple[Any, Any, Any]:
    """Change of the expected 5-seed max avg. reward, ``other - base``, per variant and for the
    mean over the nine: (point (10,), low (10,), high (10,)), a 95 % CI from a paired bootstrap
    over seeds (the same seed indices resampled for both), its percentiles centred on the
    estimate."""
    import numpy as np

    n = base.shape[1]
    subsets = seed_subsets(n)
    point = _expected_rows(other, subsets) - _expected_rows(base, subsets)
    rng = np.random.default_rng(seed)
    k = min(PAPER_SEEDS, n)
    draws = np.empty((n_boot, 9))
    for b in range(n_boot):
        idx = rng.integers(0, n, n)
        sub = idx[rng.integers(0, n, (n_subsets, k))]
        draws[b] = _expected_rows(other, sub) - _expected_rows(base, sub)
    point = np.append(point, point.mean())
    draws = np.concatenate([draws, draws.mean(axis=1, keepdims=True)], axis=1)
    # the resampled statistic is biased (resamples repeat seeds): its distribution is centred
    # on the estimate, so the CI is the bootstrap's spread around it
    q_low, q_high = np.percentile(draws, [2.5, 97.5], axis=0)
    centre = draws.mean(axis=0)
    return point, point + q_low - centre, point + q_high - centre


# --------------------------------------------------------------------------------------
# The fit
# --------------------------------------------------------------------------------------
@dataclass
class Point:
    """One evaluated profile of the fit."""

    values: dict[str, float]
    stage: str  # "grid" or "confirm"
    n_seeds: int
    stats: Table2Stats
    objective: float  # RMSE of the expected 5-seed max avg. rewards against the target


@dataclass
class FitResult:
    """The grid, the response surface's optimum, its check at the full seeds, its bootstrap."""

    grid: list[Point]
    confirm: Point  # the model run at the fitted values on the full seed set
    predicted: Any  # (9,) the surface's expected 5-seed max avg. rewards at the fit
    predicted_objective: float
    profile: Any  # RigProfile with the fitted values
    grid_names: tuple[str, ...]
    continuous: tuple[str, ...]
    degree: int  # of the response surface in the continuous parameters
    surface_rms: float  # RMS of the grid's values about the surface (seed noise + misfit)
    intervals: dict[str, tuple[float, float]]  # 95 % bootstrap interval of each fitted value
    shares: dict[str, dict[float, float]]  # integer parameters: value -> share of resamples
    n_boot: int

    @property
    def best(self) -> Point:
        return self.confirm


def _apply(profile: Any, values: Mapping[str, float]) -> Any:
    return profile.replace(**{k: _cast(profile, k, v) for k, v in values.items()})


def _terms(u: Any, degree: int) -> Any:
    """Polynomial terms (1, u_i, and for degree 2 u_i u_j) of scaled parameters u (N, d)."""
    import numpy as np

    cols = [np.ones(len(u))]
    d = u.shape[1]
    cols += [u[:, i] for i in range(d)]
    if degree >= 2:
        cols += [u[:, i] * u[:, j] for i in range(d) for j in range(i, d)]
    return np.stack(cols, axis=1)


class Surface:
    """A response surface of the nine expected max avg. rewards over the fitted parameters: a
    polynomial in the continuous ones (scaled to [0, 1] over the grid), one per combination of
    the integer ones, fitted by least squares to the grid's values."""

    def __init__(
        self, names: Sequence[str], continuous: Sequence[str], grid: Sequence[Point]
    ) -> None:
        import numpy as np

        self.names = tuple(names)
        self.continuous = tuple(continuous)
        self.discrete = tuple(n for n in names if n not in continuous)
        values = np.array([[p.values[n] for n in self.continuous] for p in grid]).reshape(
            len(grid), len(self.continuous)
        )
        self.lo = values.min(axis=0) if len(grid) else np.zeros(0)
        self.hi = values.max(axis=0) if len(grid) else np.zeros(0)
        self.combos = sorted({tuple(p.values[n] for n in self.discrete) for p in grid})
        self.rows = {
            c: [i for i, p in enumerate(grid) if self._combo(p.values) == c] for c in self.combos
        }
        n_min = min(len(r) for r in self.rows.values())
        d = len(self.continuous)
        distinct = min((len(set(values[:, i])) for i in range(d)), default=0)
        quad = 1 + d + d * (d + 1) // 2
        self.degree = 2 if distinct >= 3 and n_min >= quad + 1 else 1 if n_min >= d + 1 else 0
        self.u = self._scale(values)

    def _combo(self, values: Mapping[str, float]) -> tuple[float, ...]:
        return tuple(values[n] for n in self.discrete)

    def _scale(self, x: Any) -> Any:
        import numpy as np

        span = np.where(self.hi > self.lo, self.hi - self.lo, 1.0)
        return (np.asarray(x, dtype=float) - self.lo) / span

    def coefficients(self, y: Any) -> dict[tuple[float, ...], Any]:
        """Least-squares coefficients per integer combination, from the grid's values y (P, 9)."""
        import numpy as np

        out = {}
        for c, rows in self.rows.items():
            x = _terms(self.u[rows], self.degree)
            out[c] = np.linalg.lstsq(x, y[rows], rcond=None)[0]
        return out

    def predict(
        self, coef: Mapping[tuple[float, ...], Any], combo: tuple[float, ...], u: Any
    ) -> Any:
        return _terms(u, self.degree) @ coef[combo]

    def candidates(self) -> Any:
        """The points (scaled) where the surface is minimised: a fine grid over the range."""
        import itertools

        import numpy as np

        d = len(self.continuous)
        if d == 0:
            return np.zeros((1, 0))
        n = {1: 121, 2: 61, 3: 21}.get(d, 9)
        axis = np.linspace(0.0, 1.0, n)
        return np.array(list(itertools.product(axis, repeat=d)))

    def minimise(
        self, coef: Mapping[tuple[float, ...], Any], target: Any
    ) -> tuple[dict[str, float], Any, float]:
        """The values whose predicted nine are nearest the target: (values, predicted, RMSE)."""
        import numpy as np

        cand = self.candidates()
        best: tuple[float, tuple[float, ...], Any, Any] | None = None
        for combo in self.combos:
            pred = self.predict(coef, combo, cand)  # (M, 9)
            err = np.sqrt(((pred - target) ** 2).mean(axis=1))
            j = int(np.argmin(err))
            if best is None or err[j] < best[0]:
                best = (float(err[j]), combo, cand[j], pred[j])
        assert best is not None
        err, combo, u, pred = best
        x = self.lo + u * np.where(self.hi > self.lo, self.hi - self.lo, 0.0)
        values = dict(zip(self.discrete, combo, strict=True))
        values.update({n: round(float(v), 4) for n, v in zip(self.continuous, x, strict=True)})
        return {n: values[n] for n in self.names}, pred, err


def fit(
    evaluator: Evaluator,
    base: Any,
    grid: Mapping[str, Sequence[float]],
    target: Any,
    *,
    grid_seeds: Sequence[int],
    seeds: Sequence[int],
    n_boot: int = BOOTSTRAP,
    progress: Progress | None = None,
) -> FitResult:
    """Simulation-based least squares on a response surface.

    1. Run the rig study at every point of ``grid`` (``grid_seeds``, the same seeds and 5-seed
       subsets everywhere).
    2. Fit each variant's expected 5-seed max avg. reward by a quadratic in the continuous
       parameters (per value of the integer ones): the surface smooths the seed noise, which a
       point-by-point search would chase (a changed parameter changes every trajectory, so
       common random numbers do not make the objective smooth).
    3. The fit: the surface's minimum of the RMSE to ``target`` inside the grid's range.
    4. Its uncertainty: the same on seeds resampled with replacement (``n_boot`` times).
    5. The model run at the fitted values on ``seeds``: the residuals reported.
    """
    import itertools

    import numpy as np

    progress = progress or (lambda message: None)
    names = tuple(grid)
    _check_grid(grid, base)
    target = np.asarray(target, dtype=float)
    points: list[Point] = []
    grid_returns = []
    sub_grid = seed_subsets(len(grid_seeds))
    combos = list(itertools.product(*(grid[n] for n in names)))
    for i, combo in enumerate(combos):
        values = dict(zip(names, (float(c) for c in combo), strict=True))
        returns = evaluator.returns(_apply(base, values), grid_seeds)
        stats = table2_stats(returns, sub_grid)
        points.append(Point(values, "grid", len(grid_seeds), stats, rmse(stats.expected, target)))
        grid_returns.append(returns)
        objective = points[-1].objective
        progress(f"grid {i + 1}/{len(combos)}: {_fmt_values(values)} RMSE {objective:.2f}")

    continuous = tuple(
        n for n in names if isinstance(getattr(base, n), float) and len(set(grid[n])) > 1
    )
    surface = Surface(names, continuous, points)
    y = np.array([p.stats.expected for p in points])
    coef = surface.coefficients(y)
    values, predicted, predicted_rmse = surface.minimise(coef, target)
    fitted_y = np.array(
        [
            surface.predict(coef, surface._combo(p.values), surface.u[[i]])[0]
            for i, p in enumerate(points)
        ]
    )
    surface_rms = float(np.sqrt(np.mean((y - fitted_y) ** 2)))

    # the fit's uncertainty: resample the seeds, refit the surface, minimise again
    rng = np.random.default_rng(1)
    n = len(grid_seeds)
    k = min(PAPER_SEEDS, n)
    stack = np.stack(grid_returns)  # (P, 9, n, T)
    draws: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(n_boot):
        idx = rng.integers(0, n, n)
        sub = idx[rng.integers(0, n, (60, k))]
        y_b = stack[:, :, sub, :].mean(axis=3).max(axis=3).mean(axis=2)  # (P, 9)
        v_b, _, _ = surface.minimise(surface.coefficients(y_b), target)
        for name in names:
            draws[name].append(v_b[name])
    intervals = {
        name: (float(np.percentile(draws[name], 2.5)), float(np.percentile(draws[name], 97.5)))
        for name in continuous
    }
    shares = {
        name: {v: draws[name].count(v) / n_boot for v in sorted(set(grid[name]))}
        for name in names
        if name not in continuous
    }
    progress(f"fit on the surface: {_fmt_values(values)}, predicted RMSE {predicted_rmse:.2f}")

    returns = evaluator.returns(_apply(base, values), seeds)
    stats = table2_stats(returns)
    confirm = Point(values, "confirm", len(seeds), stats, rmse(stats.expected, target))
    progress(f"the model at the fit, {len(seeds)} seeds: RMSE {confirm.objective:.2f}")
    return FitResult(
        grid=points,
        confirm=confirm,
        predicted=predicted,
        predicted_objective=predicted_rmse,
        profile=_apply(base, values),
        grid_names=names,
        continuous=continuous,
        degree=surface.degree,
        surface_rms=surface_rms,
        intervals=intervals,
        shares=shares,
        n_boot=n_boot,
    )


def _fmt_values(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())


def _fmt(v: Any, digits: int = 4) -> str:
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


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


def check_out_dir(out: Path, overwrite: bool) -> None:
    """An existing DIR is replaced only with ``overwrite`` and only if rig-fit wrote it."""
    from airsled.experiments.outdir import check_out_dir as check

    check(out, overwrite, MARKER, "airsled rig-fit", RigFitError)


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
    """Run the three stages (module docstring) and write ``out``."""
    t0 = time.perf_counter()
    progress = progress or (lambda message: None)
    check_out_dir(out, options.overwrite)
    setting, grid = prepare(options)
    evaluator = Evaluator(setting, options.n_jobs, progress)
    seeds = tuple(range(options.n_seeds))
    grid_seeds = tuple(range(options.n_fit_seeds))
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
    staging = out.absolute().parent / f".{out.name}.partial"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    try:
        t = time.perf_counter()
        from airsled.experiments import rigfit_report

        rigfit_report.write_outputs(study, staging)
        timings["report"] = time.perf_counter() - t
        study.wall_s = time.perf_counter() - t0
        rigfit_report.write_report(study, staging)
        old = out.absolute().parent / f".{out.name}.old"
        if old.exists():
            shutil.rmtree(old)
        if out.exists():
            out.rename(old)
        staging.rename(out)
        if old.exists():
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return study
