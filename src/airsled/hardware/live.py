"""The live view of a rig run (``airsled train --rig serial:PORT --live``; issue #12).

A full-terminal rich display, refreshed a few times a second, of what the sled and the learner
are doing: the track with the sled, the target and the safety zones; the run, the episode, its
kind and exploration half; the motor value; the last and best test returns with a sparkline of
the learning curve; the loop's period, jitter, over-runs and missing readings; the device's
status.

The 20 Hz loop never waits for the display. :class:`LiveRig` wraps the rig: after each step it
builds a small immutable :class:`StepSnapshot` and swaps it into :attr:`LiveView.step`, a plain
attribute assignment (atomic under the GIL); at the end of each episode the grid's callback
swaps in a :class:`RunSnapshot`. The display thread only reads those two references, and draws
while the loop sleeps toward its next deadline (woken as a step begins, so never during the
learner's compute between steps); the loop takes no lock and does no formatting. While the view is
shown, the interpreter's thread switch interval is lowered (:data:`SWITCH_INTERVAL`), so that a
frame being drawn delays the loop's wake-up by at most that much.
"""

from __future__ import annotations

import collections
import math
import sys
import threading
import time
import types
from dataclasses import dataclass, field
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

__all__ = [
    "GridTracker",
    "LiveRig",
    "LiveView",
    "RunSnapshot",
    "StepSnapshot",
    "sparkline",
    "track_bar",
]

REFRESH_HZ = 4.0
"""Frames per second of the view."""

SWITCH_INTERVAL = 0.0005
"""The thread switch interval (s) while the view is shown (Python's default: 0.005)."""

JITTER_WINDOW = 400
"""Steps over which the view's |jitter| percentiles are taken (20 s at 20 Hz)."""

_SPARK = "▁▂▃▄▅▆▇█"


@dataclass(frozen=True, slots=True)
class StepSnapshot:
    """What the loop publishes after each step (built in the loop thread, never mutated)."""

    steps: int
    x: float
    v: float
    motor: int
    period: float
    jitter: float
    overruns: int
    missing: int
    recent_abs_jitter: tuple[float, ...]
    failsafe: bool | None
    failsafe_trips: int
    rx_errors: int
    readings_lost: int
    wall: float


@dataclass(frozen=True, slots=True)
class RunSnapshot:
    """What the grid publishes after each episode."""

    run: str
    run_index: int
    n_runs: int
    episode: int
    """The episode now running (the one after the last completed)."""
    n_episodes: int
    kind: str
    half: str
    """The exploration half of an exploration episode ("low", "high"), else ""."""
    n_steps: int
    steps_at_start: int
    """The rig's step count when this episode began."""
    tests: tuple[float, ...] = ()
    """The test returns of the run so far."""
    episodes_done: int = 0
    """Episodes completed in this session, all runs together."""
    last_return: float | None = None
    last_kind: str = ""
    overrides: int = 0
    """Safety overrides in the last exploration episode."""
    finished: bool = False


def sparkline(values: tuple[float, ...] | list[float], width: int = 32) -> str:
    """The last ``width`` values as block characters, scaled between their min and max."""
    vals = [v for v in values if math.isfinite(v)][-width:]
    if not vals:
        return ""
    lo, hi = min(vals), max(vals)
    span = hi - lo
    if span <= 0:
        return _SPARK[len(_SPARK) // 2] * len(vals)
    return "".join(_SPARK[min(int((v - lo) / span * len(_SPARK)), len(_SPARK) - 1)] for v in vals)


def track_bar(x: float, track_length: float, target: float, safety: float, width: int = 60) -> Text:
    """The track as one line: safety zones (red ▒), the target (green │), the sled (yellow █)."""
    width = max(width, 10)
    cells = ["─"] * width
    styles = ["grey50"] * width

    def cell(pos: float) -> int:
        return min(max(int(pos / track_length * width), 0), width - 1)

    for i in range(width):
        centre = (i + 0.5) / width * track_length
        if centre < safety or centre > track_length - safety:
            cells[i], styles[i] = "▒", "red"
    t = cell(target)
    cells[t], styles[t] = "│", "bold green"
    s = cell(x) if math.isfinite(x) else None
    if s is not None:
        cells[s], styles[s] = "█", "bold yellow"
    text = Text("0 ")
    for ch, st in zip(cells, styles, strict=True):
        text.append(ch, style=st)
    text.append(f" {track_length:g} m")
    return text


class LiveView:
    """The display: a daemon thread drawing the latest snapshots with rich's Live (alternate
    screen). Use as a context manager around the grid's execution."""

    def __init__(
        self,
        console: Console,
        *,
        profile: Any,
        scheme: Any,
        title: str = "airsled train",
        device: str = "",
        refresh_hz: float = REFRESH_HZ,
    ) -> None:
        self.console = console
        self.profile = profile
        self.scheme = scheme
        self.title = title
        self.device = device
        self.refresh_hz = refresh_hz
        self.step: StepSnapshot | None = None
        self.run: RunSnapshot | None = None
        self.frames = 0
        self._stepped = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._switch: float | None = None
        self._live: Live | None = None
        self.best_test: float | None = None

    # -- publishing (the loop's thread) --------------------------------------------------
    def publish_step(self, snap: StepSnapshot) -> None:
        self.step = snap

    def loop_idle(self) -> None:
        """The loop is about to sleep toward its next deadline: a good moment to draw."""
        self._stepped.set()

    def publish_run(self, snap: RunSnapshot) -> None:
        self.run = snap

    # -- the display thread ----------------------------------------------------------------
    def __enter__(self) -> LiveView:
        self._live = Live(
            self.render(),
            console=self.console,
            screen=True,
            auto_refresh=False,
            redirect_stdout=False,
            redirect_stderr=False,
            transient=True,
        )
        self._live.start()
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch, SWITCH_INTERVAL))
        self._thread = threading.Thread(target=self._draw_loop, name="airsled-live", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._stepped.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._live is not None:
            self._live.stop()
        if self._switch is not None:
            sys.setswitchinterval(self._switch)

    def _draw_loop(self) -> None:
        period = 1.0 / self.refresh_hz
        next_frame = time.perf_counter()
        while not self._stop.is_set():
            # Draw when the loop enters a step: it then sleeps most of a period toward the
            # step's deadline, so the frame is drawn while the loop has nothing to do (never
            # during the learner's compute between steps). Without steps (opening, a
            # checkpoint), draw on the clock.
            self._stepped.wait(timeout=period)
            self._stepped.clear()
            now = time.perf_counter()
            if now < next_frame or self._stop.is_set():
                continue
            next_frame = now + period
            try:
                self._live.update(self.render(), refresh=True)  # type: ignore[union-attr]
                self.frames += 1
            except Exception:  # a display problem must never stop the run
                pass

    # -- drawing -----------------------------------------------------------------------------
    def render(self) -> Panel:
        s, r = self.step, self.run
        p = self.profile
        width = max(min(self.console.width - 16, 100), 20)
        grid = Table.grid(padding=(0, 1))
        grid.add_column(style="bold", justify="right", no_wrap=True)
        grid.add_column()

        if r is not None:
            what = f"{r.kind} (the {r.half} half)" if r.kind == "explore" and r.half else r.kind
            stepno = 0 if s is None else max(s.steps - r.steps_at_start, 0)
            state = "finished" if r.finished else f"step {min(stepno, r.n_steps)}/{r.n_steps}"
            grid.add_row(
                "run",
                Text(f"{r.run}  ({r.run_index + 1} of {r.n_runs})", style="bold cyan"),
            )
            grid.add_row(
                "episode",
                Text(f"{r.episode}/{r.n_episodes}  {what}  ·  {state}", style="bold"),
            )
        else:
            grid.add_row("run", Text("starting …"))
        x = s.x if s is not None else math.nan
        grid.add_row("track", track_bar(x, p.track_length, p.target, self.scheme.safety_distance,
                                        width))  # fmt: skip
        if s is not None:
            grid.add_row(
                "sled",
                Text(f"x {s.x:6.3f} m   v {s.v:+6.3f} m/s   target {p.target:g} m"),
            )
            frac = s.motor / max(p.motor_max, 1)
            bar = "█" * int(round(frac * 20)) + "░" * (20 - int(round(frac * 20)))
            grid.add_row("motor", Text(f"{bar} {s.motor:3d}"))
        if r is not None and r.tests:
            best = max(r.tests)
            grid.add_row(
                "tests",
                Text(f"last {r.tests[-1]:8.2f}   best {best:8.2f}   ")
                + Text(sparkline(r.tests, 40), style="green"),
            )
        elif r is not None:
            grid.add_row("tests", Text("no test episode yet (episode 0, 4, 8, …)"))
        if r is not None and r.last_return is not None:
            extra = f"   safety overrides {r.overrides}" if r.last_kind == "explore" else ""
            grid.add_row("last", Text(f"{r.last_kind} return {r.last_return:8.2f}{extra}"))
        if s is not None:
            jit = sorted(s.recent_abs_jitter)
            p99 = jit[min(int(0.99 * len(jit)), len(jit) - 1)] if jit else math.nan
            jmax = jit[-1] if jit else math.nan
            bad = s.overruns > 0 or (math.isfinite(p99) and p99 > 2e-3)
            grid.add_row(
                "loop",
                Text(
                    f"period {1e3 * s.period:6.2f} ms   |jitter| p99 {1e3 * p99:5.2f} ms  "
                    f"max {1e3 * jmax:5.2f} ms (last {len(jit)} steps)   over-runs "
                    f"{s.overruns}   missing readings {s.missing}   steps {s.steps}",
                    style="bold red" if bad else "",
                ),
            )
            if s.failsafe is None:
                fs = "no status yet"
            else:
                fs = "FAILSAFE (motor held at 0)" if s.failsafe else "failsafe off"
            grid.add_row(
                "device",
                Text(
                    f"{self.device}   {fs}   trips {s.failsafe_trips}   rx errors "
                    f"{s.rx_errors}   readings lost {s.readings_lost}"
                ),
            )
        done = r.episodes_done if r is not None else 0
        footer = Text(
            f"episodes done this session: {done} · Ctrl-C stops safely: motor off, checkpoint, "
            "resume later",
            style="dim",
        )
        return Panel(Group(grid, Text(""), footer), title=self.title, border_style="blue")


@dataclass
class _Counters:
    steps: int = 0
    overruns: int = 0
    missing: int = 0
    last_step_at: float = field(default_factory=time.perf_counter)


class LiveRig:
    """A rig that publishes a :class:`StepSnapshot` to ``view`` after every step; everything
    else is the wrapped rig's (attributes are forwarded)."""

    def __init__(self, rig: Any, view: LiveView) -> None:
        self._rig = rig
        self._view = view
        self._c = _Counters()
        self._abs_jitter: collections.deque[float] = collections.deque(maxlen=JITTER_WINDOW)
        self._nominal = float(getattr(rig, "period", rig.profile.dt))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rig, name)

    def step(self, action: int) -> tuple[float, float]:
        self._view.loop_idle()  # an Event.set(): wakes the display thread, never waits
        x, v = self._rig.step(action)
        c = self._c
        now = time.perf_counter()
        c.steps += 1
        records = getattr(getattr(self._rig, "timing", None), "records", None)
        rec = records[-1] if records else None
        if rec is not None:
            period, jitter = rec.period, rec.jitter
            c.overruns += bool(rec.overrun)
            c.missing += bool(rec.missing)
            motor = rec.motor
            first = rec.step == 0
        else:  # a rig without step records: the view measures the period itself
            period = now - c.last_step_at
            jitter = period - self._nominal
            motor = int(self._rig.motor_value(action)) if hasattr(self._rig, "motor_value") else 0
            first = c.steps == 1
        c.last_step_at = now
        if not first and math.isfinite(jitter):
            self._abs_jitter.append(abs(jitter))
        link = getattr(self._rig, "link", None)
        status = getattr(link, "status", None)
        self._view.publish_step(
            StepSnapshot(
                steps=c.steps,
                x=float(x),
                v=float(v),
                motor=int(motor),
                period=period,
                jitter=jitter,
                overruns=c.overruns,
                missing=c.missing,
                recent_abs_jitter=tuple(self._abs_jitter),
                failsafe=None if status is None else status.failsafe,
                failsafe_trips=-1 if status is None else status.failsafe_trips,
                rx_errors=-1 if status is None else status.rx_errors,
                readings_lost=int(getattr(link, "readings_lost", 0)),
                wall=now,
            )
        )
        return x, v


def explore_half(scheme: Any, episode: int) -> str:
    """The exploration half of ``episode`` ("low"/"high"), as :meth:`Run.explore_half`."""
    from airsled.scheme import LOW, Run

    half = Run.explore_half(types.SimpleNamespace(scheme=scheme), episode)  # type: ignore[arg-type]
    return "low" if half == LOW else "high"


class GridTracker:
    """Turns the grid's per-episode callback into :class:`RunSnapshot` s for the view."""

    def __init__(
        self, view: LiveView, specs: list[Any], scheme: Any, rig: LiveRig, resume: bool = False
    ) -> None:
        self.view = view
        self.specs = specs
        self.scheme = scheme
        self.rig = rig
        self.tests: dict[str, list[float]] = {}
        self.done = 0
        if not resume:  # a resumed grid starts where its checkpoints say: shown after an episode
            self._publish(0, 0)

    def _snapshot(self, index: int, episode: int, **extra: Any) -> RunSnapshot:
        spec = self.specs[min(index, len(self.specs) - 1)]
        n = self.scheme.n_episodes
        e = min(episode, n - 1)
        kind = self.scheme.episode_kind(e)
        return RunSnapshot(
            run=spec.label,
            run_index=index,
            n_runs=len(self.specs),
            episode=e,
            n_episodes=n,
            kind=kind,
            half=explore_half(self.scheme, e) if kind == "explore" else "",
            n_steps=self.scheme.explore_steps if kind == "explore" else self.scheme.train_steps,
            steps_at_start=self.rig._c.steps,
            tests=tuple(self.tests.get(spec.label, ())),
            episodes_done=self.done,
            **extra,
        )

    def _publish(self, index: int, episode: int, **extra: Any) -> None:
        self.view.publish_run(self._snapshot(index, episode, **extra))

    def on_episode(self, spec: Any, rec: Any) -> None:
        self.done += 1
        if rec.kind == "test":
            self.tests.setdefault(spec.label, []).append(float(rec.ret))
        index = self.specs.index(spec)
        extra = {
            "last_return": float(rec.ret),
            "last_kind": rec.kind,
            "overrides": int(rec.safety_overrides),
        }
        if rec.episode + 1 >= self.scheme.n_episodes:
            if index + 1 < len(self.specs):
                self._publish(index + 1, 0, **extra)
            else:
                self._publish(index, rec.episode, finished=True, **extra)
        else:
            self._publish(index, rec.episode + 1, **extra)
