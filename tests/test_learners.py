"""The learner interface and its registries (docs/extending.md): every built-in learner,
exploration-episode update and exploration policy is an entry that the command line, the config
file, the run directory and the tables read; a new one is one file and one entry; and the
paper's linear learners run on any Gymnasium env with a bounded Box observation and a Discrete
action space, the Fourier basis generic in the dimension."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import airsled
from airsled import metrics
from airsled.config import ConfigError, RunConfig, parse_choices
from airsled.features import MAX_FEATURES, box_basis, fourier_basis
from airsled.learners import (
    CompiledLearner,
    Learner,
    RegistryError,
    UnsupportedSpace,
    learner_names,
    make_learner,
    make_linear_learner,
    registry,
    variant_names,
)
from airsled.params import ALGORITHMS, VARIANTS, AgentParams, RigProfile, SchemeParams
from airsled.scheme import Run, observation_box

SHORT = SchemeParams(n_episodes=9, train_steps=60, explore_steps=40)


# --------------------------------------------------------------------------------------
# the registries
# --------------------------------------------------------------------------------------
def test_the_papers_nine_variants_are_registry_entries() -> None:
    """The paper's A2C, A2C(λ), PPO × base, Off-PAC, ER are entries, first and in order."""
    assert learner_names()[:3] == ALGORITHMS
    assert variant_names()[:3] == VARIANTS
    for algo in ALGORITHMS:
        # the paper's three first, then the model-based two (docs/model_based.md)
        assert registry.learner_entry(algo).variants == (*VARIANTS, "plan", "dyna")
    assert metrics.variant_label("a2c-lambda", "offpac") == "A2C(λ) Off-PAC"
    assert metrics.variant_label("sarsa-lambda", "er") == "Sarsa(λ) ER"


def test_the_command_line_config_and_tables_read_the_registry() -> None:
    assert parse_choices("sarsa-lambda", learner_names(), "algo", ALGORITHMS) == ("sarsa-lambda",)
    assert parse_choices("all", learner_names(), "algo", ALGORITHMS) == ALGORITHMS
    with pytest.raises(ConfigError, match="unknown algo 'sac'; choose from a2c, .*sarsa-lambda"):
        parse_choices("sac", learner_names(), "algo", ALGORITHMS)
    with pytest.raises(ConfigError, match="sarsa-lambda has no selection 'deterministic'"):
        RunConfig(algos=("sarsa-lambda",), selection="deterministic")
    from airsled.cli_options import AlgoOption

    assert "sarsa-lambda" in AlgoOption.__metadata__[0].help


def test_an_unknown_name_is_one_clear_line() -> None:
    with pytest.raises(RegistryError, match="unknown algorithm 'dqn'; choose from a2c"):
        make_learner("dqn", low=[0.0], high=[1.0], n_actions=2, rng=np.random.default_rng())
    with pytest.raises(RegistryError, match="unknown variant 'pilco'"):
        registry.check_learner("a2c", "pilco", "stochastic")
    with pytest.raises(RegistryError, match="sarsa-lambda has no variant 'dyna'"):
        registry.check_learner("sarsa-lambda", "dyna", "stochastic")
    with pytest.raises(RegistryError, match="registered already"):
        registry.register_learner("a2c", registry.learner_entry("a2c"))


def test_every_learner_meets_the_interface() -> None:
    low, high = observation_box(RigProfile())
    for algo in learner_names():
        learner = make_learner(algo, low=low, high=high, n_actions=11, rng=np.random.default_rng())
        assert isinstance(learner, Learner) and isinstance(learner, CompiledLearner)
        assert set(learner.weights()) == set(learner.weight_shapes())


# --------------------------------------------------------------------------------------
# a learner that is not compiled: the Python-driven loop through the interface
# --------------------------------------------------------------------------------------
class GreedyBangBang:
    """A hand-written learner of pure Python: full thrust below the target, none above."""

    def __init__(self, spec) -> None:
        self.spec = spec
        self.rng = spec.rng
        self.calls = {"train": 0, "test": 0, "explore": 0, "learn": 0, "learn_explore": 0}

    def start_episode(self, kind):
        self.calls[kind] += 1

    def act(self, obs):
        return self.greedy(obs), 1.0

    def learn(self, obs, action, weight, reward, next_obs, terminal):
        self.calls["learn"] += 1

    def learn_explore(self, obs, action, behaviour_prob, reward, next_obs, terminal):
        self.calls["learn_explore"] += 1

    def greedy(self, obs):
        return self.spec.n_actions - 1 if obs[0] < 0.6 else 0

    def get_state(self):
        return {"arrays": {}, "rng": self.rng.bit_generator.state}

    def set_state(self, state):
        self.rng.bit_generator.state = state["rng"]

    def weights(self):
        return {}


def test_a_python_learner_runs_under_the_scheme(monkeypatch) -> None:
    entry = registry.LearnerEntry(f"{__name__}:GreedyBangBang", "bang-bang", "a test")
    monkeypatch.setitem(registry.LEARNERS, "bang-bang", entry)
    run = Run("bang-bang", "base", scheme=SHORT).run()
    assert run.loop == "python"
    calls = run.learner.calls
    assert (calls["train"], calls["test"], calls["explore"]) == (2, 3, 4)
    assert calls["learn"] == 5 * 60 and calls["learn_explore"] == 4 * 40
    assert run.records[-1].kind == "test" and np.isfinite(run.test_returns()).all()


# --------------------------------------------------------------------------------------
# the Fourier basis on any bounded box
# --------------------------------------------------------------------------------------
def expected_box_phi(obs, low, high, order):
    s = np.clip((np.asarray(obs) - low) / (high - low), 0.0, 1.0)
    c = np.array(list(itertools.product(range(order + 1), repeat=len(low))), dtype=float)
    return np.cos(np.pi * c @ s)


@pytest.mark.parametrize("dim, order", [(1, 3), (3, 2), (4, 3), (6, 3)])
def test_the_basis_in_any_dimension_is_cos_pi_c_dot_scaled_observation(dim, order) -> None:
    rng = np.random.default_rng(dim)
    low, high = -rng.uniform(0.5, 3.0, dim), rng.uniform(0.5, 3.0, dim)
    observations = rng.uniform(low - 0.5, high + 0.5, (20, dim))  # some outside: clipped
    got = box_basis(observations, low, high, order)
    assert got.shape == (20, (order + 1) ** dim)
    for obs, row in zip(observations, got, strict=True):
        np.testing.assert_allclose(row, expected_box_phi(obs, low, high, order), atol=1e-12)
    unclipped = box_basis(observations, low, high, order, clip=False)
    s = (observations[0] - low) / (high - low)
    c = np.array(list(itertools.product(range(order + 1), repeat=dim)), dtype=float)
    np.testing.assert_allclose(unclipped[0], np.cos(np.pi * c @ s), atol=1e-12)


def test_on_the_air_sleds_box_the_basis_is_the_schemes_to_the_bit() -> None:
    """x - 0 = x, v - (-v_max) = v + v_max and v_max - (-v_max) = 2 v_max are exact."""
    low, high = observation_box(RigProfile())
    states = np.random.default_rng(0).uniform([-0.1, -1.5], [1.3, 1.5], (200, 2))
    np.testing.assert_array_equal(box_basis(states, low, high, 3), fourier_basis(states, 3))


# --------------------------------------------------------------------------------------
# make_linear_learner: any Gymnasium env with a bounded Box observation and Discrete actions
# --------------------------------------------------------------------------------------
BOX2 = spaces.Box(low=np.array([0.0, -1.0]), high=np.array([1.2, 1.0]), dtype=np.float64)


@pytest.mark.parametrize(
    "observation, action, words",
    [
        (spaces.Dict({"x": BOX2}), spaces.Discrete(3), "1-D Box observation, got Dict"),
        (BOX2, spaces.MultiDiscrete([3, 3]), "Discrete action space, got MultiDiscrete"),
        (BOX2, spaces.Box(-1.0, 1.0, (1,)), "Discrete action space, got Box"),
        (spaces.Box(-np.inf, np.inf, (4,)), spaces.Discrete(2), "unbounded"),
        (spaces.Box(-1.0, 1.0, (9,)), spaces.Discrete(2), f"limit of {MAX_FEATURES:,}"),
        (BOX2, spaces.Discrete(3, start=1), "actions 0..n-1"),
    ],
    ids=["dict", "multidiscrete", "box-action", "unbounded", "too-many-features", "start"],
)
def test_an_unsuitable_space_is_one_line_that_says_what_to_do(observation, action, words):
    with pytest.raises(UnsupportedSpace) as info:
        make_linear_learner(observation, action, "a2c", "base")
    message = str(info.value)
    assert words in message and "\n" not in message
    assert isinstance(info.value, ValueError)


def test_on_airsled_v0_it_is_the_learner_the_scheme_trains() -> None:
    """make_linear_learner on AirSled-v0's spaces, driven step by step with the scheme's
    rewards and exploration, gives the scheme's weights to the bit."""
    run = Run("ppo", "er", "deterministic", seed=2, scheme=SHORT, record_trajectories=True)
    run.run()
    airsled.register_envs()  # airsled is imported already: gym.make("airsled:…") cannot register
    env = gym.make("airsled/AirSled-v0")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(2).spawn(2)[0]))
    learner = make_linear_learner(
        env.observation_space, env.action_space, "ppo", "er", "deterministic", rng=rng,
        scheme=SHORT,
    )  # fmt: skip
    for rec in run.records:
        learner.start_episode(rec.kind)
        traj = rec.trajectory
        for t, (x, v, a, r, _, x2, v2, *_) in enumerate(traj):
            obs, obs2 = np.array([x, v]), np.array([x2, v2])
            if rec.kind == "explore":
                forced = traj[t, 4] == 1  # the safety action, b = 1; else one draw from 1/6
                if not forced:
                    learner.rng.random()  # the exploration policy draws from the same stream
                learner.learn_explore(obs, int(a), 1.0 if forced else 1.0 / 6.0, r, obs2, False)
            else:
                got, weight = learner.act(obs)
                assert got == int(a)
                learner.learn(obs, got, weight, r, obs2, t == len(traj) - 1)
    np.testing.assert_array_equal(learner.weights()["theta"], run.weights()["theta"])


def _mountain_car(algo: str, agent: AgentParams, episodes: int, **kw) -> tuple[np.ndarray, dict]:
    """Episodic MountainCar-v0 (env resets: the plain Gymnasium loop), seed 0; the returns."""
    env = gym.make("MountainCar-v0")
    learner = make_linear_learner(
        env.observation_space, env.action_space, algo, params=agent, rng=np.random.default_rng(0),
        **kw,
    )  # fmt: skip
    obs, _ = env.reset(seed=0)
    returns = []
    for _ in range(episodes):
        learner.start_episode("train")
        ret, done = 0.0, False
        while not done:
            a, weight = learner.act(obs)
            obs_next, r, terminated, truncated, _ = env.step(a)
            learner.learn(obs, a, weight, r, obs_next, terminated)
            ret, obs, done = ret + r, obs_next, terminated or truncated
        returns.append(ret)
        obs, _ = env.reset()
    return np.array(returns), learner.weights()


def test_sarsa_lambda_learns_mountain_car() -> None:
    """Sarsa(λ), α = 0.01, greedy (optimistic zero weights explore; Sutton & Barto §10.1):
    in 40 episodes the mean return of the last ten beats the first ten by 30 (measured, seed 0:
    −194.4 → −136.1; the car reaches the goal in 200 steps from the ~6th episode)."""
    from airsled.learners.sarsa_lambda import SarsaParams

    returns, weights = _mountain_car(
        "sarsa-lambda", AgentParams(epsilon=0.0), 40, learner_params=SarsaParams(alpha=0.01)
    )
    assert all(np.isfinite(w).all() for w in weights.values())
    assert returns[-10:].mean() > returns[:10].mean() + 30.0, returns


def test_a2c_learns_mountain_car() -> None:
    """A2C (α = 0.01, stochastic selection): the first ten episodes time out at −200, and the
    last ten of 40 reach the goal (measured, seed 0: mean −158.9)."""
    returns, weights = _mountain_car("a2c", AgentParams(alpha=0.01), 40)
    assert all(np.isfinite(w).all() for w in weights.values())
    assert returns[-10:].mean() > -190.0, returns


# --------------------------------------------------------------------------------------
# the nine built-in variants behind the interface: the numbers of the code before it
# --------------------------------------------------------------------------------------
#: (sum |theta|, sum w, sum of the returns) of a short run of each variant (realistic model,
#: seed 5, 7 episodes of 50/30 steps), computed by the scheme as it was before the learner
#: interface (its own episode and step kernels). The compiled kernels of the learners are
#: inlined into the scheme's loop; numba's inliner has miscompiled code before (numba issue
#: 7365), so this pins every variant's numbers to the bit, independently of both loops.
BEFORE_THE_INTERFACE = {
    "a2c/base/stochastic": (1.1496720723617988, -0.256135868449403, -53.131806447329396),
    "a2c/offpac/deterministic": (0.5944388846515674, -0.16236484056504905, -33.77530852308805),
    "a2c/er/deterministic": (0.5387293819604323, -0.03973553768809959, -35.250560758656924),
    "a2c-lambda/base/stochastic": (1.8541641434025595, -0.41160949568687955, -54.097962661461146),
    "a2c-lambda/offpac/deterministic": (1.008507673920142, -0.265545714909017, -45.68442791891483),
    "a2c-lambda/er/deterministic": (0.8978215952043128, 0.06588853121621346, -36.18714132783623),
    "ppo/base/stochastic": (5.698537082710402, -0.16952314465189128, -56.14867407901734),
    "ppo/offpac/deterministic": (0.9222593079889043, -0.023586069398799037, -34.864871842629924),
    "ppo/er/deterministic": (1.2812020584941521, -0.2061483500230455, -32.0515719001922),
}


@pytest.mark.parametrize("key", list(BEFORE_THE_INTERFACE))
def test_every_built_in_variant_gives_the_numbers_it_gave_before_the_interface(key) -> None:
    algo, variant, selection = key.split("/")
    scheme = SchemeParams(n_episodes=7, train_steps=50, explore_steps=30)
    for loop in ("compiled", "python"):
        run = Run(algo, variant, selection, 5, scheme=scheme, loop=loop,
                  profile=RigProfile(model="realistic")).run()  # fmt: skip
        got = (
            float(np.abs(run.state.theta).sum()),
            float(run.state.w.sum()),
            float(sum(r.ret for r in run.records)),
        )
        assert got == BEFORE_THE_INTERFACE[key], loop
