"""The base variant: exploration episodes only re-seed the start state; nothing is learned from
them (paper §3.1). It is also the compiled half of the model-based updates, *plan* and *Dyna*,
which do nothing at a step: their work is at the episodes' boundaries, in Python
(:mod:`airsled.model_based`, named by the registry entry's ``episodes``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from airsled.jit import kernel  # noqa: F401 (its code is compiled into kernels: jit.py's fingerprint)
from airsled.learners import kernels as lk
from airsled.params import ObsArray

if TYPE_CHECKING:
    from airsled.learners.registry import LearnerSpec


class NoUpdate(NamedTuple):
    """No exploration-episode update."""


@lk.implements(lk.on_train_step, NoUpdate)
def none_on_train_step(
    update: NoUpdate,
    memory: lk.Memory,
    params: object,
    arrays: object,
    obs: ObsArray,
    action: int,
    reward: float,
    obs_next: ObsArray,
) -> None:
    pass


@lk.implements(lk.on_explore_step, NoUpdate)
def none_on_explore_step(
    update: NoUpdate,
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


def make(spec: LearnerSpec) -> NoUpdate:
    return NoUpdate()
