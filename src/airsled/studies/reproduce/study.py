"""``airsled reproduce``: the paper's studies regenerated in one command, each claim checked.

Studies (all simulated; parameters from the paper and params.py, readings in docs/reproduction.md):

``simulation``  Fig. 3. The 9 variants, 10 seeds (0-9), α = 0.01, ``ideal`` model, 101
                episodes; *stochastic* selection by default (the paper brings in ε-greedy only
                for the hardware, §4.2), ``--sim-selection`` to change it.
``selection-stochastic``, ``selection-deterministic``
                Fig. 4. PPO base with each selection mode. The paper ran it on the rig, so it
                takes the rig study's settings (``realistic`` model, α_rig, 5 seeds).
``rig``         Fig. 5, Table 2. The 9 variants, deterministic ε-greedy selection, 5 seeds
                (0-4), α = AgentParams.alpha_rig (1e-3), ``realistic`` model.

Then the control tests of Fig. 6 on the rig and simulation policies (best seed by combined
reward), the optimal controller of the ideal model (:mod:`airsled.experiments.optimal`) as
their ceiling, and every claim of :mod:`airsled.experiments.claims` with its verdict.

Every study runs the *powered* count of seeds (default 30, ``--powered-seeds``) and every claim
gets two verdicts from the same runs: at the paper's seed count (the first 10 / 5 seeds) and at
the powered count, each part with the smallest margin its CI can resolve
(:mod:`airsled.experiments.judge`).

The work is split: :mod:`~airsled.studies.plan` plans and runs the studies,
:mod:`~airsled.experiments.judge` judges the claims, this module runs them in order, and
:mod:`~airsled.studies.reproduce.report` renders the report.

Output (``DIR``)::

    REPORT.md                 self-contained report (figures linked relatively)
    reproduce.toml            the options, command, version and wall time of this run
    figures/*.png             Fig. 3-6 (Fig. 6 with the optimal controller as a panel)
    tables/*.csv              Table 2, selection, control tests, ceiling, claims, curves
    studies/<name>/           each study in the ``airsled train`` format (``airsled report``
                              and ``airsled control-test`` work on it)

:func:`reproduce` writes the studies' run directories; the command
(:mod:`airsled.studies.reproduce.command`) runs it in a staging folder beside ``DIR``, then the
report (:mod:`~airsled.studies.reproduce.report` and its files), and renames the folder into
place at the end, so an interrupted run never leaves a half-written ``DIR`` and never touches an
old one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from airsled.experiments import judge as judge_mod
from airsled.experiments.claims import ClaimResult
from airsled.experiments.judge import ClaimData, Judgement
from airsled.studies import plan as studies_mod
from airsled.studies.plan import (
    MARKER,
    POWERED_SEEDS,
    QUICK_EPISODES,
    QUICK_SEEDS,
    RIG_SEEDS,
    SIM_SEEDS,
    Ceiling,
    Options,
    Progress,
    ReproduceError,
    Study,
    StudyResult,
    plan_studies,
    settings_line,
)

__all__ = [
    "DEFAULT_OUT",
    "SIM_SEEDS",
    "RIG_SEEDS",
    "POWERED_SEEDS",
    "QUICK_SEEDS",
    "QUICK_EPISODES",
    "MARKER",
    "ReproduceError",
    "Options",
    "Study",
    "plan_studies",
    "total_units",
    "stage",
    "report_units",
    "reproduce",
]

DEFAULT_OUT = Path("reproduction")


@dataclass
class Reproduction:
    """Everything the report is made of."""

    options: Options
    out: Path
    command: str
    studies: dict[str, StudyResult] = field(default_factory=dict)
    ceilings: dict[str, Ceiling] = field(default_factory=dict)  # study name -> its ceiling
    #: the rig study's realistic-model ceiling (airsled.control.planner.realistic_ceiling)
    realistic_ceiling: dict[str, Any] | None = None
    claims: list[ClaimResult] = field(default_factory=list)  # at the paper's seed count
    #: the verdicts at the paper's count (``claims``) and at the powered count
    paper: Judgement | None = None
    powered: Judgement | None = None
    timings: dict[str, float] = field(default_factory=dict)
    figures: dict[str, str] = field(default_factory=dict)  # key -> path relative to DIR
    tables: dict[str, str] = field(default_factory=dict)
    started: str = ""
    wall_s: float = math.nan
    selection_matches_rig: bool = False

    def judgements(self) -> tuple[Judgement, Judgement]:
        """(paper count, powered count); a reproduction without a powered count has both equal."""
        paper = self.paper or Judgement("paper", {}, self.claims)
        return paper, self.powered or Judgement("powered", paper.seeds, paper.claims)


# --------------------------------------------------------------------------------------
# Progress: training episodes plus weighted post-processing stages
# --------------------------------------------------------------------------------------
#: Post-processing stages in episode-equivalents per training episode, so that the bar moves
#: at a roughly even speed (measured on 2 cores: training is about a third of the time).
STAGE_WEIGHTS: dict[str, float] = {
    "results": 1.1,  # metrics (bootstrap CIs), parquet, weights, learning-curve figure
    "control": 0.35,
    "ceiling": 0.25,
    "claims": 0.2,
    "report": 0.6,
}


def total_units(studies: Sequence[Study]) -> float:
    """The progress bar's total: every training episode plus the weighted stages."""
    episodes = sum(s.n_episodes for s in studies)
    return episodes * (1.0 + sum(STAGE_WEIGHTS.values()))


def paper_counts(results: Mapping[str, StudyResult]) -> dict[str, int]:
    """Seeds of the paper-count verdicts per claim study (:attr:`Study.n_paper`)."""
    return {
        "simulation": results["simulation"].study.n_paper,
        "selection": results["selection-stochastic"].study.n_paper,
        "rig": results["rig"].study.n_paper,
    }


def claim_data(results: Mapping[str, StudyResult], never_settles_s: float) -> ClaimData:
    """The claims' batches from finished studies (the rig study's control tests run)."""
    sel = {
        ("ppo", mode): results[f"selection-{mode}"].returns[("ppo", "base")]
        for mode in ("stochastic", "deterministic")
    }
    rig = results["rig"]
    assert rig.control is not None, "the rig study's control tests have not run"
    return ClaimData(
        results["simulation"].returns,
        sel,
        rig.returns,
        studies_mod.control_rows(rig.control, never_settles_s),
    )


@contextmanager
def stage(rep: Reproduction, progress: Progress, label: str, units: float) -> Iterator[None]:
    """Announce a stage on the bar, time it into ``rep.timings``, then advance the bar by its
    weight (:data:`STAGE_WEIGHTS`)."""
    progress(label, 0.0)
    t = time.perf_counter()
    yield
    rep.timings[label] = time.perf_counter() - t
    progress(label, units)


def report_units(rep: Reproduction) -> float:
    """The progress units of the report's stage (figures and tables)."""
    return sum(r.study.n_episodes for r in rep.studies.values()) * STAGE_WEIGHTS["report"]


def reproduce(
    root: Path,
    options: Options,
    *,
    out: Path | None = None,
    progress: Progress | None = None,
    on_episode: Callable[[Study, Any, Any], None] | None = None,
) -> Reproduction:
    """Run every study into ``root/studies/<name>`` (``airsled train`` run directories), then
    the control tests, the ceiling and the claims; the report is written by
    :mod:`airsled.studies.reproduce.report` and its files.

    ``out``: the folder ``root`` becomes (the report's command names it; default ``root``).
    ``on_episode(study, spec, record)`` is called after every training episode (TensorBoard).
    """
    from airsled.experiments import rundir
    from airsled.experiments.control import CONTROL_STEPS, control_test_dir

    progress = progress or (lambda description, units: None)
    out = root if out is None else out
    studies = plan_studies(options)
    rep = Reproduction(
        options, out, options.command(out), started=datetime.now(UTC).isoformat(timespec="seconds")
    )
    n_episodes = sum(s.n_episodes for s in studies)
    runs_by_study = {}
    for study in studies:
        t = time.perf_counter()
        runs_by_study[study.name] = studies_mod.run_study(
            study,
            options.n_jobs,
            progress,
            root=root,
            rig_profile=options.rig_profile,
            on_episode=on_episode,
        )
        rep.timings[f"training: {study.name}"] = time.perf_counter() - t

    for study in studies:
        with stage(rep, progress, f"results: {study.name}",
                   study.n_episodes * STAGE_WEIGHTS["results"]):  # fmt: skip
            path = root / "studies" / study.name
            runs = runs_by_study.pop(study.name)
            title = f"{study.figure}: {study.name} study ({settings_line(study)})"
            doc = rundir.write_results(path, study.config, runs, title=title)
            returns = rundir.test_returns_by_variant(rundir.read_episodes(path))
            rep.studies[study.name] = StudyResult(
                study, path, doc, returns, pinned=studies_mod.pinned_share(runs)
            )

    tested = ("rig", "simulation")
    tested_runs = sum(rep.studies[name].study.n_runs for name in tested)
    for name in tested:
        res = rep.studies[name]
        share = res.study.n_runs / tested_runs
        with stage(rep, progress, f"control tests: {name}",
                   n_episodes * STAGE_WEIGHTS["control"] * share):  # fmt: skip
            res.control = control_test_dir(res.path)["results"]

    with stage(rep, progress, "optimal controller (DP)", n_episodes * STAGE_WEIGHTS["ceiling"]):
        sim_profile = rep.studies["simulation"].study.config.rig
        rig_profile = rep.studies["rig"].study.config.rig
        rep.ceilings["simulation"] = studies_mod.solve_ceiling(sim_profile, options.dp_grid)
        if rig_profile.replace(model="ideal") == sim_profile.replace(model="ideal"):
            rep.ceilings["rig"] = rep.ceilings["simulation"]
        else:
            rep.ceilings["rig"] = studies_mod.solve_ceiling(rig_profile, options.dp_grid)
        if rig_profile.model == "realistic":  # its own ceiling (docs/control.md)
            from airsled.control.planner import plan_dp, realistic_ceiling

            dp = plan_dp(rig_profile, nx=options.dp_grid, nv=options.dp_grid)
            _, result = realistic_ceiling(rig_profile, controller=dp)
            rep.realistic_ceiling = {**result.summary(), "grid": options.dp_grid}

    with stage(rep, progress, "claims (bootstrap CIs)", n_episodes * STAGE_WEIGHTS["claims"]):
        data = claim_data(rep.studies, CONTROL_STEPS * rig_profile.dt)
        rep.selection_matches_rig = np.array_equal(
            data.selection[("ppo", "deterministic")], data.rig[("ppo", "base")]
        )
        rep.paper, rep.powered = judge_mod.judge_counts(
            data, paper_counts(rep.studies), data.n_seeds(), jobs=options.n_jobs
        )
        rep.claims = rep.paper.claims
    return rep
