"""The paper's linear learners on any Gymnasium env with a bounded ``Box`` observation and a
``Discrete`` action space.

:func:`make_linear_learner` takes an env's spaces and returns the learner of the registry (A2C,
A2C(λ), PPO, Sarsa(λ)) on the Fourier basis of ``params.fourier_order`` over the observation
normalised by its bounds (paper §2.1; :func:`airsled.features.box_features`), with the variant's
exploration-episode update (Off-PAC, ER or none). On ``airsled/AirSled-v0`` it is the very
learner :class:`airsled.scheme.Run` trains, to the bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from airsled.features import MAX_FEATURES, n_features
from airsled.learners.registry import make_learner
from airsled.params import AgentParams, SchemeParams

__all__ = ["UnsupportedSpace", "check_spaces", "make_linear_learner"]


class UnsupportedSpace(ValueError):
    """A space the linear learners cannot take; the message names it and what to do."""


def check_spaces(observation_space: Any, action_space: Any, order: int) -> tuple[Any, Any, int]:
    """(low, high, n_actions) of a bounded 1-D ``Box`` observation and a ``Discrete`` action
    space, or :class:`UnsupportedSpace`."""
    from gymnasium import spaces

    if not isinstance(action_space, spaces.Discrete):
        what = type(action_space).__name__
        hint = (
            "discretise it (e.g. gymnasium.wrappers.DiscretizeAction) or use an SB3 algorithm "
            "such as SAC"
            if isinstance(action_space, spaces.Box)
            else "wrap the env so that its actions are one Discrete(n)"
        )
        raise UnsupportedSpace(
            f"the linear learners need a Discrete action space, got {what} {action_space}; {hint}"
        )
    if int(action_space.start) != 0:
        raise UnsupportedSpace(
            f"the linear learners need actions 0..n-1, got {action_space} (start "
            f"{int(action_space.start)}); wrap the env to shift its actions to start at 0"
        )
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise UnsupportedSpace(
            f"the linear learners need a 1-D Box observation, got "
            f"{type(observation_space).__name__} {observation_space}; flatten it "
            "(gymnasium.wrappers.FlattenObservation) to a bounded Box"
        )
    low = np.asarray(observation_space.low, dtype=np.float64)
    high = np.asarray(observation_space.high, dtype=np.float64)
    finite = np.isfinite(low) & np.isfinite(high)
    unbounded = [i for i in range(low.shape[0]) if not finite[i]]
    if unbounded:
        raise UnsupportedSpace(
            f"the Fourier basis needs a bounded observation box, but dimension(s) "
            f"{', '.join(map(str, unbounded))} of {observation_space} are unbounded; wrap the "
            "env with bounds of your own (e.g. gymnasium.wrappers.TransformObservation with a "
            "Box of finite low and high)"
        )
    if not np.all(high > low):
        raise UnsupportedSpace(
            f"the observation box {observation_space} has a dimension with high <= low; "
            "give every dimension a range"
        )
    f = n_features(order, low.shape[0])
    if f > MAX_FEATURES:
        raise UnsupportedSpace(
            f"a Fourier basis of order {order} on the {low.shape[0]}-dimensional "
            f"{observation_space} has {f:,} features, over the limit of {MAX_FEATURES:,}; "
            "lower AgentParams.fourier_order or observe fewer dimensions"
        )
    return low, high, int(action_space.n)


def make_linear_learner(
    observation_space: Any,
    action_space: Any,
    algo: str = "a2c",
    variant: str = "base",
    selection: str = "stochastic",
    params: AgentParams | None = None,
    rng: np.random.Generator | None = None,
    *,
    learner_params: Any = None,
    scheme: SchemeParams | None = None,
) -> Any:
    """The learner ``algo`` (a name of :mod:`airsled.learners.registry`: a2c, a2c-lambda, ppo,
    sarsa-lambda) with exploration-episode update ``variant`` (base, offpac, er) for an env's
    spaces, a :class:`~airsled.learners.base.Learner`.

    ``params``: the shared learner parameters (Table 1; ``fourier_order`` sets the basis);
    ``learner_params``: the learner's own (e.g. SarsaParams); ``scheme``: only ER's memory
    size and draws per step (``replay_episodes × train_steps`` transitions, ``replay_draws``).
    ``rng``: the learner's own generator (default: a fresh unseeded one).
    Raises :class:`UnsupportedSpace` for a space it cannot take."""
    params = params if params is not None else AgentParams()
    low, high, n_actions = check_spaces(observation_space, action_space, params.fourier_order)
    return make_learner(
        algo,
        variant,
        selection,
        low=low,
        high=high,
        n_actions=n_actions,
        rng=rng if rng is not None else np.random.default_rng(),
        agent=params,
        scheme=scheme,
        params=learner_params,
    )
