"""The compiled half of the model-based exploration-episode updates, *plan* and *Dyna*
(docs/model_based.md): nothing at a training or exploration step. Their work is at the
episodes' boundaries, in Python (:mod:`airsled.model_based`, named by the registry entry's
``episodes``), so their runs take the scheme's Python-driven loop."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from airsled.jit import kernel  # noqa: F401 (its code is compiled into kernels: jit.py's fingerprint)
from airsled.learners import kernels as lk
from airsled.params import ObsArray

if TYPE_CHECKING:
    from airsled.learners.registry import LearnerSpec

__all__ = ["NoStepUpdate", "make"]


class NoStepUpdate(NamedTuple):
    """The compiled part of a model-based update: nothing at a training or exploration step."""


@lk.implements(lk.on_train_step, NoStepUpdate)
def model_on_train_step(
    update: NoStepUpdate,
    memory: lk.Memory,
    params: object,
    arrays: object,
    obs: ObsArray,
    action: int,
    reward: float,
    obs_next: ObsArray,
) -> None:
    pass


@lk.implements(lk.on_explore_step, NoStepUpdate)
def model_on_explore_step(
    update: NoStepUpdate,
    memory: lk.Memory,
    params: object,
    arrays: object,
    obs: ObsArray,
    action: int,
    behaviour_prob: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
    rng: np.random.Generator,
) -> None:
    pass


def make(spec: LearnerSpec) -> NoStepUpdate:
    return NoStepUpdate()
