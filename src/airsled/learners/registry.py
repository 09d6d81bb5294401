"""The registries: every learner, exploration-episode update and exploration policy by name.

A learner, an update or a policy is one file plus one line here. An entry names its factory as
``"module:attribute"``, imported only when one is made, so that reading the registry (the
command line's choices, a config file's check) imports neither numba nor the learners.

* A **learner** (``airsled train --algo NAME``): ``factory(spec: LearnerSpec) -> Learner``, the
  variants (exploration-episode updates) and selections it supports, and optionally the
  dataclass of its own parameters (a config file's ``[learner.NAME]`` table).
* An **exploration-episode update** (``--variant NAME``, paper §3.2): ``factory(spec) ->``
  a named tuple whose type selects its kernels (``on_train_step``, ``on_explore_step``); a
  model-based one (*plan*, *Dyna*) also names ``episodes``, ``factory(run) ->`` its Python side,
  which the scheme calls at the episodes' boundaries (:mod:`airsled.model_based`), and
  ``deployed``, what its run deploys on the control test.
* An **exploration policy** (paper §3.1): ``factory(scheme, profile) ->`` a named tuple whose
  type selects its ``explore_action`` kernel.

Code outside the package adds its own with :func:`register_learner` (and the two others) before
it builds a run. docs/extending.md walks through adding each.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from airsled.params import SELECTIONS, VARIANTS, AgentParams, FloatArray, RigProfile, SchemeParams

if TYPE_CHECKING:  # the registry imports no numpy (the command line reads it)
    import numpy as np
    from numpy.typing import ArrayLike

__all__ = [
    "EXPLORATION_POLICIES",
    "EXPLORATION_UPDATES",
    "LEARNERS",
    "Entry",
    "LearnerEntry",
    "LearnerSpec",
    "ModelEpisodes",
    "RegistryError",
    "check_learner",
    "learner_entry",
    "learner_label",
    "learner_names",
    "learner_params",
    "make_exploration_policy",
    "make_exploration_update",
    "make_learner",
    "make_deployed",
    "make_model_episodes",
    "register_exploration_policy",
    "register_exploration_update",
    "register_learner",
    "variant_label",
    "variant_names",
]


class RegistryError(ValueError):
    """An unknown name, or a learner asked for a variant or selection it does not support."""


@dataclass(frozen=True)
class Entry:
    """An exploration-episode update or an exploration policy."""

    factory: str  # "module:attribute"
    label: str  # the paper's name (tables, figures)
    source: str  # where it comes from (paper section, reference)
    #: "module:attribute" of a model-based update's Python side, called with the Run (its runs
    #: take the Python-driven loop); None for an update that is all compiled
    episodes: str | None = None
    #: "module:attribute" of what a model-based run deploys on the control test instead of its
    #: learner, called with (the run's profile, its plans/RUN.json); None: the learner
    deployed: str | None = None


@dataclass(frozen=True)
class LearnerEntry:
    """A learner: its factory, name in tables, source, and what it supports."""

    factory: str  # "module:attribute", called with a LearnerSpec
    label: str
    source: str
    variants: tuple[str, ...] = ("base",)
    selections: tuple[str, ...] = SELECTIONS
    params: str | None = None  # "module:Class": its own parameters (dataclass), if any
    #: the row label of a variant where it is not "<label> <update label>"
    variant_labels: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class LearnerSpec:
    """What a learner factory is given: the choice, the spaces, the parameters and the stream.

    ``low``/``high``: the bounds of the observation box (float arrays); ``n_actions``: the
    Discrete actions. ``agent``: the shared learner parameters (Table 1; the Fourier basis);
    ``params``: the learner's own parameters (its entry's params class) or None; ``scheme``: the
    schedule (the replay memory holds ``replay_episodes × train_steps`` transitions); ``rng``:
    the learner's own ``numpy.random.Generator``."""

    algo: str
    variant: str
    selection: str
    low: FloatArray
    high: FloatArray
    n_actions: int
    agent: AgentParams
    scheme: SchemeParams
    rng: np.random.Generator
    params: object = None

    @property
    def obs_dim(self) -> int:
        return len(self.low)


_AC = "airsled.learners.actor_critic:make"
#: the actor-critics' exploration-episode updates: the paper's three and the model-based two
_AC_VARIANTS = (*VARIANTS, "plan", "dyna")
_SARSA = "airsled.learners.sarsa_lambda"

#: The learners. The paper's three come first (tables keep this order).
LEARNERS: dict[str, LearnerEntry] = {
    "a2c": LearnerEntry(_AC, "A2C", "paper §2.1 eq. 1-4", _AC_VARIANTS),
    "a2c-lambda": LearnerEntry(_AC, "A2C(λ)", "paper §2.1 eq. 5-8", _AC_VARIANTS),
    "ppo": LearnerEntry(_AC, "PPO", "paper §2.1 eq. 5-9", _AC_VARIANTS),
    "sarsa-lambda": LearnerEntry(
        f"{_SARSA}:make",
        "Sarsa(λ)",
        "Sutton & Barto 2018 §12.7",
        ("base", "offpac", "er"),
        ("stochastic",),
        params=f"{_SARSA}:SarsaParams",
        variant_labels={"offpac": "Sarsa(λ) off-policy"},
    ),
}


class ModelEpisodes(Protocol):
    """The Python side of a model-based exploration-episode update (*plan*, *Dyna*:
    docs/model_based.md), which the scheme calls at the episodes' boundaries; the registry
    entry's ``episodes`` makes it (``factory(run) ->``). ``run`` is the scheme's
    :class:`airsled.scheme.Run`. One that also has ``training_controller(obs)`` gives the
    controller the next training episode follows (*plan*)."""

    def start_episode(self, run: object, episode: int, kind: str) -> None:
        """Before episode ``episode`` of ``kind``: an exploration episode starts its model's
        identification here, beside the episode."""

    def end_episode(self, run: object, episode: int, kind: str, trajectory: np.ndarray) -> None:
        """After it, with its steps' rows: keeps the transitions, adopts a finished model."""

    def abandon(self, run: object) -> None:
        """The episode did not finish (an error, a stop): no identification outlives it."""

    def notes(self) -> list[str]:
        """What ``airsled train`` tells the user of the run's models at its end (one line
        each; e.g. the exploration episodes in which no model could be identified)."""

    def get_state(self) -> dict[str, object]:
        """The transitions and the model, for a checkpoint that resumes bit for bit."""

    def set_state(self, state: dict[str, object]) -> None: ...


#: The exploration-episode updates (the paper's variants, §3.2).
EXPLORATION_UPDATES: dict[str, Entry] = {
    "base": Entry("airsled.learners.explore.none:make", "base", "paper §3.1 (no update)"),
    "offpac": Entry("airsled.learners.explore.offpac:make", "Off-PAC", "paper §3.2"),
    "er": Entry("airsled.learners.explore.replay:make", "ER", "paper §3.2, Algorithm 1"),
    # model-based (beyond the paper; docs/model_based.md)
    "plan": Entry(
        "airsled.learners.explore.none:make",
        "plan",
        "docs/model_based.md: identified model, latency-aware DP (docs/control.md)",
        episodes="airsled.model_based.plan:make_episodes",
        deployed="airsled.model_based.plan:deployed",
    ),
    "dyna": Entry(
        "airsled.learners.explore.none:make",
        "Dyna",
        "docs/model_based.md; Sutton & Barto 2018 §8.2",
        episodes="airsled.model_based.dyna:make_episodes",
    ),
}

#: The exploration policies (paper §3.1).
EXPLORATION_POLICIES: dict[str, Entry] = {
    "halves": Entry(
        "airsled.learners.explore.halves:make",
        "alternating halves with the safety zone",
        "paper §3.1",
    ),
}


def _check_new(table: dict[str, Any], kind: str, name: str, replace: bool) -> None:
    if name in table and not replace:
        raise RegistryError(f"a {kind} named {name!r} is registered already")


def register_learner(name: str, entry: LearnerEntry, *, replace: bool = False) -> None:
    _check_new(LEARNERS, "learner", name, replace)
    LEARNERS[name] = entry


def register_exploration_update(name: str, entry: Entry, *, replace: bool = False) -> None:
    _check_new(EXPLORATION_UPDATES, "exploration-episode update", name, replace)
    EXPLORATION_UPDATES[name] = entry


def register_exploration_policy(name: str, entry: Entry, *, replace: bool = False) -> None:
    _check_new(EXPLORATION_POLICIES, "exploration policy", name, replace)
    EXPLORATION_POLICIES[name] = entry


# ------------------------------------------------------------------------ lookups
def learner_names() -> tuple[str, ...]:
    return tuple(LEARNERS)


def variant_names() -> tuple[str, ...]:
    return tuple(EXPLORATION_UPDATES)


def _unknown(kind: str, name: str, choices: Any) -> RegistryError:
    return RegistryError(f"unknown {kind} {name!r}; choose from {', '.join(choices)}")


def learner_entry(name: str) -> LearnerEntry:
    try:
        return LEARNERS[name]
    except KeyError:
        raise _unknown("algorithm", name, LEARNERS) from None


def check_learner(algo: str, variant: str, selection: str) -> None:
    """Raise :class:`RegistryError` (one line) unless ``algo`` supports ``variant`` and
    ``selection``."""
    entry = learner_entry(algo)
    if variant not in EXPLORATION_UPDATES:
        raise _unknown("variant", variant, EXPLORATION_UPDATES)
    if variant not in entry.variants:
        raise RegistryError(
            f"{algo} has no variant {variant!r}; it supports {', '.join(entry.variants)}"
        )
    if selection not in entry.selections:
        raise RegistryError(
            f"{algo} has no selection {selection!r}; it supports {', '.join(entry.selections)}"
        )


def learner_label(algo: str) -> str:
    entry = LEARNERS.get(algo)
    return entry.label if entry is not None else algo


def variant_label(algo: str, variant: str) -> str:
    """The row name of a variant: ``"A2C"`` for the base, ``"A2C Off-PAC"`` otherwise."""
    entry = LEARNERS.get(algo)
    if entry is not None and variant in entry.variant_labels:
        return entry.variant_labels[variant]
    label = learner_label(algo)
    if variant == "base":
        return label
    update = EXPLORATION_UPDATES.get(variant)
    return f"{label} {update.label if update is not None else variant}"


def _load(ref: str) -> Any:
    module, _, attribute = ref.partition(":")
    return getattr(importlib.import_module(module), attribute)


def learner_params(algo: str) -> type | None:
    """The dataclass of ``algo``'s own parameters (None for learners that read AgentParams)."""
    ref = learner_entry(algo).params
    return None if ref is None else _load(ref)


# ------------------------------------------------------------------------ factories
def make_learner(
    algo: str,
    variant: str = "base",
    selection: str = "stochastic",
    *,
    low: ArrayLike,
    high: ArrayLike,
    n_actions: int,
    rng: np.random.Generator,
    agent: AgentParams | None = None,
    scheme: SchemeParams | None = None,
    params: object = None,
) -> Any:
    """The learner ``algo`` with exploration-episode update ``variant`` on the observation box
    [low, high] with ``n_actions`` discrete actions. ``params`` defaults to its params class."""
    import numpy as np

    check_learner(algo, variant, selection)
    if params is None:
        cls = learner_params(algo)
        params = cls() if cls is not None else None
    spec = LearnerSpec(
        algo,
        variant,
        selection,
        np.asarray(low, dtype=np.float64),
        np.asarray(high, dtype=np.float64),
        int(n_actions),
        agent if agent is not None else AgentParams(),
        scheme if scheme is not None else SchemeParams(),
        rng,
        params,
    )
    return _load(learner_entry(algo).factory)(spec)


def make_exploration_update(name: str, spec: LearnerSpec) -> tuple[object, ...]:
    """The exploration-episode update ``name`` of ``spec``: a named tuple of its parameters."""
    if name not in EXPLORATION_UPDATES:
        raise _unknown("variant", name, EXPLORATION_UPDATES)
    update: tuple[object, ...] = _load(EXPLORATION_UPDATES[name].factory)(spec)
    return update


def make_model_episodes(name: str, run: object) -> ModelEpisodes | None:
    """The Python side of the model-based update ``name`` for ``run`` (None for the others)."""
    if name not in EXPLORATION_UPDATES:
        raise _unknown("variant", name, EXPLORATION_UPDATES)
    ref = EXPLORATION_UPDATES[name].episodes
    if ref is None:
        return None
    episodes: ModelEpisodes = _load(ref)(run)
    return episodes


def make_deployed(name: str, profile: RigProfile, plan: Mapping[str, object]) -> object | None:
    """What a run of the update ``name`` deploys on the control test instead of its learner,
    from its ``plans/RUN.json`` (None: the learner)."""
    entry = EXPLORATION_UPDATES.get(name)
    if entry is None or entry.deployed is None:
        return None
    deployed: object | None = _load(entry.deployed)(profile, plan)
    return deployed


def make_exploration_policy(
    name: str, scheme: SchemeParams, profile: RigProfile
) -> tuple[object, ...]:
    """The exploration policy ``name`` of the schedule and the rig: a named tuple."""
    if name not in EXPLORATION_POLICIES:
        raise _unknown("exploration policy", name, EXPLORATION_POLICIES)
    policy: tuple[object, ...] = _load(EXPLORATION_POLICIES[name].factory)(scheme, profile)
    return policy
