"""Experience replay: exploration time replays the training episodes (paper §3.2, Algorithm 1).

Every training step stores its quadruple (S, A, S', R) in the scheme's memory, which holds the
most recent ``replay_episodes`` training episodes; every exploration step draws
``replay_draws`` quadruples uniformly (with replacement) and hands them, in draw order, to the
learner's ``learn_replayed`` (for the actor-critics :func:`airsled.agents.replay.replay_step`:
ratio 1, at α_ER of Table 1). The exploration transition itself is not learned from. (The draws
use no other random number in between, so drawing all of them first draws what drawing each
before its update would.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from airsled.agents.replay import replay_draw, replay_push
from airsled.jit import kernel
from airsled.learners import kernels as lk
from airsled.params import IntArray, ObsArray

if TYPE_CHECKING:
    from airsled.learners.registry import LearnerSpec


class ReplayUpdate(NamedTuple):
    """ER's exploration-episode update."""

    draws: int  # quadruples replayed per exploration step (SchemeParams.replay_draws)
    rows: np.ndarray  # scratch: the rows drawn


@kernel
def draw_rows(meta: IntArray, rows: IntArray, draws: int, rng: np.random.Generator) -> int:
    """``draws`` uniform draws of stored rows into ``rows``; returns how many (0 when the memory
    is empty)."""
    for i in range(draws):
        k = replay_draw(meta, rng)
        if k < 0:
            return 0
        rows[i] = k
    return draws


@lk.implements(lk.on_train_step, ReplayUpdate)
def replay_on_train_step(
    update: ReplayUpdate,
    memory: lk.Memory,
    params: object,
    arrays: object,
    obs: ObsArray,
    action: int,
    reward: float,
    obs_next: ObsArray,
) -> None:
    replay_push(memory.transitions, memory.actions, memory.meta, obs, action, obs_next, reward)


@lk.implements(lk.on_explore_step, ReplayUpdate)
def replay_on_explore_step(
    update: ReplayUpdate,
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
    n = draw_rows(memory.meta, update.rows, update.draws, rng)
    lk.learn_replayed(params, arrays, memory.transitions, memory.actions, update.rows, n)


def make(spec: LearnerSpec) -> ReplayUpdate:
    draws = int(spec.scheme.replay_draws)
    return ReplayUpdate(draws, np.zeros(draws, dtype=np.int64))
