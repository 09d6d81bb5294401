"""The paper's measures of learning, as pure functions on arrays (paper §3.3, §5, Table 2).

Every function here takes the *test-episode returns* of one algorithm variant,

    returns.shape == (n_seeds, n_tests)

row = one seed's run, column = one test episode (episodes 0, 4, ..., 100 of a run: 26 columns,
paper §3.3), value = the sum of rewards over that episode's 400 steps. Nothing here runs an
agent or reads a file: the experiment layer turns runs into such arrays and writes what
:func:`summarise` returns to ``metrics.json``.

Conventions the paper leaves open and this module fixes (each a named constant or parameter):

* Test episodes are counted by **index**, 0 to n_tests - 1, index 0 being the untrained
  episode 0. TTBM and σ<4 are such indices (Table 2 prints A2C's TTBM as 22 of 26 test
  episodes; its largest TTBM, 25, is the last index).
* The spread across seeds is the population standard deviation, ``ddof = STD_DDOF = 0``.
* "Surpass" (TTBM) is strict ``>``; "below 4" (σ<4) is strict ``<``.
* Confidence intervals are bootstrap intervals over seeds (not in the paper, which reports the
  std only; with 5 seeds they are wide, and that is the point of showing them).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any, NamedTuple, TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray

from airsled.learners import registry
from airsled.params import ALGORITHMS, VARIANTS

__all__ = [
    "STD_DDOF",
    "SIGMA_THRESHOLD",
    "SETTLING_BAND",
    "CONFIDENCE",
    "N_RESAMPLES",
    "BOOTSTRAP_METHOD",
    "BOOTSTRAP_SEED",
    "FINAL_K",
    "ALGORITHM_LABELS",
    "VARIANT_LABELS",
    "variant_label",
    "curve",
    "max_avg_reward",
    "ttbm",
    "sigma_below",
    "bootstrap_ci",
    "bootstrap_statistic",
    "settling_time",
    "variant_summary",
    "summarise",
    "Table2Row",
    "PAPER_TABLE2",
    "table2",
    "format_table2",
]

# --------------------------------------------------------------------------------------
# Conventions, each in one place
# --------------------------------------------------------------------------------------
#: Delta degrees of freedom of the std across seeds (Fig. 3, Fig. 5 bottom row, σ<4).
#: The paper does not say; its analysis was written in Python (paper §3.3 names scipy) and
#: ``np.std``'s default is the population std, ddof = 0. With 5 seeds ddof = 1 would be
#: sqrt(5/4) ≈ 1.12 times larger, which moves σ<4 crossings: pass ``ddof=1`` to compare.
STD_DDOF: int = 0

#: σ<4 threshold on the std of test returns across seeds (paper §5, red dotted line of Fig. 5).
SIGMA_THRESHOLD: float = 4.0

#: Settling band of the control test: ±10 % of the target (paper §5, Fig. 6 black dotted lines).
SETTLING_BAND: float = 0.1

#: Bootstrap defaults (project choice, not in the paper). BCa is scipy's default method; the
#: seed makes ``metrics.json`` reproducible.
CONFIDENCE: float = 0.95
N_RESAMPLES: int = 9999
BOOTSTRAP_METHOD: str = "BCa"
BOOTSTRAP_SEED: int = 0

#: Test episodes averaged for the "final return" of a seed (project choice: the last 5 test
#: episodes = the last 20 episodes of a run).
FINAL_K: int = 5

#: The paper's names for the code names of :data:`airsled.params.ALGORITHMS` / ``VARIANTS``
#: (from the registry, :mod:`airsled.learners.registry`, which names every other learner too).
ALGORITHM_LABELS: dict[str, str] = {a: registry.learner_label(a) for a in ALGORITHMS}
VARIANT_LABELS: dict[str, str] = {v: registry.EXPLORATION_UPDATES[v].label for v in VARIANTS}

FloatArray = NDArray[np.float64]


def variant_label(algorithm: str, variant: str) -> str:
    """The paper's row name of Table 2: ``"A2C"`` for the base, ``"A2C Off-PAC"`` otherwise
    (any learner of the registry by its label)."""
    return registry.variant_label(algorithm, variant)


def _as_returns(returns: ArrayLike) -> FloatArray:
    arr = np.asarray(returns, dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(
            f"returns must have shape (n_seeds, n_tests) with both >= 1, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("returns must be finite (a missing seed is a missing row, not a nan)")
    return arr


def _as_curve(values: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.size < 1:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    return arr


# --------------------------------------------------------------------------------------
# Curves and the Table 2 measures
# --------------------------------------------------------------------------------------
def curve(returns: ArrayLike, ddof: int = STD_DDOF) -> tuple[FloatArray, FloatArray]:
    """Mean and std across seeds of each test episode: the curves of Fig. 3 and Fig. 5.

    Paper §5: "The rewards from the 5 renditions ... are averaged to represent the reward for
    that algorithm ... along with the standard deviation of reward earned per episode".
    ``ddof`` defaults to :data:`STD_DDOF` (0); with one seed and ``ddof=1`` the std is nan.
    """
    arr = _as_returns(returns)
    mean = arr.mean(axis=0)
    if arr.shape[0] - ddof <= 0:
        return mean, np.full(arr.shape[1], np.nan)
    return mean, arr.std(axis=0, ddof=ddof)


def max_avg_reward(mean: ArrayLike) -> float:
    """Max avg. reward (Table 2): the best mean-over-seeds test return."""
    return float(np.max(_as_curve(mean, "mean")))


def ttbm(variant_mean: ArrayLike, base_max: float | None, *, is_base: bool = False) -> int | None:
    """Test episodes to base maximum (TTBM, paper §5, Table 2).

    For a variant: the index of the first test episode whose mean return *surpasses* (``>``)
    the base algorithm's max avg. reward ``base_max`` ("the number of episodes required for
    each algorithm variant to surpass the base algorithm's maximum reward").

    For the base itself (``is_base=True``) nothing surpasses its own maximum; Table 2 lists the
    index at which the base first *reaches* it (A2C: 22, PPO: 23 — "not reaching its maximum
    average reward until episode 23"). ``base_max`` is then ignored (it may be None).

    Returns None when the curve never surpasses ``base_max`` (or ``base_max`` is None).
    """
    mean = _as_curve(variant_mean, "variant_mean")
    if is_base:
        return int(np.argmax(mean))
    if base_max is None:
        return None
    above = np.flatnonzero(mean > base_max)
    return int(above[0]) if above.size else None


def sigma_below(std: ArrayLike, threshold: float = SIGMA_THRESHOLD) -> tuple[int | None, int]:
    """σ<4 of Table 2: ``(first, total)``.

    ``first``: the index of the first test episode from which the std across seeds stays
    strictly below ``threshold`` through the last test episode (paper §5: "the first test
    episode in which the standard deviation drops below 4 ... and then remains below 4 until
    training is complete"); None — printed "–" as for A2C in Table 2 — when the last test
    episode is not below. ``total``: how many test episodes have std below ``threshold``
    (Table 2's number in parentheses). A nan std (one seed, ddof=1) counts as not below.
    """
    sd = _as_curve(std, "std")
    below = sd < threshold  # nan compares False
    total = int(np.count_nonzero(below))
    if not below[-1]:
        return None, total
    not_below = np.flatnonzero(~below)
    first = int(not_below[-1] + 1) if not_below.size else 0
    return first, total


def settling_time(
    x: ArrayLike, target: float, dt: float, band: float = SETTLING_BAND
) -> float | None:
    """Settling time of a control test (paper §5, Fig. 6).

    The first time from which ``|x - target| <= band * target`` holds for the rest of the
    series (edge included); sample k is at time ``k * dt`` (``x[0]`` at t = 0, the start
    position). None when the last sample is outside the band (the sled never settles); 0.0
    when it never leaves.
    """
    pos = _as_curve(x, "x")
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    # A relative 1e-9 slack keeps a sample on the band's edge (0.66 for 0.6 ± 10 %) inside
    # despite floating rounding.
    inside = np.abs(pos - target) <= band * abs(target) * (1.0 + 1e-9)
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    k = int(outside[-1] + 1) if outside.size else 0
    return k * dt


# --------------------------------------------------------------------------------------
# Bootstrap confidence intervals over seeds (project addition)
# --------------------------------------------------------------------------------------
def _rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _finish_interval(
    point: FloatArray,
    low: ArrayLike,
    high: ArrayLike,
    distribution: FloatArray,
    confidence: float,
) -> tuple[FloatArray, FloatArray]:
    """Repair the intervals BCa cannot compute (nan), one per row of ``distribution``.

    BCa divides by the spread of the jackknife values. Where every resample gives the same
    value the interval is that point; where the spread is merely below floating resolution
    (e.g. returns differing by 1e-300) the percentile interval of the same resamples is used.
    """
    low = np.array(low, dtype=float, ndmin=1)
    high = np.array(high, dtype=float, ndmin=1)
    bad = ~(np.isfinite(low) & np.isfinite(high))
    for i in np.flatnonzero(bad):
        dist = distribution[i]
        if np.ptp(dist) == 0:
            low[i] = high[i] = point[i]
        else:
            tail = 100.0 * (1.0 - confidence) / 2.0
            low[i], high[i] = np.percentile(dist, [tail, 100.0 - tail])
    return low, high


def bootstrap_ci(
    returns: ArrayLike,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    *,
    method: str = BOOTSTRAP_METHOD,
    seed: int | np.random.Generator | None = BOOTSTRAP_SEED,
) -> tuple[FloatArray, FloatArray]:
    """Bootstrap CI, per test episode, of the mean return across seeds: ``(low, high)``.

    Seeds are resampled with replacement (``scipy.stats.bootstrap``, columns vectorised).
    Degenerate inputs, where BCa divides by zero:

    * a column whose seeds all agree gives ``low = high =`` that value (every resample has
      the same mean, so the interval is the point);
    * fewer than 2 seeds gives nan for every column (no spread can be estimated);
    * where BCa still fails (a spread below floating resolution) the percentile interval of
      the same resamples is returned.

    ``seed`` (int, Generator or None) makes the result reproducible; the default is
    :data:`BOOTSTRAP_SEED`.
    """
    from scipy import stats  # imported here: the CLI starts without scipy

    arr = _as_returns(returns)
    n_seeds, n_tests = arr.shape
    low = np.full(n_tests, np.nan)
    high = np.full(n_tests, np.nan)
    if n_seeds < 2:
        return low, high
    constant = np.ptp(arr, axis=0) == 0
    low[constant] = high[constant] = arr[0, constant]
    varying = ~constant
    if varying.any():
        with warnings.catch_warnings():
            # BCa's nan on (numerically) degenerate columns is repaired by _finish_interval.
            warnings.simplefilter("ignore", stats.DegenerateDataWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            res = stats.bootstrap(
                (arr[:, varying],),
                np.mean,
                axis=0,
                vectorized=True,
                n_resamples=n_resamples,
                confidence_level=confidence,
                method=method,
                rng=_rng(seed),
            )
        low[varying], high[varying] = _finish_interval(
            arr[:, varying].mean(axis=0),
            res.confidence_interval.low,
            res.confidence_interval.high,
            res.bootstrap_distribution,
            confidence,
        )
    return low, high


def bootstrap_statistic(
    samples: ArrayLike,
    statistic: Callable[[np.ndarray], float],
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    method: str = BOOTSTRAP_METHOD,
    seed: int | np.random.Generator | None = BOOTSTRAP_SEED,
    batched: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[float, float, float]:
    """Bootstrap CI of a scalar statistic of a set of seeds: ``(point, low, high)``.

    ``batched``, if given, is the same statistic over a stack of resampled seed sets (shape
    ``(B, n_seeds, ...)`` → ``(B,)``); it replaces ``B`` Python calls of ``statistic`` by one.

    ``samples`` has the seeds along axis 0 (e.g. ``returns`` of shape (n_seeds, n_tests), or
    one number per seed); ``statistic`` maps such an array (any number of rows) to a float.
    The seed *set* is resampled with replacement, so statistics of the whole set work:

    * max avg. reward: ``lambda r: max_avg_reward(r.mean(axis=0))``;
    * final return: ``lambda r: r[:, -k:].mean()``.

    ``point`` is ``statistic(samples)``. If every resample gives the same value the interval
    is ``(point, point)``; with fewer than 2 seeds it is ``(nan, nan)``; where BCa fails
    otherwise, the percentile interval (see :func:`bootstrap_ci`).
    """
    from scipy import stats  # imported here: the CLI starts without scipy

    arr = np.asarray(samples, dtype=float)
    if arr.ndim < 1 or arr.shape[0] < 1:
        raise ValueError(f"samples need the seeds along axis 0, got shape {arr.shape}")
    point = float(statistic(arr))
    n = arr.shape[0]
    if n < 2:
        return point, math.nan, math.nan

    def on_indices(idx: np.ndarray, axis: int = -1) -> np.ndarray:
        # scipy hands over resampled seed *indices*; evaluate the statistic on each set.
        idx = np.moveaxis(np.asarray(idx), axis, -1)
        flat = idx.reshape(-1, idx.shape[-1])
        if batched is not None:
            values = np.asarray(batched(arr[flat]), dtype=float)
        else:
            values = np.fromiter((statistic(arr[i]) for i in flat), dtype=float, count=len(flat))
        return values.reshape(idx.shape[:-1])

    with warnings.catch_warnings():
        # A constant bootstrap distribution makes BCa warn and return nan; handled below.
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        res = stats.bootstrap(
            (np.arange(n),),
            on_indices,
            vectorized=True,
            n_resamples=n_resamples,
            confidence_level=confidence,
            method=method,
            rng=_rng(seed),
        )
    low, high = _finish_interval(
        np.array([point]),
        np.array([res.confidence_interval.low]),
        np.array([res.confidence_interval.high]),
        res.bootstrap_distribution[np.newaxis],
        confidence,
    )
    return point, float(low[0]), float(high[0])


# --------------------------------------------------------------------------------------
# Summaries for metrics.json
# --------------------------------------------------------------------------------------
def _json_float(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _json_list(a: ArrayLike) -> list[float | None]:
    return [_json_float(v) for v in np.asarray(a, dtype=float).tolist()]


class _Bootstrap(TypedDict):
    """The bootstrap's settings, shared by every interval of a summary."""

    confidence: float
    n_resamples: int
    method: str


def variant_summary(
    returns: ArrayLike,
    base_returns: ArrayLike | None = None,
    *,
    threshold: float = SIGMA_THRESHOLD,
    ddof: int = STD_DDOF,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    method: str = BOOTSTRAP_METHOD,
    seed: int | None = BOOTSTRAP_SEED,
    final_k: int = FINAL_K,
) -> dict[str, Any]:
    """Every measure of one variant, as a JSON-serialisable dict (nan becomes None).

    ``base_returns`` are the test returns of the same algorithm's base variant, whose max avg.
    reward sets the TTBM bar; ``None`` means ``returns`` *is* the base (TTBM = where its own
    maximum first occurs, Table 2). Keys:

    ``mean``, ``std``, ``ci_low``, ``ci_high``: per-test-episode lists; ``max_avg_reward`` and
    ``max_avg_reward_ci`` ([low, high], seeds bootstrapped); ``final_mean`` / ``final_ci``:
    mean return over the last ``final_k`` test episodes; ``ttbm``; ``sigma4_first``,
    ``sigma4_total`` (σ < ``threshold``); ``base_max_avg_reward``; ``is_base``; ``n_seeds``,
    ``n_tests``, ``ddof``, ``threshold``, ``confidence``, ``n_resamples``, ``method``,
    ``final_k``.
    """
    arr = _as_returns(returns)
    mean, std = curve(arr, ddof=ddof)
    best = max_avg_reward(mean)
    is_base = base_returns is None
    if base_returns is None:  # is_base
        base_max = best
    else:
        base_mean, _ = curve(base_returns, ddof=ddof)
        base_max = max_avg_reward(base_mean)
    first, total = sigma_below(std, threshold)
    boot = _Bootstrap(confidence=confidence, n_resamples=n_resamples, method=method)
    ci_low, ci_high = bootstrap_ci(arr, seed=seed, **boot)
    _, best_low, best_high = bootstrap_statistic(
        arr,
        lambda r: max_avg_reward(r.mean(axis=0)),
        seed=seed,
        batched=lambda b: b.mean(axis=1).max(axis=1),
        **boot,
    )
    k = max(1, min(final_k, arr.shape[1]))
    final, final_low, final_high = bootstrap_statistic(
        arr,
        lambda r: float(r[:, -k:].mean()),
        seed=seed,
        batched=lambda b: b[:, :, -k:].mean(axis=(1, 2)),
        **boot,
    )
    return {
        "mean": _json_list(mean),
        "std": _json_list(std),
        "ci_low": _json_list(ci_low),
        "ci_high": _json_list(ci_high),
        "max_avg_reward": best,
        "max_avg_reward_ci": [_json_float(best_low), _json_float(best_high)],
        "final_mean": final,
        "final_ci": [_json_float(final_low), _json_float(final_high)],
        "ttbm": ttbm(mean, base_max, is_base=is_base),
        "sigma4_first": first,
        "sigma4_total": total,
        "base_max_avg_reward": base_max,
        "is_base": is_base,
        "n_seeds": int(arr.shape[0]),
        "n_tests": int(arr.shape[1]),
        "ddof": int(ddof),
        "threshold": float(threshold),
        "confidence": float(confidence),
        "n_resamples": int(n_resamples),
        "method": method,
        "final_k": int(k),
    }


def _order(keys: Collection[str], known: Sequence[str]) -> list[str]:
    return [k for k in known if k in keys] + sorted(k for k in keys if k not in known)


def summarise(
    returns_by_variant: Mapping[tuple[str, str], ArrayLike], **kwargs: Any
) -> dict[str, dict[str, dict[str, Any]]]:
    """:func:`variant_summary` of every variant, TTBM against the same algorithm's base.

    ``returns_by_variant`` maps ``(algorithm, variant)`` code names (``("a2c", "offpac")``,
    see :data:`airsled.params.ALGORITHMS` / ``VARIANTS``) to returns arrays. The result is
    nested ``{algorithm: {variant: summary}}`` in the paper's order, ready for
    ``metrics.json``. A variant whose algorithm has no ``"base"`` entry gets ``ttbm = None``
    and ``base_max_avg_reward = None``. ``kwargs`` go to :func:`variant_summary`.
    """
    algorithms = _order({a for a, _ in returns_by_variant}, registry.learner_names())
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for algo in algorithms:
        present = {v for a, v in returns_by_variant if a == algo}
        base = returns_by_variant.get((algo, "base"))
        out[algo] = {}
        for var in _order(present, registry.variant_names()):
            returns = returns_by_variant[(algo, var)]
            if var == "base":
                summary = variant_summary(returns, None, **kwargs)
            elif base is not None:
                summary = variant_summary(returns, base, **kwargs)
            else:
                summary = variant_summary(returns, None, **kwargs)
                summary.update(ttbm=None, base_max_avg_reward=None, is_base=False)
            out[algo][var] = {"algorithm": algo, "variant": var, **summary}
    return out


# --------------------------------------------------------------------------------------
# Table 2
# --------------------------------------------------------------------------------------
class Table2Row(NamedTuple):
    """One row of Table 2 ("Hardware learning performance metrics")."""

    algorithm: str
    variant: str
    max_avg_reward: float
    ttbm: int | None
    sigma4_first: int | None
    sigma4_total: int

    @property
    def label(self) -> str:
        return variant_label(self.algorithm, self.variant)


#: Table 2 of the paper (rig, 5 seeds), as printed (paper §5, p. 11). A2C's σ<4 is
#: printed "(4)" only: its std never stays below 4, hence None.
PAPER_TABLE2: tuple[Table2Row, ...] = (
    Table2Row("a2c", "base", -10.7, 22, None, 4),
    Table2Row("a2c", "offpac", -6.02, 11, 17, 12),
    Table2Row("a2c", "er", -5.85, 7, 21, 13),
    Table2Row("a2c-lambda", "base", -6.05, 12, 11, 15),
    Table2Row("a2c-lambda", "offpac", -5.88, 25, 10, 18),
    Table2Row("a2c-lambda", "er", -4.71, 6, 23, 14),
    Table2Row("ppo", "base", -5.62, 23, 13, 18),
    Table2Row("ppo", "offpac", -4.83, 10, 8, 22),
    Table2Row("ppo", "er", -3.78, 2, 5, 24),
)

_DASH = "–"  # the paper's en dash for "never"


def table2(summaries: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[Table2Row]:
    """Rows of Table 2 from :func:`summarise`'s nested result, in the paper's order."""
    rows: list[Table2Row] = []
    for algo in _order(list(summaries), registry.learner_names()):
        for var in _order(list(summaries[algo]), registry.variant_names()):
            s = summaries[algo][var]
            rows.append(
                Table2Row(
                    algo,
                    var,
                    float(s["max_avg_reward"]),
                    s["ttbm"],
                    s["sigma4_first"],
                    int(s["sigma4_total"]),
                )
            )
    return rows


def _fmt_int(v: int | None) -> str:
    return _DASH if v is None else str(v)


def _fmt_sigma(first: int | None, total: int) -> str:
    return f"{_fmt_int(first)} ({total})"


#: What Table 2's columns mean (paper §5), printed under the table where a user first sees it.
TABLE2_LEGEND = (
    "TTBM: test episodes a variant needs for its mean over seeds to surpass its base's max avg. "
    "reward. σ<4: the first test episode after which the std of the return across seeds stays "
    "below 4 to the end (in parentheses: test episodes with std below 4); '–': never. "
    "docs/paper.md"
)


def format_table2(rows: Sequence[Table2Row], paper: Sequence[Table2Row] | None = None) -> str:
    """Plain-text Table 2: Algorithm | Max avg. reward | TTBM | σ<4 (total).

    With ``paper`` (e.g. :data:`PAPER_TABLE2`) each measure is followed by the paper's value
    for the same (algorithm, variant), "·" where the paper has no such row.
    """
    ref = {(r.algorithm, r.variant): r for r in paper} if paper is not None else None
    header = ["Algorithm", "Max avg. reward", "TTBM", "σ<4 (total)"]
    if ref is not None:
        header = [header[0], header[1], "paper", header[2], "paper", header[3], "paper"]
    body: list[list[str]] = []
    for r in rows:
        cells = [r.label, f"{r.max_avg_reward:.2f}"]
        p = ref.get((r.algorithm, r.variant)) if ref is not None else None
        if ref is not None:
            cells.append(f"{p.max_avg_reward:.2f}" if p else "·")
        cells.append(_fmt_int(r.ttbm))
        if ref is not None:
            cells.append(_fmt_int(p.ttbm) if p else "·")
        cells.append(_fmt_sigma(r.sigma4_first, r.sigma4_total))
        if ref is not None:
            cells.append(_fmt_sigma(p.sigma4_first, p.sigma4_total) if p else "·")
        body.append(cells)
    widths = [max(len(row[i]) for row in [header, *body]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = (c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True))
        return "  ".join([first, *rest]).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule, *(line(c) for c in body)])
