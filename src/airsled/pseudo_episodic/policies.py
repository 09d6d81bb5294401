"""Exploration policies and safety overrides: what acts during an exploration episode.

An *exploration policy* (paper §3.1) is a callable ``policy(obs, rng) -> (action, b)``: the
action of one exploration step and its behaviour probability b(A|S), which Off-PAC's
importance ratio pi(A|S) / b(A|S) divides by (paper eq. 12; a density for a ``Box`` space).
Exploration episodes alternate between a list of such policies. The paper's are the lower and
upper halves of the ordered motor values (the six lowest and the six highest of eleven, so
that consecutive exploration episodes push the sled down and up the track):
:func:`default_exploration_policies` builds the same split for any ``Discrete`` space, and the
lower and upper half of every dimension for a bounded ``Box``.

A *safety override* is a callable ``safety(obs) -> action | None``: ``None`` lets the policy
act; an action replaces it (with b = 1) and the step is counted as a safety override. The air
sled's end-zone rule (paper §3.1) is :class:`EndZoneSafety`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from gymnasium import spaces

from airsled.pseudo_episodic.errors import UnsupportedSpaceError

if TYPE_CHECKING:
    from airsled.params import RigProfile, SchemeParams

__all__ = [
    "BoxRange",
    "DiscreteRange",
    "EndZoneSafety",
    "ExplorationPolicy",
    "SafetyOverride",
    "default_exploration_policies",
    "discrete_half_size",
    "end_zone_safety",
]


class ExplorationPolicy(Protocol):
    """One exploration step: ``(action, b(action | obs))``, drawing from ``rng`` only."""

    def __call__(self, obs: np.ndarray, rng: np.random.Generator) -> tuple[Any, float]: ...


#: ``safety(obs) -> action | None``; any callable of that shape is a safety override
SafetyOverride = Callable[[np.ndarray], Any]


def discrete_half_size(n: int) -> int:
    """Actions in each half of an ordered ``Discrete(n)``: ceil(n / 2), so that an odd space
    shares its middle action, as the paper's 11 motor values give halves of six (paper §3.1)."""
    return (n + 1) // 2


@dataclass(frozen=True)
class DiscreteRange:
    """Uniform over the ``count`` actions ``first, ..., first + count - 1``; b = 1 / count."""

    first: int
    count: int
    name: str = ""

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError(f"DiscreteRange needs count >= 1, got {self.count}")

    def __call__(self, obs: np.ndarray, rng: np.random.Generator) -> tuple[int, float]:
        return self.first + int(rng.integers(self.count)), 1.0 / self.count

    def __str__(self) -> str:
        label = f"{self.name} " if self.name else ""
        return f"{label}actions {self.first}..{self.first + self.count - 1}"


class BoxRange:
    """Uniform on the box ``[low, high]`` (a part of a ``Box`` action space); b is its density,
    1 / volume (1 where the box is a point)."""

    def __init__(self, low: np.ndarray, high: np.ndarray, dtype: Any, name: str = "") -> None:
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.dtype = np.dtype(dtype)
        self.name = name
        if self.low.shape != self.high.shape or not np.all(self.low <= self.high):
            raise ValueError("BoxRange needs low <= high of the same shape")
        if not (np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high))):
            raise ValueError("BoxRange needs finite bounds")
        width = self._width = self.high - self.low
        self.density = float(1.0 / np.prod(np.where(width > 0, width, 1.0)))

    def __call__(self, obs: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        draw = self.low + rng.random(self.low.shape) * self._width
        return draw.astype(self.dtype), self.density

    def __str__(self) -> str:
        label = f"{self.name} " if self.name else ""
        return f"{label}box [{self.low.tolist()}, {self.high.tolist()}]"


def default_exploration_policies(action_space: spaces.Space) -> list[ExplorationPolicy]:
    """The paper's two alternating exploration policies for ``action_space`` (paper §3.1).

    - ``Discrete(n, start)``: the ceil(n/2) lowest and the ceil(n/2) highest actions (for the
      air sled's 11 motor values, the six lowest and the six highest);
    - a bounded ``Box``: the lower and the upper half of every dimension.

    Any other space (unbounded ``Box``, ``MultiDiscrete``, ``Dict``, ...) has no ordered halves:
    :class:`UnsupportedSpaceError` says to pass ``explore_policies``.
    """
    policies: list[Any]
    if isinstance(action_space, spaces.Discrete):
        n, start = int(action_space.n), int(action_space.start)
        size = discrete_half_size(n)
        policies = [
            DiscreteRange(start, size, "lower half"),
            DiscreteRange(start + n - size, size, "upper half"),
        ]
    elif isinstance(action_space, spaces.Box):
        low = np.asarray(action_space.low, dtype=np.float64)
        high = np.asarray(action_space.high, dtype=np.float64)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise UnsupportedSpaceError(
                f"the action space {action_space} is unbounded, so it has no lower and upper "
                "halves to explore; pass explore_policies=[...] (callables obs, rng -> "
                "(action, b))"
            )
        mid = (low + high) / 2.0
        dtype = action_space.dtype
        policies = [
            BoxRange(low, mid, dtype, "lower half"),
            BoxRange(mid, high, dtype, "upper half"),
        ]
    else:
        raise UnsupportedSpaceError(
            f"the action space {action_space} has no default exploration policies (only "
            "Discrete and bounded Box spaces are split into halves); pass "
            "explore_policies=[...] (callables obs, rng -> (action, b))"
        )
    for policy in policies:  # inside the space by construction: the wrapper need not check
        object.__setattr__(policy, "in_space_of", action_space)
    return policies


@dataclass(frozen=True)
class EndZoneSafety:
    """The air sled's end-zone rule (paper §3.1): within ``distance`` of the bottom end, unless
    moving up-track at ``velocity`` or more, the ``push_up`` action (full thrust); within
    ``distance`` of the top end, unless moving down-track at ``velocity`` or more, the
    ``push_down`` action (propeller off). The observation is ``(x, v)`` in m and m/s."""

    track_length: float
    distance: float
    velocity: float
    push_up: int
    push_down: int = 0

    def __call__(self, obs: np.ndarray) -> int | None:
        x, v = float(obs[0]), float(obs[1])
        if x < self.distance and v < self.velocity:
            return self.push_up
        if x > self.track_length - self.distance and v > -self.velocity:
            return self.push_down
        return None


def end_zone_safety(
    profile: RigProfile | None = None, scheme: SchemeParams | None = None
) -> EndZoneSafety:
    """The end-zone rule of ``airsled/AirSled-v0`` from a rig profile and the scheme's
    ``safety_distance`` (0.05 m) and ``safety_velocity`` (0.1 m/s) (paper §3.1)."""
    from airsled.params import RigProfile, SchemeParams

    profile = profile or RigProfile()
    scheme = scheme or SchemeParams()
    return EndZoneSafety(
        track_length=float(profile.track_length),
        distance=float(scheme.safety_distance),
        velocity=float(scheme.safety_velocity),
        push_up=int(profile.n_actions) - 1,
        push_down=0,
    )
