"""Linear Sarsa(λ) (Sutton & Barto 2018 §12.7), the learner written as a user would add one:
its updates against the book's equations, derived here with plain numpy, and the promises every
learner of the registry keeps on the air sled (loops agree, checkpoints resume bit for bit, the
control test and the report work, it learns).

The pieces the book fixes:

* q(S, A, w) = w[A] . phi(S) on the Fourier basis of paper §2.1, grad q(S, A) = one-hot(A) (x)
  phi(S) (§10.1, linear action values).
* Sarsa(λ), accumulating traces (§12.7): delta = R + gamma q(S', A') - q(S, A) (R - q(S, A) at a
  terminal S'), z <- gamma lambda z + grad q(S, A), w <- w + alpha delta z, with A' the next
  action, chosen ε-greedily in S' before the update and then taken.
* Expected Sarsa (§6.6), one step, on an exploration transition: delta = R + gamma
  sum_b pi(b|S') q(S', b) - q(S, A), w[A] <- w[A] + alpha_x delta phi(S), pi ε-greedy.
"""

from __future__ import annotations

import itertools
import os
import random
import signal
import subprocess
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from airsled.experiments.checkpoint import load_checkpoint, save_checkpoint
from airsled.learners import make_learner
from airsled.learners.sarsa_lambda import SarsaParams
from airsled.params import AgentParams, ParameterError, RigProfile, SchemeParams
from airsled.scheme import Run, observation_box
from clitools import cli_argv

RTOL = 1e-12
N_ACTIONS = 11
TRACK = 1.2
SHORT = SchemeParams(n_episodes=9, train_steps=60, explore_steps=40)


def phi_of(x: float, v: float, order: int = 3) -> np.ndarray:
    """cos(pi c . s~), s~ = (x / 1.2, (v + 1) / 2) clipped into [0, 1]^2 (paper §2.1)."""
    s = np.clip([x / TRACK, (v + 1.0) / 2.0], 0.0, 1.0)
    c = np.array(list(itertools.product(range(order + 1), repeat=2)), dtype=float)
    return np.cos(np.pi * c @ s)


def sarsa(w, epsilon=0.0, alpha=0.05, lam=0.9, variant="base", seed=0, explore_factor=1.0):
    low, high = observation_box(RigProfile())
    learner = make_learner(
        "sarsa-lambda",
        variant,
        low=low,
        high=high,
        n_actions=N_ACTIONS,
        rng=np.random.default_rng(seed),
        agent=AgentParams(epsilon=epsilon),
        params=SarsaParams(alpha=alpha, trace_decay=lam, explore_factor=explore_factor),
    )
    learner.set_weights({"w": w})
    learner.start_episode("train")
    return learner


def initial_w(seed: int = 0) -> np.ndarray:
    return 0.1 * np.random.default_rng(seed).standard_normal((N_ACTIONS, 16))


PATH = [(0.35, -0.2), (0.34, -0.25), (0.33, -0.1)]  # S0, S1, S2
REWARDS = [-0.0625, -0.0676]


# --------------------------------------------------------------------------------------
# §12.7: Sarsa(λ) with accumulating traces
# --------------------------------------------------------------------------------------
def test_one_sarsa_lambda_step_is_the_books_update() -> None:
    """ε = 0: A' = argmax q(S', .); delta = R + q(S', A') - q(S, A); z = x(S, A);
    w' = w + alpha delta z."""
    w = initial_w()
    learner = sarsa(w)
    s, s2 = np.array(PATH[0]), np.array(PATH[1])
    a, weight = learner.act(s)
    assert a == int(np.argmax(w @ phi_of(*PATH[0]))) and weight == 1.0
    learner.learn(s, a, weight, REWARDS[0], s2, False)
    phi, phi2 = phi_of(*PATH[0]), phi_of(*PATH[1])
    a2 = int(np.argmax(w @ phi2))
    delta = REWARDS[0] + w[a2] @ phi2 - w[a] @ phi
    z = np.zeros_like(w)
    z[a] = phi
    np.testing.assert_allclose(learner.state.w, w + 0.05 * delta * z, rtol=RTOL, atol=1e-15)
    # A' is chosen by the update and taken at the next step
    assert learner.act(s2)[0] == a2


def test_traces_carry_the_earlier_step_into_the_later_update() -> None:
    """Two steps: z = gamma lambda x(S0, A0) + x(S1, A1), and the second delta moves both."""
    w = initial_w(1)
    learner = sarsa(w, lam=0.8)
    phis = [phi_of(*p) for p in PATH]
    expected, z = w.copy(), np.zeros_like(w)
    a = learner.act(np.array(PATH[0]))[0]
    for t in range(2):
        s, s2 = np.array(PATH[t]), np.array(PATH[t + 1])
        learner.learn(s, a, 1.0, REWARDS[t], s2, False)
        a2 = int(np.argmax(expected @ phis[t + 1]))
        delta = REWARDS[t] + expected[a2] @ phis[t + 1] - expected[a] @ phis[t]
        z = 0.8 * z
        z[a] += phis[t]
        expected = expected + 0.05 * delta * z
        assert learner.act(s2)[0] == a2
        a = a2
    np.testing.assert_allclose(learner.state.w, expected, rtol=RTOL, atol=1e-15)
    np.testing.assert_allclose(learner.state.z, z, rtol=RTOL, atol=1e-15)


def test_a_terminal_step_does_not_bootstrap() -> None:
    """At a terminal S' (AgentParams.episode_end = terminal): delta = R - q(S, A)."""
    w = initial_w(2)
    learner = sarsa(w)
    s = np.array(PATH[0])
    a = learner.act(s)[0]
    learner.learn(s, a, 1.0, -0.5, np.array(PATH[1]), True)
    phi = phi_of(*PATH[0])
    expected = w.copy()
    expected[a] += 0.05 * (-0.5 - w[a] @ phi) * phi
    np.testing.assert_allclose(learner.state.w, expected, rtol=RTOL, atol=1e-15)


def test_traces_restart_with_each_training_episode() -> None:
    learner = sarsa(initial_w(3))
    s = np.array(PATH[0])
    learner.learn(s, learner.act(s)[0], 1.0, -0.1, np.array(PATH[1]), False)
    assert np.abs(learner.state.z).sum() > 0
    learner.start_episode("explore")
    assert np.abs(learner.state.z).sum() > 0
    learner.start_episode("train")
    assert not learner.state.z.any()


def test_selection_is_epsilon_greedy_in_the_action_values() -> None:
    """With probability 1 - ε the greedy action, else uniform over all 11 (S&B §10.1)."""
    w = initial_w(4)
    learner = sarsa(w, epsilon=0.3, seed=5)
    s = np.array(PATH[0])
    greedy = int(np.argmax(w @ phi_of(*PATH[0])))
    n = 20000
    counts = np.bincount([learner.act(s)[0] for _ in range(n)], minlength=N_ACTIONS)
    expected = np.full(N_ACTIONS, 0.3 / N_ACTIONS)
    expected[greedy] += 0.7
    from scipy import stats

    assert stats.chisquare(counts, n * expected).pvalue > 1e-3
    assert learner.greedy(s) == greedy


# --------------------------------------------------------------------------------------
# exploration steps: one-step Expected Sarsa, off-policy (§6.6)
# --------------------------------------------------------------------------------------
def _expected_sarsa(w, s, a, r, s2, epsilon, alpha):
    phi, q_next = phi_of(*s), w @ phi_of(*s2)
    target = r + epsilon * q_next.mean() + (1 - epsilon) * q_next.max()
    out = w.copy()
    out[a] += alpha * (target - w[a] @ phi) * phi
    return out


def test_an_exploration_step_makes_a_one_step_expected_sarsa_update() -> None:
    """Variant offpac: the exploration transition (any behaviour probability b) moves w[A]
    toward R + E_pi q(S', .), pi ε-greedy; no importance ratio, the traces untouched."""
    w = initial_w(6)
    for b in (1.0 / 6.0, 1.0):
        learner = sarsa(w, epsilon=0.1, variant="offpac", explore_factor=2.0)
        z = learner.state.z.copy()
        learner.learn_explore(np.array(PATH[0]), 4, b, -0.09, np.array(PATH[1]), False)
        expected = _expected_sarsa(w, PATH[0], 4, -0.09, PATH[1], 0.1, 2.0 * 0.05)
        np.testing.assert_allclose(learner.state.w, expected, rtol=RTOL, atol=1e-15)
        np.testing.assert_array_equal(learner.state.z, z)


def test_base_and_replay_learn_nothing_from_the_exploration_transition() -> None:
    w = initial_w(7)
    for variant in ("base", "er"):  # er: an empty memory replays nothing
        learner = sarsa(w, variant=variant)
        learner.learn_explore(np.array(PATH[0]), 4, 1 / 6, -0.09, np.array(PATH[1]), False)
        np.testing.assert_array_equal(learner.state.w, w)


def test_replay_makes_expected_sarsa_updates_on_stored_training_steps() -> None:
    """Variant er: a training step is stored; each exploration step replays it 10 times
    (SchemeParams.replay_draws), each an Expected Sarsa update from the weights before."""
    w = initial_w(8)
    learner = sarsa(w, epsilon=0.1, variant="er", seed=3)
    s, s2 = np.array(PATH[0]), np.array(PATH[1])
    a = learner.act(s)[0]
    learner.learn(s, a, 1.0, REWARDS[0], s2, True)  # terminal: a plain, known first update
    after_train = learner.state.w.copy()
    learner.learn_explore(np.array(PATH[2]), 0, 1 / 6, -0.2, np.array(PATH[1]), False)
    expected = after_train
    for _ in range(10):
        expected = _expected_sarsa(expected, PATH[0], a, REWARDS[0], PATH[1], 0.1, 0.05)
    np.testing.assert_allclose(learner.state.w, expected, rtol=1e-11, atol=1e-14)


def test_sarsa_params_are_checked() -> None:
    with pytest.raises(ParameterError, match="trace_decay"):
        SarsaParams(trace_decay=1.5)
    with pytest.raises(ParameterError, match="alpha"):
        SarsaParams(alpha=0.0)


# --------------------------------------------------------------------------------------
# on the air sled, under Algorithm 1
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["base", "offpac", "er"])
def test_compiled_and_python_loops_are_bit_identical(variant) -> None:
    for model in ("ideal", "realistic"):
        profile = RigProfile(model=model)
        a = Run("sarsa-lambda", variant, seed=3, scheme=SHORT, profile=profile).run()
        b = Run("sarsa-lambda", variant, seed=3, scheme=SHORT, profile=profile, loop="python")
        b.run()
        assert a.loop == "compiled" and b.loop == "python"
        assert [r.row() for r in a.records] == [r.row() for r in b.records]
        np.testing.assert_array_equal(a.state.w, b.state.w)


@pytest.mark.parametrize("variant", ["base", "er"])
def test_a_checkpoint_continues_the_run_bit_for_bit(tmp_path, variant) -> None:
    """A pending A' and the traces are part of the state: a run checkpointed after a training
    episode with a bootstrapped end continues exactly."""
    agent = AgentParams(episode_end="bootstrap")
    whole = Run("sarsa-lambda", variant, seed=4, scheme=SHORT, agent=agent).run()
    part = Run("sarsa-lambda", variant, seed=4, scheme=SHORT, agent=agent)
    for _ in range(5):
        part.run_episode()
    assert part.state.next_action[0] >= 0, "the test means to checkpoint a pending A'"
    save_checkpoint(tmp_path / "c.ckpt", part.get_state(), {"label": "x"})
    resumed = Run("sarsa-lambda", variant, seed=4, scheme=SHORT, agent=agent)
    resumed.set_state(load_checkpoint(tmp_path / "c.ckpt")[0])
    resumed.run()
    assert [r.row() for r in resumed.records] == [r.row() for r in whole.records]
    np.testing.assert_array_equal(resumed.state.w, whole.state.w)


def test_it_learns_to_hold_the_sled_near_the_target() -> None:
    """Base Sarsa(λ), defaults, 5 seeds: the mean of the last five test returns beats the first
    test episode by at least 15. Measured (docs/algorithms.md): seeds 0-9, mean first test −53.9,
    last five −12.0, every 5-seed subset gains at least 36.8; held-out seeds 10-19, −50.4 →
    −17.0, every 5-seed subset gains at least 22.7."""
    returns = np.array([Run("sarsa-lambda", "base", seed=s).run().test_returns() for s in range(5)])
    mean = returns.mean(axis=0)
    assert np.isfinite(returns).all()
    assert mean[-5:].mean() > mean[0] + 15.0, mean


# --------------------------------------------------------------------------------------
# from the command line, as a user runs it
# --------------------------------------------------------------------------------------
TRAIN = ("train", "--algo", "sarsa-lambda", "--variant", "all", "--seeds", "0-1")
TRAIN += ("--episodes", "41", "--loop", "python", "--jobs", "1", "--checkpoint-every", "1")


def _read(out):
    table = pq.read_table(out / "episodes.parquet").to_pydict()
    weights = {p.name: dict(np.load(p)) for p in sorted((out / "weights").glob("*.npz"))}
    return table, weights


def test_killed_then_resumed_from_the_command_line_is_bit_identical(tmp_path) -> None:
    ref = tmp_path / "ref"
    subprocess.run(cli_argv(*TRAIN, "--out", str(ref)), check=True, capture_output=True)
    rnd = random.Random(os.getpid())
    for attempt in range(5):
        out = tmp_path / f"killed{attempt}"
        proc = subprocess.Popen(
            cli_argv(*TRAIN, "--out", str(out)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 120
        while not any((out / "checkpoints").glob("*.ckpt")) and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(rnd.uniform(0.0, 0.6))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if proc.returncode == -signal.SIGKILL and not (out / "metrics.json").exists():
            break
    else:
        pytest.fail("the trainer finished before it could be killed five times over")
    resumed = subprocess.run(cli_argv("train", "--resume", str(out)), capture_output=True)
    assert resumed.returncode == 0, resumed.stderr
    (t_ref, w_ref), (t_res, w_res) = _read(ref), _read(out)
    assert t_res == t_ref
    assert w_res.keys() == w_ref.keys() and len(w_ref) == 6
    for name in w_ref:
        assert set(w_ref[name]) == {"w"}
        np.testing.assert_array_equal(w_res[name]["w"], w_ref[name]["w"])


def test_control_test_and_report_read_its_run_directory(tmp_path) -> None:
    out = tmp_path / "run"
    args = ("train", "--algo", "sarsa-lambda", "--variant", "base", "--seeds", "0")
    subprocess.run(cli_argv(*args, "--episodes", "9", "--out", str(out)), check=True)
    control = subprocess.run(cli_argv("control-test", str(out)), capture_output=True, text=True)
    assert control.returncode == 0, control.stderr
    assert "Sarsa(λ)" in control.stdout
    report = subprocess.run(cli_argv("report", str(out)), capture_output=True, text=True)
    assert report.returncode == 0, report.stderr
    assert "Sarsa(λ)" in report.stdout
    config = (out / "config.toml").read_text()
    assert "[learner.sarsa-lambda]" in config and "trace_decay" in config


def test_its_own_parameters_come_from_the_config_file(tmp_path) -> None:
    cfg = tmp_path / "sarsa.toml"
    cfg.write_text('algo = "sarsa-lambda"\nseeds = "0"\nepisodes = 3\n\n'
                   '[learner.sarsa-lambda]\nalpha = 0.02\ntrace_decay = 0.5\n')  # fmt: skip
    out = tmp_path / "run"
    subprocess.run(cli_argv("train", "--config", str(cfg), "--out", str(out)), check=True)
    from airsled.config import load_config

    saved = load_config(out / "config.toml")
    assert saved.learner_params("sarsa-lambda") == SarsaParams(alpha=0.02, trace_decay=0.5)
    bad = cfg.read_text().replace("trace_decay = 0.5", "lambda = 0.5")
    cfg.write_text(bad)
    proc = subprocess.run(
        cli_argv("train", "--config", str(cfg), "--out", str(tmp_path / "x")),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "learner.sarsa-lambda" in proc.stderr


def test_an_unsupported_selection_is_one_line_exit_2(tmp_path) -> None:
    proc = subprocess.run(
        cli_argv(*TRAIN[:3], "--selection", "deterministic", "--out", str(tmp_path / "x")),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "airsled: error: sarsa-lambda has no selection 'deterministic'; it supports stochastic"
    ]
    assert not (tmp_path / "x").exists()


def test_tune_refuses_a_learner_with_parameters_of_its_own(tmp_path) -> None:
    """airsled tune searches [agent]/[scheme]; Sarsa(λ)'s step size is [learner.sarsa-lambda]."""
    proc = subprocess.run(
        cli_argv("tune", "--algo", "sarsa-lambda", "--trials", "1", "--out", str(tmp_path / "t")),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "sarsa-lambda" in proc.stderr
    assert not (tmp_path / "t").exists()
