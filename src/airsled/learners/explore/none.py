"""The base variant: exploration episodes only re-seed the start state; nothing is learned from
them (paper §3.1)."""

from __future__ import annotations

from typing import Any, NamedTuple

from airsled.jit import kernel  # noqa: F401 (its code is compiled into kernels: jit.py's fingerprint)
from airsled.learners import kernels as lk


class NoUpdate(NamedTuple):
    """No exploration-episode update."""


@lk.implements(lk.on_train_step, NoUpdate)
def none_on_train_step(update, memory, params, arrays, obs, action, reward, obs_next):
    pass


@lk.implements(lk.on_explore_step, NoUpdate)
def none_on_explore_step(
    update, memory, params, arrays, obs, action, behaviour_prob, reward, obs_next, terminal, rng
):
    pass


def make(spec: Any) -> NoUpdate:
    return NoUpdate()
