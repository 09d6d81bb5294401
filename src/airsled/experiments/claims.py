"""The paper's claims about its results, each a rule in code with a verdict from bootstrap CIs.

A claim is stated in the paper's words and split into *parts* (one per base algorithm where the
paper says "for each"). Every part is a :class:`Comparison`: a *measure* of learning (early
return, max avg. reward, TTBM, σ<4, control-test reward, ...) computed for a set of *favoured*
variants (the ones the paper says are better) and a set of *other* variants, turned into one
signed number, the **margin**, that is positive exactly when the paper's ordering is seen:

* higher is better: margin = (k-th best favoured) − (best other);
* lower is better (TTBM, σ<4 first, settling time): margin = (best other) − (k-th best favoured);

k = 1 except for "the top 4 include only Off-PAC / ER", where k = 4. The margin's 95 % CI is a
bootstrap over seeds (``scipy.stats.bootstrap``, BCa, each variant's seeds resampled
independently, the defaults of :mod:`airsled.metrics`), and the verdict follows one rule:

* **holds**: the CI lies above 0 (the ordering is seen beyond seed-to-seed noise);
* **does not hold**: the CI lies below 0 (the opposite ordering is seen);
* **inconclusive**: the CI contains 0, or cannot be computed (fewer than 2 seeds).

A claim holds when every part holds, does not hold when any part does not hold, and is
inconclusive otherwise. No verdict is written by hand: :func:`evaluate` computes them all, and
``tests/test_reproduce.py`` drives every rule through all three outcomes on constructed data.

Measures are *vectorised*: each takes arrays with the bootstrap resamples along axis 0, shape
(B, n_seeds, n_tests) for test returns and (B, n_seeds, 3) for control tests, and returns (B,).
Never-events are censored so that they rank last: a TTBM or σ<4 that never happens counts as
n_tests (one past the last test-episode index); a control test that never settles counts as its
full length, 20 s.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airsled import metrics
from airsled.metrics import (
    BOOTSTRAP_METHOD,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    FINAL_K,
    N_RESAMPLES,
    SIGMA_THRESHOLD,
    STD_DDOF,
    variant_label,
)
from airsled.params import ALGORITHMS

__all__ = [
    "HOLDS",
    "DOES_NOT_HOLD",
    "INCONCLUSIVE",
    "VERDICTS",
    "EARLY_TESTS",
    "CONTROL_COLUMNS",
    "PAPER_CONTROL_TEST",
    "Key",
    "Measure",
    "MEASURES",
    "Comparison",
    "ClaimSpec",
    "PartResult",
    "ClaimResult",
    "verdict_from_ci",
    "combine_verdicts",
    "bootstrap_margin",
    "simulation_claims",
    "selection_claims",
    "rig_claims",
    "evaluate",
    "evaluate_all",
    "key_label",
]

HOLDS = "holds"
DOES_NOT_HOLD = "does not hold"
INCONCLUSIVE = "inconclusive"
VERDICTS = (HOLDS, DOES_NOT_HOLD, INCONCLUSIVE)

#: Test-episode indices of "early learning": 1-5, i.e. episodes 4, 8, ..., 20 (the first 20 %
#: of a 101-episode run; index 0 is the untrained episode 0, identical for every variant of a
#: base). Project reading: the paper judges early speed from the curves of Fig. 3 and Fig. 4.
EARLY_TESTS: tuple[int, int] = (1, 5)

#: Columns of a control-test sample: one row per seed.
CONTROL_COLUMNS = ("combined", "settling_0.2", "settling_1.0")

#: The paper's control-test results (§5, Fig. 6), for the report.
PAPER_CONTROL_TEST: dict[str, Any] = {
    "best_combined": -11.35,  # PPO Off-PAC
    "best_combined_variant": ("ppo", "offpac"),
    "next_best": (("a2c-lambda", "er"), ("a2c-lambda", "offpac"), ("a2c", "er")),  # > -13
    "best_settling_0.2": 4.2,  # s, A2C(λ) Off-PAC
    "best_settling_0.2_variant": ("a2c-lambda", "offpac"),
    "best_settling_1.0": 6.25,  # s, A2C
    "best_settling_1.0_variant": ("a2c", "base"),
}

#: (algorithm, variant) for learning studies; the selection study uses (algorithm, selection).
Key = tuple[str, str]
Batch = Mapping[Key, np.ndarray]


def key_label(key: Key) -> str:
    """The paper's name of a variant ("A2C(λ) Off-PAC"); selection keys read "PPO stochastic"."""
    algo, variant = key
    if variant in ("stochastic", "deterministic"):
        return f"{metrics.ALGORITHM_LABELS.get(algo, algo)} {variant}"
    return variant_label(algo, variant)


# --------------------------------------------------------------------------------------
# Verdicts
# --------------------------------------------------------------------------------------
def verdict_from_ci(low: float, high: float) -> str:
    """holds if the CI of the margin lies above 0, does not hold if below, else inconclusive."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return INCONCLUSIVE
    if low > 0.0:
        return HOLDS
    if high < 0.0:
        return DOES_NOT_HOLD
    return INCONCLUSIVE


def combine_verdicts(verdicts: Sequence[str]) -> str:
    """A claim over parts ("for each base"): holds if all hold, fails if any fails."""
    if not verdicts:
        raise ValueError("a claim needs at least one part")
    if any(v not in VERDICTS for v in verdicts):
        raise ValueError(f"unknown verdict in {list(verdicts)}")
    if all(v == HOLDS for v in verdicts):
        return HOLDS
    if any(v == DOES_NOT_HOLD for v in verdicts):
        return DOES_NOT_HOLD
    return INCONCLUSIVE


# --------------------------------------------------------------------------------------
# Measures on resampled seed sets (vectorised over axis 0)
# --------------------------------------------------------------------------------------
def _early_slice(n_tests: int) -> slice:
    lo, hi = EARLY_TESTS
    if n_tests <= lo:  # a run too short to have test episodes after the untrained one
        return slice(0, n_tests)
    return slice(lo, min(hi, n_tests - 1) + 1)


def early_return(r: np.ndarray) -> np.ndarray:
    """Mean test return over test episodes 1-5 (:data:`EARLY_TESTS`) and seeds."""
    return r[..., _early_slice(r.shape[-1])].mean(axis=(-2, -1))


def final_return(r: np.ndarray) -> np.ndarray:
    """Mean test return over the last :data:`~airsled.metrics.FINAL_K` test episodes and seeds."""
    k = max(1, min(FINAL_K, r.shape[-1]))
    return r[..., -k:].mean(axis=(-2, -1))


def max_avg(r: np.ndarray) -> np.ndarray:
    """Max avg. reward (Table 2): the best mean-over-seeds test return."""
    return r.mean(axis=-2).max(axis=-1)


def ttbm_censored(r: np.ndarray, base: np.ndarray | None) -> np.ndarray:
    """TTBM (Table 2): first test index whose mean surpasses the base's max avg. reward.

    ``base=None``: ``r`` is the base, whose TTBM is where its own maximum first occurs
    (:func:`airsled.metrics.ttbm`). Never surpassed: n_tests (censored).
    """
    mean = r.mean(axis=-2)
    if base is None:
        return np.argmax(mean, axis=-1).astype(float)
    above = mean > max_avg(base)[..., np.newaxis]
    first = np.argmax(above, axis=-1).astype(float)
    return np.where(above.any(axis=-1), first, float(mean.shape[-1]))


def _std(r: np.ndarray) -> np.ndarray:
    n = r.shape[-2]
    if n - STD_DDOF <= 0:
        return np.full(r.shape[:-2] + r.shape[-1:], np.nan)
    return r.std(axis=-2, ddof=STD_DDOF)


def sigma4_first(r: np.ndarray) -> np.ndarray:
    """σ<4 (Table 2): first test index from which the std across seeds stays below 4.

    n_tests (censored) when the last test episode is not below: the paper's "–".
    """
    below = _std(r) < SIGMA_THRESHOLD
    n = below.shape[-1]
    not_below = ~below
    # index of the last test episode not below; -1 when every one is below
    last = np.where(not_below.any(axis=-1), n - 1 - np.argmax(not_below[..., ::-1], axis=-1), -1)
    return (last + 1).astype(float)


def sigma4_total(r: np.ndarray) -> np.ndarray:
    """How many test episodes have a std across seeds below 4 (Table 2, in parentheses)."""
    return np.count_nonzero(_std(r) < SIGMA_THRESHOLD, axis=-1).astype(float)


def _best_seed(c: np.ndarray) -> np.ndarray:
    return np.argmax(c[..., 0], axis=-1)[..., np.newaxis]


def control_best_combined(c: np.ndarray) -> np.ndarray:
    """Combined control-test reward of the best seed (Fig. 6: "the random seed of best
    performance", best by the combined reward)."""
    return c[..., 0].max(axis=-1)


def _settling_of_best(column: int) -> Callable[[np.ndarray], np.ndarray]:
    def measure(c: np.ndarray) -> np.ndarray:
        return np.take_along_axis(c[..., column], _best_seed(c), axis=-1)[..., 0]

    return measure


@dataclass(frozen=True)
class Measure:
    """A measure of one variant, vectorised over bootstrap resamples."""

    name: str
    symbol: str  # in margin formulas
    description: str
    unit: str
    higher_is_better: bool
    fn: Callable[..., np.ndarray]
    needs_base: bool = False  # fn(r, base_r): TTBM against the same algorithm's base
    data: str = "returns"  # or "control"

    def __call__(self, batch: Batch, key: Key) -> np.ndarray:
        if not self.needs_base:
            return self.fn(batch[key])
        if key[1] == "base":
            return self.fn(batch[key], None)
        return self.fn(batch[key], batch[(key[0], "base")])

    def keys(self, key: Key) -> tuple[Key, ...]:
        """The variants whose samples this measure of ``key`` reads."""
        if self.needs_base and key[1] != "base":
            return (key, (key[0], "base"))
        return (key,)


_early_lo, _early_hi = EARLY_TESTS
MEASURES: dict[str, Measure] = {
    m.name: m
    for m in (
        Measure(
            "early",
            "early",
            f"early return: mean test return over test episodes {_early_lo}-{_early_hi} "
            f"(episodes {4 * _early_lo}-{4 * _early_hi}) and seeds",
            "",
            True,
            early_return,
        ),
        Measure(
            "final",
            "final",
            f"final return: mean test return over the last {FINAL_K} test episodes and seeds",
            "",
            True,
            final_return,
        ),
        Measure("max_avg", "max_avg", "max avg. reward (Table 2)", "", True, max_avg),
        Measure(
            "ttbm",
            "TTBM",
            "TTBM (Table 2): test episodes to surpass the base's max avg. reward; never = n_tests",
            " tests",
            False,
            ttbm_censored,
            needs_base=True,
        ),
        Measure(
            "sigma4_first",
            "σ4_first",
            "σ<4 (Table 2): first test episode from which std < 4 to the end; never = n_tests",
            " tests",
            False,
            sigma4_first,
        ),
        Measure(
            "sigma4_total",
            "σ4_total",
            "σ<4 total (Table 2): test episodes with std < 4",
            " tests",
            True,
            sigma4_total,
        ),
        Measure(
            "control_combined",
            "combined",
            "combined control-test reward (x0 = 0.2 m plus x0 = 1.0 m) of the best seed",
            "",
            True,
            control_best_combined,
            data="control",
        ),
        Measure(
            "settling_0.2",
            "settle_0.2",
            "settling time from x0 = 0.2 m of the best seed (never settling = 20 s)",
            " s",
            False,
            _settling_of_best(1),
            data="control",
        ),
        Measure(
            "settling_1.0",
            "settle_1.0",
            "settling time from x0 = 1.0 m of the best seed (never settling = 20 s)",
            " s",
            False,
            _settling_of_best(2),
            data="control",
        ),
    )
}


# --------------------------------------------------------------------------------------
# Comparisons, claims, and their evaluation
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Comparison:
    """One part of a claim: the k-th best of ``favoured`` beats the best of ``others``."""

    label: str
    measure: str
    favoured: tuple[Key, ...]
    others: tuple[Key, ...]
    k: int = 1

    def __post_init__(self) -> None:
        if self.measure not in MEASURES:
            raise ValueError(f"unknown measure {self.measure!r}")
        if not 1 <= self.k <= len(self.favoured) or not self.others:
            raise ValueError(f"{self.label}: need 1 <= k <= len(favoured) and some others")

    @property
    def keys(self) -> tuple[Key, ...]:
        """Every variant whose samples the margin reads, in a fixed order."""
        m = MEASURES[self.measure]
        out: list[Key] = []
        for key in (*self.favoured, *self.others):
            for k in m.keys(key):
                if k not in out:
                    out.append(k)
        return tuple(out)

    def values(self, batch: Batch) -> dict[Key, np.ndarray]:
        m = MEASURES[self.measure]
        return {key: m(batch, key) for key in (*self.favoured, *self.others)}

    def margin(self, batch: Batch) -> np.ndarray:
        """Positive exactly when the claimed ordering is seen (module docstring)."""
        m = MEASURES[self.measure]
        fav = np.stack([m(batch, key) for key in self.favoured], axis=-1)
        oth = np.stack([m(batch, key) for key in self.others], axis=-1)
        if m.higher_is_better:
            kth = -np.sort(-fav, axis=-1)[..., self.k - 1]
            return kth - oth.max(axis=-1)
        kth = np.sort(fav, axis=-1)[..., self.k - 1]
        return oth.min(axis=-1) - kth

    def formula(self, generic: bool = False) -> str:
        """The margin as a formula, e.g. ``early(ER) − max[early(base), early(Off-PAC)]``.

        ``generic``: variants by their variant name only ("Off-PAC"), for claims whose parts
        differ only in the base algorithm.
        """
        m = MEASURES[self.measure]

        def name(key: Key) -> str:
            return metrics.VARIANT_LABELS.get(key[1], key[1]) if generic else key_label(key)

        best = "max" if m.higher_is_better else "min"
        fav = [name(k) for k in self.favoured]
        if len(fav) == 1:
            favoured = f"{m.symbol}({fav[0]})"
        else:
            rank = f"{_ordinal(self.k)} {'highest' if m.higher_is_better else 'lowest'}"
            favoured = f"{rank} {m.symbol} of {{{', '.join(fav)}}}"
        oth = [name(k) for k in self.others]
        if len(oth) == 1:
            others = f"{m.symbol}({oth[0]})"
        elif len(oth) <= 3:
            others = f"{best}[{', '.join(f'{m.symbol}({o})' for o in oth)}]"
        else:
            others = f"{best} {m.symbol} of the {len(oth)} others"
        return f"{favoured} − {others}" if m.higher_is_better else f"{others} − {favoured}"


def _ordinal(k: int) -> str:
    return {1: "1st", 2: "2nd", 3: "3rd"}.get(k, f"{k}th")


@dataclass(frozen=True)
class ClaimSpec:
    """A claim of the paper, in its words, as comparisons (one per part)."""

    id: str
    study: str
    text: str
    source: str
    parts: tuple[Comparison, ...]
    note: str = ""

    @property
    def measure(self) -> str:
        """The first part's measure (every part reads the same kind of data)."""
        return self.parts[0].measure

    @property
    def measures(self) -> tuple[str, ...]:
        """The distinct measures of the parts, in order."""
        return tuple(dict.fromkeys(p.measure for p in self.parts))

    def __post_init__(self) -> None:
        kinds = {MEASURES[m].data for m in self.measures}
        if len(kinds) != 1:
            raise ValueError(f"claim {self.id}: parts mix data kinds {sorted(kinds)}")


@dataclass(frozen=True)
class PartResult:
    """One part's measured values (each variant's measure), margin, 95 % CI and verdict."""

    comparison: Comparison
    values: dict[Key, float]
    margin: float
    low: float
    high: float
    verdict: str


@dataclass(frozen=True)
class ClaimResult:
    """A claim's parts and its combined verdict (:func:`combine_verdicts`)."""

    spec: ClaimSpec
    parts: tuple[PartResult, ...]
    verdict: str = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "verdict", combine_verdicts([p.verdict for p in self.parts]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the claim, its measure and every part's numbers (nan as None)."""
        return {
            "id": self.spec.id,
            "study": self.spec.study,
            "claim": self.spec.text,
            "source": self.spec.source,
            "measure": "; ".join(MEASURES[m].description for m in self.spec.measures),
            "verdict": self.verdict,
            "parts": [
                {
                    "part": p.comparison.label,
                    "margin": p.comparison.formula(),
                    "values": {key_label(k): _finite(v) for k, v in p.values.items()},
                    "point": _finite(p.margin),
                    "ci_low": _finite(p.low),
                    "ci_high": _finite(p.high),
                    "verdict": p.verdict,
                }
                for p in self.parts
            ],
        }


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def bootstrap_margin(
    samples: Sequence[np.ndarray],
    margin: Callable[[list[np.ndarray]], np.ndarray],
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    method: str = BOOTSTRAP_METHOD,
    seed: int | None = BOOTSTRAP_SEED,
) -> tuple[float, float, float]:
    """Bootstrap CI of ``margin`` over independent seed sets: ``(point, low, high)``.

    ``samples[i]`` has seeds along axis 0; ``margin`` maps the list of resampled sets, each
    with a leading resample axis (shape (B, n_i, ...)), to shape (B,). Each sample's seeds are
    resampled with replacement independently (``scipy.stats.bootstrap`` on seed indices,
    vectorised). Fewer than 2 seeds in any sample: ``(point, nan, nan)``. A constant bootstrap
    distribution gives ``(point, point)``; where BCa fails otherwise, the percentile interval.
    """
    from scipy import stats  # imported here: the CLI starts without scipy

    arrays = [np.asarray(s, dtype=float) for s in samples]
    point = float(margin([a[np.newaxis] for a in arrays])[0])
    if any(a.shape[0] < 2 for a in arrays):
        return point, math.nan, math.nan

    def statistic(*indices: np.ndarray, axis: int = -1) -> np.ndarray:
        idx = [np.moveaxis(np.asarray(i), axis, -1) for i in indices]
        lead = np.broadcast_shapes(*(i.shape[:-1] for i in idx))
        flat = [np.broadcast_to(i, lead + i.shape[-1:]).reshape(-1, i.shape[-1]) for i in idx]
        return margin([a[f] for a, f in zip(arrays, flat, strict=True)]).reshape(lead)

    with warnings.catch_warnings():
        # a constant or degenerate distribution makes BCa warn and return nan; repaired below
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        res = stats.bootstrap(
            tuple(np.arange(a.shape[0]) for a in arrays),
            statistic,
            vectorized=True,
            paired=False,
            n_resamples=n_resamples,
            confidence_level=confidence,
            method=method,
            rng=np.random.default_rng(seed),
        )
    low, high = metrics._finish_interval(
        np.array([point]),
        np.array([res.confidence_interval.low]),
        np.array([res.confidence_interval.high]),
        np.asarray(res.bootstrap_distribution, dtype=float)[np.newaxis],
        confidence,
    )
    return point, float(low[0]), float(high[0])


def evaluate(spec: ClaimSpec, data: Mapping[Key, np.ndarray], **bootstrap: Any) -> ClaimResult:
    """Every part's margin, CI and verdict. ``data[key]``: test returns (n_seeds, n_tests) or,
    for control-test measures, per-seed rows of :data:`CONTROL_COLUMNS`."""
    parts = []
    for comp in spec.parts:
        keys = comp.keys
        missing = [k for k in keys if k not in data]
        if missing:
            raise KeyError(f"claim {spec.id} needs {', '.join(map(key_label, missing))}")
        arrays = [np.asarray(data[k], dtype=float) for k in keys]

        def margin(
            resampled: list[np.ndarray], keys: tuple[Key, ...] = keys, comp: Comparison = comp
        ) -> np.ndarray:
            return comp.margin(dict(zip(keys, resampled, strict=True)))

        point, low, high = bootstrap_margin(arrays, margin, **bootstrap)
        single = {k: a[np.newaxis] for k, a in zip(keys, arrays, strict=True)}
        values = {k: float(v[0]) for k, v in comp.values(single).items()}
        parts.append(PartResult(comp, values, point, low, high, verdict_from_ci(low, high)))
    return ClaimResult(spec, tuple(parts))


# --------------------------------------------------------------------------------------
# The claims
# --------------------------------------------------------------------------------------
def _k(algo: str, variant: str) -> Key:
    return (algo, variant)


def _label(algo: str) -> str:
    return metrics.ALGORITHM_LABELS[algo]


def simulation_claims(algorithms: Sequence[str] = ALGORITHMS) -> list[ClaimSpec]:
    """Paper §3.3 on Fig. 3, measured on the simulation study."""
    src = "paper §3.3, Fig. 3"
    fast = [a for a in ("a2c", "ppo") if a in algorithms]
    return [
        ClaimSpec(
            "SIM-1",
            "simulation",
            "Off-PAC speeds up the early learning of every base algorithm.",
            src,
            tuple(
                Comparison(_label(a), "early", (_k(a, "offpac"),), (_k(a, "base"),))
                for a in algorithms
            ),
        ),
        ClaimSpec(
            "SIM-2",
            "simulation",
            "...but Off-PAC levels off slightly below the base algorithm.",
            src,
            tuple(
                Comparison(_label(a), "final", (_k(a, "base"),), (_k(a, "offpac"),))
                for a in algorithms
            ),
            note="Tested: the base's final return is above Off-PAC's; 'slightly' is not tested.",
        ),
        ClaimSpec(
            "SIM-3",
            "simulation",
            "ER shows the fastest learning of all variants for A2C and PPO.",
            src,
            tuple(
                Comparison(_label(a), "early", (_k(a, "er"),), (_k(a, "base"), _k(a, "offpac")))
                for a in fast
            ),
        ),
        ClaimSpec(
            "SIM-4",
            "simulation",
            "ER earns the highest average reward in all three cases.",
            src,
            tuple(
                Comparison(_label(a), "max_avg", (_k(a, "er"),), (_k(a, "base"), _k(a, "offpac")))
                for a in algorithms
            ),
        ),
    ]


def selection_claims(algorithm: str = "ppo") -> list[ClaimSpec]:
    """Paper §4.2 on Fig. 4, measured on the selection study."""
    return [
        ClaimSpec(
            "SEL-1",
            "selection",
            "Deterministic (ε-greedy) action selection learns in a much shorter training "
            "period than stochastic selection.",
            "paper §4.2, Fig. 4",
            (
                Comparison(
                    _label(algorithm),
                    "early",
                    (_k(algorithm, "deterministic"),),
                    (_k(algorithm, "stochastic"),),
                ),
            ),
        )
    ]


def rig_claims(algorithms: Sequence[str] = ALGORITHMS) -> list[ClaimSpec]:
    """Paper §5 on Fig. 5, Table 2 and Fig. 6, measured on the rig study."""
    src = "paper §5, Table 2"
    every = tuple(algorithms)

    def per_base(measure: str, fav: str, others: tuple[str, ...]) -> tuple[Comparison, ...]:
        return tuple(
            Comparison(_label(a), measure, (_k(a, fav),), tuple(_k(a, o) for o in others))
            for a in every
        )

    consistency_first = []
    for a in every:
        leader = "er" if a == "ppo" else "offpac"
        rest = tuple(v for v in ("base", "offpac", "er") if v != leader)
        consistency_first.append(
            Comparison(_label(a), "sigma4_first", (_k(a, leader),), tuple(_k(a, v) for v in rest))
        )
    all_keys = [_k(a, v) for a in every for v in ("base", "offpac", "er")]
    extra = tuple(k for k in all_keys if k[1] != "base")
    bases = tuple(k for k in all_keys if k[1] == "base")
    best = PAPER_CONTROL_TEST["best_combined_variant"]
    s02 = PAPER_CONTROL_TEST["best_settling_0.2_variant"]
    s10 = PAPER_CONTROL_TEST["best_settling_1.0_variant"]
    claims = [
        ClaimSpec(
            "RIG-1",
            "rig",
            "By TTBM, ER surpasses both the base and the Off-PAC variant for each of the three "
            "algorithms.",
            src,
            per_base("ttbm", "er", ("base", "offpac")),
        ),
        ClaimSpec(
            "RIG-2",
            "rig",
            "The ER variant consistently earns the highest average rewards overall.",
            src,
            per_base("max_avg", "er", ("base", "offpac")),
        ),
        ClaimSpec(
            "RIG-3",
            "rig",
            "In each case, the addition of Off-PAC improves the highest average reward of the "
            "base algorithm.",
            src,
            per_base("max_avg", "offpac", ("base",)),
        ),
        ClaimSpec(
            "RIG-4",
            "rig",
            "In each case, the addition of ER improves the highest average reward of the base "
            "algorithm.",
            src,
            per_base("max_avg", "er", ("base",)),
        ),
        ClaimSpec(
            "RIG-5",
            "rig",
            "Introducing Off-PAC improves consistency in every case: σ<4 is reached earlier than "
            "with the base.",
            src,
            per_base("sigma4_first", "offpac", ("base",)),
        ),
        ClaimSpec(
            "RIG-6",
            "rig",
            "Introducing Off-PAC improves consistency in every case: more test episodes with "
            "σ<4 than the base.",
            src,
            per_base("sigma4_total", "offpac", ("base",)),
        ),
        ClaimSpec(
            "RIG-8",
            "rig",
            "Off-PAC achieves consistency after the fewest test episodes for A2C and A2C(λ); "
            "for PPO, ER does.",
            src,
            tuple(consistency_first),
        ),
        ClaimSpec(
            "RIG-9",
            "rig",
            "The overall best control-test performance is PPO with Off-PAC "
            f"(combined reward {PAPER_CONTROL_TEST['best_combined']}).",
            "paper §5, Fig. 6",
            (
                Comparison(
                    "all variants",
                    "control_combined",
                    (best,),
                    tuple(k for k in all_keys if k != best),
                ),
            ),
        ),
        ClaimSpec(
            "RIG-10",
            "rig",
            "The top 4 control-test performances all come from variants with Off-PAC or ER.",
            "paper §5, Fig. 6",
            (Comparison("all variants", "control_combined", extra, bases, k=min(4, len(extra))),),
        ),
        ClaimSpec(
            "RIG-11",
            "rig",
            "A2C(λ) Off-PAC settles fastest from x = 0.2 m (4.2 s) and the base A2C from "
            "x = 1.0 m (6.25 s).",
            "paper §5, Fig. 6",
            (
                Comparison(
                    "from 0.2 m",
                    "settling_0.2",
                    (s02,),
                    tuple(k for k in all_keys if k != s02),
                ),
                Comparison(
                    "from 1.0 m",
                    "settling_1.0",
                    (s10,),
                    tuple(k for k in all_keys if k != s10),
                ),
            ),
        ),
    ]
    if "a2c-lambda" in every:
        claims.insert(
            6,
            ClaimSpec(
                "RIG-7",
                "rig",
                "When added to A2C(λ), Off-PAC is slower than the baseline (TTBM).",
                src,
                (
                    Comparison(
                        _label("a2c-lambda"),
                        "ttbm",
                        (_k("a2c-lambda", "base"),),
                        (_k("a2c-lambda", "offpac"),),
                    ),
                ),
            ),
        )
    return claims


def evaluate_all(
    simulation: Mapping[Key, np.ndarray],
    selection: Mapping[Key, np.ndarray],
    rig: Mapping[Key, np.ndarray],
    rig_control: Mapping[Key, np.ndarray],
    **bootstrap: Any,
) -> list[ClaimResult]:
    """Every claim on the studies' data: test returns per key, control-test rows per key."""
    results = [evaluate(s, simulation, **bootstrap) for s in simulation_claims()]
    results += [evaluate(s, selection, **bootstrap) for s in selection_claims()]
    for spec in rig_claims():
        data = rig_control if MEASURES[spec.measure].data == "control" else rig
        results.append(evaluate(spec, data, **bootstrap))
    return results
