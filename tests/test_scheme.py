"""Algorithm 1 (paper §3.1-3.3): the schedule, no resets, the exploration halves, determinism
of the compiled and Python-driven loops, the golden run and learning itself."""

from __future__ import annotations

import numpy as np
import pytest

from airsled.config import RunConfig
from airsled.experiments.runner import RunSpec, execute
from airsled.params import ALGORITHMS, VARIANTS, AgentParams, RigProfile, SchemeParams
from airsled.scheme import Run

SHORT = SchemeParams(n_episodes=9, train_steps=60, explore_steps=40)


def _run(algo="a2c", variant="base", selection="stochastic", seed=0, scheme=SHORT, **kw):
    return Run(algo, variant, selection, seed, scheme=scheme, **kw).run()


def test_schedule_matches_the_paper():
    """101 episodes: even ones train for 400 steps, odd ones explore for 200; tests are
    0, 4, ..., 100 (26 of them)."""
    run = Run("a2c", "base")
    run.run()
    kinds = [r.kind for r in run.records]
    assert len(kinds) == 101
    assert [r.episode for r in run.records if r.kind == "test"] == list(range(0, 101, 4))
    assert all(k == "explore" for k in kinds[1::2])
    assert all(r.steps == 400 for r in run.records if r.kind != "explore")
    assert all(r.steps == 200 for r in run.records if r.kind == "explore")
    assert len(run.test_returns()) == 26


def test_first_episode_starts_at_rest_at_zero_and_no_episode_teleports():
    """No human resets the rig: each episode starts exactly where the previous one ended."""
    for model in ("ideal", "realistic"):
        run = _run(profile=RigProfile(model=model))
        assert (run.records[0].start_x, run.records[0].start_v) == (0.0, 0.0)
        for prev, cur in zip(run.records, run.records[1:], strict=False):
            assert (cur.start_x, cur.start_v) == (prev.end_x, prev.end_v)


def test_exploration_alternates_low_and_high_halves_and_starts_the_next_episode_apart():
    """Odd episodes draw from the six lowest, then the six highest motor values (§3.1)."""
    run = _run(scheme=SchemeParams(n_episodes=8), record_trajectories=True)
    low, high = set(range(6)), set(range(5, 11))
    for rec in run.records:
        if rec.kind != "explore":
            continue
        traj = rec.trajectory
        free = traj[traj[:, 4] == 0, 2].astype(int)
        half = low if ((rec.episode - 1) // 2) % 2 == 0 else high
        assert set(free) <= half and len(set(free)) == 6
    # after a low half the sled ends below the target, after a high half above it
    assert run.records[1].end_x < 0.6 < run.records[3].end_x


def test_safety_override_fires_near_the_ends_only_during_exploration():
    run = _run(scheme=SchemeParams(n_episodes=4), record_trajectories=True)
    for rec in run.records:
        traj = rec.trajectory
        forced = traj[:, 4] == 1
        if rec.kind != "explore":
            assert not forced.any()
            continue
        assert forced.any(), "200 random steps reach an end of the track"
        x, v, a = traj[forced, 0], traj[forced, 1], traj[forced, 2]
        bottom = x < 0.05
        assert np.all(a[bottom] == 10) and np.all(v[bottom] < 0.1)
        assert np.all(a[~bottom] == 0) and np.all(x[~bottom] > 1.15)
        assert rec.safety_overrides == int(forced.sum())


@pytest.mark.parametrize("algo", ALGORITHMS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_compiled_and_python_loops_are_bit_identical(algo, variant):
    """One kernel set serves both loops: same seed, same episodes and weights, to the bit."""
    for selection in ("stochastic", "deterministic"):
        for model in ("ideal", "realistic"):
            profile = RigProfile(model=model)
            a = _run(algo, variant, selection, 3, profile=profile, loop="compiled")
            b = _run(algo, variant, selection, 3, profile=profile, loop="python")
            assert [r.row() for r in a.records] == [r.row() for r in b.records]
            np.testing.assert_array_equal(a.state.theta, b.state.theta)
            np.testing.assert_array_equal(a.state.w, b.state.w)


def test_seeds_in_parallel_are_bit_identical_to_seeds_alone():
    config = RunConfig(algos=("a2c", "ppo"), variants=("base", "er"), seeds=(0, 1, 2), scheme=SHORT)
    together = execute(config, None, jobs=2)
    for spec, run in together.items():
        alone = _run(spec.algo, spec.variant, seed=spec.seed)
        assert [r.row() for r in run.records] == [r.row() for r in alone.records]
        np.testing.assert_array_equal(run.state.theta, alone.state.theta)


def test_different_seeds_differ():
    a, b = _run(seed=0), _run(seed=1)
    assert not np.array_equal(a.state.theta, b.state.theta)


def test_traces_restart_at_each_training_episode():
    run = Run("a2c-lambda", "base", scheme=SHORT)
    run.run_episode()
    assert np.abs(run.state.z_theta).sum() > 0
    run.run_episode()  # exploration: traces untouched
    z = run.state.z_theta.copy()
    run.state.z_w[:] = 1e6  # would dominate the next update if not reset
    w_before = run.state.w.copy()
    run.run_episode()
    assert np.all(np.abs(run.state.w - w_before) < 1e3)
    assert not np.array_equal(z, run.state.z_theta)


def test_golden_run():
    """A short seeded run's final weights, fixed. A change here changes published numbers:
    update the constants only with a CHANGELOG entry that says why. The ends are `stop`, the
    reading these numbers were published under (the `stop` reading still gives them)."""
    run = _run("a2c", "er", "deterministic", 7, profile=RigProfile(track_ends="stop"))
    theta, w = run.state.theta, run.state.w
    got = (theta[3, 5], theta[10, 0], np.abs(theta).sum(), w.sum(), w[0])
    np.testing.assert_allclose(got, GOLDEN_WEIGHTS, rtol=1e-12, atol=0)
    np.testing.assert_allclose([r.ret for r in run.records], GOLDEN_RETURNS, rtol=0, atol=1e-6)


GOLDEN_WEIGHTS = (
    0.009803606860941944,
    0.02853082849995395,
    3.0199016781079333,
    0.08708718548894334,
    -0.7059831841667349,
)
GOLDEN_RETURNS = (
    -20.569164,
    -12.011526,
    -19.828297,
    -5.763302,
    -3.130088,
    -12.241915,
    -21.166678,
    -4.27604,
    -16.882393,
)


def test_learning_raises_the_test_return_well_above_the_untrained_start():
    """Base A2C (deterministic ε-greedy, α = 0.01, ideal model, 5 seeds) learns: the mean of the
    last five test returns beats the untrained first test episode by at least 40.

    Why 40 is safe and not tuned: the untrained first test episode sits near −95 (a sled that
    slides to the padded bottom end and stays, r ≈ −0.36 a step, for part of 400 steps), and the
    learned policies hold the sled within ~0.2 m of the target (≈ −15 … −35). Measured on seeds
    0-9: every one of the 252 five-seed subsets clears 40 (smallest gain 57, median 75).
    Stochastic selection is not used here: on this simulator it gets stuck at the padded top
    end (docs/algorithms.md)."""
    config = RunConfig(
        algos=("a2c",), variants=("base",), selection="deterministic", seeds=tuple(range(5))
    )
    runs = execute(config, None, jobs=2)
    returns = np.array([runs[RunSpec("a2c", "base", s)].test_returns() for s in range(5)])
    mean = returns.mean(axis=0)
    assert mean[-5:].mean() > mean[0] + 40.0, mean


def test_agent_params_reject_ppo_without_a_pass():
    with pytest.raises(ValueError, match="ppo_epochs"):
        AgentParams(ppo_epochs=0)


class _MeasuredOnly:
    """A rig seen only through its measurements, as a physical one is (no true state)."""

    def __init__(self, profile: RigProfile, seed: int) -> None:
        from airsled.rig import SimulatedRig

        self._sim = SimulatedRig(profile, np.random.default_rng(seed))
        self.profile = profile

    def observe(self):
        return self._sim.observe()

    def step(self, action):
        return self._sim.step(action)

    def place(self, x, v=0.0):
        self._sim.place(x, v)

    def safe(self):
        pass

    def close(self):
        pass


def test_trajectories_carry_the_true_state_after_each_step_on_a_simulated_rig():
    """true_x_next, true_v_next: the model's state after the step (what identifying a rig model
    needs), the same from both loops; on the realistic model it differs from the measured
    x_next, v_next. A rig that only measures cannot know it: NaN."""
    from airsled.scheme import TRAJECTORY_COLUMNS

    assert TRAJECTORY_COLUMNS[-2:] == ("true_x_next", "true_v_next")
    profile = RigProfile(model="realistic")
    a = _run(profile=profile, record_trajectories=True)
    b = _run(profile=profile, record_trajectories=True, loop="python")
    for ra, rb in zip(a.records, b.records, strict=True):
        np.testing.assert_array_equal(ra.trajectory, rb.trajectory)
    traj = a.records[-1].trajectory
    assert not np.array_equal(traj[:, 7], traj[:, 5])  # true x after the step vs measured
    assert (a.records[-1].end_true_x, a.records[-1].end_true_v) == tuple(traj[-1, 7:9])
    measured = Run("a2c", "base", scheme=SHORT, rig=_MeasuredOnly(profile, 0))
    measured.record_trajectories = True
    measured.run()
    assert measured.loop == "python"
    assert np.isnan(measured.records[0].trajectory[:, 7:9]).all()
