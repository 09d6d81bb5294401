"""The readings of the paper that ``airsled readings`` varies: each ambiguity of the paper as a
named option with its alternatives and the config keys they set (:data:`REGISTRY`), and the
readings in force before the readings study (:data:`TODAY`). docs/readings.md describes every one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from airsled.config import RunConfig
from airsled.params import ALGORITHMS, MODELS
from airsled.studies import plan as studies_mod
from airsled.studies.plan import ReproduceError

__all__ = [
    "REGISTRY",
    "TODAY",
    "Alternative",
    "Reading",
    "registry",
    "supported",
    "today_settings",
]


@dataclass(frozen=True)
class Alternative:
    """One value of a reading and the dotted settings that select it."""

    value: str
    settings: tuple[tuple[str, Any], ...]
    meaning: str = ""


@dataclass(frozen=True)
class Reading:
    """An ambiguity of the paper as a named option with its alternatives."""

    name: str
    alternatives: tuple[Alternative, ...]
    paper: str  # what the paper says, briefly
    models: tuple[str, ...] = MODELS  # rig models it applies to
    algos: tuple[str, ...] = ALGORITHMS  # the algorithms whose runs it can change
    related: tuple[str, ...] = ()  # further keys its alternatives use from the profile

    @property
    def keys(self) -> tuple[str, ...]:
        """Every config key its alternatives set, then the related ones."""
        keys = [k for a in self.alternatives for k, _ in a.settings]
        return tuple(dict.fromkeys([*keys, *self.related]))

    @property
    def values(self) -> tuple[str, ...]:
        return tuple(a.value for a in self.alternatives)

    def alternative(self, value: str) -> Alternative:
        for a in self.alternatives:
            if a.value == value:
                return a
        raise ReproduceError(
            f"reading {self.name} has no value {value!r}; choose from {', '.join(self.values)}"
        )


def _alt(value: str, meaning: str, **settings: Any) -> Alternative:
    return Alternative(
        value, tuple((k.replace("__", "."), v) for k, v in settings.items()), meaning
    )


#: The readings the study varies (docs/readings.md); each alternative's settings are dotted keys of
#: [rig], [agent] or [scheme]. A reading whose keys or values this build lacks is skipped.
REGISTRY: tuple[Reading, ...] = (
    Reading(
        "rig.track_ends",
        (
            _alt("stop", "x held in [0, L], the velocity into the end set to 0",
                 rig__track_ends="stop"),
            _alt("bounce", "the velocity reversed times the restitution (ideal model: "
                 "rig.restitution = 1, elastic), the speed limited to rig.speed_limit",
                 rig__track_ends="bounce", rig__restitution=1.0),
            _alt("bounce-e0.5", "as bounce, the ideal model's ends half elastic "
                 "(rig.restitution = 0.5, the rig's padding)",
                 rig__track_ends="bounce", rig__restitution=0.5),
            _alt("clip", "x held in [0, L], the velocity kept (limited)", rig__track_ends="clip"),
        ),
        "§3.3 gives x ∈ [0, 1.2] m and |v| ≤ 1 m/s, not what happens at an end",
        related=("rig.restitution", "rig.rig_restitution", "rig.speed_limit"),
    ),
    Reading(
        "agent.episode_end",
        (
            _alt("terminal", "v(S') = 0 at the last step of an episode",
                 agent__episode_end="terminal"),
            _alt("bootstrap", "the last step bootstraps from v(S')",
                 agent__episode_end="bootstrap"),
        ),
        "pseudo-episodes end after 400 steps; whether the end is terminal is not stated",
    ),
    Reading(
        "agent.critic_step",
        (
            _alt("alpha", "the critic's step is the common α", agent__critic_step="alpha"),
            _alt("fixed", "the critic's step fixed at Table 1's 0.01 while α changes (α_rig)",
                 agent__critic_step="fixed", agent__critic_alpha=0.01),
        ),
        "Table 1 gives one α; the rig study's α = 1e-3 may or may not apply to the critic",
    ),
    Reading(
        "agent.replay_critic",
        (
            _alt("false", "ER updates the actor only (Algorithm 1)", agent__replay_critic=False),
            _alt("true", "ER updates the critic as well", agent__replay_critic=True),
        ),
        "Algorithm 1 replays into θ; whether w is updated too is not stated",
    ),
    Reading(
        "agent.behaviour_ratio",
        (
            _alt("paper", "eq. 12 as printed: π_b = 1 greedy, 1/11 random",
                 agent__behaviour_ratio="paper"),
            _alt("mixture", "the exact ε-greedy probability", agent__behaviour_ratio="mixture"),
        ),
        "eq. 12's behaviour probability of the ε-greedy selection",
    ),
    Reading(
        "agent.ppo_epochs",
        (
            _alt("1", "one pass of the clipped objective per step", agent__ppo_epochs=1),
            _alt("4", "four passes", agent__ppo_epochs=4),
            _alt("10", "ten passes", agent__ppo_epochs=10),
        ),
        "passes of PPO's clipped objective per step are not given",
        algos=("ppo",),
    ),
    Reading(
        "agent.step_scaling",
        (
            _alt("none", "every feature's step is α", agent__step_scaling="none"),
            _alt("fourier", "per-feature steps α/‖c‖ (Konidaris et al.)",
                 agent__step_scaling="fourier"),
        ),
        "the Fourier basis (§2.1) without the per-feature step sizes its authors recommend",
    ),
    Reading(
        "agent.feature_clip",
        (
            _alt("clip", "the scaled state clipped into [0, 1] before the basis",
                 agent__feature_clip="clip"),
            _alt("none", "not clipped (the periodic basis aliases a state outside the box)",
                 agent__feature_clip="none"),
        ),
        "§3.3 scales v over [-1, 1] m/s; a state outside the box is not discussed",
    ),
    Reading(
        "scheme.first_explore_half",
        (
            _alt("low", "episode 1 explores the six lowest motor values",
                 scheme__first_explore_half="low"),
            _alt("high", "episode 1 explores the six highest", scheme__first_explore_half="high"),
        ),
        "§3.1 alternates the halves without saying which comes first",
    ),
    Reading(
        "rig.velocity_estimate",
        (
            _alt("difference", "v from successive measured positions",
                 rig__velocity_estimate="difference"),
            _alt("true", "the model's true velocity", rig__velocity_estimate="true"),
        ),
        "§4.1: the rig estimates v from IR positions; how is not given",
        models=("realistic",),
    ),
    Reading(
        "rig.rig_restitution",
        (
            _alt("0.5", "the rig's padded ends return half the speed", rig__rig_restitution=0.5),
            _alt("0.25", "a softer padding", rig__rig_restitution=0.25),
            _alt("1.0", "elastic ends on the rig", rig__rig_restitution=1.0),
        ),
        "§4.1 'we included padding at either end of the air-track'; its restitution is not "
        "measured (used under rig.track_ends = bounce)",
        models=("realistic",),
    ),
)  # fmt: skip

#: The readings before the readings study (the `stop` report): for regenerating it and for the
#: golden test.
TODAY: tuple[tuple[str, Any], ...] = (
    ("rig.track_ends", "stop"),
    ("agent.episode_end", "terminal"),
    ("agent.critic_step", "alpha"),
    ("agent.replay_critic", False),
    ("agent.behaviour_ratio", "paper"),
    ("agent.ppo_epochs", 4),
    ("agent.step_scaling", "none"),
    ("agent.feature_clip", "clip"),
    ("scheme.first_explore_half", "low"),
    ("rig.velocity_estimate", "difference"),
    ("rig.rig_restitution", 0.5),
)


def registry() -> dict[str, Reading]:
    return {r.name: r for r in REGISTRY}


def _base_config(model: str) -> RunConfig:
    from airsled.params import RigProfile

    return RunConfig(rig=RigProfile(model=model))


def supported(settings: Sequence[tuple[str, Any]], model: str = "realistic") -> bool:
    """Whether this build has every key of ``settings`` and accepts its values."""
    try:
        studies_mod.apply_settings(_base_config(model), settings)
    except ReproduceError:
        return False
    return True


def today_settings() -> tuple[tuple[str, Any], ...]:
    """:data:`TODAY` restricted to the keys this build has."""
    return tuple(s for s in TODAY if supported((s,)))
