"""Off-PAC: learn from every exploration transition, off-policy (paper §3.2; Degris et al. 2012).

The behaviour policy's probability b(A|S) of each exploration action comes from the exploration
policy (1/6 for a draw from a half, 1 for a forced safety action); the learner's own
``learn_off_policy`` makes the update (for the actor-critics the importance-weighted Off-PAC step
of :mod:`airsled.agents.offpac`, at α_OP = 3α, Table 1).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from airsled.jit import kernel  # noqa: F401 (its code is compiled into kernels: jit.py's fingerprint)
from airsled.learners import kernels as lk
from airsled.params import ObsArray

if TYPE_CHECKING:
    from airsled.learners.registry import LearnerSpec


class OffPolicyUpdate(NamedTuple):
    """Off-PAC's exploration-episode update (its rates are the learner's: alpha_op)."""


@lk.implements(lk.on_train_step, OffPolicyUpdate)
def offpac_on_train_step(
    update: OffPolicyUpdate,
    memory: lk.Memory,
    params: object,
    arrays: object,
    obs: ObsArray,
    action: int,
    reward: float,
    obs_next: ObsArray,
) -> None:
    pass


@lk.implements(lk.on_explore_step, OffPolicyUpdate)
def offpac_on_explore_step(
    update: OffPolicyUpdate,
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
    lk.learn_off_policy(params, arrays, obs, action, behaviour_prob, reward, obs_next, terminal)


def make(spec: LearnerSpec) -> OffPolicyUpdate:
    return OffPolicyUpdate()
