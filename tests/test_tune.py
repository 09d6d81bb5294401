"""airsled tune with the embedded storage: the search space, its bad inputs, a short study whose
best configuration ``airsled train --config`` runs, continuing a study, the objectives and
pruning, and a killed local worker's trial failed and retried."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

optuna = pytest.importorskip("optuna", reason="the tune extra is not installed")

from airsled.config import RunConfig  # noqa: E402
from airsled.params import SchemeParams  # noqa: E402
from airsled.tune import objective as obj  # noqa: E402
from airsled.tune.space import SpaceError, apply, default_space, parse_space  # noqa: E402
from clitools import run_cli  # noqa: E402

SMALL = ["--algo", "a2c", "--variant", "base", "--seeds", "0-1", "--episodes", "9"]


def load(out: Path, name: str = "airsled"):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(out / "study.journal")))
    return optuna.load_study(study_name=name, storage=storage)


# ----------------------------------------------------------------------------- the space
def test_default_space_holds_only_what_the_grid_uses():
    a2c = default_space(RunConfig())
    assert {"alpha", "selection", "fourier_order", "epsilon"} <= set(a2c.names)
    assert not {"lambda_w", "clip_epsilon", "ppo_epochs", "replay_draws", "alpha_op_factor"} & set(
        a2c.names
    )
    every = default_space(
        RunConfig(algos=("a2c", "a2c-lambda", "ppo"), variants=("base", "offpac", "er"))
    )
    for name in (
        "alpha",
        "alpha_op_factor",
        "alpha_er_factor_a2c",
        "alpha_er_factor_ppo",
        "lambda_w",
        "lambda_theta",
        "epsilon",
        "clip_epsilon",
        "ppo_epochs",
        "replay_draws",
        "replay_episodes",
        "selection",
        "fourier_order",
    ):
        assert name in every.names, name
    # every paper value lies inside the default ranges: the baseline is the whole point
    base = every.baseline(RunConfig())
    assert set(base) == set(every.names)
    assert base["fourier_order"] == 3 and base["alpha"] == 0.01


def test_space_values_reach_the_config():
    config = RunConfig(algos=("ppo",), variants=("er",))
    cfg = apply(config, {"alpha": 0.02, "replay_draws": 7, "selection": "deterministic"})
    assert cfg.agent.alpha == 0.02 and cfg.scheme.replay_draws == 7
    assert cfg.selection == "deterministic" and cfg.algos == ("ppo",)


@pytest.mark.parametrize(
    ("data", "words"),
    [
        ({"alpah": {"low": 0.1, "high": 0.2}}, "unknown parameter 'alpah'"),
        ({"n_episodes": {"low": 10, "high": 20}}, "unknown parameter 'n_episodes'"),
        ({"alpha": {"low": 0.1, "high": 0.1}}, "empty range"),
        ({"alpha": {"low": 0.2, "high": 0.1}}, "empty range"),
        ({"selection": {"choices": []}}, "non-empty list"),
        ({"alpha": {"low": "0.1", "high": 0.2}}, "low must be a number"),
        ({"fourier_order": {"low": 2.5, "high": 5}}, "low must be an integer"),
        ({"alpha": {"low": 0.0, "high": 0.2, "log": True}}, "log range needs low > 0"),
        ({"alpha": {"low": 0.0, "high": 0.2}}, "outside its domain"),
        ({"lambda_w": {"low": 0.5, "high": 1.5}}, "outside its domain"),
        ({"alpha": {"low": 0.1, "high": 0.2, "lg": True}}, "unknown key 'lg'"),
        ({"selection": {"choices": ["greedy"]}}, "unknown selection"),
        ({"selection": {"low": 1, "high": 2}}, "is a choice"),
        ({"alpha": 0.1}, "must be a table"),
        ({}, "empty"),
    ],
)
def test_space_rejects(data, words):
    with pytest.raises(SpaceError, match=words):
        parse_space(data, RunConfig(), "space.toml")


@pytest.mark.parametrize(
    "text",
    [
        "[alpah]\nlow = 0.1\nhigh = 0.2\n",  # unknown name
        "[alpha]\nlow = 0.3\nhigh = 0.1\n",  # empty range
        '[ppo_epochs]\nlow = "two"\nhigh = 4\n',  # wrong type
        "[alpha\nlow = 1\n",  # not TOML
    ],
)
def test_bad_space_file_exits_2_and_writes_nothing(tmp_path, capsys, text):
    space = tmp_path / "space.toml"
    space.write_text(text)
    out = tmp_path / "tune"
    code, stdout, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "1", "--space", str(space), "--out", str(out)
    )
    assert code == 2
    assert stderr.startswith("airsled: error:") and stderr.count("\n") == 1, stderr
    assert "space.toml" in stderr and "Traceback" not in stderr
    assert not out.exists()


def test_unreachable_storage_names_the_url_without_its_password(tmp_path, capsys):
    out = tmp_path / "tune"
    url = "postgresql://tuner:s3cret-pw@127.0.0.1:1/airsled"
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "1", "--storage", url, "--out", str(out)
    )
    assert code == 2 and stderr.count("\n") == 1, stderr
    assert "postgresql://tuner:***@127.0.0.1:1/airsled" in stderr
    assert "s3cret" not in stderr
    assert not out.exists()


def test_other_bad_flags(tmp_path, capsys):
    out = tmp_path / "tune"
    for args, words in (
        (["--trials", "1", "--objective", "best"], "unknown objective"),
        (["--trials", "1", "--heldout-seeds", "1-3"], "also search seeds"),
        ([], "--trials N and/or --timeout"),
        (["--trials", "1", "--pruner", "hyperband"], "unknown --pruner"),
        (["--trials", "0"], "only reports an existing study"),
        (["--trials", "1", "--heartbeat", "30", "--grace", "10"], "--heartbeat < --grace"),
        (["--trials", "1", "--validation-seeds", "1-30"], "are also --seeds"),
        (["--trials", "1", "--validation-seeds", "105"], "are also --heldout-seeds"),
        (["--trials", "1", "--validation-seeds", "x"], "seed"),
        (["--trials", "1", "--validate", "-1"], "--validate must be >= 0"),
        (["--trials", "1", "--sampler-seed", "-1"], "--sampler-seed must be in"),
        (["--trials", "1", "--sampler-seed", str(2**32)], "--sampler-seed must be in"),
    ):
        code, _, stderr = run_cli(capsys, "tune", *SMALL, *args, "--out", str(out))
        assert code == 2 and words in stderr and stderr.count("\n") == 1, (args, stderr)
        assert not out.exists()
    train_dir = tmp_path / "a-run"
    train_dir.mkdir()
    code, _, stderr = run_cli(capsys, "tune", *SMALL, "--trials", "1", "--out", str(train_dir))
    assert code == 2 and "not an airsled tune directory" in stderr


def test_missing_optuna_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)
    code, _, stderr = run_cli(capsys, "tune", *SMALL, "--trials", "1", "--out", str(tmp_path / "t"))
    assert code == 2 and "pip install 'airsled[tune]'" in stderr and stderr.count("\n") == 1


# ----------------------------------------------------------------------------- a short study
def test_short_study_writes_a_best_config_that_train_runs_and_continues(tmp_path, capsys):
    out = tmp_path / "tune"
    code, stdout, stderr = run_cli(
        capsys,
        "tune",
        *SMALL,
        "--trials",
        "3",
        "--jobs",
        "2",
        "--heldout-seeds",
        "100-101",
        "--out",
        str(out),
    )
    assert code == 0, stderr
    for name in (
        "best.toml",
        "TUNING.md",
        "trials.csv",
        "study.journal",
        "figures/history.png",
        "heldout/tuned/metrics.json",
        "heldout/paper/metrics.json",
    ):
        assert (out / name).exists(), name
    text = (out / "TUNING.md").read_text()
    assert "Held-out evaluation" in text and "Held-out seeds: 100,101" in text
    # chosen among the best trials and the paper's settings on the validation seeds
    assert "## How it was chosen" in text and "Validation seeds: 200-219" in text
    assert "(paper's settings)" in text and "**chosen**" in text
    assert "| A2C |" in text
    study = load(out)
    assert len(study.trials) == 3
    assert study.trials[0].user_attrs.get("baseline") is True  # the paper's settings first
    assert study.trials[0].params["alpha"] == 0.01
    # piped stderr: one plain line per trial, no control characters
    assert stderr.count("trial ") >= 3 and "\x1b" not in stderr

    best = (out / "best.toml").read_text()
    assert best.startswith("# The best configuration") and "airsled tune" in best
    run = tmp_path / "retrain"
    code, stdout, stderr = run_cli(
        capsys, "train", "--config", str(out / "best.toml"), "--out", str(run)
    )
    assert code == 0, stderr
    from airsled.config import load_config

    config = load_config(run / "config.toml")
    assert config.seeds == (100, 101)
    import json

    chosen = json.loads((out / "heldout.json").read_text())["selection"]["trial"]
    assert config.agent.alpha == pytest.approx(study.trials[chosen].params["alpha"])
    assert f"(trial {chosen} of 3)" in best

    # the same --out and study name continue the study
    code, stdout, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "2", "--no-report", "--out", str(out)
    )
    assert code == 0, stderr
    study = load(out)
    assert len(study.trials) == 5
    assert sorted(t.number for t in study.trials) == list(range(5))
    # ... but not with other settings
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "1", "--objective", "auc", "--out", str(out)
    )
    assert code == 2 and "objective" in stderr and stderr.count("\n") == 1
    assert len(load(out).trials) == 5
    # a report-only rerun names the command that ran the trials, and itself as the reporter
    code, _, stderr = run_cli(
        capsys, "tune", *SMALL, "--trials", "0", "--heldout-seeds", "100-101", "--out", str(out)
    )
    assert code == 0, stderr
    assert len(load(out).trials) == 5
    best = (out / "best.toml").read_text()
    assert "--trials 2" in best.splitlines()[1] and "--trials 0" not in best
    written = (out / "TUNING.md").read_text().splitlines()[2]
    assert "(this report by `airsled tune " in written
    at = written.index
    assert at("--trials 2") < at("this report by") < at("--trials 0")


# ----------------------------------------------------------------------------- selection
def _study_with(values: dict[float, float]):
    """An in-memory study of A2C trials, one per α, each with the given in-search value; the
    trial of α = 0.01 (the paper's) is marked as the baseline."""
    from optuna.distributions import FloatDistribution
    from optuna.trial import create_trial

    from airsled.tune.study import TuneStudy

    base = RunConfig(algos=("a2c",), variants=("base",), seeds=(0, 1))
    study = optuna.create_study(direction="maximize")
    for alpha, value in values.items():
        study.add_trial(
            create_trial(
                params={"alpha": alpha},
                distributions={"alpha": FloatDistribution(1e-4, 0.1, log=True)},
                value=value,
                user_attrs={"baseline": True} if alpha == 0.01 else {},
            )
        )
    space = parse_space({"alpha": {"low": 1e-4, "high": 0.1, "log": True}}, base, "test")
    return TuneStudy(study, base, space, obj.Settings(), "memory", created=True)


def test_selection_re_scores_the_best_trials_and_the_paper_on_validation_seeds(monkeypatch):
    from airsled.tune import select as sel

    ts = _study_with({0.05: -1.0, 0.02: -2.0, 0.001: -3.0, 0.01: -9.0})
    seen = []

    def fake(config, settings, *a, **k):  # validation: the smaller α, the better
        seen.append((config.agent.alpha, config.seeds))
        return obj.TrialResult(-config.agent.alpha, {}, {}, 0)

    monkeypatch.setattr(obj, "evaluate", fake)
    s = sel.select(ts, 2, (200, 201), jobs=2)
    # the 2 best in search (α 0.05, 0.02) and the paper's (0.01, last in search) compete
    assert sorted(a for a, _ in seen) == [0.01, 0.02, 0.05]
    assert {seeds for _, seeds in seen} == {(200, 201)}
    assert [c.number for c in s.candidates] == [0, 1, 3] and s.candidates[2].baseline
    assert s.trial.params["alpha"] == 0.01 and s.chosen.validation_value == -0.01
    assert s.to_dict()["validation_seeds"] == [200, 201]
    # without validation: the in-search best, nothing retrained
    seen.clear()
    s = sel.select(ts, 0, (200, 201), jobs=1)
    assert s.trial.params["alpha"] == 0.05 and not s.validated and seen == []


def test_a_candidate_that_diverges_on_validation_is_never_chosen(monkeypatch):
    from airsled.tune import select as sel

    ts = _study_with({0.05: -1.0, 0.01: -2.0})

    def fake(config, settings, *a, **k):
        if config.agent.alpha == 0.05:
            raise obj.Diverged(3, "a2c-base-seed200: ZeroDivisionError")
        return obj.TrialResult(-50.0, {}, {}, 0)

    monkeypatch.setattr(obj, "evaluate", fake)
    s = sel.select(ts, 1, (200,), jobs=1)
    assert s.trial.params["alpha"] == 0.01
    assert s.candidates[0].validation_value == float("-inf")


# ----------------------------------------------------------------------------- objectives
def test_objective_values():
    returns = np.array([[-10.0, -5.0, -4.0], [-12.0, -3.0, -8.0], [-11.0, -6.0, -2.0]])
    # max-avg: the best test episode of the seed-aggregated curve
    assert obj.variant_value("max-avg", "median", returns) == -4.0
    assert obj.variant_value("max-avg", "mean", returns) == pytest.approx(-14.0 / 3)
    assert obj.variant_value("auc", "median", returns) == pytest.approx(np.median(returns.mean(1)))
    # final = last FINAL_K (5) tests, here all three
    assert obj.variant_value("final", "min", returns) == pytest.approx(-23.0 / 3)
    control = np.array([-6.0, -5.5, -9.0])
    assert obj.variant_value("control", "median", returns, control) == -6.0


def test_evaluate_reports_and_prunes():
    config = RunConfig(seeds=(0, 1), scheme=SchemeParams(n_episodes=41))
    seen: list[tuple[int, float]] = []

    def report(step: int, value: float) -> bool:
        seen.append((step, value))
        return False

    result = obj.evaluate(config, obj.Settings(objective="max-avg"), report)
    assert [s for s, _ in seen] == [4, 9]  # tests 0..10; every 5th but the last
    assert seen[1][1] >= seen[0][1]  # the best so far can only grow
    assert set(result.variants) == {"a2c/base"} and len(result.seeds["a2c/base"]) == 2

    with pytest.raises(obj.Pruned) as info:
        obj.evaluate(config, obj.Settings(objective="control"), lambda s, v: True)
    assert info.value.step == 4


# ----------------------------------------------------------------------------- a dead worker
def _worker(out: Path, trials: int) -> subprocess.Popen:
    args = [
        sys.executable,
        "-c",
        "from airsled.cli import main; main()",
        "tune",
        "--algo",
        "ppo",
        "--variant",
        "er",
        "--seeds",
        "0-5",
        "--episodes",
        "61",
        "--trials",
        str(trials),
        "--jobs",
        "1",
        "--no-report",
        "--pruner",
        "none",
        "--out",
        str(out),
    ]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_running(load_study, proc: subprocess.Popen, timeout: float = 240.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            pytest.fail(f"worker exited early: {proc.stderr.read()}")
        try:
            running = [t for t in load_study().trials if t.state.name == "RUNNING"]
        except Exception:  # the study does not exist yet
            running = []
        # a trial's worker is recorded just after it starts: only then can a kill be traced
        running = [t for t in running if t.user_attrs.get("worker")]
        if running:
            return running
        time.sleep(0.05)
    pytest.fail("no trial started")


def test_killed_local_worker_trial_is_failed_and_retried(tmp_path):
    for attempt in range(3):  # a kill that lands just as a trial ends leaves nothing running
        out = tmp_path / f"tune-{attempt}"
        proc = _worker(out, trials=5)
        try:
            running = _wait_running(lambda out=out: load(out), proc)
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            proc.kill()
            proc.wait()
        killed = {t.number for t in load(out).trials if t.state.name == "RUNNING"}
        if killed:
            break
    assert killed, "the killed worker had no running trial, three times"
    assert {t.number for t in running} <= killed | {
        t.number for t in load(out).trials if t.state.name == "COMPLETE"
    }
    before = len(load(out).trials)
    proc = _worker(out, trials=len(killed))
    _, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    study = load(out)
    by_number = {t.number: t for t in study.trials}
    for n in killed:
        assert by_number[n].state.name == "FAIL"
    retried = [t for t in study.trials if t.system_attrs.get("failed_trial") in killed]
    assert len(retried) == len(killed)
    assert all(t.state.name == "COMPLETE" for t in retried)
    assert len(study.trials) == before + len(killed)


# a worker that Optuna has just given a trial (RUNNING), killed before it wrote anything else
_KILLED_AS_ITS_TRIAL_STARTS = """
import os, signal, sys
from pathlib import Path
import optuna
from airsled.tune.storage import open_storage
study = optuna.load_study(study_name="airsled", storage=open_storage(None, Path(sys.argv[1])))
study.ask()
os.kill(os.getpid(), signal.SIGKILL)
"""


def _killed_as_its_trial_starts(out: Path) -> int:
    """Leave a RUNNING trial of a worker killed the moment it started it; its number."""
    done = subprocess.run([sys.executable, "-c", _KILLED_AS_ITS_TRIAL_STARTS, str(out)])
    assert done.returncode == -signal.SIGKILL
    (running,) = [t for t in load(out).trials if t.state.name == "RUNNING"]
    assert "worker" not in running.user_attrs  # nothing but the record that started it
    return running.number


def _failed_and_retried(out: Path, number: int) -> None:
    study = load(out)
    assert study.trials[number].state.name == "FAIL"
    retried = [t for t in study.trials if t.system_attrs.get("failed_trial") == number]
    assert len(retried) == 1 and retried[0].state.name == "COMPLETE"


def test_a_worker_killed_as_its_trial_starts_has_it_failed_and_retried(tmp_path, capsys):
    """The record that starts a trial names its worker: a worker killed before it wrote anything
    else about the trial still has it failed and retried."""
    out = tmp_path / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    assert code == 0, stderr
    number = _killed_as_its_trial_starts(out)
    code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    assert code == 0, stderr
    _failed_and_retried(out, number)


def _process_with_pid(pid: int) -> subprocess.Popen | None:
    """A sleeping process that the system gave ``pid`` (as it does once its PIDs wrap round),
    or None where the next PID cannot be chosen (not root, or other processes took it)."""
    last = Path("/proc/sys/kernel/ns_last_pid")
    for _ in range(50):
        try:
            last.write_text(str(pid - 1))
        except OSError:
            return None
        proc = subprocess.Popen(["sleep", "600"])
        if proc.pid == pid:
            return proc
        proc.kill()
        proc.wait()
    return None


def test_a_dead_workers_pid_given_to_another_process_does_not_keep_its_trial(tmp_path, capsys):
    """A PID is only the worker while the process with it started when the worker did: on a
    busy machine the system soon gives a dead worker's PID to another process."""
    out = tmp_path / "tune"
    args = ["tune", *SMALL, "--jobs", "1", "--no-report", "--out", str(out)]
    code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    assert code == 0, stderr
    number = _killed_as_its_trial_starts(out)
    from airsled.tune.storage import open_storage, trial_worker

    storage = open_storage(None, out)
    dead = optuna.load_study(study_name="airsled", storage=storage).trials[number]
    _, pid, _ = trial_worker(dead, storage)
    other = _process_with_pid(pid)
    if other is None:
        pytest.skip(f"cannot have the system give PID {pid} to another process here")
    try:
        code, _, stderr = run_cli(capsys, *args, "--trials", "1")
    finally:
        other.kill()
        other.wait()
    assert code == 0, stderr
    _failed_and_retried(out, number)


@pytest.mark.parametrize("model", ["ideal", "realistic"])
def test_shipped_tuned_configs_train(tmp_path, capsys, model):
    from airsled.config import load_config

    path = Path(__file__).parents[1] / "configs" / f"tuned-{model}.toml"
    assert "airsled tune" in path.read_text().split("airsled_version")[0]  # the command
    config = load_config(path)
    assert config.rig.model == model and config.seeds == tuple(range(100, 110))
    assert config.scheme.n_episodes == 101
    out = tmp_path / "run"
    code, _, stderr = run_cli(
        capsys,
        "train",
        "--config",
        str(path),
        "--episodes",
        "5",
        "--seeds",
        "100",
        "--out",
        str(out),
    )
    assert code == 0, stderr


def test_summary_ships_the_study_chosen_by_its_validation_value(tmp_path):
    import json

    from airsled.tune import summary

    def study_dir(name, search_best, validation):
        d = tmp_path / "ideal" / name
        d.mkdir(parents=True)
        stats = {
            "max_avg_reward": -5.0, "max_avg_reward_ci": [-6.0, -4.0], "control_median": -6.0,
            "control_median_ci": [-7.0, -5.5], "control_best": -5.3,
        }  # fmt: skip
        key = name.replace("-", "/")
        sel = {"trial": 4, "validation_seeds": [200, 201],
               "candidates": [{"number": 4, "search_value": search_best,
                               "validation_value": validation, "baseline": False}]}  # fmt: skip
        doc = {"tuned": {key: stats}, "paper": {key: stats}, "ceiling": -5.16, "selection": sel}
        (d / "heldout.json").write_text(json.dumps(doc))
        (d / "trials.csv").write_text(f"number,state,value\n4,COMPLETE,{search_best}\n")
        (d / "best.toml").write_text(f"# {name}\n")

    study_dir("a2c-base", search_best=-1.0, validation=-9.0)  # best in search, worse after
    study_dir("ppo-er", search_best=-3.0, validation=-4.0)
    out = tmp_path / "tuned.toml"
    summary.main([str(tmp_path / "ideal"), "--config-out", str(out)])
    text = out.read_text()
    assert "ppo/er's chose" in text and "best validation value (-4.00)" in text
    assert text.endswith("# ppo-er\n")


def test_the_median_pruner_reads_the_study_once_a_trial_and_decides_as_optunas():
    import optuna

    from airsled.tune.pruners import SnapshotMedianPruner

    rng = np.random.default_rng(0)
    study = optuna.create_study(direction="maximize")
    for _ in range(12):  # finished trials with noisy learning curves
        t = study.ask()
        for step in range(10):
            t.report(float(rng.normal(step, 3.0)), step)
        study.tell(t, float(rng.normal(10, 3.0)))
    ours = SnapshotMedianPruner(n_startup_trials=5, n_warmup_steps=5)
    theirs = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=5)
    decisions = []
    for _ in range(6):  # running trials, reporting at every step
        t = study.ask()
        for step in range(10):
            t.report(float(rng.normal(step, 3.0)), step)
            frozen = study._storage.get_trial(t._trial_id)
            decisions.append((ours.prune(study, frozen), theirs.prune(study, frozen)))
        study.tell(t, 0.0)
    assert all(a == b for a, b in decisions)
    assert any(a for a, _ in decisions) and not all(a for a, _ in decisions)  # both kinds
    assert ours.reads == 6  # once per trial, not once per report (60)
