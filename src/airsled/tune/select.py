"""Choosing the configuration a study reports: the best in-search trials, re-scored on
validation seeds.

The best in-search value of a study is an optimistic estimate of its trial: of many noisy
trials the largest is the one whose search seeds happened to suit it best (the winner's curse),
and on the realistic model a held-out evaluation has found the in-search winner worse than the
paper's settings. So the report does not take the in-search winner as it is. It re-scores the
``k`` best complete trials, and the paper's settings (the study's trial 0), on validation seeds
that neither the search nor the held-out evaluation uses, with the study's own objective, and
takes the best of them there. The held-out seeds stay untouched until the one chosen
configuration is evaluated on them.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from airsled.tune.study import TuneStudy, config_of, finished_trials

__all__ = ["Candidate", "Selection", "select"]

#: The best in-search trials re-scored on the validation seeds (plus the paper's settings).
VALIDATE = 5
VALIDATION_SEEDS = "200-219"


@dataclass(frozen=True)
class Candidate:
    """One re-scored trial: its number, in-search value and value on the validation seeds."""

    number: int
    search_value: float
    validation_value: float | None
    baseline: bool

    @property
    def score(self) -> float:
        """The value the choice is made on (the in-search value without validation)."""
        return self.search_value if self.validation_value is None else self.validation_value


@dataclass(frozen=True)
class Selection:
    """The chosen trial and every candidate, best in-search first."""

    trial: Any
    candidates: tuple[Candidate, ...]
    seeds: tuple[int, ...]  # the validation seeds; () when the choice is the in-search best

    @property
    def validated(self) -> bool:
        return bool(self.seeds)

    @property
    def chosen(self) -> Candidate:
        return next(c for c in self.candidates if c.number == self.trial.number)

    def to_dict(self) -> dict[str, Any]:
        return {
            "trial": self.trial.number,
            "validation_seeds": list(self.seeds),
            "candidates": [dataclasses.asdict(c) for c in self.candidates],
        }


def select(ts: TuneStudy, k: int, seeds: tuple[int, ...], jobs: int) -> Selection:
    """The trial to report: of the ``k`` best complete trials and the paper's settings, the one
    with the best value on ``seeds`` (ties: the better in-search value). ``k`` = 0 or no
    seeds: the best in-search trial, as Optuna's ``best_trial``."""
    from airsled.tune.objective import Pruned, evaluate

    complete = finished_trials(ts.study)
    if not complete:
        raise ValueError(f"study {ts.study.study_name!r} has no complete trial yet")
    ranked = sorted(complete, key=lambda t: (-t.value, t.number))
    if k <= 0 or not seeds:
        best = ranked[0]
        candidates: tuple[Candidate, ...] = (
            Candidate(best.number, best.value, None, _is_baseline(best)),
        )
        return Selection(best, candidates, ())
    chosen = ranked[:k]
    chosen += [t for t in ranked[k:] if _is_baseline(t)]  # the paper's settings always compete

    def score(trial: Any) -> float:
        config = dataclasses.replace(config_of(ts, trial.params), seeds=tuple(seeds))
        try:
            return evaluate(config, ts.settings).value
        except Pruned:  # diverged on a validation seed: never the one chosen
            return float("-inf")

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        values = list(pool.map(score, chosen))
    candidates = tuple(
        Candidate(t.number, t.value, v, _is_baseline(t))
        for t, v in zip(chosen, values, strict=True)
    )
    pairs = zip(chosen, candidates, strict=True)
    trial, _ = max(pairs, key=lambda tc: (tc[1].score, tc[1].search_value))
    return Selection(trial, candidates, tuple(seeds))


def _is_baseline(trial: Any) -> bool:
    return bool(trial.user_attrs.get("baseline"))
