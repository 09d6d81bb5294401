"""The live view of a rig run (``airsled train --rig serial:PORT --live``; docs/performance.md).

A full-terminal rich display, refreshed a few times a second, of what the sled and the learner
are doing: the track with the sled, the target and the safety zones; the run, the episode, its
kind and exploration half; the motor value; the last and best test returns with a sparkline of
the learning curve; the loop's period, jitter, over-runs and missing readings; the device's
status.

The 20 Hz loop never waits for the display, and never shares an interpreter lock with it: the
display is drawn by a child process (:func:`display_main`) at normal scheduling priority (the
loop's own may be real-time). :class:`LiveRig` wraps the rig; after each step it builds a small
immutable :class:`StepSnapshot` (a named tuple) and writes it, packed with ``struct``, to a
non-blocking pipe (microseconds; when the pipe is full, because the display lags, the snapshot
is dropped, never waited for). At the end of each episode the grid's callback sends a
:class:`RunSnapshot` (pickled) the same way. The child keeps the newest of each and draws
them; it ignores Ctrl-C (the loop handles it: motor safe, checkpoint) and restores the screen
when the pipe closes.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import math
import os
import pickle
import signal
import struct
import subprocess
import sys
import time
import types
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from rich.console import Console, Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

__all__ = [
    "Display",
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

JITTER_WINDOW = 400
"""Steps over which the view's |jitter| percentiles are taken (20 s at 20 Hz)."""

_SPARK = "▁▂▃▄▅▆▇█"
_LEN = struct.Struct("<I")
# A step snapshot on the pipe: packed, not pickled (about a microsecond in the loop's thread).
_STEP = struct.Struct("<qddiddBqqbiiq")
_STEP_TAG, _PICKLE_TAG = b"S", b"P"


class StepSnapshot(NamedTuple):
    """What the loop publishes after each step (built in the loop thread, immutable)."""

    steps: int
    x: float
    v: float
    motor: int
    period: float
    jitter: float
    first: bool
    """The first step of a session (its period runs from the opening: no jitter)."""
    overruns: int
    missing: int
    failsafe: bool | None
    failsafe_trips: int
    rx_errors: int
    readings_lost: int


class RunSnapshot(NamedTuple):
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


class Display:
    """The view's state and drawing: the newest snapshots, and a window of |jitter|."""

    def __init__(
        self, console: Console, *, profile: Any, scheme: Any, title: str = "airsled train",
        device: str = "",
    ) -> None:  # fmt: skip
        self.console = console
        self.profile = profile
        self.scheme = scheme
        self.title = title
        self.device = device
        self.step: StepSnapshot | None = None
        self.run: RunSnapshot | None = None
        self.abs_jitter: collections.deque[float] = collections.deque(maxlen=JITTER_WINDOW)

    def publish_step(self, snap: StepSnapshot) -> None:
        self.step = snap
        if not snap.first and math.isfinite(snap.jitter):
            self.abs_jitter.append(abs(snap.jitter))

    def publish_run(self, snap: RunSnapshot) -> None:
        self.run = snap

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
            jit = sorted(self.abs_jitter)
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


class LiveView:
    """The parent's end of the view: starts the display process, sends it snapshots, stops it.
    Use as a context manager around the grid's execution.

    ``sink``: ``"stderr"`` (the terminal the command runs in) or ``"devnull"`` (draw in full
    into /dev/null as to a 120x30 terminal: for benchmarks).
    """

    def __init__(
        self,
        *,
        profile: Any,
        scheme: Any,
        title: str = "airsled train",
        device: str = "",
        refresh_hz: float = REFRESH_HZ,
        sink: str = "stderr",
    ) -> None:
        self.config = {
            "profile": profile,
            "scheme": scheme,
            "title": title,
            "device": device,
            "refresh_hz": refresh_hz,
            "sink": sink,
        }
        self.sent = 0
        self.dropped = 0
        self.frames = 0
        """Frames the display drew (known after the view is closed)."""
        self._fd: int | None = None
        self._proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> LiveView:
        read, write = os.pipe()
        try:
            self._proc = subprocess.Popen(
                [
                    sys.executable,
                    "-c",
                    "from airsled.hardware.live import display_main; display_main()",
                ],  # fmt: skip
                stdin=read,
                stdout=subprocess.PIPE,  # the frame count, at the end
                close_fds=True,
            )
        finally:
            os.close(read)
        self._fd = write
        self._send(("config", self.config), block=True)
        os.set_blocking(write, False)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.close(self._fd)  # end of file: the display restores the screen and exits
            self._fd = None
        if self._proc is not None:
            try:
                out, _ = self._proc.communicate(timeout=5)
                self.frames = int(out.strip() or 0)
            except (subprocess.TimeoutExpired, ValueError):
                self._proc.kill()
                self._proc.wait()
            self._proc = None

    def _send(self, message: Any, block: bool = False) -> None:
        self._write(_PICKLE_TAG + pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL), block)

    def _write(self, data: bytes, block: bool = False) -> None:
        if self._fd is None:
            return
        frame = _LEN.pack(len(data)) + data
        try:
            if block:  # the configuration, before the pipe is made non-blocking
                view = memoryview(frame)
                while view:
                    view = view[os.write(self._fd, view) :]
            elif os.write(self._fd, frame) != len(frame):
                # a snapshot is far below PIPE_BUF (4 KiB), which a pipe writes whole or not
                raise OSError(errno.EIO, "partial write to the live view")
        except BlockingIOError:
            self.dropped += 1  # the display lags: drop this one, never wait
            return
        except OSError:  # the display has gone: carry on without it
            os.close(self._fd)
            self._fd = None
            return
        self.sent += 1

    # -- publishing (the loop's thread) --------------------------------------------------
    def publish_step(self, snap: StepSnapshot) -> None:
        fs = snap.failsafe
        self._write(
            _STEP_TAG
            + _STEP.pack(
                snap.steps,
                snap.x,
                snap.v,
                snap.motor,
                snap.period,
                snap.jitter,
                snap.first,
                snap.overruns,
                snap.missing,
                -1 if fs is None else int(fs),
                snap.failsafe_trips,
                snap.rx_errors,
                snap.readings_lost,
            )  # fmt: skip
        )

    def publish_run(self, snap: RunSnapshot) -> None:
        self._send(("run", tuple(snap)))


def _read_exact(fd: int, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = os.read(fd, n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def display_main() -> None:
    """The display process: read snapshots from stdin, draw them, until end of file."""
    import select

    from rich.live import Live

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle
    if hasattr(os, "sched_setscheduler"):
        # a child of a real-time loop inherits its policy: the display must not have it
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    fd = sys.stdin.fileno()
    header = _read_exact(fd, _LEN.size)
    if header is None:
        return
    _, config = pickle.loads((_read_exact(fd, _LEN.unpack(header)[0]) or b"P")[1:])
    if config["sink"] == "devnull":
        sink = open(os.devnull, "w")  # noqa: SIM115 - as long as the process
        console = Console(file=sink, force_terminal=True, width=120, height=30)
    else:
        console = Console(stderr=True)
    display = Display(
        console,
        profile=config["profile"],
        scheme=config["scheme"],
        title=config["title"],
        device=config["device"],
    )
    period = 1.0 / config["refresh_hz"]
    frames = 0
    open_ = True
    with Live(
        display.render(), console=console, screen=True, auto_refresh=False,
        redirect_stdout=False, redirect_stderr=False, transient=True,
    ) as live:  # fmt: skip
        next_frame = time.perf_counter()
        while open_:
            # Sleep on this process's own clock rather than wait on the pipe: no reader is
            # ever blocked on it, so the loop's writes wake nobody (no context switch for it).
            time.sleep(max(next_frame - time.perf_counter(), 0.0))
            ready, _, _ = select.select([fd], [], [], 0)
            while ready:  # take every waiting snapshot; keep the newest
                header = _read_exact(fd, _LEN.size)
                if header is None:
                    open_ = False
                    break
                data = _read_exact(fd, _LEN.unpack(header)[0])
                if data is None:
                    open_ = False
                    break
                if data[:1] == _STEP_TAG:
                    v = list(_STEP.unpack(data[1:]))
                    v[6] = bool(v[6])
                    v[9] = None if v[9] < 0 else bool(v[9])
                    display.publish_step(StepSnapshot(*v))
                else:
                    kind, values = pickle.loads(data[1:])
                    if kind == "run":
                        display.publish_run(RunSnapshot(*values))
                ready, _, _ = select.select([fd], [], [], 0)
            if open_ and time.perf_counter() >= next_frame:
                next_frame = time.perf_counter() + period
                try:
                    live.update(display.render(), refresh=True)
                    frames += 1
                except Exception:  # a drawing problem must never end the view
                    pass
    print(frames, flush=True)


@dataclass
class _Counters:
    steps: int = 0
    overruns: int = 0
    missing: int = 0
    last_step_at: float = field(default_factory=time.perf_counter)


class LiveRig:
    """A rig that publishes a :class:`StepSnapshot` to ``view`` after every step; everything
    else is the wrapped rig's (attributes are forwarded). ``view``: anything with
    ``publish_step`` (a :class:`LiveView`, or a :class:`Display` in the same process)."""

    def __init__(self, rig: Any, view: Any) -> None:
        self._rig = rig
        self._view = view
        self._c = _Counters()
        self._nominal = float(getattr(rig, "period", rig.profile.dt))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rig, name)

    def step(self, action: int) -> tuple[float, float]:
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
        link = getattr(self._rig, "link", None)
        status = getattr(link, "status", None)
        self._view.publish_step(
            StepSnapshot(
                c.steps,
                float(x),
                float(v),
                int(motor),
                period,
                jitter,
                first,
                c.overruns,
                c.missing,
                None if status is None else status.failsafe,
                -1 if status is None else status.failsafe_trips,
                -1 if status is None else status.rx_errors,
                int(getattr(link, "readings_lost", 0)),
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
        self, view: Any, specs: list[Any], scheme: Any, rig: LiveRig, resume: bool = False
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
