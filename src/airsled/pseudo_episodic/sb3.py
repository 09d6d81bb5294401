"""Stable-Baselines3 under the pseudo-episodic scheme.

Any SB3 algorithm trains on a :class:`~airsled.pseudo_episodic.PseudoEpisodic` environment
unchanged: SB3's ``VecEnv`` calls ``reset()`` at the end of every training episode, which runs
the exploration episode, and a training episode ends in ``truncated=True``, which SB3 turns into
``info["TimeLimit.truncated"]`` and bootstraps from (PPO and A2C add γ·V(s_T) to the last
reward; the replay buffers of SAC, TD3 and DQN keep ``handle_timeout_termination``). On-policy
algorithms (PPO, A2C) learn from their own actions only: for them the exploration episodes
re-seed the start state, as the paper's base variants (paper §3.1).

:class:`PseudoEpisodicCallback` adds the rest of the scheme:

- ``count_exploration_steps`` (default): the exploration steps count in ``model.num_timesteps``,
  so that ``learn(total_timesteps=N)`` stops after N steps on the system, training and
  exploration together, and SB3's schedules (learning rate, DQN's ε) run on that clock;
- ``replay`` (default for off-policy algorithms: SAC, TD3, DQN): every exploration transition
  goes into the replay buffer, and the exploration episode's time carries gradient steps at the
  algorithm's own rate (``gradient_steps`` per ``train_freq``), with DQN's target-network
  updates. This is the analogue of the paper's experience replay during exploration
  (paper §3.2).

The buffer stores what SB3 stores: the unnormalised observation, the action rescaled to
[-1, 1] for a ``Box`` space (``policy.scale_action``), and ``done`` only for a terminal state
(the last exploration step continues; a timeout is never a termination).
"""

from __future__ import annotations

import collections
import math

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit

from airsled.pseudo_episodic.errors import PseudoEpisodicError, UnsupportedSpaceError
from airsled.pseudo_episodic.wrapper import ExplorationEpisode, PseudoEpisodic

__all__ = ["PseudoEpisodicCallback", "gradient_steps_per_transition"]


def gradient_steps_per_transition(model: OffPolicyAlgorithm, train_steps: int) -> float:
    """SB3's own rate of gradient steps per collected transition: ``gradient_steps`` per
    ``train_freq`` steps (or episodes of ``train_steps``) of ``n_envs`` environments; -1 (as
    many as collected) is 1."""
    if model.gradient_steps < 0:
        return 1.0
    freq = model.train_freq
    frequency = int(freq.frequency)  # type: ignore[union-attr]
    if freq.unit == TrainFrequencyUnit.EPISODE:  # type: ignore[union-attr]
        per_rollout = frequency * train_steps
    else:
        per_rollout = frequency * model.n_envs
    return float(model.gradient_steps) / float(per_rollout)


class PseudoEpisodicCallback(BaseCallback):
    """Counts the exploration steps on SB3's clock and, for off-policy algorithms, learns from
    them: the exploration transitions go into the replay buffer and carry gradient steps.

    ``replay``: None (default) replays for off-policy algorithms and not for on-policy ones;
    True insists (an on-policy algorithm is then refused); False only counts.
    ``gradient_steps_per_step``: gradient steps per exploration transition (default: the
    algorithm's own rate, :func:`gradient_steps_per_transition`).
    """

    def __init__(
        self,
        replay: bool | None = None,
        count_exploration_steps: bool = True,
        gradient_steps_per_step: float | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if gradient_steps_per_step is not None and not (
            gradient_steps_per_step >= 0 and math.isfinite(gradient_steps_per_step)
        ):
            raise PseudoEpisodicError(
                f"gradient_steps_per_step must be a finite number >= 0, got "
                f"{gradient_steps_per_step!r}"
            )
        self.replay_requested = replay
        self.count_exploration_steps = count_exploration_steps
        self.gradient_steps_per_step = gradient_steps_per_step
        self.replay = False
        #: exploration transitions added to the replay buffer, and gradient steps they carried
        self.replayed_transitions = 0
        self.exploration_gradient_steps = 0
        self._seen: dict[int, int] = {}
        self._pending: list[collections.deque] = []
        self._rate = 0.0
        self._owed = 0.0
        self._check_all = True

    # ------------------------------------------------------------------ set-up
    def _init_callback(self) -> None:
        env = self.training_env
        wrapped = env.env_is_wrapped(PseudoEpisodic)
        if not all(wrapped):
            raise PseudoEpisodicError(
                "PseudoEpisodicCallback needs every training env wrapped in PseudoEpisodic "
                "(airsled.pseudo_episodic); wrap it before giving it to the algorithm"
            )
        model = self.model
        off_policy = isinstance(model, OffPolicyAlgorithm)
        if self.replay_requested and not off_policy:
            raise PseudoEpisodicError(
                f"{type(model).__name__} learns on-policy and has no replay buffer for the "
                "exploration transitions; use replay=False (the exploration episodes still "
                "re-seed the start) or an off-policy algorithm (SAC, TD3, DQN)"
            )
        self.replay = off_policy if self.replay_requested is None else bool(self.replay_requested)
        if self.replay:
            self._check_buffer(model)
            train_steps = int(env.get_attr("train_steps", indices=[0])[0])
            self._rate = (
                gradient_steps_per_transition(model, train_steps)  # type: ignore[arg-type]
                if self.gradient_steps_per_step is None
                else float(self.gradient_steps_per_step)
            )
        if len(self._pending) != env.num_envs:
            self._pending = [collections.deque() for _ in range(env.num_envs)]
        self._check_all = True

    @staticmethod
    def _check_buffer(model: BaseAlgorithm) -> None:
        buffer = getattr(model, "replay_buffer", None)
        if type(buffer) is not ReplayBuffer:
            raise UnsupportedSpaceError(
                f"the replay buffer {type(buffer).__name__} is not SB3's ReplayBuffer (Dict "
                "observations and HER are not supported); use a Box or Discrete observation "
                "space, or replay=False"
            )
        if buffer.optimize_memory_usage:
            raise PseudoEpisodicError(
                "optimize_memory_usage=True stores each next observation as the following "
                "row, which the exploration transitions would break; use "
                "optimize_memory_usage=False, or replay=False"
            )
        if isinstance(model.observation_space, spaces.Dict):  # pragma: no cover (type check)
            raise UnsupportedSpaceError("Dict observations cannot be replayed; use replay=False")

    # ------------------------------------------------------------------ each step
    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        if self._check_all:
            indices = list(range(self.training_env.num_envs))
            self._check_all = False
        elif dones is None or not np.any(dones):
            return True
        else:
            indices = [int(i) for i in np.flatnonzero(dones)]
        episodes = self.training_env.get_attr("last_exploration", indices=indices)
        for i, episode in zip(indices, episodes, strict=True):
            if episode is None or episode.index <= self._seen.get(i, -1):
                continue
            self._seen[i] = episode.index
            self._on_exploration(i, episode)
        return True

    def _on_exploration(self, i: int, episode: ExplorationEpisode) -> None:
        if self.count_exploration_steps:
            self.model.num_timesteps += len(episode)
        if not self.replay or len(episode) == 0:
            return
        model: OffPolicyAlgorithm = self.model  # type: ignore[assignment]
        actions = episode.actions
        if isinstance(model.action_space, spaces.Box):
            actions = model.policy.scale_action(actions)  # the buffer holds actions in [-1, 1]
        queue = self._pending[i]
        for j in range(len(episode)):
            queue.append(
                (
                    episode.observations[j],
                    episode.next_observations[j],
                    actions[j],
                    episode.rewards[j],
                    episode.terminated[j],
                )
            )
        self._flush(model)

    def _flush(self, model: OffPolicyAlgorithm) -> None:
        """Add one buffer row per exploration step of every environment (the buffer's rows
        hold one transition of each of its ``n_envs`` environments), then train."""
        buffer = model.replay_buffer
        assert buffer is not None
        infos = [{} for _ in self._pending]  # no timeout: the last exploration step continues
        while all(self._pending):
            rows = [queue.popleft() for queue in self._pending]
            obs, next_obs, action, reward, done = (np.stack(col) for col in zip(*rows, strict=True))
            buffer.add(obs, next_obs, action, reward, done, infos)
            self.replayed_transitions += len(rows)
            self._owed += self._rate * len(rows)
            steps = int(self._owed)
            if steps and model.num_timesteps > model.learning_starts:
                model.train(gradient_steps=steps, batch_size=model.batch_size)
                model.policy.set_training_mode(False)  # collect_rollouts' mode
                self.exploration_gradient_steps += steps
            self._owed -= steps
            model._on_step()  # DQN's target network and ε follow the steps on the system
