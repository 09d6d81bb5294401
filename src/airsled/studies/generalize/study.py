"""Does the pseudo-episodic scheme generalise? The grid, its runs, and the verdicts.

For every task (env) × learner × condition × seed (:mod:`.runs`), at an equal budget of steps
on the env, the study measures the deployed policy's evaluation curve and its area (AUC), the
continuing average reward, the in-place test episodes and the interventions, then judges per
env and learner how much of the gap between naive reset-free training and oracle resets the
scheme closes, by the rule below (fixed before the runs; docs/generalize.md, "The rule").

The rule, on the deployed-policy AUC with 95 % bootstrap CIs over seeds (seed sets resampled
together, :func:`airsled.metrics.bootstrap_statistic`):

0. The oracle must learn: its deployed return at the end of the budget minus at the start,
   CI over seeds. If that CI's lower end is ≤ 0, the verdict is **not learned**: the budget is
   too small for this learner on this task to say anything about resets.
1. gap = AUC(oracle) − AUC(reset-free). If its CI's lower end is ≤ 0, the verdict is
   **no gap**: reset-free training is not shown worse than oracle resets, so there is nothing
   for the scheme to close.
2. Otherwise closed = (AUC(scheme) − AUC(reset-free)) / gap, for the scheme without and with
   exploration updates, with its CI [lo, hi]:
   **closes most** (lo ≥ 0.5), **closes part** (0 < lo < 0.5), **none shown** (lo ≤ 0 ≤ hi),
   **widens** (hi < 0).
3. The headline of a learner is the scheme with exploration updates where the learner has
   them (off-policy and linear learners), else the scheme without.
"""

from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from airsled.studies.generalize.learners import LEARNERS
from airsled.studies.generalize.options import GeneralizeOptions
from airsled.studies.generalize.runs import CONDITIONS, RunSpec
from airsled.studies.generalize.tasks import TASKS, Task, task_for

__all__ = [
    "DEFAULT_ENVS",
    "MARKER",
    "GeneralizeError",
    "Estimate",
    "GeneralizeOptions",
    "Plan",
    "estimate",
    "judge",
    "plan_study",
    "summarise",
]

MARKER = "study.json"
DEFAULT_ENVS = tuple(TASKS)
#: the verdict's thresholds on the closed share of the gap (the rule above)
MOST, PART = 0.5, 0.0
#: a tail of the in-place test episodes: the last quarter of each run's
TEST_TAIL = 0.25


class GeneralizeError(ValueError):
    """Bad input to the study: one line that says what and how to fix it (exit 2)."""


@dataclass
class PlannedTask:
    task: Task
    learners: list[str]
    skipped: dict[str, str] = field(default_factory=dict)  # learner -> why not


@dataclass
class Plan:
    options: GeneralizeOptions
    tasks: list[PlannedTask]
    specs: list[RunSpec]
    #: default tasks left out because none of their learners is installed: env -> reasons
    skipped_tasks: dict[str, dict[str, str]] = field(default_factory=dict)


def _env_spaces(env_id: str) -> tuple[Any, Any, int | None]:
    """The observation and action spaces of ``env_id`` and its episode length, or a one-line
    GeneralizeError when Gymnasium cannot make it."""
    import gymnasium as gym

    import airsled.env  # noqa: F401  (registers airsled/AirSled-v0)

    try:
        env = gym.make(env_id)
    except gym.error.Error as exc:
        raise GeneralizeError(
            f"--env {env_id!r} cannot be made: {str(exc).splitlines()[0]}; list the ids with "
            "python -c 'import gymnasium; gymnasium.pprint_registry()', or name the module "
            "that registers it, MODULE:ID"
        ) from None
    except ModuleNotFoundError as exc:
        raise GeneralizeError(
            f"--env {env_id!r}: no module named {exc.name!r} to import before the env id; "
            "check MODULE:ID"
        ) from None
    except Exception as exc:  # an env's own constructor failing is the env's problem
        raise GeneralizeError(
            f"--env {env_id!r} cannot be made: {type(exc).__name__}: {exc}"
        ) from None
    try:
        steps = env.spec.max_episode_steps if env.spec is not None else None
        return env.observation_space, env.action_space, steps
    finally:
        env.close()


def plan_study(options: GeneralizeOptions) -> Plan:
    """Check the options against the envs and learners (every problem a GeneralizeError
    before anything runs) and lay out the runs."""
    unknown = [n for n in options.learners if n not in LEARNERS]
    if unknown:
        raise GeneralizeError(
            f"unknown --learner {unknown[0]!r}; choose from {', '.join(LEARNERS)}"
        )
    bad = [c for c in options.conditions if c not in CONDITIONS]
    if bad:
        raise GeneralizeError(f"unknown condition {bad[0]!r}; choose from {', '.join(CONDITIONS)}")
    if options.budget is not None and options.budget < 1:
        raise GeneralizeError(f"--budget must be >= 1 step, got {options.budget}")
    if options.eval_every is not None and options.eval_every < 1:
        raise GeneralizeError(f"--eval-every must be >= 1 step, got {options.eval_every}")
    tasks: list[PlannedTask] = []
    specs: list[RunSpec] = []
    skipped_tasks: dict[str, dict[str, str]] = {}
    for env_id in options.envs or DEFAULT_ENVS:
        obs_space, act_space, steps = _env_spaces(env_id)
        task = task_for(env_id, steps)
        planned = PlannedTask(task, [])
        if options.learners:
            for name in options.learners:
                reason = LEARNERS[name].fits(obs_space, act_space)
                if reason:
                    raise GeneralizeError(f"--env {env_id}: {reason}")
                planned.learners.append(name)
        else:
            wanted = (options.quick and task.quick_learners) or task.learners or tuple(LEARNERS)
            for name in wanted:
                entry = LEARNERS[name]
                reason = entry.fits(obs_space, act_space) or entry.missing()
                if reason:
                    planned.skipped[name] = reason
                else:
                    planned.learners.append(name)
            if not planned.learners and options.envs:
                raise GeneralizeError(
                    f"--env {env_id}: no learner of the study can take it "
                    f"({next(iter(planned.skipped.values()))})"
                )
        if planned.learners:
            tasks.append(planned)
        else:  # a default task none of whose learners is installed: said in STUDY.md
            skipped_tasks[env_id] = planned.skipped
            continue
        budget = options.budget or (task.quick_budget if options.quick else task.budget)
        every = options.eval_every or (task.quick_eval_every if options.quick else task.eval_every)
        every = min(every, budget)
        for name in planned.learners:
            hyper = task.sb3.get(name, {})
            if LEARNERS[name].family == "linear":  # their step sizes' reading (docs/generalize.md)
                hyper = {"alpha_scaling": options.alpha_scaling}
            for condition in conditions_of(name, options.conditions):
                for seed in options.run_seeds:
                    specs.append(
                        RunSpec(
                            env_id,
                            name,
                            condition,
                            seed,
                            budget,
                            every,
                            1 if options.quick else task.eval_episodes,
                            task.train_steps,
                            task.explore_steps,
                            task.test_every,
                            task.safety,
                            tuple(sorted(hyper.items())),
                        )
                    )
    for name in options.learners:  # after the spaces: a space no learner takes is said first
        missing = LEARNERS[name].missing()
        if missing:
            raise GeneralizeError(f"--learner {name}: {missing}")
    if not specs:
        raise GeneralizeError("no run to do: no task has a learner that is installed")
    return Plan(options, tasks, specs, skipped_tasks)


#: CPU seconds per step on the env of a learner the tasks have no pilot timing for (SB3's
#: small MLPs; the linear learners' compiled step), and the start of a run (env, evaluator)
GENERIC_CPU_PER_STEP = {"sb3": 3e-3, "linear": 3e-4}
RUN_START_CPU_S = 0.3


@dataclass(frozen=True)
class Estimate:
    """How long a plan will take, from the tasks' measured CPU time per run (:attr:`Task.cpu_s`)
    scaled by each run's budget."""

    runs: int
    cpu_s: float
    #: local processes, or None on a Ray cluster (whose size is the cluster's)
    processes: int | None

    @property
    def wall_s(self) -> float | None:
        """Wall time with every process busy on its own core (more on a loaded machine)."""
        return None if self.processes is None else self.cpu_s / self.processes

    def line(self) -> str:
        head = (
            f"{self.runs} runs, estimated {self.cpu_s:,.0f} CPU s from measured timings "
            "(docs/performance.md)"
        )
        if self.wall_s is None:
            return f"{head}, spread over the Ray cluster's CPUs"
        return (
            f"{head}: about {max(self.wall_s / 60, 1):.0f} min on {self.processes} "
            "process(es) with a core each, longer on a loaded machine"
        )


def estimate(plan: Plan) -> Estimate:
    """The plan's CPU time: per run, its task's CPU seconds for the learner (:attr:`Task.cpu_s`,
    one run at the task's budget) times budget / the task's budget; a learner without a
    timing at :data:`GENERIC_CPU_PER_STEP`, plus :data:`RUN_START_CPU_S`."""
    import os

    tasks = {p.task.env_id: p.task for p in plan.tasks}
    cpu = 0.0
    for spec in plan.specs:
        task = tasks[spec.env_id]
        pilot = task.cpu_s.get(spec.learner)
        if pilot is not None:
            cpu += pilot * spec.budget / task.budget
        else:
            family = LEARNERS[spec.learner].family
            cpu += GENERIC_CPU_PER_STEP[family] * spec.budget + RUN_START_CPU_S
    processes = None
    if not plan.options.ray:
        processes = max(min(plan.options.jobs or os.cpu_count() or 1, len(plan.specs)), 1)
    return Estimate(len(plan.specs), cpu, processes)


def conditions_of(learner: str, wanted: Sequence[str] = CONDITIONS) -> list[str]:
    """The conditions a learner runs: all four, less exploration updates where it has none."""
    entry = LEARNERS[learner]
    return [c for c in wanted if c != "scheme-updates" or entry.exploration_updates]


# ----------------------------------------------------------------------------- statistics
def _ci(values: np.ndarray) -> dict[str, float | None]:
    """Mean and 95 % bootstrap CI over seeds (airsled.metrics.bootstrap_ci)."""
    from airsled.metrics import bootstrap_ci

    arr = np.asarray(values, dtype=float).reshape(-1, 1)
    lo, hi = bootstrap_ci(arr)
    return {"mean": _num(arr.mean()), "low": _num(lo[0]), "high": _num(hi[0])}


def _num(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _test_tail(returns: Sequence[float]) -> float:
    if not returns:
        return math.nan
    k = max(1, math.ceil(len(returns) * TEST_TAIL))
    return float(np.mean(returns[-k:]))


def cell_summary(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The measures of one env × learner × condition over its seeds."""
    from airsled.metrics import bootstrap_ci

    runs = sorted(runs, key=lambda r: r["seed"])
    curves = np.array([r["eval_returns"] for r in runs], dtype=float)
    lo, hi = bootstrap_ci(curves) if len(runs) > 1 else (curves[0] * np.nan, curves[0] * np.nan)
    return {
        "seeds": [r["seed"] for r in runs],
        "n": len(runs),
        "eval_steps": runs[0]["eval_steps"],
        "eval_mean": [_num(v) for v in curves.mean(axis=0)],
        "eval_low": [_num(v) for v in lo],
        "eval_high": [_num(v) for v in hi],
        "auc": _ci(np.array([r["auc"] for r in runs])),
        "final_eval": _ci(np.array([r["final_eval"] for r in runs])),
        "continuing_avg_reward": _ci(np.array([r["continuing_avg_reward"] for r in runs])),
        "test_return": _ci(np.array([_test_tail(r["test_returns"]) for r in runs])),
        "interventions": _ci(np.array([r["interventions"] for r in runs], dtype=float)),
        "env_steps": _ci(np.array([r["total_steps"] for r in runs], dtype=float)),
        "exploration_steps": _ci(np.array([r["exploration_steps"] for r in runs], dtype=float)),
        "safety_overrides": _ci(np.array([r["safety_overrides"] for r in runs], dtype=float)),
    }


def _gap_stat(samples: np.ndarray) -> float:
    oracle, free, scheme = samples.mean(axis=0)
    gap = oracle - free
    return float((scheme - free) / gap) if gap != 0 else math.nan


def _gap_batched(samples: np.ndarray) -> np.ndarray:
    means = samples.mean(axis=1)
    gap = means[:, 0] - means[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return (means[:, 2] - means[:, 1]) / gap


def judge(
    aucs: dict[str, dict[int, float]], learner: str, oracle_gain: dict[int, float] | None = None
) -> dict[str, Any]:
    """The rule (module docstring) on one env × learner: ``aucs[condition][seed]``, and the
    oracle's final minus initial deployed return per seed (``oracle_gain``)."""
    from airsled.metrics import bootstrap_statistic

    out: dict[str, Any] = {"learner": learner, "headline": None}
    if "oracle" not in aucs or "reset-free" not in aucs:
        out["verdict"] = "not judged"
        out["why"] = "needs both the oracle and the reset-free condition"
        return out
    if oracle_gain is not None:
        gain = _ci(np.array([oracle_gain[s] for s in sorted(oracle_gain)]))
        out["oracle_gain"] = gain
        if not (gain["low"] is not None and gain["low"] > 0):
            out["verdict"] = "not learned"
            out["why"] = "the oracle's deployed return did not rise within the budget"
            return out
    seeds = sorted(set(aucs["oracle"]) & set(aucs["reset-free"]))
    pair = np.array([[aucs["oracle"][s], aucs["reset-free"][s]] for s in seeds])
    gap, g_lo, g_hi = bootstrap_statistic(
        pair,
        lambda a: float(a[:, 0].mean() - a[:, 1].mean()),
        batched=lambda b: b[..., 0].mean(axis=-1) - b[..., 1].mean(axis=-1),
    )
    out["gap"] = {"mean": _num(gap), "low": _num(g_lo), "high": _num(g_hi)}
    schemes = [c for c in ("scheme", "scheme-updates") if c in aucs]
    headline = "scheme-updates" if "scheme-updates" in schemes else "scheme"
    out["headline"] = headline if headline in aucs else None
    no_gap = not (math.isfinite(g_lo) and g_lo > 0)
    out["verdict"] = "no gap" if no_gap else None
    out["closed"] = {}
    for condition in schemes:
        common = [s for s in seeds if s in aucs[condition]]
        samples = np.array(
            [[aucs["oracle"][s], aucs["reset-free"][s], aucs[condition][s]] for s in common]
        )
        diff = float(samples[:, 2].mean() - samples[:, 1].mean())
        entry: dict[str, Any] = {"vs_reset_free": _num(diff)}
        if not no_gap:
            f, lo, hi = bootstrap_statistic(samples, _gap_stat, batched=_gap_batched)
            entry.update(mean=_num(f), low=_num(lo), high=_num(hi), verdict=_label(lo, hi))
        out["closed"][condition] = entry
    if not no_gap and out["headline"] in out["closed"]:
        out["verdict"] = out["closed"][out["headline"]]["verdict"]
    return out


def _label(lo: float, hi: float) -> str:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "none shown"
    if lo >= MOST:
        return "closes most"
    if lo > PART:
        return "closes part"
    if hi < 0:
        return "widens"
    return "none shown"


def summarise(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Every cell's measures and every env × learner's verdict, from the runs' results."""
    cells: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in results:
        cells.setdefault((r["env_id"], r["learner"], r["condition"]), []).append(r)
    envs: dict[str, Any] = {}
    for (env_id, learner, condition), runs in cells.items():
        envs.setdefault(env_id, {}).setdefault(learner, {"cells": {}})
        envs[env_id][learner]["cells"][condition] = cell_summary(runs)
    for env_id, learners in envs.items():
        for learner, doc in learners.items():
            aucs = {
                c: {r["seed"]: float(r["auc"]) for r in cells[(env_id, learner, c)]}
                for c in doc["cells"]
            }
            oracle = cells.get((env_id, learner, "oracle"), [])
            gain = {r["seed"]: r["final_eval"] - r["eval_returns"][0] for r in oracle}
            doc["verdict"] = judge(aucs, learner, gain if oracle else None)
    return {"envs": envs}


# ----------------------------------------------------------------------------- the run
def diverged(result: dict[str, Any]) -> bool:
    """Whether a run diverged: a non-finite return, or (the linear learners) a non-finite
    weight, which acts on as if it learned nothing while its returns stay finite."""
    values = [result["auc"], result["continuing_avg_reward"], *result["eval_returns"]]
    if result.get("weights_finite") is False:
        return True
    return not all(math.isfinite(float(v)) for v in values)


def run_study(
    plan: Plan,
    *,
    on_result: Callable[[dict[str, Any], int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every spec of ``plan`` (local processes, or the Ray cluster of ``--ray``); the
    results in the plan's order."""
    from airsled.studies.generalize.executors import run_local, run_ray

    if plan.options.ray:
        return run_ray(plan.specs, plan.options.ray, on_result=on_result)
    return run_local(plan.specs, plan.options.jobs, on_result=on_result)


def study_doc(plan: Plan, results: Sequence[dict[str, Any]], wall_s: float, command: str) -> dict:
    """``study.json``: what ran, with what, how long; the summary and every verdict."""
    import airsled

    cpu = sum(r["timing"]["cpu_s"] for r in results)
    return {
        "command": command,
        "version": airsled.__version__,
        "quick": plan.options.quick,
        "seeds": list(plan.options.run_seeds),
        "conditions": list(plan.options.conditions),
        "executor": f"ray {plan.options.ray}" if plan.options.ray else "local processes",
        "tasks": [
            {
                "env_id": p.task.env_id,
                "learners": p.learners,
                "skipped": p.skipped,
                "train_steps": p.task.train_steps,
                "explore_steps": p.task.explore_steps,
                "budget": _budget(plan, p.task.env_id),
                "eval_every": _every(plan, p.task.env_id),
                "eval_episodes": next(
                    (s.eval_episodes for s in plan.specs if s.env_id == p.task.env_id), None
                ),
                "test_every": p.task.test_every,
                "safety": p.task.safety,
                "note": p.task.note,
            }
            for p in plan.tasks
        ],
        "skipped_tasks": plan.skipped_tasks,
        "runs": len(results),
        "diverged": [list(map(str, _key(r))) for r in results if diverged(r)],
        "wall_s": wall_s,
        "cpu_s": cpu,
        "machine": f"{platform.machine()}, {_cores()} cores, Python {platform.python_version()}",
        "summary": summarise(results),
        "written": time.strftime("%Y-%m-%d %H:%M"),
    }


def _key(r: dict[str, Any]) -> tuple[Any, ...]:
    return (r["env_id"], r["learner"], r["condition"], r["seed"])


def _budget(plan: Plan, env_id: str) -> int | None:
    return next((s.budget for s in plan.specs if s.env_id == env_id), None)


def _every(plan: Plan, env_id: str) -> int | None:
    return next((s.eval_every for s in plan.specs if s.env_id == env_id), None)


def _cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def write_results(out: Path, doc: dict[str, Any], results: Sequence[dict[str, Any]]) -> None:
    """``study.json`` (the marker), ``runs.jsonl`` (one line per run) and ``tables/``."""
    from airsled.config import atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / MARKER, json.dumps(doc, indent=1))
    lines = "".join(json.dumps(r, sort_keys=True) + "\n" for r in results)
    atomic_write_text(out / "runs.jsonl", lines)
    tables = out / "tables"
    tables.mkdir(exist_ok=True)
    rows = ["env,learner,condition,measure,mean,low,high"]
    measures = ("auc", "final_eval", "continuing_avg_reward", "test_return", "interventions")
    for env_id, learners in doc["summary"]["envs"].items():
        for learner, ldoc in learners.items():
            for condition, cell in ldoc["cells"].items():
                for m in measures:
                    v = cell[m]
                    rows.append(
                        f"{env_id},{learner},{condition},{m},{_csv(v['mean'])},"
                        f"{_csv(v['low'])},{_csv(v['high'])}"
                    )
    atomic_write_text(tables / "cells.csv", "\n".join(rows) + "\n")
    header = "env,learner,gap,gap_low,gap_high,condition,closed,closed_low,closed_high,verdict"
    verdict_rows = [header]
    for env_id, learners in doc["summary"]["envs"].items():
        for learner, ldoc in learners.items():
            v = ldoc["verdict"]
            gap = v.get("gap", {})
            for condition, c in v.get("closed", {}).items():
                verdict_rows.append(
                    f"{env_id},{learner},{_csv(gap.get('mean'))},{_csv(gap.get('low'))},"
                    f"{_csv(gap.get('high'))},{condition},{_csv(c.get('mean'))},"
                    f"{_csv(c.get('low'))},{_csv(c.get('high'))},"
                    f"{c.get('verdict', v['verdict'])}"
                )
    atomic_write_text(tables / "verdicts.csv", "\n".join(verdict_rows) + "\n")


def _csv(v: Any) -> str:
    return "" if v is None else f"{v:.6g}"
