"""The live view of a rig run (``airsled train --rig ... --live``): what it draws, the snapshots
the loop publishes, and the whole thing under tmux against the virtual rig (Ctrl-C included)."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from rich.console import Console

from airsled.hardware.live import (
    Display,
    GridTracker,
    LiveRig,
    LiveView,
    RunSnapshot,
    StepSnapshot,
    sparkline,
    track_bar,
)
from airsled.hardware.timing import StepTiming, TimingLog
from airsled.params import RigProfile, SchemeParams
from clitools import cli_argv

SRC = Path(__file__).resolve().parents[1] / "src"


def test_sparkline_scales_between_min_and_max() -> None:
    assert sparkline([-100.0, -50.0, 0.0]) == "▁▅█"
    assert sparkline([3.0, 3.0]) == "▅▅"
    assert sparkline([]) == ""
    assert len(sparkline([float(i) for i in range(100)], width=10)) == 10


def test_track_bar_places_sled_target_and_safety_zones() -> None:
    text = track_bar(0.9, 1.2, 0.6, 0.1, width=60).plain
    cells = text[2 : 2 + 60]
    assert cells.index("│") == 30  # the target, x* = 0.6 of 1.2 m
    assert cells.index("█") == 45  # the sled at 0.9 m
    assert cells[:5] == "▒" * 5 and cells[-5:] == "▒" * 5  # 0.1 m of 1.2 m at each end
    assert "▒" not in cells[5:-5]


def _step(**kw) -> StepSnapshot:
    base = dict(
        steps=123, x=0.45, v=-0.1, motor=60, period=0.0501, jitter=1e-4, first=False,
        overruns=2, missing=1, failsafe=False, failsafe_trips=0, rx_errors=0, readings_lost=3,
    )  # fmt: skip
    base.update(kw)
    return StepSnapshot(**base)


def test_render_shows_episode_kind_half_motor_returns_timing_and_device() -> None:
    console = Console(record=True, width=120, force_terminal=False)
    view = Display(console, profile=RigProfile(), scheme=SchemeParams(), device="/dev/pts/9")
    for j in (1e-4, 3e-4, 5e-4):
        view.publish_step(_step(jitter=j))
    view.publish_step(_step(jitter=9.0, first=True))  # a session's first step: no jitter
    view.publish_run(
        RunSnapshot(
            run="ppo-er-seed0",
            run_index=0,
            n_runs=2,
            episode=5,
            n_episodes=101,
            kind="explore",
            half="high",
            n_steps=200,
            steps_at_start=100,
            tests=(-80.0, -40.0, -60.0),
            episodes_done=5,
            last_return=-60.0,
            last_kind="test",
        )  # fmt: skip
    )
    console.print(view.render())
    out = console.export_text()
    for part in (
        "ppo-er-seed0",
        "(1 of 2)",
        "episode 5/101",
        "explore (the high half)",
        "step 23/200",
        "x  0.450 m",
        " 60",
        "last   -60.00",
        "best   -40.00",
        "over-runs 2",
        "missing readings 1",
        "|jitter| p99  0.50 ms",
        "/dev/pts/9",
        "failsafe off",
        "readings lost 3",
        "Ctrl-C",
    ):
        assert part in out, part


class FakeRig:
    """A rig with the SerialRig attributes LiveRig reads."""

    def __init__(self) -> None:
        self.profile = RigProfile()
        self.period = 0.05
        self.timing = TimingLog(0.05)
        self.link = SimpleNamespace(
            status=SimpleNamespace(failsafe=True, failsafe_trips=4, rx_errors=1),
            readings_lost=7,
        )
        self.n = 0
        self.rearmed = False

    def step(self, action: int) -> tuple[float, float]:
        self.timing.append(
            StepTiming(
                step=self.n,
                t=0.05 * self.n,
                period=0.06 if self.n == 2 else 0.05,
                jitter=0.01 if self.n == 2 else 0.0,
                overrun=self.n == 2,
                compute=1e-4,
                send=1e-5,
                wait=0.04,
                motor=10 * action,
                readings=2,
                valid=2,
                missing=False,
                seq=self.n,
                device_time_us=0,
                failsafe_trips=4,
            )  # fmt: skip
        )
        self.n += 1
        return 0.1 * self.n, 0.0

    def rearm(self) -> None:
        self.rearmed = True


def test_live_rig_publishes_a_snapshot_per_step_and_forwards_the_rest() -> None:
    view = Display(Console(file=io.StringIO()), profile=RigProfile(), scheme=SchemeParams())
    inner = FakeRig()
    rig = LiveRig(inner, view)
    for a in (3, 5, 7):
        assert rig.step(a) == pytest.approx((0.1 * (inner.n), 0.0))
    snap = view.step
    assert snap is not None and snap.steps == 3 and snap.motor == 70
    assert snap.overruns == 1 and snap.x == pytest.approx(0.3)
    assert list(view.abs_jitter) == pytest.approx([0.0, 0.01])  # step 0 (from opening) left out
    assert snap.failsafe is True and snap.failsafe_trips == 4 and snap.readings_lost == 7
    rig.rearm()
    assert inner.rearmed and rig.timing is inner.timing and rig.profile is inner.profile


def test_live_view_process_draws_the_snapshots_it_is_sent() -> None:
    view = LiveView(profile=RigProfile(), scheme=SchemeParams(), refresh_hz=20.0, sink="devnull")
    with view:
        for i in range(60):
            view.publish_step(_step(steps=i, first=i == 0))
            time.sleep(0.02)
        view.publish_run(
            RunSnapshot(
                run="a2c-base-seed0",
                run_index=0,
                n_runs=1,
                episode=1,
                n_episodes=5,
                kind="explore",
                half="low",
                n_steps=10,
                steps_at_start=0,
            )  # fmt: skip
        )
        time.sleep(0.5)
    assert view.sent == 62 and view.dropped == 0  # the configuration, 60 steps, 1 run
    assert view.frames >= 2  # 20 a second once the process runs (it starts in ~0.3 s)
    view.publish_step(_step())  # after the view closed: ignored, never raises


def test_grid_tracker_follows_episodes_and_runs() -> None:
    from airsled.experiments.runner import RunSpec

    scheme = SchemeParams(n_episodes=5)
    view = Display(Console(file=io.StringIO()), profile=RigProfile(), scheme=scheme)
    specs = [RunSpec("a2c", "er", 0), RunSpec("a2c", "er", 1)]
    tracker = GridTracker(view, specs, scheme, LiveRig(FakeRig(), view))
    assert view.run.episode == 0 and view.run.kind == "test"
    rec = SimpleNamespace(episode=0, kind="test", ret=-12.0, safety_overrides=0)
    tracker.on_episode(specs[0], rec)
    assert view.run.episode == 1 and view.run.kind == "explore" and view.run.half == "low"
    assert view.run.tests == (-12.0,)
    tracker.on_episode(
        specs[0], SimpleNamespace(episode=4, kind="test", ret=-3.0, safety_overrides=0)
    )
    assert view.run.run == "a2c-er-seed1" and view.run.episode == 0 and view.run.tests == ()
    tracker.on_episode(
        specs[1], SimpleNamespace(episode=4, kind="test", ret=-1.0, safety_overrides=0)
    )
    assert view.run.finished


# ------------------------------------------------------------------------------ end to end
SMALL = "[scheme]\nn_episodes = 21\ntrain_steps = 100\nexplore_steps = 50\n"


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


@pytest.fixture
def virtual_rig():
    if sys.platform != "linux":
        pytest.skip("the virtual rig needs a Linux pty")
    proc = subprocess.Popen(
        cli_argv("virtual-rig", "--speed", "2", "--seed", "1", "--duration", "240"),
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=_env(),
    )
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), path
    yield path
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()


def test_live_without_a_rig_is_bad_input(tmp_path, capsys) -> None:
    from airsled.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["train", "--live", "--episodes", "3", "--out", str(tmp_path / "run")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--live" in err and "--rig" in err
    assert not (tmp_path / "run").exists()


def test_live_without_a_terminal_says_so_and_runs_without_it(tmp_path, virtual_rig) -> None:
    (tmp_path / "small.toml").write_text(
        "[scheme]\nn_episodes = 3\ntrain_steps = 40\nexplore_steps = 20\n"
    )
    proc = subprocess.run(
        cli_argv(
            "train",
            "--config",
            str(tmp_path / "small.toml"),
            "--algo",
            "a2c",
            "--variant",
            "base",
            "--seeds",
            "0",
            "--rig",
            f"serial:{virtual_rig}?max_missing_steps=20",
            "--out",
            str(tmp_path / "run"),
            "--live",
        ),  # fmt: skip
        capture_output=True,
        text=True,
        timeout=180,
        env=_env(),
    )
    assert proc.returncode == 0, proc.stderr
    assert "--live needs a terminal" in proc.stderr
    assert "\x1b" not in proc.stderr + proc.stdout  # piped: no control characters
    assert (tmp_path / "run" / "episodes.parquet").exists()


class Tmux:
    """A tmux server of this test only (its own socket), for one pane of 120x32."""

    def __init__(self, tmp_path: Path) -> None:
        self.socket = f"airsled-test-{os.getpid()}-{time.monotonic_ns()}"

    def __call__(self, *args: str) -> str:
        out = subprocess.run(
            ["tmux", "-L", self.socket, *args], capture_output=True, text=True, timeout=20
        )
        return out.stdout

    def screen(self) -> str:
        return self("capture-pane", "-p", "-t", "live")

    def wait_for(self, needle: str, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            screen = self.screen()
            if needle in screen:
                return screen
            time.sleep(0.25)
        raise AssertionError(f"{needle!r} not on the screen after {timeout} s:\n{self.screen()}")

    def close(self) -> None:
        self("kill-server")


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt install tmux)")
def test_live_view_under_tmux_against_the_virtual_rig_and_ctrl_c(tmp_path, virtual_rig) -> None:
    (tmp_path / "small.toml").write_text(SMALL)
    out = tmp_path / "run"
    command = " ".join(
        cli_argv(
            "train",
            "--config",
            str(tmp_path / "small.toml"),
            "--algo",
            "ppo",
            "--variant",
            "er",
            "--seeds",
            "0",
            "--rig",
            f"serial:{virtual_rig}?max_missing_steps=20",
            "--out",
            str(out),
            "--live",
        )  # fmt: skip
    ).replace("from airsled.cli import main; main()", "'from airsled.cli import main; main()'")
    tmux = Tmux(tmp_path)
    try:
        tmux(
            "new-session", "-d", "-s", "live", "-x", "120", "-y", "32", "-e",
            f"PYTHONPATH={_env()['PYTHONPATH']}", f"{command}; echo EXIT=$?; sleep 60",
        )  # fmt: skip
        screen = tmux.wait_for("explore (the", timeout=120)  # episode 1 is an exploration one
        for part in ("airsled train", "ppo-er-seed0", "episode", "track", "▒", "│", "█", "motor",
                     "tests", "last", "best", "loop", "|jitter| p99", "over-runs", "device",
                     "failsafe", "Ctrl-C"):  # fmt: skip
            assert part in screen, (part, screen)
        # the view refreshes: the step counter moves
        first = [ln for ln in screen.splitlines() if "steps" in ln]
        time.sleep(1.5)
        assert [ln for ln in tmux.screen().splitlines() if "steps" in ln] != first

        tmux("send-keys", "-t", "live", "C-c")
        screen = tmux.wait_for("EXIT=", timeout=60)
        assert "EXIT=3" in screen, screen
        joined = "".join(screen.split())  # tmux wraps long lines anywhere, mid-word too
        assert "Motorsetsafe" in joined and "Resumewith:airsledtrain--resume" in joined, screen
        assert (out / "checkpoints" / "ppo-er-seed0.ckpt").exists()
    finally:
        tmux.close()
