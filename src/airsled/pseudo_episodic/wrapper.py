"""The pseudo-episodic scheme (paper §3.1, Algorithm 1) on any Gymnasium environment.

:class:`PseudoEpisodic` changes what ``reset()`` means, and nothing else: the learner that
trains on it is unchanged (the shape of Leave No Trace's ``SafetyWrapper`` and EARL's
``PersistentStateWrapper``). The first ``reset()`` is the one set-up a person does; every later
``reset()`` runs an *exploration episode* on the environment as it stands and returns the state
where it ended, so that the next training episode starts somewhere new without anyone touching
the system. Training episodes end by time, ``truncated=True`` after ``train_steps`` steps, so
that a learner that bootstraps at a truncation (Stable-Baselines3 does) treats the state as
continuing.

A state that the environment *terminates* in (a CartPole that falls, a MountainCar car at the
flag) cannot be left by exploring: the wrapper then resets the environment for real. That is an
**intervention** (a person would have to do it), and it is counted in
:attr:`PseudoEpisodic.interventions`, said in ``info["intervention"]``, and never hidden. An
intervention starts the next training episode at once, from the reset's state, without an
exploration episode (the reset has already moved the start).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from airsled.pseudo_episodic.errors import (
    ExplorationPolicyError,
    PseudoEpisodicError,
    SafetyOverrideError,
)
from airsled.pseudo_episodic.policies import (
    ExplorationPolicy,
    SafetyOverride,
    default_exploration_policies,
)

__all__ = [
    "EPISODE_KINDS",
    "EpisodeSummary",
    "ExplorationEpisode",
    "ExplorationListener",
    "PseudoEpisodic",
]

#: what an episode is: a training episode, a test episode (a training episode whose return is
#: the paper's learning curve, paper §3.3), or an exploration episode (paper §3.1)
EPISODE_KINDS = ("train", "test", "explore")

#: ``fn(obs, action, behaviour_prob, reward, next_obs, terminated)``, once per exploration step:
#: the arguments of ``Learner.learn_explore`` (Off-PAC, experience replay)
ExplorationListener = Callable[[np.ndarray, Any, float, float, np.ndarray, bool], None]


@dataclass
class ExplorationEpisode:
    """The transitions of one exploration episode, as arrays (one row per step).

    ``behaviour_probs`` holds b(A|S) of each action (1 where the safety override acted, paper
    §3.1); ``terminated`` is True only on a step that ended in a terminal state (after which the
    environment was reset: an intervention).
    """

    index: int  # 0 for the first exploration episode of the wrapper, then 1, 2, ...
    policy: int  # which of the alternating exploration policies acted
    observations: np.ndarray
    actions: np.ndarray
    behaviour_probs: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminated: np.ndarray
    safety_overrides: np.ndarray

    def __len__(self) -> int:
        return int(self.rewards.shape[0])


@dataclass
class EpisodeSummary:
    """One episode of the schedule: its kind, return and length, the safety overrides in it,
    and the intervention that ended it, if any ("terminated" or "requested")."""

    index: int
    kind: str
    ret: float
    steps: int
    safety_overrides: int = 0
    intervention: str | None = None

    def row(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "kind": self.kind,
            "return": self.ret,
            "steps": self.steps,
            "safety_overrides": self.safety_overrides,
            "intervention": self.intervention,
        }


@dataclass
class _Counters:
    interventions: int = 0
    total_steps: int = 0
    training_steps: int = 0
    exploration_steps: int = 0
    safety_overrides: int = 0
    total_reward: float = 0.0
    training_episodes: int = 0
    exploration_episodes: int = 0
    episodes: list[EpisodeSummary] = field(default_factory=list)


def _space_action(space: spaces.Space, action: Any) -> Any:
    """``action`` as an element of ``space`` (an int for Discrete, an array of the space's dtype
    for Box), or raise ValueError."""
    if isinstance(space, spaces.Discrete):
        if type(action) is int and space.start <= action < space.start + space.n:
            return action  # the common case, without numpy
        if isinstance(action, bool | np.bool_):
            raise ValueError("a bool is not a discrete action")
        value = np.asarray(action)
        if value.shape not in ((), (1,)) or not np.issubdtype(value.dtype, np.integer):
            raise ValueError("not an integer")
        a = int(value.reshape(()))
        if not space.start <= a < space.start + space.n:
            raise ValueError("out of range")
        return a
    if isinstance(space, spaces.Box):
        value = np.asarray(action, dtype=space.dtype)
        if value.shape != space.shape or not np.all(np.isfinite(value)):
            raise ValueError("wrong shape or not finite")
        if not (np.all(value >= space.low) and np.all(value <= space.high)):
            raise ValueError("out of bounds")
        return value
    if not space.contains(action):
        raise ValueError("not in the space")
    return action


class PseudoEpisodic(gymnasium.Wrapper):
    """An environment that nobody resets, trained in episodes: the pseudo-episodic scheme.

    Haughn et al. (2022, §3.1, Algorithm 1) train an episodic learner on an air sled that no
    one resets: *training episodes* of ``train_steps`` steps alternate with *exploration
    episodes* of ``explore_steps`` steps that move the system to a new start, alternately with
    the lower and the upper half of the actions, under a safety override near the track's ends.
    This wrapper is that schedule for any Gymnasium environment:

    - the first ``reset()`` resets the environment: the one set-up a person does;
    - ``step()`` is a step of a training episode; after ``train_steps`` of them it returns
      ``truncated=True`` (the state continues: a learner should bootstrap);
    - every later ``reset()`` runs one exploration episode with the next of
      ``explore_policies`` (the safety override, if any, may replace its actions) and returns
      the state where it ended, without resetting the environment;
    - a terminal state (``terminated=True``, of a training or an exploration step) cannot be
      explored from: the next ``reset()`` (or the exploration episode itself) resets the
      environment for real: an **intervention**, counted in :attr:`interventions` and said in
      ``info["intervention"]``. ``reset(options={"intervention": True})`` asks for one.

    With ``explore_steps=0`` it is naive reset-free training: one continuing episode cut into
    training episodes by truncation only.

    The environment's own ``truncated`` (a ``TimeLimit`` of ``gymnasium.make``) is ignored: the
    wrapper's schedule replaces the time limit of an episodic task; it is kept in
    ``info["env_truncated"]``.

    Every ``test_every``-th training episode (0, test_every, 2·test_every, ...) is a *test
    episode* (paper §3.3: episodes 0, 4, 8, ... of Algorithm 1, which counts the exploration
    episodes between; ``test_every=2`` training episodes); it trains like the others, and its
    return is the paper's learning curve. ``info["episode_kind"]`` says which kind each step
    belongs to (``"train"`` or ``"test"``); ``reset()``'s info holds ``"exploration"`` (a
    summary of the exploration episode it ran, or None), ``"intervention"`` (None,
    ``"terminated"`` or ``"requested"``) and ``"interventions"`` (the count so far).

    Exploration transitions reach a learner two ways: every listener added with
    :meth:`add_exploration_listener` is called at each exploration step as
    ``fn(obs, action, behaviour_prob, reward, next_obs, terminated)`` (``learner.learn_explore``
    fits as it is), and :attr:`last_exploration` holds the last exploration episode as arrays.

    Random numbers: the exploration policies draw from a generator seeded by the first
    ``reset(seed=...)`` (a child of ``SeedSequence(seed)``, so independent of the
    environment's own stream); a later ``reset(seed=...)`` reseeds it, and the environment only
    at an intervention.
    """

    def __init__(
        self,
        env: gymnasium.Env,
        train_steps: int,
        explore_steps: int,
        explore_policies: Sequence[ExplorationPolicy] | None = None,
        safety: SafetyOverride | None = None,
        test_every: int = 2,
    ) -> None:
        super().__init__(env)
        for name, value, least in (
            ("train_steps", train_steps, 1),
            ("explore_steps", explore_steps, 0),
            ("test_every", test_every, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
                raise PseudoEpisodicError(
                    f"{name} must be an integer >= {least} (steps or episodes), got {value!r}"
                )
        self.train_steps = int(train_steps)
        self.explore_steps = int(explore_steps)
        self.test_every = int(test_every)
        if explore_policies is None:
            policies: list[ExplorationPolicy] = (
                default_exploration_policies(env.action_space) if self.explore_steps else []
            )
        else:
            policies = list(explore_policies)
            if self.explore_steps and not policies:
                raise PseudoEpisodicError(
                    "explore_policies is empty; give at least one policy, or None for the "
                    "default halves of the action space"
                )
            for p in policies:
                if not callable(p):
                    raise PseudoEpisodicError(
                        f"exploration policy {p!r} is not callable; give callables "
                        "policy(obs, rng) -> (action, b)"
                    )
        if safety is not None and not callable(safety):
            raise PseudoEpisodicError(
                f"safety {safety!r} is not callable; give safety(obs) -> action or None"
            )
        self.explore_policies: list[ExplorationPolicy] = policies
        self.safety = safety
        self._listeners: list[ExplorationListener] = []
        self._counters = _Counters()
        self._rng: np.random.Generator | None = None
        self._started = False
        self._obs: Any = None
        self._t = 0  # steps of the current training episode
        self._ret = 0.0
        self._kind = "test" if self.test_every else "train"
        self._needs_reset = True
        self._terminal = False
        #: the last exploration episode's transitions (None before the first)
        self.last_exploration: ExplorationEpisode | None = None

    # ------------------------------------------------------------------ what it counts
    @property
    def interventions(self) -> int:
        """Real resets of the environment after the first: terminal states (forced) and
        requested ones. The set-up ``reset()`` is not one."""
        return self._counters.interventions

    @property
    def total_steps(self) -> int:
        """Steps taken on the environment, training and exploration together."""
        return self._counters.total_steps

    @property
    def training_steps(self) -> int:
        return self._counters.training_steps

    @property
    def exploration_steps(self) -> int:
        return self._counters.exploration_steps

    @property
    def safety_overrides(self) -> int:
        """Exploration steps whose action the safety override chose."""
        return self._counters.safety_overrides

    @property
    def total_reward(self) -> float:
        """The sum of every reward the environment gave, training and exploration."""
        return self._counters.total_reward

    @property
    def episodes(self) -> list[EpisodeSummary]:
        """Every finished episode, in order (training, test and exploration)."""
        return self._counters.episodes

    def will_explore(self) -> bool:
        """Whether the next ``reset()`` runs an exploration episode (not the set-up, and not an
        intervention after a terminal state)."""
        return self._started and not self._terminal and self.explore_steps > 0

    def add_exploration_listener(self, fn: ExplorationListener) -> None:
        """Call ``fn(obs, action, behaviour_prob, reward, next_obs, terminated)`` at every
        exploration step (e.g. ``learner.learn_explore``)."""
        if not callable(fn):
            raise PseudoEpisodicError(f"exploration listener {fn!r} is not callable")
        self._listeners.append(fn)

    def remove_exploration_listener(self, fn: ExplorationListener) -> None:
        self._listeners.remove(fn)

    # ------------------------------------------------------------------ the schedule
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        options = dict(options or {})
        requested = bool(options.pop("intervention", False))
        if not self._started:
            self._seed_exploration(seed)
            obs, info = self.env.reset(seed=seed, options=options or None)
            self._started = True
            return self._begin_training(obs, info, exploration=None, intervention=None)
        if seed is not None:
            self._seed_exploration(seed)
        if self._needs_reset is False and self._t > 0:
            self._finish_training_episode(None)  # reset() before the episode's end
        if requested or self._terminal:
            reason = "requested" if requested else "terminated"
            obs, info = self._intervene(reason, seed=seed, options=options)
            return self._begin_training(obs, info, exploration=None, intervention=reason)
        if self.explore_steps == 0:  # naive reset-free: the next episode starts where it stands
            return self._begin_training(self._obs, {}, exploration=None, intervention=None)
        return self._explore()

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise PseudoEpisodicError(
                "step() after the end of a training episode (or before the first reset); call "
                "reset(), which runs the exploration episode"
            )
        obs, reward, terminated, env_truncated, info = self.env.step(action)
        r = float(reward)
        c = self._counters
        c.total_steps += 1
        c.training_steps += 1
        c.total_reward += r
        self._t += 1
        self._ret += r
        self._obs = obs
        truncated = self._t >= self.train_steps and not terminated
        info["episode_kind"] = self._kind  # the env's own dict: no copy on the hot path
        info["interventions"] = c.interventions
        if env_truncated:
            info["env_truncated"] = True
        if terminated or truncated:
            self._terminal = bool(terminated)
            self._finish_training_episode("terminated" if terminated else None)
        return obs, reward, bool(terminated), bool(truncated), info

    # ------------------------------------------------------------------ internals
    def _seed_exploration(self, seed: int | None) -> None:
        if seed is None:
            if self._rng is None:
                self._rng = np.random.default_rng()
            return
        (child,) = np.random.SeedSequence(seed).spawn(1)
        self._rng = np.random.Generator(np.random.PCG64(child))

    def _begin_training(
        self,
        obs: Any,
        info: dict[str, Any],
        *,
        exploration: dict[str, Any] | None,
        intervention: str | None,
    ) -> tuple[Any, dict[str, Any]]:
        c = self._counters
        self._obs = obs
        self._t = 0
        self._ret = 0.0
        self._terminal = False
        self._needs_reset = False
        episode = c.training_episodes
        self._kind = "test" if self.test_every and episode % self.test_every == 0 else "train"
        info = dict(info)
        info["episode_kind"] = self._kind
        info["episode_index"] = episode
        info["interventions"] = c.interventions
        info["intervention"] = intervention
        info["exploration"] = exploration
        return obs, info

    def _finish_training_episode(self, intervention: str | None) -> None:
        c = self._counters
        c.episodes.append(
            EpisodeSummary(len(c.episodes), self._kind, self._ret, self._t, 0, intervention)
        )
        c.training_episodes += 1
        self._needs_reset = True

    def _intervene(
        self, reason: str, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._counters.interventions += 1
        obs, info = self.env.reset(seed=seed, options=options or None)
        info = dict(info)
        info["intervention_reason"] = reason
        return obs, info

    def _checked_action(self, action: Any, what: str, source: Any, error: type) -> Any:
        try:
            return _space_action(self.action_space, action)
        except (ValueError, TypeError) as exc:
            raise error(
                f"{what} {source} returned the action {action!r}, which is not in the action "
                f"space {self.action_space} ({exc}); make it return actions of that space"
            ) from None

    def _in_space_by_construction(self, policy: Any) -> bool:
        """The default halves draw inside the action space by construction: their actions
        need no check (a user's policy is checked at every step)."""
        return bool(getattr(policy, "in_space_of", None) is self.action_space)

    def _explore(self) -> tuple[Any, dict[str, Any]]:
        """One exploration episode from the state as it stands (paper §3.1, Algorithm 1)."""
        c = self._counters
        k = c.exploration_episodes
        which = k % len(self.explore_policies)
        policy = self.explore_policies[which]
        rng = self._rng
        assert rng is not None
        n = self.explore_steps
        obs = self._obs
        obs_arr = np.asarray(obs)
        act_shape = self.action_space.shape or ()
        act_dtype = (
            np.int64
            if isinstance(self.action_space, spaces.Discrete)
            else (self.action_space.dtype or object)
        )
        observations = np.zeros((n, *obs_arr.shape), dtype=obs_arr.dtype)
        next_observations = np.zeros_like(observations)
        actions = np.zeros((n, *act_shape), dtype=act_dtype)
        probs = np.zeros(n)
        rewards = np.zeros(n)
        terminated_at = np.zeros(n, dtype=bool)
        overridden = np.zeros(n, dtype=bool)
        trusted = self._in_space_by_construction(policy)
        ret, overrides, steps = 0.0, 0, 0
        info: dict[str, Any] = {}
        intervention: str | None = None
        for t in range(n):
            action: Any = None
            if self.safety is not None:
                try:
                    action = self.safety(obs)
                except Exception as exc:
                    raise SafetyOverrideError(
                        f"the safety override {self.safety!r} raised "
                        f"{type(exc).__name__}: {exc} at the observation "
                        f"{np.asarray(obs).tolist()}; fix it to return an action or None"
                    ) from exc
            if action is not None:
                action = self._checked_action(
                    action, "the safety override", repr(self.safety), SafetyOverrideError
                )
                b = 1.0  # the override is certain (paper §3.1)
                overridden[t] = True
                overrides += 1
            else:
                try:
                    proposed, b = policy(obs, rng)
                except (TypeError, ValueError) as exc:
                    raise ExplorationPolicyError(
                        f"the exploration policy {policy} failed ({type(exc).__name__}: {exc}); "
                        "it must be policy(obs, rng) -> (action, b)"
                    ) from exc
                action = (
                    proposed
                    if trusted
                    else self._checked_action(
                        proposed, "the exploration policy", policy, ExplorationPolicyError
                    )
                )
                b = float(b)
                if not (b > 0.0 and math.isfinite(b)):
                    raise ExplorationPolicyError(
                        f"the exploration policy {policy} returned the behaviour probability "
                        f"{b!r}; it must be a finite number > 0 (Off-PAC divides by it)"
                    )
            next_obs, reward, terminated, env_truncated, info = self.env.step(action)
            r = float(reward)
            observations[t] = obs
            next_observations[t] = next_obs
            actions[t] = action
            probs[t] = b
            rewards[t] = r
            terminated_at[t] = bool(terminated)
            for fn in self._listeners:
                fn(obs, action, b, r, next_obs, bool(terminated))
            ret += r
            steps += 1
            c.total_steps += 1
            c.exploration_steps += 1
            c.total_reward += r
            obs = next_obs
            if terminated:  # a terminal state cannot be explored from: a person resets it
                intervention = "terminated"
                break
        c.safety_overrides += overrides
        c.exploration_episodes += 1
        c.episodes.append(
            EpisodeSummary(len(c.episodes), "explore", ret, steps, overrides, intervention)
        )
        self.last_exploration = ExplorationEpisode(
            k,
            which,
            observations[:steps],
            actions[:steps],
            probs[:steps],
            rewards[:steps],
            next_observations[:steps],
            terminated_at[:steps],
            overridden[:steps],
        )
        summary = {
            "index": k,
            "policy": which,
            "steps": steps,
            "return": ret,
            "safety_overrides": overrides,
            "terminated": intervention is not None,
        }
        info = dict(info)
        if intervention is not None:
            obs, info = self._intervene(intervention)
        return self._begin_training(obs, info, exploration=summary, intervention=intervention)

    def stats(self) -> dict[str, Any]:
        """The counts of the run so far, as plain numbers."""
        c = self._counters
        return {
            "interventions": c.interventions,
            "total_steps": c.total_steps,
            "training_steps": c.training_steps,
            "exploration_steps": c.exploration_steps,
            "safety_overrides": c.safety_overrides,
            "total_reward": c.total_reward,
            "training_episodes": c.training_episodes,
            "exploration_episodes": c.exploration_episodes,
        }
