"""The Gymnasium face of the rig: API conformance, eq. 10-11, the models, seeding, episode end."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from airsled.env import ENV_ID, MAX_EPISODE_STEPS, AirSledEnv, register_envs
from airsled.params import RigProfile

register_envs()

# The paper's numbers (§3.3, eq. 10-11) and the project's thrust curve (docs/algorithms.md),
# written out here on purpose: the test checks the simulator against the equations, not against
# its own kernels.
DT = 0.05  # s, 20 Hz
G = 0.52  # m/s^2
TRACK = 1.2  # m
TARGET = 0.6  # m
A_MAX = 0.85  # m/s^2
TAU = 100.0 / math.log(10.0)  # motor units: 90 % of A_MAX at motor value 100


def eq_10_11(x: float, v: float, action: int) -> tuple[float, float]:
    """x' = x + (T - G)/2 dt^2 + v dt, v' = v + (T - G) dt, then the ends
    (docs/algorithms.md)."""
    motor = 10.0 * action
    thrust = A_MAX * (1.0 - math.exp(-motor / TAU))
    x2 = x + (thrust - G) / 2.0 * DT**2 + v * DT
    v2 = v + (thrust - G) * DT
    if x2 < 0.0:
        x2, v2 = 0.0, max(v2, 0.0)
    elif x2 > TRACK:
        x2, v2 = TRACK, min(v2, 0.0)
    return x2, v2


STOP = RigProfile(track_ends="stop")  # the ends reading the dynamics tests check


def make(**kwargs) -> gym.Env:
    return gym.make(ENV_ID, **kwargs)


# --------------------------------------------------------------------------------------
# Gymnasium API
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"noise": False},
        {"model": "realistic"},
        {"model": "realistic", "noise": False, "start": "uniform"},
        {"render_mode": "rgb_array"},
    ],
    ids=["ideal", "ideal-noise-free", "realistic", "realistic-noise-free-uniform", "render"],
)
def test_check_env_passes_without_warnings(kwargs: dict) -> None:
    # Gymnasium's checker reports problems as warnings; every one of them is a failure here.
    # It is given the unwrapped env (as it asks) but one made by gym.make, so that it has the
    # spec it needs to test the other render modes.
    env = make(**kwargs).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


def test_spaces_are_the_papers() -> None:
    env = AirSledEnv()
    assert env.action_space == gym.spaces.Discrete(11)
    assert env.observation_space.dtype == np.float64
    np.testing.assert_array_equal(env.observation_space.low, [0.0, -1.0])
    np.testing.assert_array_equal(env.observation_space.high, [TRACK, 1.0])
    np.testing.assert_array_equal(env.motor_values, np.arange(0.0, 101.0, 10.0))


def test_register_envs_is_idempotent() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "Overriding environment ... already in registry"
        register_envs()
        register_envs()
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "airsled.env:AirSledEnv"
    assert spec.max_episode_steps == MAX_EPISODE_STEPS == 400


# --------------------------------------------------------------------------------------
# Dynamics: eq. 10-11
# --------------------------------------------------------------------------------------
def test_noise_free_ideal_is_eq_10_11_step_by_step() -> None:
    """Every transition, from wherever the sled is, is eq. 10-11 with the padded ends."""
    env = make(noise=False, profile=STOP)
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=0, options={"x": 0.3, "v": 0.0})
    ends_hit = 0
    for t in range(MAX_EPISODE_STEPS):
        # Long runs of full and zero thrust drive the sled into both ends.
        action = int(rng.integers(0, 11)) if t % 100 < 20 else (10 if (t // 100) % 2 else 0)
        expected = eq_10_11(info["x"], info["v"], action)
        obs, reward, terminated, truncated, info = env.step(action)
        # Equal up to rounding: the kernel evaluates a/2·Δt·Δt where this test writes
        # (T − G)/2·Δt², so about one step in a hundred differs in the last bit.
        assert (info["x"], info["v"]) == pytest.approx(expected, rel=1e-12, abs=1e-15)
        # The ideal model measures the true state; the observation is it, clipped to the box.
        assert (info["x_measured"], info["v_measured"]) == (info["x"], info["v"])
        np.testing.assert_array_equal(obs, [info["x"], np.clip(info["v"], -1.0, 1.0)])
        assert reward == pytest.approx(-((info["x"] - TARGET) ** 2), rel=1e-12)
        assert info["motor"] == info["motor_applied"] == 10.0 * action
        ends_hit += info["x"] in (0.0, TRACK)
        assert not terminated
    assert ends_hit > 0, "the sequence was meant to exercise the padded ends"


def test_noise_free_ideal_trajectory_matches_the_equations() -> None:
    """A whole episode integrated by the test alone stays on the simulator's trajectory."""
    env = make(noise=False, profile=STOP)
    env.reset(options={"x": 0.0})
    x, v = 0.0, 0.0
    actions = [10] * 60 + [0] * 80 + [4] * 100 + [6] * 160
    for action in actions:
        x, v = eq_10_11(x, v, action)
        _, _, _, _, info = env.step(action)
        assert info["x"] == pytest.approx(x, abs=1e-9)
        assert info["v"] == pytest.approx(v, abs=1e-9)


def test_ends_hold_the_sled_and_stop_it() -> None:
    """The `stop` reading of the ends (docs/algorithms.md): x is held in [0, 1.2] and the velocity
    into an end becomes 0."""
    env = make(noise=False, profile=STOP)
    _, info = env.reset(options={"x": 0.001, "v": -0.5})
    _, _, _, _, info = env.step(0)
    assert (info["x"], info["v"]) == (0.0, 0.0)
    _, info = env.reset(options={"x": 1.199, "v": 0.5})
    _, _, _, _, info = env.step(10)
    assert (info["x"], info["v"]) == (TRACK, 0.0)


def test_observation_is_clipped_and_info_is_not() -> None:
    """Sliding the whole track down-track passes |v| = 1 m/s; the observation stays in the box."""
    env = make(noise=False, profile=STOP)
    env.reset(options={"x": TRACK})
    fastest = 0.0
    for _ in range(60):
        obs, _, _, _, info = env.step(0)
        assert env.observation_space.contains(obs)
        fastest = min(fastest, info["v_measured"])
    assert fastest < -1.0
    # On the last step into the padded end the velocity is 0 again.
    assert info["x"] == 0.0


def test_thrust_noise_is_on_by_default_and_seeded() -> None:
    def run(seed: int, noise: bool = True) -> list[float]:
        env = make(noise=noise)
        env.reset(seed=seed, options={"x": 0.6})
        return [env.step(5)[4]["x"] for _ in range(50)]

    assert run(0) == run(0)
    assert run(0) != run(1)
    assert run(0) != run(0, noise=False)
    assert run(0, noise=False) == run(1, noise=False)


# --------------------------------------------------------------------------------------
# The realistic model
# --------------------------------------------------------------------------------------
def _trajectory(env: gym.Env, seed: int, actions: list[int]) -> np.ndarray:
    obs, _ = env.reset(seed=seed, options={"x": 0.5})
    out = [obs]
    for a in actions:
        out.append(env.step(a)[0])
    return np.array(out)


ACTIONS = [int(a) for a in np.random.default_rng(3).integers(0, 11, size=200)]


def test_realistic_model_differs_from_ideal() -> None:
    ideal = _trajectory(make(), 0, ACTIONS)
    realistic = _trajectory(make(model="realistic"), 0, ACTIONS)
    assert not np.allclose(ideal, realistic)


def test_realistic_model_is_seeded_deterministic() -> None:
    a = _trajectory(make(model="realistic"), 11, ACTIONS)
    b = _trajectory(make(model="realistic"), 11, ACTIONS)
    c = _trajectory(make(model="realistic"), 12, ACTIONS)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # Re-seeding the same env reproduces the episode too.
    env = make(model="realistic")
    np.testing.assert_array_equal(_trajectory(env, 11, ACTIONS), _trajectory(env, 11, ACTIONS))


def test_realistic_noise_free_keeps_latency_and_is_seed_independent() -> None:
    """noise=False zeroes every random draw of the realistic model but keeps its latency."""
    env = make(model="realistic", noise=False)
    np.testing.assert_array_equal(_trajectory(env, 0, ACTIONS), _trajectory(env, 1, ACTIONS))
    env.reset(options={"x": 0.6})
    _, _, _, _, info = env.step(10)
    assert info["motor"] == 100.0 and info["motor_applied"] == 0.0  # one step late
    _, _, _, _, info = env.step(3)
    assert info["motor"] == 30.0 and info["motor_applied"] == 100.0


def test_realistic_reward_uses_the_measured_position() -> None:
    env = make(model="realistic")
    env.reset(seed=0, options={"x": 0.9})
    for _ in range(20):
        _, reward, _, _, info = env.step(4)
        assert reward == pytest.approx(-((info["x_measured"] - TARGET) ** 2), rel=1e-12)


# --------------------------------------------------------------------------------------
# Starting state, seeding, episode end
# --------------------------------------------------------------------------------------
def test_starts() -> None:
    obs, info = make().reset(seed=0)
    np.testing.assert_array_equal(obs, [0.0, 0.0])  # the paper's first episode: rest at x = 0
    obs, _ = make(start_x=0.2).reset(seed=0)
    np.testing.assert_array_equal(obs, [0.2, 0.0])
    starts = [make(start="uniform").reset(seed=s)[0] for s in range(30)]
    xs = np.array([o[0] for o in starts])
    assert np.all((xs >= 0.0) & (xs <= TRACK)) and np.ptp(xs) > 0.5
    assert all(o[1] == 0.0 for o in starts)
    a, _ = make(start="uniform").reset(seed=4)
    b, _ = make(start="uniform").reset(seed=4)
    np.testing.assert_array_equal(a, b)
    obs, info = make(start="uniform").reset(seed=0, options={"x": 1.0, "v": -0.25})
    np.testing.assert_array_equal(obs, [1.0, -0.25])
    assert (info["x"], info["v"]) == (1.0, -0.25)


def test_rig_draws_from_the_envs_generator() -> None:
    env = AirSledEnv()
    env.reset(seed=5)
    assert env.rig.rng is env.np_random


@pytest.mark.parametrize(
    "kwargs",
    [{"model": "toy"}, {"start": "random"}, {"start_x": 1.5}, {"render_mode": "human"}],
)
def test_bad_arguments_are_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        AirSledEnv(**kwargs)


def test_a_custom_profile_is_used() -> None:
    env = AirSledEnv(profile=RigProfile(track_length=2.0, target=1.0))
    assert env.observation_space.high[0] == 2.0
    assert AirSledEnv(profile=RigProfile(model="realistic")).profile.model == "realistic"
    assert AirSledEnv(model="ideal", profile=RigProfile(model="realistic")).profile.model == "ideal"


def test_never_terminates_and_truncates_at_400() -> None:
    """Episodes end by time (paper §3.1): 400 steps, then truncated, never terminated."""
    env = make()
    env.reset(seed=0)
    for t in range(1, MAX_EPISODE_STEPS + 1):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (t == MAX_EPISODE_STEPS)


def test_render_draws_track_target_and_sled() -> None:
    env = make(render_mode="rgb_array")
    env.reset(options={"x": 0.3})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert (frame == (220, 30, 30)).all(axis=2).any()  # target
    assert (frame == (30, 80, 200)).all(axis=2).any()  # sled
    assert AirSledEnv().render() is None


# --------------------------------------------------------------------------------------
# Property: the sled never leaves the track
# --------------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(
    model=st.sampled_from(["ideal", "realistic"]),
    x0=st.floats(0.0, TRACK),
    v0=st.floats(-1.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    actions=st.lists(st.integers(0, 10), min_size=1, max_size=400),
)
def test_sled_stays_on_the_track(
    model: str, x0: float, v0: float, seed: int, actions: list[int]
) -> None:
    env = AirSledEnv(model=model)
    env.reset(seed=seed, options={"x": x0, "v": v0})
    for a in actions:
        obs, _, _, _, info = env.step(a)
        assert 0.0 <= info["x"] <= TRACK
        assert 0.0 <= obs[0] <= TRACK
