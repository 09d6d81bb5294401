"""``airsled reproduce``: the paper's studies regenerated in one command, each claim checked.

Studies (all simulated; parameters from SPEC.md, readings in docs/reproduction.md):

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
:mod:`~airsled.experiments.judge` judges the claims, :mod:`~airsled.studies.reproduce.report`
renders the report; this module runs them in order.

Output (``DIR``)::

    REPORT.md                 self-contained report (figures linked relatively)
    reproduce.toml            the options, command, version and wall time of this run
    figures/*.png             Fig. 3-6 (Fig. 6 with the optimal controller as a panel)
    tables/*.csv              Table 2, selection, control tests, ceiling, claims, curves
    studies/<name>/           each study in the ``airsled train`` format (``airsled report``
                              and ``airsled control-test`` work on it)

Everything is written into a staging folder beside ``DIR`` and renamed into place at the end,
so an interrupted run never leaves a half-written ``DIR`` and never touches an old one.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from airsled.config import atomic_write_text
from airsled.experiments import judge as judge_mod
from airsled.experiments.judge import ClaimData
from airsled.studies import plan as studies_mod
from airsled.studies.plan import (
    MARKER,
    POWERED_SEEDS,
    QUICK_EPISODES,
    QUICK_SEEDS,
    RIG_SEEDS,
    SIM_SEEDS,
    Options,
    Progress,
    ReproduceError,
    Study,
    StudyResult,
    check_out_dir,
    plan_studies,
)
from airsled.studies.reproduce.report import (
    REPORT_SECTIONS,
    Reproduction,
    render_report,
    settings_line,
)
from airsled.studies.reproduce.report_files import write_figures, write_marker, write_tables

__all__ = [
    "DEFAULT_OUT",
    "SIM_SEEDS",
    "RIG_SEEDS",
    "POWERED_SEEDS",
    "QUICK_SEEDS",
    "QUICK_EPISODES",
    "REPORT_SECTIONS",
    "MARKER",
    "ReproduceError",
    "Options",
    "Study",
    "plan_studies",
    "check_out_dir",
    "total_units",
    "reproduce",
]

DEFAULT_OUT = Path("reproduction")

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


def reproduce(
    out: Path,
    options: Options,
    *,
    progress: Progress | None = None,
    started: float | None = None,
    on_episode: Callable[[Study, Any, Any], None] | None = None,
) -> Reproduction:
    """Run every study, the control tests, the ceiling and the claims; write DIR (see module).

    ``on_episode(study, spec, record)`` is called after every training episode (TensorBoard).
    """
    from airsled.experiments import rundir
    from airsled.experiments.control import CONTROL_STEPS, control_test_dir

    t_start = time.perf_counter() if started is None else started
    progress = progress or (lambda description, units: None)
    check_out_dir(out, options.overwrite)
    studies = plan_studies(options)
    rep = Reproduction(
        options, out, options.command(out), started=datetime.now(UTC).isoformat(timespec="seconds")
    )
    staging = studies_mod.staging_dir(out)
    if staging.exists():
        shutil.rmtree(staging)  # a leftover of an interrupted reproduce into the same DIR
    staging.mkdir(parents=True)
    n_episodes = sum(s.n_episodes for s in studies)

    @contextmanager
    def stage(label: str, units: float) -> Iterator[None]:
        """Announce a stage on the bar, time it, then advance the bar by its weight."""
        progress(label, 0.0)
        t = time.perf_counter()
        yield
        rep.timings[label] = time.perf_counter() - t
        progress(label, units)

    try:
        runs_by_study = {}
        for study in studies:
            t = time.perf_counter()
            runs_by_study[study.name] = studies_mod.run_study(
                study,
                options.n_jobs,
                progress,
                root=staging,
                rig_profile=options.rig_profile,
                on_episode=on_episode,
            )
            rep.timings[f"training: {study.name}"] = time.perf_counter() - t

        for study in studies:
            with stage(f"results: {study.name}", study.n_episodes * STAGE_WEIGHTS["results"]):
                path = staging / "studies" / study.name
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
            with stage(f"control tests: {name}", n_episodes * STAGE_WEIGHTS["control"] * share):
                res.control = control_test_dir(res.path)["results"]

        with stage("optimal controller (DP)", n_episodes * STAGE_WEIGHTS["ceiling"]):
            sim_profile = rep.studies["simulation"].study.config.rig
            rig_profile = rep.studies["rig"].study.config.rig
            rep.ceilings["simulation"] = studies_mod.solve_ceiling(sim_profile, options.dp_grid)
            if rig_profile.replace(model="ideal") == sim_profile.replace(model="ideal"):
                rep.ceilings["rig"] = rep.ceilings["simulation"]
            else:
                rep.ceilings["rig"] = studies_mod.solve_ceiling(rig_profile, options.dp_grid)

        with stage("claims (bootstrap CIs)", n_episodes * STAGE_WEIGHTS["claims"]):
            data = claim_data(rep.studies, CONTROL_STEPS * rig_profile.dt)
            rep.selection_matches_rig = np.array_equal(
                data.selection[("ppo", "deterministic")], data.rig[("ppo", "base")]
            )
            rep.paper, rep.powered = judge_mod.judge_counts(
                data, paper_counts(rep.studies), data.n_seeds(), jobs=options.n_jobs
            )
            rep.claims = rep.paper.claims

        with stage("figures and tables", n_episodes * STAGE_WEIGHTS["report"]):
            write_figures(rep, staging)
            write_tables(rep, staging)
        rep.wall_s = time.perf_counter() - t_start
        atomic_write_text(staging / "REPORT.md", render_report(rep))
        write_marker(rep, staging)
        studies_mod.swap_into_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    for res in rep.studies.values():
        res.path = out / "studies" / res.study.name
    return rep
