"""The pseudo-episodic scheme on any Gymnasium environment (paper §3.1, Algorithm 1).

:class:`PseudoEpisodic` wraps an environment that nobody resets: training episodes of a fixed
length alternate with exploration episodes that move it to a new start, and the real resets a
terminal state forces are counted as interventions. :mod:`airsled.pseudo_episodic.loop` trains
a learner of the scheme (``act``, ``learn``, ``learn_explore``) on it;
:mod:`airsled.pseudo_episodic.sb3` lets Stable-Baselines3 learn from the exploration episodes.
docs/generalize.md says what the scheme does on other tasks.
"""

from airsled.pseudo_episodic.errors import (
    ExplorationPolicyError,
    PseudoEpisodicError,
    SafetyOverrideError,
    UnsupportedSpaceError,
)
from airsled.pseudo_episodic.policies import (
    BoxRange,
    DiscreteRange,
    EndZoneSafety,
    ExplorationPolicy,
    SafetyOverride,
    default_exploration_policies,
    end_zone_safety,
)
from airsled.pseudo_episodic.wrapper import (
    EPISODE_KINDS,
    EpisodeSummary,
    ExplorationEpisode,
    PseudoEpisodic,
)

__all__ = [
    "EPISODE_KINDS",
    "BoxRange",
    "DiscreteRange",
    "EndZoneSafety",
    "EpisodeSummary",
    "ExplorationEpisode",
    "ExplorationPolicy",
    "ExplorationPolicyError",
    "PseudoEpisodic",
    "PseudoEpisodicError",
    "SafetyOverride",
    "SafetyOverrideError",
    "UnsupportedSpaceError",
    "default_exploration_policies",
    "end_zone_safety",
]
