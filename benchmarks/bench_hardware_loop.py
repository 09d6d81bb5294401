"""Speed of the host's control loop on a rig (docs/protocol.md): compute per step, period jitter and
over-runs at real time (20 Hz), over the virtual rig. Figures go to docs/performance.md.

    python benchmarks/bench_hardware_loop.py                 # 2,000 steps at 20 Hz (~100 s)
    python benchmarks/bench_hardware_loop.py --steps 200     # a quick look
    python benchmarks/bench_hardware_loop.py --realtime-priority 20   # SCHED_FIFO (Linux)
    python benchmarks/bench_hardware_loop.py --live          # with the live view drawing
    python benchmarks/bench_hardware_loop.py --sweep 1,2,3,5,7,10 --steps 1000
        # the largest virtual-rig --speed this machine sustains (docs/performance.md)

The virtual rig runs in its own process (as the Nano is its own hardware), at --speed 1. The
host runs the real scheme (Algorithm 1, PPO with experience replay, deterministic selection:
the heaviest per-step compute of the nine variants, 10 replayed updates per exploration step)
through :class:`airsled.hardware.SerialRig`, driven step by step from Python as on the rig.

Targets: host compute per step p99 <= 1 ms, |jitter| p99 <= 2 ms, no over-run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from airsled.hardware import SerialRig, plot_timing
from airsled.params import AgentParams, SchemeParams
from airsled.rig import RigError
from airsled.scheme import EpisodeAborted, Run

TARGETS = {"compute_p99_s": 1e-3, "abs_jitter_p99_s": 2e-3, "overruns": 0}


def process_cpu(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def warm_kernels(algo: str, variant: str, selection: str) -> None:
    """Load the compiled kernels once, so compilation is not timed as a step."""
    Run(
        algo,
        variant,
        selection,
        scheme=SchemeParams(n_episodes=3, train_steps=20, explore_steps=20),
        loop="python",
    ).run()


def start_virtual_rig(speed: float, seed: int) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "airsled.hardware.virtual_rig",
            "--speed",
            str(speed),
            "--seed",
            str(seed),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None
    path = proc.stdout.readline().strip()
    if not path.startswith("/dev/"):
        proc.kill()
        raise SystemExit(f"the virtual rig did not start (printed {path!r})")
    return proc, path


def live_view(run: Run, rig: SerialRig) -> tuple[Any, Any, str]:
    """The live view of ``airsled train --live`` over ``run``: (view, on_episode, where)."""
    from airsled.experiments.runner import RunSpec
    from airsled.hardware.live import GridTracker, LiveRig, LiveView

    sink = "stderr" if sys.stderr.isatty() else "devnull"
    where = "this terminal" if sink == "stderr" else "/dev/null as a 120x30 terminal"
    view = LiveView(profile=rig.profile, scheme=run.scheme, device=rig.port_name, sink=sink)
    run.rig = LiveRig(rig, view)
    spec = RunSpec(run.algo, run.variant, run.seed)
    tracker = GridTracker(view, [spec], run.scheme, run.rig)
    return view, lambda _run, rec: tracker.on_episode(spec, rec), where


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="control steps to time")
    parser.add_argument("--speed", type=float, default=1.0, help="virtual rig speed (1 = 20 Hz)")
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--variant", default="er")
    parser.add_argument("--selection", default="deterministic")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the summary here")
    parser.add_argument("--figure", type=Path, default=None, help="draw the timing figure here")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    parser.add_argument(
        "--realtime-priority",
        type=int,
        default=None,
        help="run the host loop (and the virtual rig) under SCHED_FIFO at this priority",
    )
    parser.add_argument(
        "--live",
        action="store_true",
        help="draw the live view (airsled train --live) while timing: on this terminal, or, "
        "when stderr is not one, rendered in full to /dev/null as to a 120x30 terminal",
    )
    parser.add_argument(
        "--sweep",
        default=None,
        help="comma-separated speeds: run --steps at each, report missing steps and over-runs, "
        "and the largest speed with none missing",
    )
    args = parser.parse_args(argv)

    warm_kernels(args.algo, args.variant, args.selection)
    if args.sweep:
        return sweep(args, [float(k) for k in args.sweep.split(",")])
    return report(args, *measure(args, args.speed))


def sweep(args: argparse.Namespace, speeds: list[float]) -> int:
    """Each speed in turn; the largest where no step was starved of readings (none arrived:
    the device or the host fell behind) and none over-ran. Missing steps also count steps whose
    readings all had the sensor out of range, which is the sled at an end, not timing."""
    clean = []
    print(f"{args.steps} steps of {args.algo}/{args.variant}/{args.selection} at each speed")
    for speed in speeds:
        summary = measure(args, speed)[0]
        missing, overruns = summary["missing_steps"], summary["overruns"]
        print(
            f"  --speed {speed:g} ({1e3 * 0.05 / speed:g} ms steps): missing {missing} "
            f"(starved {summary['starved_steps']}), "
            f"over-runs {overruns}, readings lost {summary['link']['readings_lost']}, "
            f"|jitter| p99 {1e3 * summary['abs_jitter_p99_s']:.2f} ms, CPU device "
            f"{100 * summary['device_cpu_share']:.0f}% host {100 * summary['host_cpu_share']:.0f}%"
            + (f"; STOPPED after {summary['steps']} steps" if summary["stopped"] else ""),
            flush=True,
        )
        if summary["starved_steps"] == 0 and overruns == 0 and not summary["stopped"]:
            clean.append(speed)
    best = max(clean) if clean else None
    print(f"largest speed with no starved step and no over-run: {best:g}" if best else "none clean")
    if os.path.exists("/proc/loadavg"):
        print(f"load average at the end: {Path('/proc/loadavg').read_text().split()[:3]}")
    return 0


def measure(args: argparse.Namespace, speed: float) -> tuple[dict, SerialRig, object, float]:
    """Run ``args.steps`` steps against a virtual rig at ``speed``; the timing summary."""
    proc, path = start_virtual_rig(speed, args.seed)
    if args.realtime_priority is not None:  # the device is its own hardware: not starved either
        os.sched_setscheduler(proc.pid, os.SCHED_FIFO, os.sched_param(args.realtime_priority))
    try:
        rig = SerialRig(path, realtime_priority=args.realtime_priority)
        try:
            agent = AgentParams()
            run = Run(
                args.algo,
                args.variant,
                args.selection,
                seed=args.seed,
                agent=agent.replace(alpha=agent.alpha_rig),
                rig=rig,
                loop="python",
            )
            run.should_stop = lambda: len(rig.timing) >= args.steps
            view, on_episode, sink = contextlib.nullcontext(), None, "off"
            if args.live:
                view, on_episode, sink = live_view(run, rig)
            start = time.perf_counter()
            device_cpu0, host_cpu0 = process_cpu(proc.pid), time.process_time()
            stopped = None
            try:
                with view, contextlib.suppress(EpisodeAborted):  # should_stop ends it mid-episode
                    run.run(on_episode=on_episode)
            except RigError as exc:  # too many missing readings in a row
                stopped = str(exc)
            wall = time.perf_counter() - start
            device_cpu = (process_cpu(proc.pid) - device_cpu0) / wall
            host_cpu = (time.process_time() - host_cpu0) / wall
            realtime = rig.realtime  # close() restores normal scheduling
        finally:
            rig.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)

    summary = rig.timing.summary()
    summary.update(
        live_view=sink,
        live_frames=getattr(view, "frames", 0),
        live_snapshots_dropped=getattr(view, "dropped", 0),
        wall_s=wall,
        algo=args.algo,
        variant=args.variant,
        selection=args.selection,
        speed=speed,
        realtime=realtime,
        episodes_completed=len(run.records),
        stopped=stopped,
        device_cpu_share=device_cpu,
        host_cpu_share=host_cpu,
        link=rig.info()["link"],
        python=platform.python_version(),
        machine=f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"{platform.system()} {platform.release()}",
    )
    return summary, rig, realtime, wall


def report(
    args: argparse.Namespace, summary: dict, rig: SerialRig, realtime: object, wall: float
) -> int:
    """Print one measurement, write its JSON and figure."""
    ms = 1e3
    sched = f"SCHED_FIFO {args.realtime_priority}" if realtime else "normal scheduling"
    print(
        f"{summary['steps']} steps of {args.algo}/{args.variant}/{args.selection} at "
        f"{1 / rig.period:g} Hz over the virtual rig, {sched} ({wall:.1f} s)"
    )
    if args.live:
        print(
            f"  live view drawn on {summary['live_view']} by its own process: "
            f"{summary['live_frames']} frames, "
            f"{summary['live_snapshots_dropped']} snapshots dropped"
        )
    print(
        f"  host compute per step  p50 {summary['compute_p50_s'] * ms:.3f} ms   "
        f"p99 {summary['compute_p99_s'] * ms:.3f} ms   max {summary['compute_max_s'] * ms:.3f} ms"
    )
    print(
        f"  |period jitter|        p50 {summary['abs_jitter_p50_s'] * ms:.3f} ms   "
        f"p99 {summary['abs_jitter_p99_s'] * ms:.3f} ms   "
        f"max {summary['abs_jitter_max_s'] * ms:.3f} ms"
    )
    print(
        f"  period mean {summary['period_mean_s'] * ms:.3f} ms, min "
        f"{summary['period_min_s'] * ms:.3f}, max {summary['period_max_s'] * ms:.3f}"
    )
    print(
        f"  over-runs {summary['overruns']}, steps without a valid reading "
        f"{summary['missing_steps']}, readings lost on the line {summary['link']['readings_lost']}"
    )
    missed = [k for k, limit in TARGETS.items() if not summary[k] <= limit]
    print(
        "  targets (compute p99 <= 1 ms, jitter p99 <= 2 ms, 0 over-runs): "
        + ("met" if not missed else f"MISSED {', '.join(missed)}")
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2))
    if args.figure:
        plot_timing(
            rig.timing,
            args.figure,
            title=f"Host loop over the virtual rig, {args.algo} {args.variant}",
        )
    return 1 if (args.check and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
