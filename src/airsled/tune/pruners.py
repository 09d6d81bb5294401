"""The pruners of ``airsled tune --pruner`` (imports Optuna: import this module lazily).

``median`` is Optuna's ``MedianPruner`` deciding on a snapshot of the study's complete trials
that is read once per trial (again after :data:`MAX_AGE_S`), not at each of the trial's reports.
Optuna's own reads the whole study at every report: on PostgreSQL that is 7 queries a report,
about 40 ms of a trial's 100 ms of storage work (docs/performance.md, "Tuning"). Complete
trials never change, so the snapshot lacks only the trials that other workers complete while
this one runs; with one worker its decisions are Optuna's own.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

__all__ = ["MAX_AGE_S", "SnapshotMedianPruner", "make_pruner"]

MAX_AGE_S = 5.0  # s a trial's snapshot of the complete trials is reused
KEPT = 64  # snapshots kept (one per trial running or lately run in this process)


def make_pruner(name: str) -> optuna.pruners.BasePruner:
    """The Optuna pruner of ``--pruner NAME`` (median, halving or none)."""
    if name == "median":
        # the first 5 finished trials set the bar; never prune before the 2nd report
        return SnapshotMedianPruner(n_startup_trials=5, n_warmup_steps=5)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=5, reduction_factor=3)
    return optuna.pruners.NopPruner()


class _CompleteTrials:
    """The study as the pruner sees it: its complete trials from a snapshot, the rest live."""

    def __init__(self, study: optuna.Study, complete: list[FrozenTrial]) -> None:
        self._study = study
        self._complete = complete

    def get_trials(self, deepcopy: bool = True, states: Any = None) -> list[FrozenTrial]:
        if states is not None and tuple(states) == (TrialState.COMPLETE,) and not deepcopy:
            return self._complete
        return self._study.get_trials(deepcopy=deepcopy, states=states)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._study, name)


class SnapshotMedianPruner(optuna.pruners.MedianPruner):
    """``MedianPruner`` that reads the study's complete trials once per trial, not per report."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._lock = threading.Lock()
        self._snapshots: dict[int, tuple[float, list[FrozenTrial]]] = {}
        self.reads = 0  # how many times the complete trials were read

    def _complete(self, study: optuna.Study, number: int) -> list[FrozenTrial]:
        now = time.monotonic()
        with self._lock:
            hit = self._snapshots.get(number)
            if hit is None or now - hit[0] > MAX_AGE_S:
                trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
                hit = self._snapshots[number] = (now, trials)
                self.reads += 1
                while len(self._snapshots) > KEPT:
                    del self._snapshots[min(self._snapshots)]
            return hit[1]

    def prune(self, study: optuna.Study, trial: FrozenTrial) -> bool:
        view = _CompleteTrials(study, self._complete(study, trial.number))
        return super().prune(view, trial)  # type: ignore[arg-type]
