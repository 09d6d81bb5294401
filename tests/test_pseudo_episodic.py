"""The pseudo-episodic wrapper (paper §3.1, Algorithm 1) on any Gymnasium env: what reset()
means, the alternating exploration halves, the safety override, test episodes, interventions,
and the exploration transitions a learner learns from."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import airsled.env  # noqa: F401  (registers airsled/AirSled-v0)
from airsled.pseudo_episodic import (
    BoxRange,
    DiscreteRange,
    ExplorationPolicyError,
    PseudoEpisodic,
    PseudoEpisodicError,
    SafetyOverrideError,
    UnsupportedSpaceError,
    default_exploration_policies,
    end_zone_safety,
)
from airsled.pseudo_episodic.baselines import OracleResets

AIRSLED = "airsled/AirSled-v0"


class Line(gym.Env):
    """A point on a line that moves by its action (-1, 0, +1 from Discrete(3, start=-1)) and
    counts its real resets; it terminates at ``end`` (if given)."""

    def __init__(self, end: int | None = None, start: int = 0) -> None:
        self.action_space = spaces.Discrete(3, start=-1)
        self.observation_space = spaces.Box(-1e6, 1e6, (1,), dtype=np.float64)
        self.end = end
        self.start = start
        self.resets = 0
        self.x = start

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.resets += 1
        self.x = self.start
        return np.array([float(self.x)]), {"real_reset": True}

    def step(self, action: Any):
        assert self.action_space.contains(action), action
        self.x += int(action)
        terminated = self.end is not None and self.x == self.end
        return np.array([float(self.x)]), -abs(float(self.x)), terminated, False, {}


def run_training_episode(env: gym.Env, action: Any = None) -> tuple[Any, dict, int, bool, bool]:
    """Step until the episode ends; (last obs, last info, steps, terminated, truncated)."""
    steps = 0
    while True:
        a = env.action_space.sample() if action is None else action
        obs, _, terminated, truncated, info = env.step(a)
        steps += 1
        if terminated or truncated:
            return obs, info, steps, terminated, truncated


# ----------------------------------------------------------------------------- the schedule
def test_the_first_reset_is_the_set_up_and_not_an_intervention() -> None:
    inner = Line()
    env = PseudoEpisodic(inner, train_steps=5, explore_steps=3)
    obs, info = env.reset(seed=0)
    assert inner.resets == 1 and env.interventions == 0
    assert info["intervention"] is None and info["exploration"] is None
    assert info["episode_kind"] == "test" and info["episode_index"] == 0
    assert obs.tolist() == [0.0]


def test_a_training_episode_is_truncated_after_train_steps_so_that_learners_bootstrap() -> None:
    env = PseudoEpisodic(gym.make(AIRSLED), train_steps=7, explore_steps=3)
    env.reset(seed=0)
    _, _, steps, terminated, truncated = run_training_episode(env)
    assert (steps, terminated, truncated) == (7, False, True)


def test_a_later_reset_explores_from_where_the_env_stands_without_resetting_it() -> None:
    inner = Line()
    env = PseudoEpisodic(inner, train_steps=4, explore_steps=6)
    env.reset(seed=0)
    obs, _, _, _, _ = run_training_episode(env, action=1)  # x = 4
    assert obs.tolist() == [4.0]
    obs, info = env.reset()
    assert inner.resets == 1, "an exploration episode must not reset the env"
    ep = env.last_exploration
    assert ep is not None and len(ep) == 6
    assert ep.observations[0].tolist() == [4.0], "exploration starts where training ended"
    np.testing.assert_array_equal(ep.observations[1:], ep.next_observations[:-1])
    assert obs.tolist() == ep.next_observations[-1].tolist() == [float(inner.x)]
    assert info["exploration"]["steps"] == 6 and info["intervention"] is None
    assert info["episode_index"] == 1 and info["episode_kind"] == "train"


def test_exploration_episodes_alternate_the_lower_and_upper_halves_of_the_actions() -> None:
    """Paper §3.1: the six lowest and the six highest of the air sled's 11 motor values."""
    env = PseudoEpisodic(gym.make(AIRSLED), train_steps=3, explore_steps=200)
    env.reset(seed=1)
    halves = []
    for _ in range(4):
        run_training_episode(env)
        env.reset()
        ep = env.last_exploration
        halves.append((ep.policy, set(ep.actions.tolist())))
        np.testing.assert_allclose(ep.behaviour_probs, 1 / 6)
    assert [h[0] for h in halves] == [0, 1, 0, 1]
    assert halves[0][1] == set(range(6)) and halves[1][1] == set(range(5, 11))


@pytest.mark.parametrize(
    ("space", "expected"),
    [
        (spaces.Discrete(11), [(0, 6), (5, 6)]),
        (spaces.Discrete(3, start=-1), [(-1, 2), (0, 2)]),
        (spaces.Discrete(2), [(0, 1), (1, 1)]),
        (spaces.Discrete(4), [(0, 2), (2, 2)]),
    ],
)
def test_default_halves_of_an_ordered_discrete_space(
    space: spaces.Discrete, expected: list[tuple[int, int]]
) -> None:
    policies = default_exploration_policies(space)
    assert [(p.first, p.count) for p in policies] == expected
    rng = np.random.default_rng(0)
    for p in policies:
        for _ in range(50):
            a, b = p(np.zeros(1), rng)
            assert space.contains(a) and b == pytest.approx(1 / p.count)


def test_default_halves_of_a_box_are_the_lower_and_upper_half_of_each_dimension() -> None:
    space = spaces.Box(np.float32([-2.0, 0.0]), np.float32([2.0, 1.0]), dtype=np.float32)
    low, high = default_exploration_policies(space)
    rng = np.random.default_rng(0)
    lows = np.array([low(np.zeros(1), rng)[0] for _ in range(200)])
    highs = np.array([high(np.zeros(1), rng)[0] for _ in range(200)])
    assert lows.dtype == np.float32 and all(space.contains(a) for a in lows)
    assert np.all(lows <= [0.0, 0.5]) and np.all(highs >= [0.0, 0.5])
    assert low(np.zeros(1), rng)[1] == pytest.approx(1 / (2.0 * 0.5))  # a density on the half


@pytest.mark.parametrize(
    "space",
    [
        spaces.Box(-np.inf, np.inf, (2,)),
        spaces.MultiDiscrete([3, 3]),
        spaces.Dict({"a": spaces.Discrete(2)}),
    ],
    ids=["unbounded-box", "multidiscrete", "dict"],
)
def test_spaces_without_halves_ask_for_explore_policies_in_one_line(space: spaces.Space) -> None:
    with pytest.raises(UnsupportedSpaceError) as info:
        default_exploration_policies(space)
    message = str(info.value)
    assert "\n" not in message and "explore_policies" in message


def test_every_test_every_th_training_episode_is_a_test_episode() -> None:
    """Paper §3.3: episodes 0, 4, 8, ... of Algorithm 1 (which counts the exploration episodes
    between) are tests: every second training episode."""
    for test_every, expected in ((2, "TtTtTt"), (3, "TttTtt"), (0, "tttttt")):
        env = PseudoEpisodic(Line(), train_steps=2, explore_steps=1, test_every=test_every)
        kinds = []
        _, info = env.reset(seed=0)
        for _ in range(6):
            kinds.append(info["episode_kind"])
            _, step_info, _, _, _ = run_training_episode(env)
            assert step_info["episode_kind"] == kinds[-1]
            _, info = env.reset()
        assert "".join("T" if k == "test" else "t" for k in kinds) == expected
        assert [e.kind for e in env.episodes[:4]] == [kinds[0], "explore", kinds[1], "explore"]


def test_naive_reset_free_training_is_explore_steps_zero() -> None:
    inner = Line()
    env = PseudoEpisodic(inner, train_steps=3, explore_steps=0)
    env.reset(seed=0)
    obs, _, _, _, _ = run_training_episode(env, action=1)
    again, info = env.reset()
    assert again.tolist() == obs.tolist() == [3.0] and inner.resets == 1
    assert info["exploration"] is None and env.last_exploration is None
    assert env.exploration_steps == 0 and not env.will_explore()


# ----------------------------------------------------------------------------- interventions
def test_a_terminal_state_forces_a_real_reset_which_is_counted_as_an_intervention() -> None:
    """A CartPole that falls cannot be re-seeded by exploration: the env is reset for real."""
    env = PseudoEpisodic(gym.make("CartPole-v1"), train_steps=500, explore_steps=20)
    env.reset(seed=0)
    for k in range(1, 4):
        _, _, _, terminated, _ = run_training_episode(env, action=0)  # pushing left: it falls
        assert terminated and not env.will_explore()
        explored = env.exploration_steps
        _, info = env.reset()
        assert env.interventions == k and info["interventions"] == k
        assert info["intervention"] == "terminated" and info["exploration"] is None
        assert env.exploration_steps == explored, "no exploration episode after a real reset"
    assert [e.intervention for e in env.episodes] == ["terminated"] * 3


def test_a_terminal_state_inside_an_exploration_episode_ends_it_with_an_intervention() -> None:
    inner = Line(end=-2)
    policies = [DiscreteRange(-1, 1)]  # always -1: reaches the end at x = -2
    env = PseudoEpisodic(inner, train_steps=1, explore_steps=10, explore_policies=policies)
    env.reset(seed=0)
    env.step(0)  # x = 0, truncated
    obs, info = env.reset()
    assert inner.resets == 2 and env.interventions == 1
    assert info["intervention"] == "terminated" and info["exploration"]["terminated"]
    ep = env.last_exploration
    assert len(ep) == 2 and ep.terminated.tolist() == [False, True]
    assert ep.next_observations[-1].tolist() == [-2.0], "the terminal state is kept"
    assert obs.tolist() == [0.0] and info["real_reset"], "the next episode starts from the reset"
    assert env.episodes[-1].kind == "explore" and env.episodes[-1].intervention == "terminated"


def test_a_requested_reset_is_an_intervention_too() -> None:
    inner = Line()
    env = PseudoEpisodic(inner, train_steps=3, explore_steps=2)
    env.reset(seed=0)
    env.step(1)
    _, info = env.reset(options={"intervention": True})
    assert env.interventions == 1 and inner.resets == 2 and info["intervention"] == "requested"
    assert env.episodes[-1].steps == 1, "the cut training episode is recorded"


def test_oracle_resets_reset_before_every_episode_and_count_each() -> None:
    inner = Line()
    env = OracleResets(inner, train_steps=3)
    env.reset(seed=0)
    for k in range(1, 4):
        run_training_episode(env, action=1)
        obs, info = env.reset()
        assert obs.tolist() == [0.0] and info["intervention"] == "requested"
        assert env.interventions == k and inner.resets == k + 1
    assert env.exploration_steps == 0


def test_the_envs_own_time_limit_is_ignored_and_kept_in_info() -> None:
    env = PseudoEpisodic(gym.make("Pendulum-v1", max_episode_steps=3), 5, 2)
    env.reset(seed=0)
    infos = []
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
        infos.append((terminated, truncated, info.get("env_truncated", False)))
    assert [i[1] for i in infos] == [False] * 4 + [True]
    assert [i[2] for i in infos] == [False, False, True, True, True]


# ----------------------------------------------------------------------------- counts
def test_counts_add_up_over_training_and_exploration() -> None:
    env = PseudoEpisodic(gym.make(AIRSLED), train_steps=40, explore_steps=25)
    env.reset(seed=3)
    rewards = 0.0
    for _ in range(3):
        while True:
            _, r, terminated, truncated, _ = env.step(env.action_space.sample())
            rewards += float(r)
            if terminated or truncated:
                break
        env.reset()
        rewards += float(env.last_exploration.rewards.sum())
    s = env.stats()
    assert (s["training_steps"], s["exploration_steps"], s["total_steps"]) == (120, 75, 195)
    assert s["total_reward"] == pytest.approx(rewards)
    assert s["training_episodes"] == 3 and s["exploration_episodes"] == 3
    assert [e.kind for e in env.episodes] == ["test", "explore", "train", "explore", "test",
                                              "explore"]  # fmt: skip


def test_listeners_get_each_exploration_step_as_learn_explore_takes_it() -> None:
    env = PseudoEpisodic(gym.make(AIRSLED), train_steps=5, explore_steps=30,
                         safety=end_zone_safety())  # fmt: skip
    calls: list[tuple] = []

    def learn_explore(obs, action, behaviour_prob, reward, next_obs, terminal) -> None:
        calls.append((obs.copy(), action, behaviour_prob, reward, next_obs.copy(), terminal))

    env.add_exploration_listener(learn_explore)
    env.reset(seed=0)
    run_training_episode(env)
    env.reset()
    ep = env.last_exploration
    assert len(calls) == len(ep) == 30
    for j, (obs, a, b, r, nxt, term) in enumerate(calls):
        np.testing.assert_array_equal(obs, ep.observations[j])
        np.testing.assert_array_equal(nxt, ep.next_observations[j])
        assert (a, b, r, term) == (ep.actions[j], ep.behaviour_probs[j], ep.rewards[j], False)
        assert isinstance(a, int)
    env.remove_exploration_listener(learn_explore)
    run_training_episode(env)
    env.reset()
    assert len(calls) == 30


def test_the_same_seed_gives_the_same_exploration_and_the_streams_are_independent() -> None:
    def explorations(seed: int) -> list[np.ndarray]:
        env = PseudoEpisodic(gym.make(AIRSLED), train_steps=10, explore_steps=50)
        env.reset(seed=seed)
        out = []
        for _ in range(3):
            run_training_episode(env, action=5)
            env.reset()
            out.append(env.last_exploration.actions.copy())
        return out

    a, b, c = explorations(7), explorations(7), explorations(8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    env = PseudoEpisodic(gym.make(AIRSLED), 10, 50)
    env.reset(seed=7)
    child = np.random.Generator(np.random.PCG64(np.random.SeedSequence(7).spawn(1)[0]))
    root = np.random.Generator(np.random.PCG64(np.random.SeedSequence(7)))  # the env's own
    draw = env._rng.random()
    assert draw == child.random() and draw != root.random(), "a child of the seed, not the env's"


# ----------------------------------------------------------------------------- safety (§3.1)
def test_the_end_zone_rule_is_the_compiled_schemes_own() -> None:
    """end_zone_safety() decides exactly as the compiled scheme's exploration kernel."""
    from airsled.learners.explore import halves
    from airsled.params import RigProfile, SchemeParams

    profile, scheme = RigProfile(), SchemeParams()
    rule = end_zone_safety(profile, scheme)
    policy = halves.make(scheme, profile)
    rng = np.random.default_rng(0)
    for x in np.linspace(0.0, 1.2, 49):
        for v in np.linspace(-1.0, 1.0, 41):
            a, b, override = halves.half_action(policy, float(x), float(v), halves.LOW, rng)
            ours = rule(np.array([x, v]))
            assert (ours is not None) == bool(override), (x, v)
            if override:
                assert ours == a and b == 1.0


def test_safety_overrides_replace_the_policy_and_are_counted_with_b_one() -> None:
    env = PseudoEpisodic(gym.make(AIRSLED), train_steps=1, explore_steps=200,
                         safety=end_zone_safety())  # fmt: skip
    env.reset(seed=0)  # at rest at the bottom end: the rule pushes up first
    env.step(0)
    _, info = env.reset()
    ep = env.last_exploration
    assert ep.safety_overrides[0] and ep.actions[0] == 10
    assert info["exploration"]["safety_overrides"] == int(ep.safety_overrides.sum()) > 0
    np.testing.assert_array_equal(ep.behaviour_probs[ep.safety_overrides], 1.0)
    assert env.safety_overrides == int(ep.safety_overrides.sum())


# ----------------------------------------------------------------------------- bad input
def one_line(exc: BaseException) -> str:
    message = str(exc)
    assert "\n" not in message, message
    return message


def test_an_exploration_policy_action_outside_the_space_is_refused_in_one_line() -> None:
    def bad(obs, rng):
        return 7, 0.5

    env = PseudoEpisodic(Line(), 1, 5, explore_policies=[bad])
    env.reset(seed=0)
    env.step(0)
    with pytest.raises(ExplorationPolicyError) as info:
        env.reset()
    message = one_line(info.value)
    assert "7" in message and "Discrete(3, start=-1)" in message and "make it return" in message


def test_a_box_policy_outside_its_bounds_is_refused() -> None:
    wide = BoxRange(np.array([-5.0]), np.array([5.0]), np.float32)
    env = PseudoEpisodic(gym.make("Pendulum-v1"), 1, 50, explore_policies=[wide])
    env.reset(seed=0)
    env.step(np.zeros(1, dtype=np.float32))
    with pytest.raises(ExplorationPolicyError, match="not in the action space"):
        env.reset()


@pytest.mark.parametrize("b", [0.0, -1.0, float("nan"), float("inf")])
def test_a_behaviour_probability_offpac_cannot_divide_by_is_refused(b: float) -> None:
    env = PseudoEpisodic(Line(), 1, 5, explore_policies=[lambda obs, rng: (0, b)])
    env.reset(seed=0)
    env.step(0)
    with pytest.raises(ExplorationPolicyError, match="behaviour probability"):
        env.reset()


def test_a_safety_override_that_raises_is_named_in_one_line() -> None:
    def safety(obs):
        raise KeyError("sensor")

    env = PseudoEpisodic(Line(), 1, 5, safety=safety)
    env.reset(seed=0)
    env.step(0)
    with pytest.raises(SafetyOverrideError) as info:
        env.reset()
    message = one_line(info.value)
    assert "raised KeyError" in message and "fix it" in message
    assert isinstance(info.value.__cause__, KeyError)


def test_a_safety_override_action_outside_the_space_is_refused() -> None:
    env = PseudoEpisodic(Line(), 1, 5, safety=lambda obs: 5)
    env.reset(seed=0)
    env.step(0)
    with pytest.raises(SafetyOverrideError, match="not in the action space"):
        env.reset()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"train_steps": 0, "explore_steps": 1},
        {"train_steps": 2, "explore_steps": -1},
        {"train_steps": 2.5, "explore_steps": 1},
        {"train_steps": 2, "explore_steps": 1, "test_every": -2},
        {"train_steps": 2, "explore_steps": 1, "explore_policies": []},
        {"train_steps": 2, "explore_steps": 1, "explore_policies": [3]},
        {"train_steps": 2, "explore_steps": 1, "safety": "end-zone"},
    ],
)
def test_bad_wrapper_arguments_are_refused_in_one_line(kwargs: dict) -> None:
    with pytest.raises(PseudoEpisodicError) as info:
        PseudoEpisodic(Line(), **kwargs)
    one_line(info.value)


def test_a_multidiscrete_env_needs_its_own_exploration_policies() -> None:
    env = gym.make("CartPole-v1")
    env.action_space = spaces.MultiDiscrete([2, 2])
    with pytest.raises(UnsupportedSpaceError, match="explore_policies"):
        PseudoEpisodic(env, 10, 5)
    PseudoEpisodic(env, 10, 0)  # reset-free training needs no exploration policy


def test_stepping_past_the_end_of_a_training_episode_asks_for_reset() -> None:
    env = PseudoEpisodic(Line(), 2, 1)
    with pytest.raises(PseudoEpisodicError, match="call reset"):
        env.step(0)
    env.reset(seed=0)
    run_training_episode(env)
    with pytest.raises(PseudoEpisodicError, match="call reset"):
        env.step(0)
