"""Learners for the pseudo-episodic scheme (paper Algorithm 1): the interface, the registry, and
the learners themselves.

* :class:`Learner` — what the scheme needs of a learner (:mod:`airsled.learners.base`).
* :mod:`airsled.learners.registry` — every learner, exploration-episode update (the paper's
  variants) and exploration policy by name; ``airsled train --algo`` reads it.
* The built-in learners: the paper's actor-critics A2C, A2C(λ) and PPO
  (:mod:`~airsled.learners.actor_critic`) and linear Sarsa(λ)
  (:mod:`~airsled.learners.sarsa_lambda`).
* :func:`make_linear_learner` — the paper's linear learners on any Gymnasium env with a bounded
  ``Box`` observation and a ``Discrete`` action space (:mod:`airsled.learners.spaces`).

docs/extending.md says how to add a learner, an update or a policy: one file and one registry
line each. Importing this package is cheap; numba loads with the first learner made.
"""

from __future__ import annotations

from typing import Any

from airsled.learners.registry import (
    LearnerSpec,
    RegistryError,
    learner_names,
    make_learner,
    register_learner,
    variant_names,
)

__all__ = [
    "CompiledLearner",
    "Learner",
    "LearnerSpec",
    "RegistryError",
    "UnsupportedSpace",
    "learner_names",
    "make_learner",
    "make_linear_learner",
    "register_learner",
    "variant_names",
]

_LAZY = {
    "Learner": "airsled.learners.base",
    "CompiledLearner": "airsled.learners.base",
    "UnsupportedSpace": "airsled.learners.spaces",
    "make_linear_learner": "airsled.learners.spaces",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'airsled.learners' has no attribute {name!r}")
