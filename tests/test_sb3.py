"""Stable-Baselines3 trains on the env (examples/sb3_ppo.py runs end to end, briefly), and under
the pseudo-episodic scheme: PPO, SAC and DQN through airsled.pseudo_episodic, the README's
example and examples/pseudo_episodic_sb3.py.

Skipped where the optional ``sb3`` extra is not installed (it pulls torch).
"""

from __future__ import annotations

import importlib.util
import math
import warnings
from pathlib import Path
from types import ModuleType

import pytest

pytest.importorskip(
    "stable_baselines3",
    reason="stable_baselines3 is not installed (the optional sb3 extra: "
    "pip install torch==2.13.0, then pip install -e '.[sb3]')",
)

from stable_baselines3.common.env_checker import check_env  # noqa: E402

from airsled.env import AirSledEnv  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sb3_ppo.py"


def load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("sb3_ppo_example", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("model", ["ideal", "realistic"])
def test_sb3_env_checker_accepts_the_env(model: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(AirSledEnv(model=model))


def test_sb3_ppo_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    example = load_example()
    results = example.main(
        ["--timesteps", "1024", "--n-steps", "512", "--eval-episodes", "1", "--seed", "0"]
    )
    out = capsys.readouterr().out
    assert "before training: mean return" in out and "after 1024 steps" in out
    # One evaluation episode is 400 steps of rewards in [-0.36, 0].
    for key in ("before", "after"):
        assert math.isfinite(results[key])
        assert -0.36 * 400 <= results[key] <= 0.0


# ----------------------------------------------------------------------------- the scheme
# Stable-Baselines3 under the pseudo-episodic scheme (airsled.pseudo_episodic.sb3): SB3 trains
# through the wrapper unchanged; the callback counts the exploration steps and, for off-policy
# algorithms, replays them (paper §3.2's experience replay, in SB3's buffer).
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import DQN, PPO, SAC  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from airsled.env import ENV_ID, register_envs  # noqa: E402
from airsled.pseudo_episodic import PseudoEpisodic, PseudoEpisodicError, end_zone_safety  # noqa: E402
from airsled.pseudo_episodic.sb3 import (  # noqa: E402
    PseudoEpisodicCallback,
    gradient_steps_per_transition,
)

torch.set_num_threads(1)
register_envs()
SMALL = {"net_arch": [16, 16]}  # SB3 writes into policy_kwargs: pass a copy, dict(SMALL)


class Dones(BaseCallback):
    """Records the infos SB3 sees at the end of each training episode."""

    def __init__(self) -> None:
        super().__init__()
        self.ends: list[dict] = []

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self.ends.append(dict(info))
        return True


def test_ppo_trains_through_the_wrapper_unchanged_and_bootstraps_at_each_truncation() -> None:
    env = PseudoEpisodic(gym.make(ENV_ID), train_steps=100, explore_steps=50,
                         safety=end_zone_safety())  # fmt: skip
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu",
                policy_kwargs=dict(SMALL))  # fmt: skip
    dones = Dones()
    model.learn(total_timesteps=512, callback=dones)
    assert model.num_timesteps == 512 and env.training_steps == 512
    assert env.exploration_steps == 50 * len(dones.ends) > 0, "every reset() explored"
    assert env.interventions == 0, "nobody reset the air sled"
    for info in dones.ends:  # SB3 adds gamma * V(s_T) to the last reward at a truncation
        assert info["TimeLimit.truncated"] is True and "terminal_observation" in info
        assert info["episode_kind"] in ("train", "test")


def test_the_callback_counts_exploration_steps_on_sb3s_clock() -> None:
    env = PseudoEpisodic(gym.make(ENV_ID), train_steps=100, explore_steps=50)
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, seed=0, device="cpu",
                policy_kwargs=dict(SMALL))  # fmt: skip
    callback = PseudoEpisodicCallback()
    model.learn(total_timesteps=600, callback=callback)
    assert not callback.replay, "PPO is on-policy: the exploration only re-seeds the start"
    assert model.num_timesteps == env.total_steps >= 600
    assert env.total_steps == env.training_steps + env.exploration_steps
    assert env.training_steps == 128 * 4, "PPO stops after the rollout that passes the budget"


def test_sac_replays_every_exploration_transition_with_its_actions_scaled() -> None:
    env = PseudoEpisodic(gym.make("Pendulum-v1"), train_steps=100, explore_steps=60)
    model = SAC("MlpPolicy", env, seed=0, device="cpu", learning_starts=50, batch_size=32,
                policy_kwargs=dict(SMALL))  # fmt: skip
    callback = PseudoEpisodicCallback()
    model.learn(total_timesteps=400, callback=callback)
    buffer = model.replay_buffer
    assert callback.replay and env.exploration_steps == 120
    assert model.num_timesteps == env.total_steps == 400
    assert buffer.size() == env.training_steps + env.exploration_steps == 400
    assert callback.replayed_transitions == 120
    # SB3's rate: one gradient step per transition; all 120 exploration steps came after
    # learning_starts, so they carried 120 gradient steps
    assert gradient_steps_per_transition(model, 100) == 1.0
    assert callback.exploration_gradient_steps == 120
    # the last exploration episode (policy: upper half [0, 2] of Box(-2, 2)) sits in the buffer
    # as SB3 stores actions: rescaled to [-1, 1]; no done, no timeout
    ep = env.last_exploration
    rows = [i for i in range(400) if np.array_equal(buffer.observations[i, 0], ep.observations[0])]
    assert len(rows) == 1
    i = rows[0]
    np.testing.assert_allclose(buffer.actions[i : i + 60, 0], ep.actions / 2.0, atol=1e-6)
    np.testing.assert_array_equal(buffer.next_observations[i : i + 60, 0], ep.next_observations)
    assert np.all(buffer.actions[i : i + 60] >= 0.0), "upper half: [0, 2] scales to [0, 1]"
    assert not buffer.dones[i : i + 60].any() and not buffer.timeouts[i : i + 60].any()


def test_without_replay_sac_leaves_the_exploration_out_of_its_buffer() -> None:
    env = PseudoEpisodic(gym.make("Pendulum-v1"), train_steps=100, explore_steps=60)
    model = SAC("MlpPolicy", env, seed=0, device="cpu", learning_starts=50, batch_size=32,
                policy_kwargs=dict(SMALL))  # fmt: skip
    callback = PseudoEpisodicCallback(replay=False)
    model.learn(total_timesteps=400, callback=callback)
    assert model.replay_buffer.size() == env.training_steps == 400 - env.exploration_steps
    assert callback.replayed_transitions == callback.exploration_gradient_steps == 0


def test_dqn_counts_the_falls_of_cartpole_as_interventions_and_replays_terminal_steps() -> None:
    env = PseudoEpisodic(gym.make("CartPole-v1"), train_steps=200, explore_steps=30)
    model = DQN("MlpPolicy", env, seed=0, device="cpu", learning_starts=100, train_freq=4,
                policy_kwargs=dict(SMALL))  # fmt: skip
    callback = PseudoEpisodicCallback()
    model.learn(total_timesteps=1500, callback=callback)
    falls = [e for e in env.episodes if e.intervention == "terminated"]
    assert env.interventions == len(falls) > 0, "a CartPole that falls is reset by a person"
    assert model.replay_buffer.size() == env.total_steps
    assert gradient_steps_per_transition(model, 200) == 0.25  # 1 per train_freq = 4 steps
    assert model._n_calls == env.total_steps, "DQN's target network follows every step"
    # a fall in training or in exploration is a done in the buffer, and nothing else is
    assert int(model.replay_buffer.dones[: env.total_steps].sum()) == len(falls)


def test_two_envs_share_one_buffer_row_per_exploration_step() -> None:
    def make() -> PseudoEpisodic:
        return PseudoEpisodic(gym.make(ENV_ID), train_steps=50, explore_steps=20)

    vec = DummyVecEnv([make, make])
    model = DQN("MlpPolicy", vec, seed=0, device="cpu", learning_starts=50, train_freq=2,
                policy_kwargs=dict(SMALL))  # fmt: skip
    callback = PseudoEpisodicCallback()
    model.learn(total_timesteps=400, callback=callback)
    explored = sum(e.exploration_steps for e in vec.envs)
    assert callback.replayed_transitions == explored
    assert model.replay_buffer.size() * 2 == sum(e.total_steps for e in vec.envs)


def test_the_callback_refuses_what_it_cannot_do_in_one_line() -> None:
    ppo = PPO("MlpPolicy", PseudoEpisodic(gym.make(ENV_ID), 50, 20), n_steps=64, batch_size=32,
              device="cpu", policy_kwargs=dict(SMALL))  # fmt: skip
    with pytest.raises(PseudoEpisodicError, match="on-policy") as info:
        ppo.learn(64, callback=PseudoEpisodicCallback(replay=True))
    assert "\n" not in str(info.value)
    plain = DQN("MlpPolicy", gym.make(ENV_ID), device="cpu", policy_kwargs=dict(SMALL))
    with pytest.raises(PseudoEpisodicError, match="wrapped in PseudoEpisodic"):
        plain.learn(64, callback=PseudoEpisodicCallback())
    packed = DQN("MlpPolicy", PseudoEpisodic(gym.make(ENV_ID), 50, 20), device="cpu",
                 optimize_memory_usage=True, replay_buffer_kwargs={"handle_timeout_termination":
                                                                   False},
                 policy_kwargs=dict(SMALL))  # fmt: skip
    with pytest.raises(PseudoEpisodicError, match="optimize_memory_usage"):
        packed.learn(64, callback=PseudoEpisodicCallback())
    with pytest.raises(PseudoEpisodicError, match="gradient_steps_per_step"):
        PseudoEpisodicCallback(gradient_steps_per_step=-1)


def test_the_same_seed_trains_the_same_sac_under_the_scheme() -> None:
    def train() -> np.ndarray:
        env = PseudoEpisodic(gym.make("Pendulum-v1"), train_steps=60, explore_steps=30)
        model = SAC("MlpPolicy", env, seed=3, device="cpu", learning_starts=30, batch_size=16,
                    policy_kwargs=dict(SMALL))  # fmt: skip
        model.learn(total_timesteps=180, callback=PseudoEpisodicCallback())
        return torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach().numpy()

    np.testing.assert_array_equal(train(), train())


README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readmes_ten_line_example_runs_as_written(capsys: pytest.CaptureFixture[str]) -> None:
    """The README's example, with a tenth of its steps: the counts it prints are the scheme's."""
    text = README.read_text()
    start = text.index("## The scheme on any system nobody resets")
    block = text[
        text.index("```python\n", start) + len("```python\n") : text.index("```\n", start + 50)
    ]
    assert len(block.strip().splitlines()) <= 10
    assert "total_timesteps=6_000" in block
    exec(compile(block.replace("6_000", "600"), "README.md", "exec"), {})  # noqa: S102
    assert capsys.readouterr().out.split() == ["0", "200"]


def test_the_pseudo_episodic_example_runs() -> None:
    spec = importlib.util.spec_from_file_location(
        "pseudo_episodic_example", EXAMPLE.parent / "pseudo_episodic_sb3.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    results = module.main(["--algo", "ppo", "--env", ENV_ID, "--steps", "600", "--train-steps",
                           "200", "--explore-steps", "100", "--eval-episodes", "1"])  # fmt: skip
    assert results["interventions"] == 0 and results["exploration_steps"] >= 200
    assert -0.36 * 400 <= results["return"] <= 0.0
