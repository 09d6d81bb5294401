"""Judging the paper's claims on finished studies, at the paper's seed count and a powered one.

The claims and their rules are fixed in :mod:`airsled.experiments.claims`; this module only
assembles the studies' per-seed data into the batches the rules read (:class:`ClaimData`) and
evaluates them at a given number of seeds per study. Each study runs its powered count of seeds
once; the verdicts at the paper's count are taken from the *first* seeds of the same runs
(:func:`first_seeds`). Because every run owns its seeded random streams, the first five seeds of
a 30-seed study are exactly the runs of a 5-seed study, so nothing is trained twice and the
paper-count verdicts are those of a study at the paper's count.

The *power* of a part at a seed count is the smallest margin its CI can resolve there: half the
width of the part's 95 % CI (:func:`resolvable_margin`). A true margin of about that size or less
gives a CI that reaches 0, so an "inconclusive" at a count whose resolvable margin is small
means the effect is small, not that the sample is.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airsled.experiments import claims as claims_mod
from airsled.experiments.claims import (
    DOES_NOT_HOLD,
    HOLDS,
    INCONCLUSIVE,
    ClaimResult,
    Key,
    PartResult,
)

__all__ = [
    "STUDIES",
    "ClaimData",
    "Judgement",
    "first_seeds",
    "resolvable_margin",
    "judge",
    "judge_counts",
    "verdict_counts",
    "claims_document",
]

#: The claims' studies (:attr:`ClaimSpec.study`).
STUDIES = ("simulation", "selection", "rig")


@dataclass(frozen=True)
class ClaimData:
    """Every study's per-seed data, seeds along axis 0 in seed order.

    ``simulation``, ``rig``: test returns per (algorithm, variant), (n_seeds, n_tests);
    ``selection``: test returns per ("ppo", selection mode); ``rig_control``: the rig study's
    control-test rows per (algorithm, variant), (n_seeds, 3) (:data:`claims.CONTROL_COLUMNS`).
    """

    simulation: Mapping[Key, np.ndarray]
    selection: Mapping[Key, np.ndarray]
    rig: Mapping[Key, np.ndarray]
    rig_control: Mapping[Key, np.ndarray]

    def n_seeds(
        self, studies: tuple[str, ...] = ("simulation", "selection", "rig")
    ) -> dict[str, int]:
        """The fewest seeds of any variant, per claim study."""
        out = {}
        if "simulation" in studies:
            out["simulation"] = min(a.shape[0] for a in self.simulation.values())
        if "selection" in studies:
            out["selection"] = min(a.shape[0] for a in self.selection.values())
        if "rig" in studies:
            out["rig"] = min(
                min(a.shape[0] for a in self.rig.values()),
                min(a.shape[0] for a in self.rig_control.values()),
            )
        return out


def first_seeds(batch: Mapping[Key, np.ndarray], n: int) -> dict[Key, np.ndarray]:
    """Each variant's first ``n`` seeds (rows)."""
    if n < 1:
        raise ValueError(f"need at least one seed, got {n}")
    return {k: np.asarray(a)[:n] for k, a in batch.items()}


def resolvable_margin(part: PartResult) -> float:
    """Half the width of the part's CI: the smallest margin it can resolve (nan: no CI)."""
    if not (math.isfinite(part.low) and math.isfinite(part.high)):
        return math.nan
    return (part.high - part.low) / 2.0


@dataclass(frozen=True)
class Judgement:
    """Every claim's verdict at one seed count per study."""

    label: str  # "paper" or "powered"
    seeds: dict[str, int]  # claim study -> seeds used
    claims: list[ClaimResult] = field(default_factory=list)

    def by_id(self) -> dict[str, ClaimResult]:
        return {c.spec.id: c for c in self.claims}

    def verdicts(self) -> dict[str, str]:
        return {c.spec.id: c.verdict for c in self.claims}


def judge(
    data: ClaimData,
    seeds: Mapping[str, int],
    label: str,
    studies: tuple[str, ...] = STUDIES,
    jobs: int = 1,
    **bootstrap: Any,
) -> Judgement:
    """Every claim of ``studies`` (:func:`claims.evaluate_all`'s claims, in its order) on the
    first ``seeds[study]`` seeds, the claims evaluated on ``jobs`` threads."""
    have = data.n_seeds(studies)
    for study in studies:
        if seeds[study] > have[study]:
            raise ValueError(f"{study}: {seeds[study]} seeds asked for, {have[study]} run")
    # the claims of evaluate_all, in its order, each with the data its measure reads
    specs = {
        "simulation": claims_mod.simulation_claims,
        "selection": claims_mod.selection_claims,
        "rig": claims_mod.rig_claims,
    }
    tasks = []
    for study in STUDIES:
        if study not in studies:
            continue
        for spec in specs[study]():
            if study == "rig" and claims_mod.MEASURES[spec.measure].data == "control":
                batch = first_seeds(data.rig_control, seeds["rig"])
            else:
                batch = first_seeds(getattr(data, study), seeds[study])
            tasks.append((spec, batch))
    # each bootstrap is seeded on its own, so threads give the same results in the same order
    # (claims.bootstrap_margin ignores the same warnings of a degenerate bootstrap)
    if jobs > 1:
        from scipy import stats  # here, not at import: reproduce's option checks stay light

        # the filters are process-wide: set them around the pool, restored after every thread
        with warnings.catch_warnings(), ThreadPoolExecutor(max_workers=jobs) as pool:
            warnings.simplefilter("ignore", stats.DegenerateDataWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            results = list(pool.map(lambda t: claims_mod.evaluate(*t, **bootstrap), tasks))
    else:
        results = [claims_mod.evaluate(spec, batch, **bootstrap) for spec, batch in tasks]
    return Judgement(label, {s: int(seeds[s]) for s in studies}, results)


def judge_counts(
    data: ClaimData,
    paper: Mapping[str, int],
    powered: Mapping[str, int],
    studies: tuple[str, ...] = STUDIES,
    jobs: int = 1,
    **bootstrap: Any,
) -> tuple[Judgement, Judgement]:
    """The verdicts at the paper's counts and at the powered counts (evaluated once when the
    counts agree)."""
    at_paper = judge(data, paper, "paper", studies, jobs, **bootstrap)
    if all(paper[s] == powered[s] for s in studies):
        return at_paper, Judgement("powered", at_paper.seeds, at_paper.claims)
    return at_paper, judge(data, powered, "powered", studies, jobs, **bootstrap)


def verdict_counts(judgement: Judgement) -> dict[str, int]:
    """How many claims hold, do not hold and are inconclusive."""
    vs = [c.verdict for c in judgement.claims]
    return {v: vs.count(v) for v in (HOLDS, DOES_NOT_HOLD, INCONCLUSIVE)}


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def claims_document(paper: Judgement, powered: Judgement) -> list[dict[str, Any]]:
    """JSON-ready claims: each claim's paper-count result (:meth:`ClaimResult.to_dict`) with
    every part's resolvable margin, and the same at the powered count under ``"powered"``."""
    powered_by_id = powered.by_id()
    docs = []
    for c in paper.claims:
        doc = c.to_dict()
        doc["n_seeds"] = paper.seeds[c.spec.study]
        for d, p in zip(doc["parts"], c.parts, strict=True):
            d["resolvable_margin"] = _finite(resolvable_margin(p))
        pw = powered_by_id[c.spec.id]
        pdoc = pw.to_dict()
        doc["powered"] = {
            "n_seeds": powered.seeds[c.spec.study],
            "verdict": pw.verdict,
            "parts": [
                {
                    **{k: d[k] for k in ("part", "values", "point", "ci_low", "ci_high")},
                    "verdict": d["verdict"],
                    "resolvable_margin": _finite(resolvable_margin(p)),
                }
                for d, p in zip(pdoc["parts"], pw.parts, strict=True)
            ],
        }
        docs.append(doc)
    return docs
