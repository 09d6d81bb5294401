"""The statistics and the fit of ``airsled rig-fit`` (:mod:`airsled.studies.rigfit.study`): Table 2
as the paper computed it (a statistic of 5 seeds, over many 5-seed subsets of the model's seeds),
the RMSE to the paper's, paired CIs, and the simulation-based least-squares fit on a quadratic
response surface. Everything here works on returns that an evaluator produced.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, Protocol

from airsled.config import ConfigError

__all__ = [
    "BOOTSTRAP",
    "PAPER_SEEDS",
    "FitResult",
    "RigFitError",
    "Point",
    "Surface",
    "Table2Stats",
    "fit",
    "fmt_values",
    "paired_delta_ci",
    "paper_table2",
    "rmse",
    "seed_subsets",
    "table2_stats",
]

PAPER_SEEDS = 5  # paper §5: seeds 0-4 on the rig; Table 2 is a statistic of 5 seeds
MAX_SUBSETS = 1000  # 5-seed subsets drawn when there are more than this many
BOOTSTRAP = 400  # seed resamples for the CIs and the grid's bootstrap argmin

Progress = Callable[[str], None]


class Evaluator(Protocol):
    """What the fit needs of an evaluator (:class:`airsled.studies.rigfit.study.Evaluator`):
    the rig study's test returns on a profile, shape (9 variants, seeds, test episodes)."""

    def returns(self, profile: Any, seeds: Sequence[int]) -> Any: ...


class RigFitError(ConfigError):
    """An option of ``airsled rig-fit`` or its output directory is wrong."""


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
        progress(f"grid {i + 1}/{len(combos)}: {fmt_values(values)} RMSE {objective:.2f}")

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
    progress(f"fit on the surface: {fmt_values(values)}, predicted RMSE {predicted_rmse:.2f}")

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


def fmt_values(values: Mapping[str, Any]) -> str:
    """``name = value, ...`` with 4 significant digits (progress lines and the closing line)."""
    return ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())


def _fmt(v: Any, digits: int = 4) -> str:
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)
