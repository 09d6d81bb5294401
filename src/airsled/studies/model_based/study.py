"""The model-based study: *plan*, *Dyna*, PID and LQR beside the paper's model-free variants,
on the ideal model, the realistic model and a rig with a force no profile can represent
(docs/model_based.md).

One run per case, variant and training seed, exactly as ``airsled train --variant VARIANT``
runs it (:class:`airsled.scheme.Run`). Before the first episode, after every exploration
episode and at the end, the paper's control test (§5, Fig. 6: 400 steps from rest at x = 0.2 m
and 1.0 m, the summed reward of the measured position, rig-noise seed 0, as ``airsled
control-test``) of what the run deploys then: *plan*, the controller planned on its newest
model (its learner before the first); every other variant, its learner's greedy policy. PID
and LQR are tuned on each *plan* run's last model (docs/control.md) and tested once, at the end.

The cases (:data:`CASES`):

``ideal``      the paper's simulator; every variant at Table 1's settings;
``realistic``  the realistic model (docs/algorithms.md); the model-free variants at the rig
               study's settings (deterministic selection, α = 1e-3, Table 1 footnote b),
               *plan* and *Dyna* at Table 1's (as docs/model_based.md measured them);
``ripple``     the ideal model with the track's ripple (:mod:`.ripple`), a force the identified
               model has no field for; Table 1's settings.

The summary per case and variant: the median over training seeds of the last control test with
its 95 % bootstrap CI (:func:`airsled.metrics.bootstrap_statistic`), min and max, how many runs
reached :data:`WITHIN` × the ceiling (:data:`CEILING`) and after how many episodes (the median
over the runs that did), and the learning curve: the median and its CI at every control test.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from airsled.studies.model_based.ripple import STUDY_RIPPLE, TrackRipple
from airsled.studies.options import QUICK_SEEDS, StudyError, StudyOptions

__all__ = [
    "CASES",
    "CEILING",
    "MODEL_FREE",
    "MODEL_BASED",
    "WITHIN",
    "Case",
    "ModelBasedOptions",
    "RunSpec",
    "estimate_cpu_s",
    "plan_runs",
    "run_one",
    "run_study",
    "study_doc",
    "summarise",
]

#: the control test's ceilings (combined reward): the ideal model's optimum (docs/optimal.md)
#: and the realistic model's latency-aware DP on its true model, median over 30 noise seeds
#: (docs/control.md)
CEILING = {"ideal": -5.165, "realistic": -5.99}
WITHIN = 1.2  # "reached": a combined reward of at least WITHIN × the ceiling
#: the paper's nine model-free runs (paper §3.3, Table 1) and the two model-based variants
MODEL_FREE = tuple(
    (algo, variant) for algo in ("a2c", "a2c-lambda", "ppo") for variant in ("base", "offpac", "er")
)
MODEL_BASED = (("a2c", "plan"), ("a2c", "dyna"))
#: the ripple case's model-free variants: base and ER of each learner (Off-PAC, the worst of
#: the three on the ideal model after 101 episodes for every learner, docs/model_based.md, is
#: left out to keep the study within its time; ``--ripple-offpac`` adds it)
RIPPLE_MODEL_FREE = tuple((a, v) for a, v in MODEL_FREE if v != "offpac")
PLAN_EPISODES = 10  # episodes per plan / Dyna run (docs/model_based.md's targets: 10)
QUICK_PLAN_EPISODES = 4  # --quick: two exploration episodes, so two fits
MIN_PLAN_EPISODES = 2  # a training episode, then the exploration episode that fits a model

# CPU seconds measured on this project's 2 shared cores (2026-12-18, a load of about 2) for
#: the estimate the command prints: a compiled model-free episode with its control tests; a
#: model-free episode driven step by step (the ripple rig); one fit and plan (or Dyna's 2000
#: simulated steps) per exploration episode; the PID and LQR tuning of a plan run.
CPU_S_COMPILED_EPISODE = 0.002
CPU_S_PYTHON_EPISODE = 0.0225
CPU_S_FIT = {
    "plan": {"ideal": 3.0, "realistic": 3.5, "ripple": 5.0},
    "dyna": {"ideal": 0.6, "realistic": 3.0, "ripple": 2.8},
}
CPU_S_BASELINES = 3.5
CPU_S_START = 0.3


@dataclass(frozen=True)
class Case:
    """One rig of the study: its model, the ripple it has, the model-free settings, the
    ceiling its "reached" is measured against (and where that ceiling comes from)."""

    name: str
    model: str
    ripple: TrackRipple
    selection: str  # the model-free variants' action selection
    alpha: float | None  # their α (None: Table 1's 0.01)
    ceiling: float
    ceiling_note: str

    @property
    def settings(self) -> str:
        alpha = 0.01 if self.alpha is None else self.alpha
        return f"{self.selection} selection, α = {alpha:g}"


def make_cases(ripple: TrackRipple = STUDY_RIPPLE) -> dict[str, Case]:
    """The three cases (module docstring), the ripple case with ``ripple``."""
    return {
        "ideal": Case(
            "ideal", "ideal", TrackRipple(), "stochastic", None, CEILING["ideal"],
            "the ideal model's optimum (docs/optimal.md)",
        ),
        "realistic": Case(
            "realistic", "realistic", TrackRipple(), "deterministic", 1e-3, CEILING["realistic"],
            "the latency-aware DP on the true model (docs/control.md)",
        ),
        "ripple": Case(
            "ripple", "ideal", ripple, "stochastic", None, CEILING["ideal"],
            "the ideal model's optimum without the ripple; this rig's own is not known",
        ),
    }  # fmt: skip


CASES = make_cases()


@dataclass(frozen=True)
class ModelBasedOptions(StudyOptions):
    """``airsled model-based``'s options: the shared ones (:class:`StudyOptions`; ``episodes``
    is the model-free runs') and the study's own."""

    plan_episodes: int | None = None  # episodes per plan / Dyna run
    cases: tuple[str, ...] = ("ideal", "realistic", "ripple")
    ripple_amplitude: float = STUDY_RIPPLE.amplitude
    ripple_wavelength: float = STUDY_RIPPLE.wavelength
    baselines: bool = True
    ripple_offpac: bool = False

    name: ClassVar[str] = "model-based"
    min_seeds: ClassVar[int] = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        unknown = [c for c in self.cases if c not in CASES]
        if unknown or not self.cases:
            raise StudyError(
                f"--cases takes ideal, realistic and ripple (comma-separated), got "
                f"{','.join(self.cases) or 'nothing'}"
            )
        if len(set(self.cases)) != len(self.cases):
            raise StudyError(f"--cases names a case twice: {','.join(self.cases)}")
        if self.plan_episodes is not None and self.plan_episodes < MIN_PLAN_EPISODES:
            raise StudyError(
                f"--plan-episodes must be >= {MIN_PLAN_EPISODES} (a training episode, then the "
                f"exploration episode that fits the model), got {self.plan_episodes}"
            )
        try:
            TrackRipple(self.ripple_amplitude, self.ripple_wavelength)
        except ValueError as exc:
            raise StudyError(f"--ripple-amplitude / --ripple-wavelength: {exc}") from None
        if self.ripple_amplitude == 0.0 and "ripple" in self.cases:
            raise StudyError(
                "--ripple-amplitude 0 makes the ripple case the ideal one; give a positive "
                "amplitude or leave ripple out of --cases"
            )

    @property
    def ripple(self) -> TrackRipple:
        return TrackRipple(self.ripple_amplitude, self.ripple_wavelength)

    @property
    def n_plan_episodes(self) -> int:
        if self.plan_episodes is not None:
            return self.plan_episodes
        return QUICK_PLAN_EPISODES if self.quick else PLAN_EPISODES

    @property
    def run_seeds(self) -> tuple[int, ...]:
        return self.seed_list(30 if not self.quick else QUICK_SEEDS)

    def own_args(self) -> list[str]:
        """The study's own flags on a command line that reruns it."""
        args: list[str] = []
        if self.plan_episodes is not None:
            args += ["--plan-episodes", str(self.plan_episodes)]
        if self.cases != ModelBasedOptions.cases:
            args += ["--cases", ",".join(self.cases)]
        if self.ripple_amplitude != STUDY_RIPPLE.amplitude:
            args += ["--ripple-amplitude", f"{self.ripple_amplitude:g}"]
        if self.ripple_wavelength != STUDY_RIPPLE.wavelength:
            args += ["--ripple-wavelength", f"{self.ripple_wavelength:g}"]
        if not self.baselines:
            args.append("--no-baselines")
        if self.ripple_offpac:
            args.append("--ripple-offpac")
        return args


@dataclass(frozen=True)
class RunSpec:
    """One run of the study: a case, a learner (algorithm, variant), a seed, its episodes."""

    case: Case
    algo: str
    variant: str
    seed: int
    episodes: int
    selection: str
    alpha: float | None
    baselines: bool  # plan: also tune PID and LQR on the last model

    @property
    def model_based(self) -> bool:
        return self.variant in ("plan", "dyna")

    @property
    def key(self) -> str:
        return f"{self.algo}-{self.variant}"


def plan_runs(options: ModelBasedOptions) -> list[RunSpec]:
    """Every run of the study, the long ones (plan, Dyna) first so that the pool ends evenly.
    PID and LQR are tuned on the plan runs of the ideal and realistic models (the ripple case's
    plan runs are tested alone)."""
    cases = make_cases(options.ripple)
    seeds = options.run_seeds
    specs = []
    for name in options.cases:
        case = cases[name]
        for algo, variant in MODEL_BASED:
            for seed in seeds:
                specs.append(
                    RunSpec(
                        case, algo, variant, seed, options.n_plan_episodes, "stochastic", None,
                        options.baselines and variant == "plan" and not case.ripple.on,
                    )
                )  # fmt: skip
    for name in options.cases:
        case = cases[name]
        model_free = (
            RIPPLE_MODEL_FREE if case.ripple.on and not options.ripple_offpac else MODEL_FREE
        )
        for algo, variant in model_free:
            for seed in seeds:
                specs.append(
                    RunSpec(
                        case, algo, variant, seed, options.n_episodes, case.selection,
                        case.alpha, False,
                    )
                )  # fmt: skip
    return specs


def estimate_cpu_s(specs: Sequence[RunSpec]) -> float:
    """The CPU seconds of ``specs`` at the measured rates (the ``CPU_S_*`` constants)."""
    total = 0.0
    for s in specs:
        total += CPU_S_START
        if s.model_based:
            total += CPU_S_FIT[s.variant][s.case.name] * (s.episodes // 2) + 0.3 * s.episodes
            total += CPU_S_BASELINES if s.baselines else 0.0
        elif s.case.ripple.on:
            total += CPU_S_PYTHON_EPISODE * s.episodes
        else:
            total += CPU_S_COMPILED_EPISODE * s.episodes
    return total


# --------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------
def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run ``spec`` and return its record: the control test after each exploration episode
    (``curve``: episodes done, combined reward), the last one (``final``), the episodes it took
    to reach :data:`WITHIN` × the ceiling (None: never), the identification and planning
    seconds, and for *plan* the PID and LQR on its last model."""
    import numpy as np

    from airsled.experiments.control import control_test_policy
    from airsled.model_based.plan import DeployedPlan
    from airsled.params import AgentParams, RigProfile, SchemeParams
    from airsled.scheme import Run
    from airsled.studies.model_based.ripple import RippleRig, control_test_on

    t0, c0 = time.perf_counter(), time.process_time()
    case = spec.case
    profile = RigProfile(model=case.model)
    agent = AgentParams() if spec.alpha is None else AgentParams(alpha=spec.alpha)
    scheme = SchemeParams(n_episodes=spec.episodes)
    rig = None
    if case.ripple.on:  # the rig's noise stream as Run gives its own SimulatedRig
        rig_seq = np.random.SeedSequence(spec.seed).spawn(2)[1]
        rig = RippleRig(
            profile, case.ripple, np.random.Generator(np.random.PCG64(rig_seq)), scheme.start_x
        )
    run = Run(spec.algo, spec.variant, spec.selection, spec.seed, agent, scheme, profile, rig=rig)

    def test(policy: Any) -> float:
        if case.ripple.on:
            return control_test_on(policy, profile, case.ripple)
        if hasattr(policy, "fresh"):  # a controller (a learner has no fresh)
            policy = DeployedPlan(policy)
        return float(control_test_policy(policy, profile)["combined"])

    def deployed() -> Any:
        controller = getattr(run.model, "controller", None)
        return controller if controller is not None else run.learner

    curve = [(0, test(run.learner))]
    while not run.done:
        rec = run.run_episode()
        if rec.kind == "explore" or run.done:
            curve.append((run.episode, test(deployed())))
    target = WITHIN * case.ceiling
    record: dict[str, Any] = {
        "case": case.name,
        "algo": spec.algo,
        "variant": spec.variant,
        "key": spec.key,
        "seed": spec.seed,
        "episodes": spec.episodes,
        "selection": spec.selection,
        "alpha": agent.alpha,
        "curve_episodes": [n for n, _ in curve],
        "curve": [c for _, c in curve],
        "final": curve[-1][1],
        "reached": next((n for n, c in curve if c >= target), None),
    }
    from airsled.model_based.episodes import ModelBasedEpisodes

    if isinstance(run.model, ModelBasedEpisodes):  # plan, Dyna: their models' log
        log = run.model.log
        record["fit_s"] = [e["seconds"].get("total", math.nan) for e in log]
        record["identified"] = [bool(e.get("identified", False)) for e in log]
        profile_fit = getattr(run.model, "profile", None)
        if profile_fit is not None:
            record["model"] = {
                k: getattr(profile_fit, k)
                for k in ("thrust_a_max", "thrust_tau", "gravity", "latency_steps")
            }
        if spec.baselines and profile_fit is not None:
            from airsled.control import plan_controller

            for kind in ("pid", "lqr"):
                record[kind] = test(plan_controller(profile_fit, kind))
    record["wall_s"] = time.perf_counter() - t0
    record["cpu_s"] = time.process_time() - c0
    return record


# --------------------------------------------------------------------------------------
# Every run, in worker processes
# --------------------------------------------------------------------------------------
OnResult = Callable[[dict[str, Any], int, int], None]


def run_study(
    specs: Sequence[RunSpec], jobs: int, *, on_result: OnResult | None = None
) -> list[dict[str, Any]]:
    """Every run of ``specs`` in ``jobs`` worker processes (1: in this process); the records in
    the order of ``specs``, whatever order they finish in
    (:func:`airsled.experiments.processes.run_in_processes`)."""
    from airsled.experiments.processes import run_in_processes

    return run_in_processes(run_one, specs, jobs, on_result=on_result)


# --------------------------------------------------------------------------------------
# The summary
# --------------------------------------------------------------------------------------
def _median_ci(values: Sequence[float]) -> dict[str, float]:
    import numpy as np

    from airsled.metrics import bootstrap_statistic

    v = np.asarray(values, dtype=float)
    med, lo, hi = bootstrap_statistic(v, np.median, batched=lambda b: np.median(b, axis=1))
    return {"median": float(med), "low": float(lo), "high": float(hi)}


def _row(values: Sequence[float], reached: Sequence[int | None] | None) -> dict[str, Any]:
    row: dict[str, Any] = {**_median_ci(values), "min": min(values), "max": max(values)}
    row["n"] = len(values)
    if reached is not None:
        got = [r for r in reached if r is not None]
        row["reached"] = len(got)
        row["reached_median_episodes"] = statistics.median(got) if got else None
    return row


def summarise(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``{case: {key: row}}``: every variant's last control test (median, CI, min, max, the
    runs that reached WITHIN × the ceiling and the median episodes they took) and its learning
    curve (``curve``: episodes, median, low, high per control test); ``pid-on-plan`` and
    ``lqr-on-plan`` for the controllers tuned on each plan run's last model."""
    out: dict[str, dict[str, Any]] = {}
    for r in results:
        out.setdefault(r["case"], {}).setdefault(r["key"], []).append(r)
    summary: dict[str, Any] = {}
    for case, groups in out.items():
        rows: dict[str, Any] = {}
        for key, runs in groups.items():
            row = _row([r["final"] for r in runs], [r["reached"] for r in runs])
            episodes = runs[0]["curve_episodes"]
            points = [_median_ci([r["curve"][i] for r in runs]) for i in range(len(episodes))]
            row["curve"] = {
                "episodes": episodes,
                "median": [p["median"] for p in points],
                "low": [p["low"] for p in points],
                "high": [p["high"] for p in points],
            }
            fits = [s for r in runs for s in r.get("fit_s", ()) if math.isfinite(s)]
            if fits:
                row["fit_s"] = {"median": statistics.median(fits), "max": max(fits)}
            row["wall_s"] = statistics.median(r["wall_s"] for r in runs)
            rows[key] = row
            for kind in ("pid", "lqr"):
                values = [r[kind] for r in runs if kind in r]
                if values:
                    rows[f"{kind}-on-plan"] = _row(values, None)
        summary[case] = rows
    return summary


def at_episode(row: dict[str, Any], episode: int) -> float | None:
    """A variant's median control test after ``episode`` episodes (None: no test there)."""
    curve = row["curve"]
    for n, m in zip(curve["episodes"], curve["median"], strict=True):
        if n == episode:
            return float(m)
    return None


def study_doc(
    options: ModelBasedOptions, results: Sequence[dict[str, Any]], wall_s: float, command: str
) -> dict[str, Any]:
    """``study.json``: what ran, with what, how long, and the summary."""
    import platform

    import airsled
    from airsled.studies.options import seeds_text

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "command": command,
        "version": airsled.__version__,
        "quick": options.quick,
        "seeds": list(options.run_seeds),
        "seeds_text": seeds_text(options.run_seeds),
        "episodes": options.n_episodes,
        "plan_episodes": options.n_plan_episodes,
        "cases": list(options.cases),
        "ripple": {"amplitude": options.ripple_amplitude, "wavelength": options.ripple_wavelength},
        "runs": len(results),
        "wall_s": wall_s,
        "cpu_s": sum(r["cpu_s"] for r in results),
        "machine": f"{platform.machine()}, {cores} cores, Python {platform.python_version()}",
        "written": time.strftime("%Y-%m-%d %H:%M"),
        "summary": summarise(results),
    }
