"""The learners of the generalisation study, by name: which spaces each can take.

A learner entry says what it is, which observation and action spaces it takes (the reason in
one line when it cannot), whether it can learn from the exploration episodes (the fourth
condition), and whether it is installed. Adding a learner is one entry in :data:`LEARNERS` and
one branch of :func:`airsled.studies.generalize.runs.train_one`.

- ``ppo``, ``sac``, ``dqn``: Stable-Baselines3 (the ``sb3`` extra) with ``MlpPolicy``; SAC and
  DQN are off-policy, so the exploration transitions go into their replay buffers
  (:class:`~airsled.pseudo_episodic.sb3.PseudoEpisodicCallback`); PPO is on-policy and has no
  fourth condition.
- ``linear-a2c``, ``linear-a2c-lambda``, ``linear-ppo``: the paper's linear actor-critic
  learners on a 3rd-order Fourier basis (paper §2.1) from ``airsled.learners``, with experience
  replay during exploration as the fourth condition (paper §3.2). They take a bounded ``Box``
  observation (the basis needs the state scaled by its bounds) and a ``Discrete`` action.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from airsled.studies.generalize.options import ALPHA_SCALING, ALPHA_SCALINGS

__all__ = [
    "ALPHA_SCALING",
    "ALPHA_SCALINGS",
    "LEARNERS",
    "REFERENCE_FEATURES",
    "LearnerEntry",
    "linear_params",
    "register_learner",
]

#: Table 1's step sizes are the air sled's: a 3rd-order Fourier basis on its 2 observation
#: dimensions, (3 + 1)^2 = 16 features (paper §2.1, Table 1). The paper has no other basis.
REFERENCE_FEATURES = 16
#: How the study applies Table 1's step sizes to a basis of n features (a reading; the paper
#: has one basis): "features", every rate (α, and the critic's fixed rate; α_OP and α_ER are
#: factors of α) times 16 / n, so that a step moves the preferences by as much as on the air
#: sled's basis (a cosine feature's mean square is 1/2, so a step's size grows with n);
#: "none", Table 1's as given. The default is "features": with "none", 30 of the 40 Acrobot-v1
#: runs (6 dimensions, 4,096 features) diverged to NaN weights, with "features" none of the 40
#: (docs/generalize.md, "Step sizes on a larger basis"). On 2-D observations (AirSled-v0,
#: MountainCar-v0) the factor is 1 and the runs are unchanged to the last bit.


def linear_params(obs_dim: int, scaling: str = ALPHA_SCALING) -> Any:
    """The paper's learner parameters (AgentParams, Table 1) for the study's linear learners
    on ``obs_dim`` observation dimensions, under the step-size reading ``scaling``."""
    from airsled.features import n_features
    from airsled.params import AgentParams

    base = AgentParams()
    if scaling not in ALPHA_SCALINGS:
        raise ValueError(f"alpha scaling must be one of {ALPHA_SCALINGS}, got {scaling!r}")
    factor = REFERENCE_FEATURES / n_features(base.fourier_order, obs_dim)
    if scaling == "none" or factor == 1.0:
        return base
    return AgentParams(alpha=base.alpha * factor, critic_alpha=base.critic_alpha * factor)


def _is_box(space: Any, *, one_d: bool = True) -> bool:
    from gymnasium import spaces

    return isinstance(space, spaces.Box) and (not one_d or len(space.shape) == 1)


def _finite_box(space: Any) -> bool:
    import numpy as np

    return bool(np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)))


def _is_discrete(space: Any) -> bool:
    from gymnasium import spaces

    return isinstance(space, spaces.Discrete)


def _obs_mlp(name: str, obs: Any) -> str | None:
    if not _is_box(obs):
        return (
            f"{name} takes a 1-D Box observation (MlpPolicy), not {obs}; flatten it "
            "(gymnasium.wrappers.FlattenObservation) or choose another --env"
        )
    return None


def _fits_ppo(obs: Any, act: Any) -> str | None:
    if reason := _obs_mlp("ppo", obs):
        return reason
    if not (_is_discrete(act) or _is_box(act)):
        return f"ppo takes a Discrete or Box action space, not {act}; choose another --learner"
    return None


def _fits_sac(obs: Any, act: Any) -> str | None:
    if reason := _obs_mlp("sac", obs):
        return reason
    if not _is_box(act) or not _finite_box(act):
        return (
            f"sac takes a bounded Box action space, not {act}; use dqn or ppo for discrete actions"
        )
    return None


def _fits_dqn(obs: Any, act: Any) -> str | None:
    if reason := _obs_mlp("dqn", obs):
        return reason
    if not _is_discrete(act):
        return f"dqn takes a Discrete action space, not {act}; use sac or ppo for Box actions"
    return None


def _fits_linear(name: str) -> Callable[[Any, Any], str | None]:
    def fits(obs: Any, act: Any) -> str | None:
        if not _is_box(obs):
            return (
                f"{name} (a Fourier basis on the observation) takes a 1-D Box observation, not "
                f"{obs}; choose ppo, or another --env"
            )
        if not _finite_box(obs):
            return (
                f"{name} scales the observation by its bounds for the Fourier basis, but "
                f"{obs} is unbounded; give the env finite observation bounds or choose ppo, "
                "sac or dqn"
            )
        if not _is_discrete(act):
            return f"{name} takes a Discrete action space, not {act}; choose sac or ppo"
        if _linear_missing() is None:  # the learners' own check has the last word
            import numpy as np

            make = importlib.import_module("airsled.learners").make_linear_learner
            try:
                make(obs, act, name.removeprefix("linear-"), "base", rng=np.random.default_rng(0))
            except ValueError as exc:  # airsled.learners.UnsupportedSpace
                return f"{name}: {str(exc).splitlines()[0]}"
        return None

    return fits


def _sb3_missing() -> str | None:
    if importlib.util.find_spec("stable_baselines3") is None:
        return (
            "Stable-Baselines3 is not installed: pip install torch==2.13.0, then "
            "pip install 'airsled[sb3]'"
        )
    return None


def _linear_missing() -> str | None:
    try:
        module = importlib.import_module("airsled.learners")
    except ImportError:
        module = None
    if module is None or not hasattr(module, "make_linear_learner"):
        return (
            "the paper's linear learners on any env (airsled.learners.make_linear_learner) "
            "are not in this installation; choose ppo, sac or dqn"
        )
    return None


@dataclass(frozen=True)
class LearnerEntry:
    """One learner of the study."""

    name: str
    family: str  # "sb3" or "linear"
    summary: str
    #: whether it learns from exploration transitions (the fourth condition)
    exploration_updates: bool
    #: (observation space, action space) -> None, or why it cannot take them (one line)
    fits: Callable[[Any, Any], str | None]
    #: None when installed, or why not and how to install it (one line)
    missing: Callable[[], str | None]
    #: the SB3 algorithm's class name, or the linear learner's (algorithm, variant with updates)
    algorithm: str = ""
    update_variant: str = ""


LEARNERS: dict[str, LearnerEntry] = {}


def register_learner(entry: LearnerEntry) -> None:
    """Add (or replace) a learner of the study."""
    LEARNERS[entry.name] = entry


register_learner(
    LearnerEntry(
        "ppo", "sb3", "SB3 PPO (on-policy)", False, _fits_ppo, _sb3_missing, algorithm="PPO"
    )
)
register_learner(
    LearnerEntry("sac", "sb3", "SB3 SAC (off-policy, replay)", True, _fits_sac, _sb3_missing, "SAC")
)
register_learner(
    LearnerEntry("dqn", "sb3", "SB3 DQN (off-policy, replay)", True, _fits_dqn, _sb3_missing, "DQN")
)
for _algo, _label in (("a2c", "A2C"), ("a2c-lambda", "A2C(λ)"), ("ppo", "PPO")):
    register_learner(
        LearnerEntry(
            f"linear-{_algo}",
            "linear",
            f"the paper's linear {_label}, ER during exploration",
            True,
            _fits_linear(f"linear-{_algo}"),
            _linear_missing,
            algorithm=_algo,
            update_variant="er",
        )
    )
