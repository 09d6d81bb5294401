"""Algorithm 1's loop for any learner of the scheme (airsled.pseudo_episodic.loop): the order of
its calls, and that the exploration episodes carry learning (the Off-PAC and ER updates learn
from them, paper §3.1-3.2)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from airsled.pseudo_episodic import PseudoEpisodic, PseudoEpisodicError
from airsled.pseudo_episodic.loop import train_learner


class Corridor(gym.Env):
    """Cells 0..9; the action moves -1, 0 or +1 (clipped); reward -|x' - 7| / 10. No terminal
    state unless ``end`` is given (then reaching it terminates)."""

    def __init__(self, end: int | None = None) -> None:
        self.action_space = spaces.Discrete(3, start=-1)
        self.observation_space = spaces.Box(0.0, 9.0, (1,), dtype=np.float64)
        self.end = end
        self.x = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.x = 0
        return np.array([0.0]), {}

    def step(self, action: Any):
        self.x = int(np.clip(self.x + int(action), 0, 9))
        terminated = self.end is not None and self.x == self.end
        return np.array([float(self.x)]), -abs(self.x - 7) / 10.0, terminated, False, {}


class Recorder:
    """A learner of the scheme that only records what the loop asks of it."""

    def __init__(self) -> None:
        self.events: list[tuple] = []

    def start_episode(self, kind: str) -> None:
        self.events.append(("start", kind))

    def act(self, obs: np.ndarray) -> tuple[int, float]:
        self.events.append(("act", float(obs[0])))
        return 1, 1.0

    def learn(self, obs, action, weight, reward, next_obs, terminal) -> None:
        self.events.append(("learn", float(obs[0]), action, weight, float(next_obs[0]), terminal))

    def learn_explore(self, obs, action, behaviour_prob, reward, next_obs, terminal) -> None:
        self.events.append(("explore", float(obs[0]), float(next_obs[0]), terminal))

    def greedy(self, obs: np.ndarray) -> int:
        return 1


class ExplorationQ:
    """Tabular Q-learning that learns *only* from exploration steps (an off-policy learner
    such as Off-PAC or ER learns from them in the same place)."""

    def __init__(self) -> None:
        self.q = np.zeros((10, 3))
        self.rng = np.random.default_rng(0)

    def start_episode(self, kind: str) -> None:
        pass

    def act(self, obs: np.ndarray) -> tuple[int, float]:
        return int(self.rng.integers(3)) - 1, 1.0  # the training episodes wander

    def learn(self, obs, action, weight, reward, next_obs, terminal) -> None:
        pass  # training steps teach it nothing: whatever it learns came from exploration

    def learn_explore(self, obs, action, behaviour_prob, reward, next_obs, terminal) -> None:
        s, s2, a = int(obs[0]), int(next_obs[0]), int(action) + 1
        target = reward + (0.0 if terminal else 0.9 * self.q[s2].max())
        self.q[s, a] += 0.5 * (target - self.q[s, a])

    def greedy(self, obs: np.ndarray) -> int:
        return int(np.argmax(self.q[int(obs[0])])) - 1


def test_the_loop_calls_the_learner_in_algorithm_1s_order() -> None:
    learner = Recorder()
    env = PseudoEpisodic(Corridor(), train_steps=3, explore_steps=2)
    train_learner(learner, env, total_steps=12, seed=0)
    kinds = [e[0] for e in learner.events]
    assert kinds == (
        ["start"] + ["act", "learn"] * 3 + ["start", "explore", "explore"]
        + ["start"] + ["act", "learn"] * 3 + ["start", "explore", "explore"]
        + ["start"] + ["act", "learn"] * 2
    )  # fmt: skip
    starts = [e[1] for e in learner.events if e[0] == "start"]
    assert starts == ["test", "explore", "train", "explore", "test"]
    assert env.total_steps == 12
    learns = [e for e in learner.events if e[0] == "learn"]
    assert [e[1] for e in learns[:3]] == [0.0, 1.0, 2.0], "learn(obs, ...) follows the states"
    assert all(e[5] is False for e in learns), "a cut by time bootstraps by default"


def test_episode_end_terminal_makes_the_last_training_step_terminal() -> None:
    learner = Recorder()
    env = PseudoEpisodic(Corridor(), train_steps=3, explore_steps=2)
    train_learner(learner, env, total_steps=10, seed=0, episode_end="terminal")
    learns = [e for e in learner.events if e[0] == "learn"]
    assert [e[5] for e in learns] == [False, False, True] * 2


def test_a_terminal_state_is_terminal_and_its_reset_is_no_exploration() -> None:
    learner = Recorder()
    env = PseudoEpisodic(Corridor(end=2), train_steps=5, explore_steps=4)
    train_learner(learner, env, total_steps=6, seed=0)
    learns = [e for e in learner.events if e[0] == "learn"]
    assert [e[5] for e in learns[:2]] == [False, True]
    starts = [e[1] for e in learner.events if e[0] == "start"]
    assert starts[:2] == ["test", "train"], "no exploration after the intervention"
    assert env.interventions >= 1


def test_without_exploration_updates_the_learner_sees_no_exploration_step() -> None:
    learner = Recorder()
    env = PseudoEpisodic(Corridor(), train_steps=3, explore_steps=2)
    train_learner(learner, env, total_steps=12, seed=0, learn_from_exploration=False)
    assert not any(e[0] == "explore" for e in learner.events)
    assert env.exploration_steps == 4


def test_exploration_episodes_carry_learning() -> None:
    """A learner that learns only from exploration transitions finds the target (x = 7) from
    every cell; without them it learns nothing."""
    learner = ExplorationQ()
    env = PseudoEpisodic(Corridor(), train_steps=10, explore_steps=40)
    train_learner(learner, env, total_steps=3000, seed=0)
    moves = [learner.greedy(np.array([float(x)])) for x in range(10)]
    assert moves[:7] == [1] * 7 and moves[8:] == [-1, -1], moves
    untaught = ExplorationQ()
    train_learner(untaught, PseudoEpisodic(Corridor(), 10, 40), 3000, seed=0,
                  learn_from_exploration=False)  # fmt: skip
    assert not untaught.q.any()


def test_the_loop_evaluates_through_on_step_and_continues_a_running_env() -> None:
    seen: list[int] = []
    env = PseudoEpisodic(Corridor(), train_steps=3, explore_steps=2)
    train_learner(Recorder(), env, 10, seed=0, on_step=lambda e: seen.append(e.total_steps))
    assert seen[0] == 0 and seen[-1] == 10 and 5 in seen, "after each step and each reset"
    train_learner(Recorder(), env, 20)
    assert env.total_steps == 20 and env.interventions == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"episode_end": "never"}, "episode_end"), ({"total_steps": -1}, "total_steps")],
)
def test_bad_loop_arguments_are_refused(kwargs: dict, match: str) -> None:
    args = {"total_steps": 5, **kwargs}
    with pytest.raises(PseudoEpisodicError, match=match):
        train_learner(Recorder(), PseudoEpisodic(Corridor(), 3, 2), **args)
    with pytest.raises(PseudoEpisodicError, match="PseudoEpisodic"):
        train_learner(Recorder(), Corridor(), 5)  # type: ignore[arg-type]
