"""What the pseudo-episodic wrapper refuses, each as one line that says what to do.

Every error is a :class:`ValueError` (the command line prints it as one line and exits 2).
"""

from __future__ import annotations

__all__ = [
    "ExplorationPolicyError",
    "PseudoEpisodicError",
    "SafetyOverrideError",
    "UnsupportedSpaceError",
]


class PseudoEpisodicError(ValueError):
    """A pseudo-episodic wrapper, policy or callback cannot do what it was asked; the message
    names the problem and how to fix it, on one line."""


class UnsupportedSpaceError(PseudoEpisodicError):
    """A space that a default (exploration policies, a replay buffer) cannot take."""


class ExplorationPolicyError(PseudoEpisodicError):
    """An exploration policy returned an action outside the action space, or a behaviour
    probability that Off-PAC cannot divide by."""


class SafetyOverrideError(PseudoEpisodicError):
    """A safety override raised, or returned an action outside the action space."""
