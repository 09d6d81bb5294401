"""The paper's exploration policy (§3.1): random actions from the six lowest, then the six
highest motor values, alternating from one exploration episode to the next, with the safety zone
near both ends of the track.

Safety zone: within ``safety_distance`` of an end, unless moving toward the centre at
``safety_velocity`` or more, the max (bottom end) or min (top end) action is forced, with
b(A|S) = 1; otherwise the action is uniform over the active half, b(A|S) = 1 / half_size. The
observation is the air sled's (x, v).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from airsled.jit import kernel
from airsled.learners import kernels as lk
from airsled.params import ObsArray, RigProfile, SchemeParams

LOW, HIGH = 0, 1


class HalvesPolicy(NamedTuple):
    """The exploration policy of paper §3.1, resolved from SchemeParams and the rig."""

    safety_distance: float  # m
    safety_velocity: float  # m/s
    half_size: int  # actions in each half
    first_half: int  # LOW or HIGH: the half of exploration episode 1
    n_actions: int
    track_length: float  # m


def make(scheme: SchemeParams, profile: RigProfile) -> HalvesPolicy:
    return HalvesPolicy(
        float(scheme.safety_distance),
        float(scheme.safety_velocity),
        int(scheme.explore_half_size),
        LOW if scheme.first_explore_half == "low" else HIGH,
        int(profile.n_actions),
        float(profile.track_length),
    )


@kernel
def half_action(
    policy: HalvesPolicy, x: float, v: float, half: int, rng: np.random.Generator
) -> tuple[int, float, int]:
    """Random action from the active half, or the safety action; returns (A, b(A|S), override)."""
    top = policy.n_actions - 1
    if x < policy.safety_distance and v < policy.safety_velocity:
        return top, 1.0, 1
    if x > policy.track_length - policy.safety_distance and v > -policy.safety_velocity:
        return 0, 1.0, 1
    size = policy.half_size
    offset = 0 if half == LOW else policy.n_actions - size
    a = offset + min(int(rng.random() * size), size - 1)
    return a, 1.0 / size, 0


@kernel
def half_of(policy: HalvesPolicy, episode: int) -> int:
    """Exploration episodes 1, 3, 5, ... alternate the halves, starting with ``first_half``."""
    k = (episode - 1) // 2
    return policy.first_half if k % 2 == 0 else 1 - policy.first_half


@lk.implements(lk.explore_action, HalvesPolicy)
def halves_explore_action(
    policy: HalvesPolicy, obs: ObsArray, episode: int, rng: np.random.Generator
) -> tuple[int, float, int]:
    return half_action(policy, obs[0], obs[1], half_of(policy, episode), rng)
