"""The compiled half of the model-based exploration-episode updates, *plan* and *Dyna*
(docs/model_based.md): nothing at a training or exploration step. Their work is at the
episodes' boundaries, in Python (:mod:`airsled.model_based`, named by the registry entry's
``episodes``), so their runs take the scheme's Python-driven loop."""

from __future__ import annotations

from typing import Any, NamedTuple

from airsled.jit import kernel  # noqa: F401 (its code is compiled into kernels: jit.py's fingerprint)
from airsled.learners import kernels as lk

__all__ = ["NoStepUpdate", "make"]


class NoStepUpdate(NamedTuple):
    """The compiled part of a model-based update: nothing at a training or exploration step."""


@lk.implements(lk.on_train_step, NoStepUpdate)
def model_on_train_step(update, memory, params, arrays, obs, action, reward, obs_next):
    pass


@lk.implements(lk.on_explore_step, NoStepUpdate)
def model_on_explore_step(
    update, memory, params, arrays, obs, action, behaviour_prob, reward, obs_next, terminal, rng
):
    pass


def make(spec: Any) -> NoStepUpdate:
    return NoStepUpdate()
