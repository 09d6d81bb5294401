"""``airsled generalize``: the quick study end to end (local processes and a Ray cluster give the
same per-run results), the rule that judges it, and every bad input in one line.

Skipped where the optional ``sb3`` extra is not installed (the study's default learners).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import socket
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3", reason="the study's SB3 learners need the sb3 extra")

from airsled.studies.generalize.executors import run_local  # noqa: E402
from airsled.studies.generalize.runs import RunSpec, area_under_curve, train_one  # noqa: E402
from airsled.studies.generalize.study import judge  # noqa: E402
from clitools import exit_code, run_cli  # noqa: E402

RAY_ADDRESS = os.environ.get("AIRSLED_TEST_RAY_ADDRESS")
#: envs whose every training episode ends by time, so that every reset explores
NO_TERMINAL_STATE = ("airsled/AirSled-v0", "Pendulum-v1")
REQUIRE_RAY = os.environ.get("AIRSLED_REQUIRE_RAY") == "1"


def results_only(run: dict) -> dict:
    """A run's results without its timing (which no two runs share)."""
    return {k: v for k, v in run.items() if k != "timing"}


def read_runs(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def run_quietly(*args: str) -> tuple[int, str, str]:
    """``airsled ARGS`` in this process, outside pytest's per-test capture (module fixtures)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = exit_code(*args)
    return code, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, str]:
    """The quick study, as CI runs it (local processes)."""
    out = tmp_path_factory.mktemp("generalize") / "quick"
    code, stdout, stderr = run_quietly("generalize", "--quick", "--out", str(out), "--jobs", "2")
    assert code == 0, stderr
    return out, stdout, stderr


# ----------------------------------------------------------------------------- the quick study
def test_the_quick_study_writes_its_report_figures_tables_and_runs(quick) -> None:
    out, stdout, _ = quick
    for name in ("STUDY.md", "study.json", "runs.jsonl", "tables/cells.csv",
                 "tables/verdicts.csv", "figures/gap.png"):  # fmt: skip
        assert (out / name).is_file(), name
    doc = json.loads((out / "study.json").read_text())
    envs = {t["env_id"] for t in doc["tasks"]}
    assert {"airsled/AirSled-v0", "Pendulum-v1", "MountainCar-v0", "Acrobot-v1"} <= envs
    for env_id in envs:
        assert (out / "figures" / f"{env_id.replace('/', '-')}.png").is_file()
    report = (out / "STUDY.md").read_text()
    assert "**Quick run**" in report and "## Verdicts" in report
    for env_id in envs:
        assert f"## {env_id}" in report and env_id in stdout
    assert f"wrote {out / 'STUDY.md'}" in stdout


def test_the_quick_study_runs_every_cell_on_the_same_budget(quick) -> None:
    out, _, _ = quick
    doc = json.loads((out / "study.json").read_text())
    runs = read_runs(out)
    assert len(runs) == doc["runs"] and doc["seeds"] == [0, 1, 2]
    cells: dict[tuple, list[int]] = {}
    for r in runs:
        cells.setdefault((r["env_id"], r["learner"], r["condition"]), []).append(r["seed"])
        assert r["total_steps"] >= r["budget"], "every run uses its whole budget"
        assert r["total_steps"] == r["training_steps"] + r["exploration_steps"]
        assert len(r["eval_returns"]) == len(r["eval_steps"]) and r["eval_steps"][0] == 0
        assert all(math.isfinite(v) for v in r["eval_returns"])
        assert r["auc"] == pytest.approx(area_under_curve(r["eval_steps"], r["eval_returns"]))
        if r["condition"] == "oracle":  # every reset is one; the last may start a cut episode
            assert r["interventions"] in (r["training_episodes"] - 1, r["training_episodes"])
            assert r["exploration_steps"] == 0
        if r["condition"] == "reset-free":
            assert r["exploration_steps"] == 0
        if r["condition"].startswith("scheme") and r["env_id"] in NO_TERMINAL_STATE:
            assert r["exploration_steps"] > 0 and r["interventions"] == 0
    assert all(sorted(seeds) == [0, 1, 2] for seeds in cells.values())
    learners = {(r["env_id"], r["learner"]) for r in runs}
    assert ("Pendulum-v1", "sac") in learners and ("airsled/AirSled-v0", "dqn") in learners
    assert ("Pendulum-v1", "sac", "scheme-updates") in cells
    assert ("airsled/AirSled-v0", "dqn", "scheme-updates") in cells
    airsled = [r for r in runs if r["env_id"] == "airsled/AirSled-v0" and r["exploration_steps"]]
    assert all(r["safety_overrides"] > 0 for r in airsled), "the end-zone rule acts"
    replayed = [r for r in runs if r["condition"] == "scheme-updates" and r["learner"] in
                ("sac", "dqn")]  # fmt: skip
    assert all(r["replayed_transitions"] == r["exploration_steps"] for r in replayed)


def test_the_quick_study_runs_the_papers_linear_learners_where_the_spaces_fit(quick) -> None:
    """AirSled-v0, MountainCar-v0 and Acrobot-v1 have a bounded Box observation and Discrete
    actions: the paper's A2C, A2C(λ) and PPO run there under all four conditions; Pendulum-v1's
    Box action they cannot take (refused in one line when asked for, below)."""
    out, _, _ = quick
    runs = read_runs(out)
    cells = {(r["env_id"], r["learner"], r["condition"]) for r in runs}
    for env_id in ("airsled/AirSled-v0", "MountainCar-v0", "Acrobot-v1"):
        for learner in ("linear-a2c", "linear-a2c-lambda", "linear-ppo"):
            for condition in ("oracle", "reset-free", "scheme", "scheme-updates"):
                assert (env_id, learner, condition) in cells
    assert not any(e == "Pendulum-v1" and n.startswith("linear") for e, n, _ in cells)
    linear = [r for r in runs if r["learner"].startswith("linear")]
    with_updates = [r for r in linear if r["condition"] == "scheme-updates"]
    assert with_updates and all(r["exploration_steps"] > 0 for r in with_updates)


def test_the_quick_study_says_its_estimate_before_it_starts(quick) -> None:
    out, _, stderr = quick
    first = stderr.strip().splitlines()[0]
    doc = json.loads((out / "study.json").read_text())
    assert first.startswith(f"airsled generalize: {doc['runs']} runs, estimated ")
    assert "CPU s from measured timings" in first


def test_the_quick_studys_tables_hold_every_cell_and_verdict(quick) -> None:
    out, _, _ = quick
    doc = json.loads((out / "study.json").read_text())
    cells = (out / "tables" / "cells.csv").read_text().splitlines()
    n_cells = sum(len(ld["cells"]) for ls in doc["summary"]["envs"].values() for ld in ls.values())
    assert len(cells) == 1 + 5 * n_cells
    for learners in doc["summary"]["envs"].values():
        for ldoc in learners.values():
            assert ldoc["verdict"]["verdict"] in (
                "not learned", "no gap", "closes most", "closes part", "none shown", "widens"
            )  # fmt: skip


def test_local_processes_and_this_process_give_the_same_runs() -> None:
    specs = [
        RunSpec("airsled/AirSled-v0", "dqn", "scheme-updates", 3, 300, 150, 1, 100, 50, 2,
                "end-zone", (("learning_starts", 50), ("policy_kwargs", {"net_arch": [8]}))),
        RunSpec("Pendulum-v1", "sac", "scheme", 4, 160, 80, 1, 40, 20, 2, None,
                (("learning_starts", 40), ("batch_size", 16), ("policy_kwargs",
                                                               {"net_arch": [8]}))),
    ]  # fmt: skip
    here = [results_only(train_one(s)) for s in specs]
    there = [results_only(r) for r in run_local(specs, jobs=2)]
    assert here == there


@pytest.mark.skipif(
    RAY_ADDRESS is None and not REQUIRE_RAY,
    reason="no Ray cluster: set AIRSLED_TEST_RAY_ADDRESS (.ci/run starts a local head)",
)
def test_the_quick_study_on_a_ray_cluster_gives_the_same_runs(quick, tmp_path: Path) -> None:
    assert RAY_ADDRESS, "AIRSLED_REQUIRE_RAY=1 but AIRSLED_TEST_RAY_ADDRESS is not set"
    out, _, _ = quick
    ray_out = tmp_path / "ray"
    code, _, stderr = run_quietly("generalize", "--quick", "--out", str(ray_out), "--ray",
                                  RAY_ADDRESS)  # fmt: skip
    assert code == 0, stderr
    local = [results_only(r) for r in read_runs(out)]
    remote = [results_only(r) for r in read_runs(tmp_path / "ray")]
    assert remote == local
    doc = json.loads((tmp_path / "ray" / "study.json").read_text())
    assert doc["executor"] == f"ray {RAY_ADDRESS}"


# ----------------------------------------------------------------------------- the rule
def aucs(oracle, free, scheme, updates=None) -> dict[str, dict[int, float]]:
    d = {"oracle": dict(enumerate(oracle)), "reset-free": dict(enumerate(free)),
         "scheme": dict(enumerate(scheme))}  # fmt: skip
    if updates is not None:
        d["scheme-updates"] = dict(enumerate(updates))
    return d


def jitter(centre: float, n: int = 10, spread: float = 1.0) -> list[float]:
    return [centre + spread * ((k * 7919) % 11 - 5) / 5 for k in range(n)]


def test_the_rule_finds_no_gap_when_reset_free_is_not_worse_than_oracle_resets() -> None:
    v = judge(aucs(jitter(-100), jitter(-100), jitter(-90)), "x")
    assert v["verdict"] == "no gap" and v["closed"]["scheme"]["vs_reset_free"] > 0


@pytest.mark.parametrize(
    ("scheme", "verdict"),
    [(-10, "closes most"), (-60, "closes part"), (-100, "none shown"), (-140, "widens")],
)
def test_the_rule_grades_the_share_of_the_gap_the_scheme_closes(scheme: float, verdict: str):
    v = judge(aucs(jitter(0), jitter(-100), jitter(-100), jitter(scheme)), "x")
    assert v["headline"] == "scheme-updates" and v["verdict"] == verdict
    assert v["closed"]["scheme-updates"]["mean"] == pytest.approx(1 + scheme / 100, abs=0.05)
    assert v["closed"]["scheme"]["verdict"] == "none shown"


def test_the_rule_says_not_learned_when_even_the_oracle_does_not_improve() -> None:
    gain = dict(enumerate(jitter(0.0)))
    v = judge(aucs(jitter(0), jitter(-100), jitter(-10)), "x", oracle_gain=gain)
    assert v["verdict"] == "not learned"
    learned = judge(aucs(jitter(0), jitter(-100), jitter(-10)), "x",
                    oracle_gain=dict(enumerate(jitter(50.0))))  # fmt: skip
    assert learned["verdict"] == "closes most" and learned["headline"] == "scheme"


def test_a_linear_run_whose_weights_went_non_finite_is_a_divergence(monkeypatch) -> None:
    """NaN weights still act (the greedy action of NaN preferences is the first) and their
    returns stay finite: the weights, not the returns, tell that the run diverged."""
    import numpy as np

    from airsled.learners import base
    from airsled.studies.generalize.study import diverged

    spec = RunSpec("MountainCar-v0", "linear-a2c", "scheme", 0, 400, 200, 1, 100, 50, 2, None)
    clean = train_one(spec)
    assert clean["weights_finite"] is True and not diverged(clean)

    weights = base.CompiledLearner.weights
    monkeypatch.setattr(
        base.CompiledLearner,
        "weights",
        lambda self: {k: np.full_like(v, np.nan) for k, v in weights(self).items()},
    )
    broken = train_one(spec)
    assert all(math.isfinite(v) for v in broken["eval_returns"])
    assert broken["weights_finite"] is False and diverged(broken)


def test_table_1s_step_sizes_are_scaled_to_the_basis_size_and_unchanged_on_two_dimensions():
    from airsled.params import AgentParams
    from airsled.studies.generalize.learners import linear_params

    assert linear_params(2) == AgentParams()  # AirSled-v0, MountainCar-v0: 16 features
    six = linear_params(6)  # Acrobot-v1: 4,096 features
    assert six.alpha == AgentParams().alpha * 16 / 4096
    assert six.critic_alpha == AgentParams().critic_alpha * 16 / 4096
    assert linear_params(6, "none") == AgentParams()


def test_acrobot_runs_with_the_scaled_step_sizes_do_not_diverge() -> None:
    """With Table 1's α as given, A2C's weights on Acrobot-v1's 4,096 features went NaN
    (docs/generalize.md, "Step sizes on a larger basis"); seed 1 did within 1,000 steps."""
    from airsled.studies.generalize.study import diverged

    args = ("Acrobot-v1", "linear-a2c", "scheme-updates", 1, 1000, 500, 1, 500, 250, 2, None)
    scaled = train_one(RunSpec(*args, (("alpha_scaling", "features"),)))
    assert scaled["weights_finite"] is True and not diverged(scaled)
    as_given = train_one(RunSpec(*args, (("alpha_scaling", "none"),)))
    assert as_given["weights_finite"] is False and diverged(as_given)


# ----------------------------------------------------------------------------- bad input
ENVS = """
import gymnasium as gym
import numpy as np
from gymnasium import spaces


class _Base(gym.Env):
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


class DictObs(_Base):
    observation_space = spaces.Dict({"x": spaces.Box(-1.0, 1.0, (2,))})
    action_space = spaces.Discrete(2)


class MultiAct(_Base):
    observation_space = spaces.Box(-1.0, 1.0, (2,))
    action_space = spaces.MultiDiscrete([2, 2])


class Unbounded(_Base):
    observation_space = spaces.Box(-np.inf, np.inf, (2,))
    action_space = spaces.Discrete(2)


for _name in ("DictObs", "MultiAct", "Unbounded"):
    gym.register(id=f"{_name}-v0", entry_point=f"{__name__}:{_name}", max_episode_steps=10)
"""


@pytest.fixture
def odd_envs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    (tmp_path / "odd_envs_for_airsled.py").write_text(ENVS)
    monkeypatch.syspath_prepend(str(tmp_path))
    return "odd_envs_for_airsled"


def refused(capsys, tmp_path: Path, *args: str, code: int = 2) -> str:
    out = tmp_path / "study"
    got, _, err = run_cli(capsys, "generalize", "--out", str(out), *args)
    assert got == code, err
    assert len(err.strip().splitlines()) == 1, err
    assert not out.exists(), "nothing is written"
    return err


@pytest.mark.parametrize(
    ("env", "learner", "words"),
    [
        ("DictObs-v0", "ppo", ["Dict", "1-D Box observation"]),
        ("MultiAct-v0", "dqn", ["MultiDiscrete", "Discrete action space"]),
        ("Unbounded-v0", "linear-a2c", ["unbounded", "finite observation bounds"]),
    ],
)
def test_a_space_the_learner_cannot_take_is_refused(
    capsys, tmp_path: Path, odd_envs: str, env: str, learner: str, words: list[str]
) -> None:
    err = refused(capsys, tmp_path, "--env", f"{odd_envs}:{env}", "--learner", learner)
    for word in words:
        assert word in err


def test_an_env_id_that_does_not_exist_is_refused(capsys, tmp_path: Path) -> None:
    err = refused(capsys, tmp_path, "--env", "NoSuchEnv-v9")
    assert "NoSuchEnv-v9" in err and "pprint_registry" in err
    err = refused(capsys, tmp_path, "--env", "no_such_module_xyz:Thing-v0")
    assert "no_such_module_xyz" in err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--learner", "a3c"], "unknown --learner"),
        (["--env", "Pendulum-v1", "--learner", "dqn"], "Discrete action space"),
        (["--env", "Pendulum-v1", "--learner", "linear-a2c"], "Discrete action space"),
        (["--env", "CartPole-v1", "--learner", "linear-ppo"], "unbounded"),
        (["--seeds", "9-0"], "--seeds"),
        (["--alpha-scaling", "sqrt"], "--alpha-scaling must be one of features, none"),
        (["--seeds", "0"], "at least 2 seeds"),
        (["--n-seeds", "1"], "--n-seeds must be >= 2"),
        (["--seeds", "0-3", "--n-seeds", "3"], "not both"),
        (["--jobs", "-1"], "--jobs"),
        (["--budget", "0"], "--budget"),
        (["--out", "/proc/airsled/study"], "cannot write"),
    ],
)
def test_bad_options_are_refused(capsys, tmp_path: Path, args: list[str], words: str) -> None:
    assert words in refused(capsys, tmp_path, *args)


def test_the_estimate_scales_each_runs_measured_cpu_time_by_its_budget() -> None:
    from airsled.studies.generalize.options import GeneralizeOptions
    from airsled.studies.generalize.study import estimate, plan_study
    from airsled.studies.generalize.tasks import TASKS

    task = TASKS["MountainCar-v0"]
    linear = ("linear-a2c", "linear-a2c-lambda", "linear-ppo")
    full = plan_study(GeneralizeOptions(envs=("MountainCar-v0",), learners=linear, jobs=2))
    half = plan_study(
        GeneralizeOptions(
            envs=("MountainCar-v0",), learners=linear, jobs=2, budget=task.budget // 2
        )
    )
    runs = len(full.specs)
    assert runs == 3 * 4 * 10  # three linear learners, four conditions, ten seeds
    assert estimate(full).cpu_s == pytest.approx(4 * 10 * sum(task.cpu_s[n] for n in linear))
    assert estimate(half).cpu_s == pytest.approx(estimate(full).cpu_s / 2)
    assert estimate(full).wall_s == pytest.approx(estimate(full).cpu_s / 2)


def test_an_on_policy_learner_has_no_exploration_updates_arm() -> None:
    from airsled.studies.generalize.study import conditions_of

    assert conditions_of("ppo") == ["oracle", "reset-free", "scheme"], "PPO is on-policy"
    assert conditions_of("dqn")[-1] == "scheme-updates"
    assert conditions_of("linear-a2c")[-1] == "scheme-updates"


def test_seeds_and_n_seeds_read_as_in_every_study_command() -> None:
    from airsled.studies.generalize.options import GeneralizeOptions

    assert GeneralizeOptions().run_seeds == tuple(range(10))
    assert GeneralizeOptions(quick=True).run_seeds == (0, 1, 2)
    assert GeneralizeOptions(n_seeds=4).run_seeds == (0, 1, 2, 3)
    assert GeneralizeOptions(seeds=(3, 5, 9), quick=True).run_seeds == (3, 5, 9)
    o = GeneralizeOptions(seeds=(0, 1, 2), jobs=2, envs=("Pendulum-v1",), budget=500)
    line = o.command_line(Path("out"), *o.own_args())
    assert line == (
        "airsled generalize --out out --seeds 0-2 --jobs 2 --env Pendulum-v1 --budget 500"
    )


def test_an_existing_out_is_kept_without_overwrite(capsys, tmp_path: Path) -> None:
    out = tmp_path / "study"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    code, _, err = run_cli(capsys, "generalize", "--out", str(out), "--quick")
    assert code == 2 and "--overwrite" in err and (out / "mine.txt").read_text() == "keep"
    code, _, err = run_cli(capsys, "generalize", "--out", str(out), "--quick", "--overwrite")
    assert code == 2 and "not written by airsled generalize" in err


def test_ray_not_installed_is_refused(capsys, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    err = refused(capsys, tmp_path, "--quick", "--ray", "127.0.0.1:6379")
    assert "pip install 'airsled[ray]'" in err


def test_an_unreachable_ray_cluster_is_a_cluster_error(capsys, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the ray extra is not installed")
    with socket.socket() as s:  # a port on this machine that nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    err = refused(capsys, tmp_path, "--quick", "--ray", f"127.0.0.1:{port}", code=3)
    assert "cannot reach the Ray cluster" in err and "ray start --head" in err


# ----------------------------------------------------------------------------- linear learners
class FakeLinear:
    """Stands in for airsled.learners' linear learner: records what the study asks of it."""

    def __init__(self, algo: str, variant: str) -> None:
        self.algo, self.variant = algo, variant
        self.calls = {"learn": 0, "learn_explore": 0, "terminal": 0}

    def start_episode(self, kind: str) -> None:
        pass

    def act(self, obs):
        return 10, 1.0

    def learn(self, obs, action, weight, reward, next_obs, terminal) -> None:
        self.calls["learn"] += 1
        self.calls["terminal"] += bool(terminal)

    def learn_explore(self, obs, action, behaviour_prob, reward, next_obs, terminal) -> None:
        self.calls["learn_explore"] += 1

    def greedy(self, obs) -> int:
        return 5

    def weights(self) -> dict:
        """The contract's learned weights (the study checks they are finite)."""
        import numpy as np

        return {"w": np.zeros(2)}


def test_the_linear_learners_path_runs_the_contracts_learner(monkeypatch) -> None:
    """The study's linear learners come from airsled.learners.make_linear_learner: the base
    variant without exploration updates, ER with them."""
    import types

    made: list[FakeLinear] = []

    def make_linear_learner(observation_space, action_space, algo, variant, **kwargs):
        assert "rng" in kwargs
        made.append(FakeLinear(algo, variant))
        return made[-1]

    fake = types.ModuleType("airsled.learners")
    fake.make_linear_learner = make_linear_learner
    monkeypatch.setitem(sys.modules, "airsled.learners", fake)
    for condition in ("scheme", "scheme-updates"):
        spec = RunSpec("airsled/AirSled-v0", "linear-a2c", condition, 0, 600, 300, 1, 100, 50,
                       2, "end-zone")  # fmt: skip
        result = train_one(spec)
        learner = made[-1]
        assert (learner.algo, learner.variant) == ("a2c", "er" if condition != "scheme" else
                                                   "base")  # fmt: skip
        assert learner.calls["learn"] == result["training_steps"]
        expected = result["exploration_steps"] if condition == "scheme-updates" else 0
        assert learner.calls["learn_explore"] == expected
        assert learner.calls["terminal"] == result["training_episodes"], "the paper's reading"
        assert len(result["eval_returns"]) == 3


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text()
    except OSError:
        return ""


def running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_a_killed_command_leaves_no_worker_running(tmp_path: Path) -> None:
    """Kill the command mid-study: its worker processes exit too, within seconds."""
    import signal
    import subprocess
    import time

    from clitools import cli_argv

    proc = subprocess.Popen(
        cli_argv(
            "generalize",
            "--out",
            str(tmp_path / "killed"),
            "--env",
            "Pendulum-v1",
            "--learner",
            "sac",
            "--seeds",
            "0-1",
            "--jobs",
            "2",
        ),  # fmt: skip
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 300
        workers: list[int] = []
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(1)
            out = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
            workers = [int(p) for p in out.stdout.split() if "spawn_main" in cmdline(int(p))]
        assert len(workers) == 2, "the study did not start its two workers"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and any(running(p) for p in workers):
        time.sleep(0.5)
    assert [p for p in workers if running(p)] == [], "orphaned workers kept running"
    assert not (tmp_path / "killed").exists()
