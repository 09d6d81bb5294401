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

import csv
import dataclasses
import io
import json
import math
import os
import platform
import shlex
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from airsled import __version__
from airsled.config import (
    RunConfig,
    atomic_write_bytes,
    atomic_write_text,
    load_profile,
    save_config,
)
from airsled.experiments import claims as claims_mod
from airsled.experiments.claims import (
    DOES_NOT_HOLD,
    HOLDS,
    INCONCLUSIVE,
    PAPER_CONTROL_TEST,
    ClaimResult,
    Key,
    key_label,
)
from airsled.metrics import (
    CONFIDENCE,
    FINAL_K,
    N_RESAMPLES,
    PAPER_TABLE2,
    SIGMA_THRESHOLD,
    settling_time,
    variant_label,
)
from airsled.params import ALGORITHMS, SELECTIONS, VARIANTS, AgentParams, RigProfile

__all__ = [
    "DEFAULT_OUT",
    "SIM_SEEDS",
    "RIG_SEEDS",
    "QUICK_SEEDS",
    "QUICK_EPISODES",
    "REPORT_SECTIONS",
    "ReproduceError",
    "Options",
    "Study",
    "plan_studies",
    "check_out_dir",
    "total_units",
    "reproduce",
]

DEFAULT_OUT = Path("reproduction")
SIM_SEEDS = 10  # paper §3.3: seeds 0-9 in simulation
RIG_SEEDS = 5  # paper §5: seeds 0-4 on the rig
QUICK_SEEDS = 3  # --quick: for CI and tests, not for conclusions
QUICK_EPISODES = 21  # --quick: test episodes 0, 4, ..., 20 (six, so "early" = tests 1-5)
MIN_EPISODES = 5  # two test episodes (0 and 4): the least a learning curve needs
DP_GRID = 241  # default (x, v) grid of the optimal controller (docs/optimal.md)
DP_GRID_QUICK = 121  # --quick: 4x fewer nodes, ceiling 0.5 % lower (docs/optimal.md)
MARKER = "reproduce.toml"  # marks a directory as written by airsled reproduce
SETTLE_NEVER = "–"
FIGURE_DPI = 100  # the report's figures (checked into docs/reproduction/)

#: The report's sections, in order (``tests/test_reproduce.py`` checks each is present).
REPORT_SECTIONS = (
    "## Summary",
    "## Claims",
    "## Simulation study (Fig. 3)",
    "## Selection study (Fig. 4)",
    "## Rig study (Fig. 5, Table 2)",
    "## Control tests (Fig. 6)",
    "## The ceiling: optimal control of the ideal model",
    "## Readings",
    "## Files",
    "## Timing",
)

Progress = Callable[[str, float], None]  # (description, units advanced)


class ReproduceError(ValueError):
    """An option or the output directory is wrong; the message says how to fix it."""


# --------------------------------------------------------------------------------------
# Options and the plan of studies
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Options:
    """The flags of ``airsled reproduce``."""

    quick: bool = False
    seeds: int | None = None  # seeds 0..N-1 in every study (default: 10 sim, 5 rig)
    episodes: int | None = None  # episodes per run in every study (default: 101)
    jobs: int = 0  # parallel runs; 0 = all cores
    rig_profile: Path | None = None  # rig profile TOML for the rig and selection studies
    sim_selection: str = "stochastic"
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.seeds is not None and self.seeds < 1:
            raise ReproduceError(f"--seeds must be a number of seeds >= 1, got {self.seeds}")
        if self.episodes is not None and self.episodes < MIN_EPISODES:
            raise ReproduceError(
                f"--episodes must be >= {MIN_EPISODES} (test episodes 0 and 4 at least), "
                f"got {self.episodes}"
            )
        if self.jobs < 0:
            raise ReproduceError(f"--jobs must be >= 0 (0 = all cores), got {self.jobs}")
        if self.sim_selection not in SELECTIONS:
            raise ReproduceError(
                f"unknown --sim-selection {self.sim_selection!r}; choose from "
                f"{', '.join(SELECTIONS)}"
            )

    @property
    def reduced(self) -> bool:
        """Smaller than the paper's studies (``--quick`` or fewer seeds / episodes)."""
        return (
            self.quick
            or (self.seeds is not None and self.seeds < SIM_SEEDS)
            or (self.episodes is not None and self.episodes < 101)
        )

    def n_seeds(self, paper: int) -> int:
        if self.seeds is not None:
            return self.seeds
        return QUICK_SEEDS if self.quick else paper

    @property
    def n_episodes(self) -> int:
        if self.episodes is not None:
            return self.episodes
        return QUICK_EPISODES if self.quick else 101

    @property
    def n_jobs(self) -> int:
        return self.jobs or os.cpu_count() or 1

    @property
    def dp_grid(self) -> int:
        return DP_GRID_QUICK if self.quick else DP_GRID

    def command(self, out: Path) -> str:
        """The command line that reruns exactly this reproduction."""
        args = ["airsled", "reproduce", "--out", str(out)]
        if self.quick:
            args.append("--quick")
        if self.seeds is not None:
            args += ["--seeds", str(self.seeds)]
        if self.episodes is not None:
            args += ["--episodes", str(self.episodes)]
        if self.jobs:
            args += ["--jobs", str(self.jobs)]
        if self.rig_profile is not None:
            args += ["--rig-profile", str(self.rig_profile)]
        if self.sim_selection != "stochastic":
            args += ["--sim-selection", self.sim_selection]
        if self.overwrite:
            args.append("--overwrite")
        return shlex.join(args)


@dataclass(frozen=True)
class Study:
    """One grid of runs and what it reproduces."""

    name: str
    figure: str  # the paper's figure / table
    config: RunConfig
    reading: str  # how its settings were read from the paper

    @property
    def n_runs(self) -> int:
        c = self.config
        return len(c.algos) * len(c.variants) * len(c.seeds)

    @property
    def n_episodes(self) -> int:
        return self.n_runs * self.config.scheme.n_episodes

    def train_command(self, rig_profile: Path | None) -> str:
        """The ``airsled train`` command that reruns this study on its own."""
        c = self.config
        algos = "all" if c.algos == ALGORITHMS else ",".join(c.algos)
        variants = "all" if c.variants == VARIANTS else ",".join(c.variants)
        seeds = c.seeds
        seed_text = (
            f"{seeds[0]}-{seeds[-1]}"
            if len(seeds) > 1 and seeds == tuple(range(seeds[0], seeds[-1] + 1))
            else ",".join(map(str, seeds))
        )
        args = ["airsled", "train", "--algo", algos, "--variant", variants]
        args += ["--selection", c.selection, "--seeds", seed_text]
        args += ["--episodes", str(c.scheme.n_episodes), "--model", c.rig.model]
        args += ["--alpha", f"{c.agent.alpha:g}"]
        if rig_profile is not None and self.name != "simulation":
            args += ["--rig-profile", str(rig_profile)]
        args += ["--out", f"studies/{self.name}"]
        return shlex.join(args)


def _rig_profile(options: Options) -> RigProfile:
    base = RigProfile() if options.rig_profile is None else load_profile(options.rig_profile)
    return base.replace(model="realistic")


def plan_studies(options: Options) -> list[Study]:
    """The four grids of a reproduction, in the order they run."""
    agent = AgentParams()
    sim_seeds = tuple(range(options.n_seeds(SIM_SEEDS)))
    rig_seeds = tuple(range(options.n_seeds(RIG_SEEDS)))
    rig = _rig_profile(options)
    rig_agent = agent.replace(alpha=agent.alpha_rig)

    def config(**kw: Any) -> RunConfig:
        cfg = RunConfig(**kw)
        return dataclasses.replace(cfg, scheme=cfg.scheme.replace(n_episodes=options.n_episodes))

    simulation = Study(
        "simulation",
        "Fig. 3",
        config(
            algos=ALGORITHMS,
            variants=VARIANTS,
            selection=options.sim_selection,
            seeds=sim_seeds,
            agent=agent,
            rig=RigProfile(model="ideal"),
        ),
        f"{options.sim_selection} selection (the paper brings in deterministic ε-greedy only as "
        "a change for the hardware, §4.2"
        + ("" if options.sim_selection == "stochastic" else "; changed here by --sim-selection")
        + f"), α = {agent.alpha:g} (Table 1), ideal model (§3.3), {len(sim_seeds)} seeds "
        f"(paper: {SIM_SEEDS}, seeds 0–9)",
    )
    selection = [
        Study(
            f"selection-{mode}",
            "Fig. 4",
            config(
                algos=("ppo",),
                variants=("base",),
                selection=mode,
                seeds=rig_seeds,
                agent=rig_agent,
                rig=rig,
            ),
            "PPO base; the paper ran Fig. 4 on the rig, so this study takes the rig study's "
            f"settings (realistic model, α_rig = {agent.alpha_rig:g}, {len(rig_seeds)} seeds), "
            "and its deterministic arm is the rig study's PPO base",
        )
        for mode in ("stochastic", "deterministic")
    ]
    rig_study = Study(
        "rig",
        "Fig. 5, Table 2",
        config(
            algos=ALGORITHMS,
            variants=VARIANTS,
            selection="deterministic",
            seeds=rig_seeds,
            agent=rig_agent,
            rig=rig,
        ),
        f"deterministic ε-greedy selection (§4.2), α = α_rig = {agent.alpha_rig:g} (Table 1 "
        "footnote b prints '10e-4', read as 1e-3), the realistic model standing in for the "
        "physical rig"
        + (f" with the rig profile {options.rig_profile}" if options.rig_profile else "")
        + f", {len(rig_seeds)} seeds (paper: {RIG_SEEDS}, seeds 0–4)",
    )
    return [simulation, *selection, rig_study]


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


# --------------------------------------------------------------------------------------
# The output directory
# --------------------------------------------------------------------------------------
def check_out_dir(out: Path, overwrite: bool) -> None:
    """An existing DIR is replaced only with ``overwrite`` and only if reproduce wrote it."""
    if out.exists():
        if not out.is_dir():
            raise ReproduceError(f"{out} exists and is not a directory; choose another --out")
        if not overwrite:
            raise ReproduceError(
                f"{out} already exists; choose another --out or pass --overwrite to replace it"
            )
        if any(out.iterdir()) and not (out / MARKER).exists():
            raise ReproduceError(
                f"{out} exists and was not written by airsled reproduce (no {MARKER}); "
                "refusing to replace it"
            )
    probe = out.absolute().parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        raise ReproduceError(f"cannot write into {probe}; choose a writable --out")


def _staging(out: Path) -> Path:
    return out.absolute().parent / f".{out.name}.partial"


def _swap_into_place(staging: Path, out: Path) -> None:
    old = out.absolute().parent / f".{out.name}.old"
    if old.exists():
        shutil.rmtree(old)
    if out.exists():
        out.rename(old)
    staging.rename(out)
    if old.exists():
        shutil.rmtree(old)


# --------------------------------------------------------------------------------------
# Running the studies
# --------------------------------------------------------------------------------------
@dataclass
class StudyResult:
    """A finished study: its run directory, metrics.json, test returns and control tests."""

    study: Study
    path: Path
    doc: dict[str, Any]  # metrics.json
    returns: dict[Key, np.ndarray]  # test returns (n_seeds, n_tests)
    control: dict[tuple[str, str], dict[str, Any]] | None = None


@dataclass
class Ceiling:
    """The optimal controller's control test on a profile's ideal model (the ceiling)."""

    profile: RigProfile
    values: dict[str, float]
    trajectories: dict[str, np.ndarray]  # "x0=0.2" -> x after each step (400 samples)
    settling: dict[str, float | None]


@dataclass
class Reproduction:
    """Everything the report is made of."""

    options: Options
    out: Path
    command: str
    studies: dict[str, StudyResult] = field(default_factory=dict)
    ceilings: dict[str, Ceiling] = field(default_factory=dict)  # study name -> its ceiling
    claims: list[ClaimResult] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    figures: dict[str, str] = field(default_factory=dict)  # key -> path relative to DIR
    tables: dict[str, str] = field(default_factory=dict)
    started: str = ""
    wall_s: float = math.nan
    selection_matches_rig: bool = False


def _run_study(
    study: Study,
    root: Path,
    jobs: int,
    progress: Progress,
    rig_profile: Path | None,
    on_episode: Callable[[Study, Any, Any], None] | None = None,
) -> tuple[Path, dict[Any, Any]]:
    from airsled.experiments.runner import execute

    path = root / "studies" / study.name
    path.mkdir(parents=True)
    save_config(
        study.config,
        path / "config.toml",
        airsled_version=__version__,
        command=study.train_command(rig_profile),
    )

    def episode_done(spec: Any, rec: Any) -> None:
        progress(f"training: {study.name}", 1.0)
        if on_episode is not None:
            on_episode(study, spec, rec)

    runs = execute(study.config, None, jobs=jobs, on_episode=episode_done)
    return path, runs


def _control_rows(control: Mapping[Key, Mapping[str, Any]], steps_s: float) -> dict[Key, Any]:
    """Per variant, one row per seed: combined reward and censored settling times."""
    out = {}
    for key, entry in control.items():
        rows = []
        for seed in sorted(entry["seeds"]):
            r = entry["seeds"][seed]
            rows.append(
                [
                    r["combined"],
                    *(
                        steps_s if r[s]["settling_time"] is None else r[s]["settling_time"]
                        for s in ("x0=0.2", "x0=1.0")
                    ),
                ]
            )
        out[key] = np.array(rows, dtype=float)  # columns: claims.CONTROL_COLUMNS
    return out


def _solve_ceiling(profile: RigProfile, grid: int) -> Ceiling:
    from airsled.experiments import optimal

    ideal = profile.replace(model="ideal")
    policy = optimal.solve(ideal, nx=grid, nv=grid)
    values = optimal.control_test_ceiling(policy=policy)
    trajectories, settling = {}, {}
    for x0 in optimal.CONTROL_TEST_STARTS:
        run = optimal.simulate(policy, x0=x0, steps=optimal.CONTROL_TEST_STEPS)
        key = f"x0={x0:.1f}"
        # x after each step, as the learned controllers' traces (scheme.run_control_test)
        trajectories[key] = run.x[1:].copy()
        settling[key] = settling_time(run.x[1:], ideal.target, ideal.dt)
    return Ceiling(ideal, values, trajectories, settling)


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
    staging = _staging(out)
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
            runs_by_study[study.name] = _run_study(
                study, staging, options.n_jobs, progress, options.rig_profile, on_episode
            )
            rep.timings[f"training: {study.name}"] = time.perf_counter() - t

        for study in studies:
            with stage(f"results: {study.name}", study.n_episodes * STAGE_WEIGHTS["results"]):
                path, runs = runs_by_study.pop(study.name)
                title = f"{study.figure}: {study.name} study ({_settings_line(study)})"
                doc = rundir.write_results(path, study.config, runs, title=title)
                returns = rundir.test_returns_by_variant(rundir.read_episodes(path))
                rep.studies[study.name] = StudyResult(study, path, doc, returns)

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
            rep.ceilings["simulation"] = _solve_ceiling(sim_profile, options.dp_grid)
            if rig_profile.replace(model="ideal") == sim_profile.replace(model="ideal"):
                rep.ceilings["rig"] = rep.ceilings["simulation"]
            else:
                rep.ceilings["rig"] = _solve_ceiling(rig_profile, options.dp_grid)

        with stage("claims (bootstrap CIs)", n_episodes * STAGE_WEIGHTS["claims"]):
            sel = {
                ("ppo", mode): rep.studies[f"selection-{mode}"].returns[("ppo", "base")]
                for mode in ("stochastic", "deterministic")
            }
            rep.selection_matches_rig = np.array_equal(
                sel[("ppo", "deterministic")], rep.studies["rig"].returns[("ppo", "base")]
            )
            never_settles = CONTROL_STEPS * rig_profile.dt  # censored settling time, s
            rep.claims = claims_mod.evaluate_all(
                rep.studies["simulation"].returns,
                sel,
                rep.studies["rig"].returns,
                _control_rows(rep.studies["rig"].control, never_settles),
            )

        with stage("figures and tables", n_episodes * STAGE_WEIGHTS["report"]):
            _write_figures(rep, staging)
            _write_tables(rep, staging)
        rep.wall_s = time.perf_counter() - t_start
        atomic_write_text(staging / "REPORT.md", render_report(rep))
        _write_marker(rep, staging)
        _swap_into_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    for res in rep.studies.values():
        res.path = out / "studies" / res.study.name
    return rep


# --------------------------------------------------------------------------------------
# Figures and tables
# --------------------------------------------------------------------------------------
def _control_panels(
    control: Mapping[Key, Mapping[str, Any]], ceiling: Ceiling
) -> dict[Any, dict[str, Any]]:
    panels: dict[Any, dict[str, Any]] = {}
    for key, entry in control.items():
        best = entry["best"]
        panels[key] = {
            s: {
                "x": best[s]["x"],
                "reward": best[s]["reward"],
                "settling_time": best[s]["settling_time"],
            }
            for s in ("x0=0.2", "x0=1.0")
        }
    panels["Optimal (DP, ideal model)"] = {
        s: {
            "x": ceiling.trajectories[s],
            "reward": ceiling.values[f"reward_{s[3:]}"],
            "settling_time": ceiling.settling[s],
        }
        for s in ("x0=0.2", "x0=1.0")
    }
    return panels


def _write_figures(rep: Reproduction, root: Path) -> None:
    from airsled.experiments.figures import plot_control_test, plot_selection

    figs = root / "figures"
    figs.mkdir()
    for name, fig in (("simulation", "fig3_simulation.png"), ("rig", "fig5_rig.png")):
        # write_results drew the study's learning curves (Fig. 3 / Fig. 5 layout) with a title
        shutil.copyfile(root / "studies" / name / "figures" / "learning_curves.png", figs / fig)
        rep.figures[name] = f"figures/{fig}"
    sel = {
        mode: rep.studies[f"selection-{mode}"].returns[("ppo", "base")]
        for mode in ("stochastic", "deterministic")
    }
    rig_cfg = rep.studies["rig"].study.config
    plot_selection(
        sel,
        figs / "fig4_selection.png",
        title=f"Fig. 4: PPO action selection ({rig_cfg.rig.model} model, "
        f"α = {rig_cfg.agent.alpha:g}, {len(rig_cfg.seeds)} seeds)",
    )
    rep.figures["selection"] = "figures/fig4_selection.png"
    for name in ("rig", "simulation"):
        res = rep.studies[name]
        cfg = res.study.config
        path = figs / f"fig6_control_{name}.png"
        plot_control_test(
            _control_panels(res.control, rep.ceilings[name]),
            path,
            target=cfg.rig.target,
            dt=cfg.rig.dt,
            title=f"Fig. 6: control tests of the {name} study's best seeds ({cfg.rig.model} "
            "model); last panel: the optimal controller of the ideal model",
        )
        rep.figures[f"control-{name}"] = f"figures/{path.name}"
    for png in sorted(figs.glob("*.png")):
        _shrink_png(png)


def _shrink_png(path: Path, dpi: float = FIGURE_DPI) -> None:
    """Resample a figure to ``dpi`` and store it with a 256-colour palette (about 3x smaller):
    the report's figures are checked into docs/, so they are kept small."""
    from PIL import Image

    with Image.open(path) as im:
        src_dpi = float(im.info.get("dpi", (dpi, dpi))[0]) or dpi
        rgb = im.convert("RGB")
    if src_dpi > dpi:
        w, h = rgb.size
        rgb = rgb.resize((round(w * dpi / src_dpi), round(h * dpi / src_dpi)), Image.LANCZOS)
    small = rgb.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    buf = io.BytesIO()
    small.save(buf, format="PNG", optimize=True, dpi=(dpi, dpi))
    atomic_write_bytes(path, buf.getvalue())


def _csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if v is None or (isinstance(v, float) and not math.isfinite(v))
                         else v for v in row])  # fmt: skip
    atomic_write_text(path, buf.getvalue())


def _summaries(res: StudyResult) -> list[tuple[str, str, dict[str, Any]]]:
    v = res.doc["variants"]
    return [(a, var, v[a][var]) for a in v for var in v[a]]


def _early(summary: Mapping[str, Any]) -> float:
    return float(claims_mod.early_return(np.array([summary["mean"]])[np.newaxis, ...])[0])


def _write_tables(rep: Reproduction, root: Path) -> None:
    tdir = root / "tables"
    tdir.mkdir()
    paper = {(r.algorithm, r.variant): r for r in PAPER_TABLE2}
    header = [
        "algorithm", "variant", "label", "max_avg_reward", "max_avg_ci_low", "max_avg_ci_high",
        "ttbm", "sigma4_first", "sigma4_total", "early_return", "final_return", "final_ci_low",
        "final_ci_high", "n_seeds", "n_tests",
    ]  # fmt: skip
    for name in ("simulation", "rig"):
        rows = []
        for a, var, s in _summaries(rep.studies[name]):
            row = [
                a, var, variant_label(a, var), s["max_avg_reward"], *s["max_avg_reward_ci"],
                s["ttbm"], s["sigma4_first"], s["sigma4_total"], _early(s), s["final_mean"],
                *s["final_ci"], s["n_seeds"], s["n_tests"],
            ]  # fmt: skip
            if name == "rig":
                p = paper.get((a, var))
                row += [p.max_avg_reward, p.ttbm, p.sigma4_first, p.sigma4_total] if p else [""] * 4
            rows.append(row)
        extra = ["paper_max_avg_reward", "paper_ttbm", "paper_sigma4_first", "paper_sigma4_total"]
        _csv(tdir / f"table2_{name}.csv", header + (extra if name == "rig" else []), rows)
        rep.tables[f"table2-{name}"] = f"tables/table2_{name}.csv"

    rows = []
    for mode in ("stochastic", "deterministic"):
        s = rep.studies[f"selection-{mode}"].doc["variants"]["ppo"]["base"]
        rows.append(
            [mode, s["max_avg_reward"], *s["max_avg_reward_ci"], _early(s), s["final_mean"],
             *s["final_ci"], s["n_seeds"]]
        )  # fmt: skip
    _csv(
        tdir / "selection.csv",
        ["selection", "max_avg_reward", "max_avg_ci_low", "max_avg_ci_high", "early_return",
         "final_return", "final_ci_low", "final_ci_high", "n_seeds"],
        rows,
    )  # fmt: skip
    rep.tables["selection"] = "tables/selection.csv"

    for name in ("rig", "simulation"):
        ceiling = rep.ceilings[name].values["combined"]
        rows = []
        for (a, var), e in rep.studies[name].control.items():
            b = e["best"]
            rows.append(
                [a, var, variant_label(a, var), e["best_seed"], b["x0=0.2"]["reward"],
                 b["x0=1.0"]["reward"], b["combined"], b["combined"] / ceiling,
                 b["x0=0.2"]["settling_time"], b["x0=1.0"]["settling_time"]]
            )  # fmt: skip
        _csv(
            tdir / f"control_{name}.csv",
            ["algorithm", "variant", "label", "best_seed", "reward_0.2", "reward_1.0",
             "combined", "ratio_to_ceiling", "settling_0.2_s", "settling_1.0_s"],
            rows,
        )  # fmt: skip
        rep.tables[f"control-{name}"] = f"tables/control_{name}.csv"

    rows = []
    for name, c in rep.ceilings.items():
        v = c.values
        rows.append(
            [name, v["reward_0.2"], v["reward_1.0"], v["combined"], v["predicted_0.2"],
             v["predicted_1.0"], v["gap_0.2"], v["gap_1.0"], c.settling["x0=0.2"],
             c.settling["x0=1.0"], v["nx"], v["nv"], v["horizon"], v["solve_seconds"]]
        )  # fmt: skip
    _csv(
        tdir / "ceiling.csv",
        ["for_study", "reward_0.2", "reward_1.0", "combined", "predicted_0.2", "predicted_1.0",
         "gap_0.2", "gap_1.0", "settling_0.2_s", "settling_1.0_s", "nx", "nv", "horizon",
         "solve_s"],
        rows,
    )  # fmt: skip
    rep.tables["ceiling"] = "tables/ceiling.csv"

    rows = []
    for c in rep.claims:
        for p in c.parts:
            values = "; ".join(f"{key_label(k)}={v:.4g}" for k, v in p.values.items())
            rows.append(
                [c.spec.id, c.spec.study, c.spec.text, p.comparison.label, p.comparison.measure,
                 p.comparison.formula(), values, p.margin, p.low, p.high, p.verdict, c.verdict]
            )  # fmt: skip
    _csv(
        tdir / "claims.csv",
        ["id", "study", "claim", "part", "measure", "margin", "values", "margin_point",
         "ci_low", "ci_high", "part_verdict", "claim_verdict"],
        rows,
    )  # fmt: skip
    rep.tables["claims"] = "tables/claims.csv"
    claims_doc = {"airsled_version": __version__, "claims": [c.to_dict() for c in rep.claims]}
    atomic_write_text(tdir / "claims.json", json.dumps(claims_doc, indent=1, ensure_ascii=False))
    rep.tables["claims-json"] = "tables/claims.json"

    rows = []
    for name, res in rep.studies.items():
        test_every = res.study.config.scheme.test_every
        for a, var, s in _summaries(res):
            for i, (m, sd, lo, hi) in enumerate(
                zip(s["mean"], s["std"], s["ci_low"], s["ci_high"], strict=True)
            ):
                rows.append([name, a, var, i, i * test_every, m, sd, lo, hi])
    _csv(
        tdir / "curves.csv",
        ["study", "algorithm", "variant", "test_index", "episode", "mean", "std", "ci_low",
         "ci_high"],
        rows,
    )  # fmt: skip
    rep.tables["curves"] = "tables/curves.csv"


def _write_marker(rep: Reproduction, root: Path) -> None:
    o = rep.options
    doc = {
        "airsled_version": __version__,
        "command": rep.command,
        "started": rep.started,
        "wall_s": round(rep.wall_s, 2),
        "options": {
            "quick": o.quick,
            "seeds": o.seeds if o.seeds is not None else "default",
            "episodes": o.n_episodes,
            "jobs": o.n_jobs,
            "rig_profile": str(o.rig_profile) if o.rig_profile else "",
            "sim_selection": o.sim_selection,
        },
        "verdicts": {c.spec.id: c.verdict for c in rep.claims},
        "timings_s": {k: round(v, 3) for k, v in rep.timings.items()},
    }
    atomic_write_text(root / MARKER, tomli_w.dumps(doc))


# --------------------------------------------------------------------------------------
# REPORT.md
# --------------------------------------------------------------------------------------
def _f(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return SETTLE_NEVER
    if isinstance(x, int | np.integer):
        return str(x)
    return f"{x:.{digits}f}"


def _ci(pair: Sequence[Any], digits: int = 2) -> str:
    lo, hi = pair
    if lo is None or hi is None:
        return "[–]"
    return f"[{_f(lo, digits)}, {_f(hi, digits)}]"


def _signed(x: float, digits: int = 2) -> str:
    return SETTLE_NEVER if not math.isfinite(x) else f"{x:+.{digits}f}"


def _settle(t: float | None) -> str:
    return SETTLE_NEVER if t is None or not math.isfinite(t) else f"{t:.2f} s"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str = "") -> list[str]:
    align = align or "l" + "r" * (len(header) - 1)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(rule) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _verdict_md(v: str) -> str:
    return {HOLDS: "**holds**", DOES_NOT_HOLD: "**does not hold**", INCONCLUSIVE: "inconclusive"}[v]


def _measure_value(measure: str, value: float) -> str:
    m = claims_mod.MEASURES[measure]
    if m.unit == " tests":
        return f"{value:.0f}"
    if m.unit == " s":
        return f"{value:.2f} s"
    return f"{value:.2f}"


def _study_rows(res: StudyResult, paper: bool) -> list[list[str]]:
    ref = {(r.algorithm, r.variant): r for r in PAPER_TABLE2}
    rows = []
    for a, var, s in _summaries(res):
        row = [
            variant_label(a, var),
            f"{s['max_avg_reward']:.2f} {_ci(s['max_avg_reward_ci'])}",
        ]
        p = ref.get((a, var)) if paper else None
        if paper:
            row.append(f"{p.max_avg_reward:.2f}" if p else "·")
        row.append(_f(s["ttbm"]))
        if paper:
            row.append(_f(p.ttbm) if p else "·")
        row.append(f"{_f(s['sigma4_first'])} ({s['sigma4_total']})")
        if paper:
            row.append(f"{_f(p.sigma4_first)} ({p.sigma4_total})" if p else "·")
        row += [f"{_early(s):.2f}", f"{s['final_mean']:.2f} {_ci(s['final_ci'])}"]
        rows.append(row)
    return rows


def _study_header(paper: bool) -> list[str]:
    h = ["Algorithm", "Max avg. reward [95 % CI]"]
    if paper:
        h.append("paper")
    h.append("TTBM")
    if paper:
        h.append("paper")
    h.append("σ<4 (total)")
    if paper:
        h.append("paper")
    return [*h, "Early return (tests 1–5)", "Final return [95 % CI]"]


def _settings_line(study: Study) -> str:
    c = study.config
    return (
        f"{c.rig.model} model, {c.selection} selection, α = {c.agent.alpha:g}, "
        f"{len(c.seeds)} seeds ({c.seeds[0]}–{c.seeds[-1]}), {c.scheme.n_episodes} episodes, "
        f"{study.n_runs} runs"
    )


def _control_section(rep: Reproduction, name: str) -> list[str]:
    res = rep.studies[name]
    ceiling = rep.ceilings[name]
    comb = ceiling.values["combined"]
    model = res.study.config.rig.model
    lines = [
        f"![Fig. 6, {name} study]({rep.figures[f'control-{name}']})",
        "",
    ]
    rows = []
    for key, e in sorted(res.control.items(), key=lambda kv: -kv[1]["best"]["combined"]):
        b = e["best"]
        rows.append(
            [
                variant_label(*key),
                str(e["best_seed"]),
                f"{b['x0=0.2']['reward']:.2f}",
                f"{b['x0=1.0']['reward']:.2f}",
                f"{b['combined']:.2f}",
                f"{b['combined'] / comb:.2f}",
                _settle(b["x0=0.2"]["settling_time"]),
                _settle(b["x0=1.0"]["settling_time"]),
            ]
        )
    rows.append(
        [
            "*Optimal (DP, ideal model)*",
            "",
            f"{ceiling.values['reward_0.2']:.2f}",
            f"{ceiling.values['reward_1.0']:.2f}",
            f"{comb:.2f}",
            "1.00",
            _settle(ceiling.settling["x0=0.2"]),
            _settle(ceiling.settling["x0=1.0"]),
        ]
    )
    if name == "rig":
        pbest = PAPER_CONTROL_TEST["best_combined"]
        rows.append(
            [
                "*Paper, best (PPO Off-PAC, physical rig)*",
                "",
                "",
                "",
                f"{pbest:.2f}",
                f"{pbest / comb:.2f}",
                f"{PAPER_CONTROL_TEST['best_settling_0.2']:.2f} s (A2C(λ) Off-PAC)",
                f"{PAPER_CONTROL_TEST['best_settling_1.0']:.2f} s (A2C)",
            ]
        )
    lines += _table(
        ["Algorithm (best seed)", "seed", "x₀ = 0.2", "x₀ = 1.0", "Combined", "× ceiling",
         "Settling 0.2", "Settling 1.0"],
        rows,
    )  # fmt: skip
    bound = (
        "the ceiling is the optimum of the *ideal* model, an optimistic bound for this "
        "realistic model"
        if model == "realistic"
        else "the ceiling is the optimum of this same (ideal) model"
    )
    lines += [
        "",
        f"Sorted by combined reward. × ceiling = combined reward / optimal combined reward "
        f"(1 is optimal, 2 costs twice as much); {bound}. Settling: first time after which "
        "x stays within ±10 % of the target; – = never within 20 s.",
        "",
    ]
    return lines


def render_report(rep: Reproduction) -> str:
    """REPORT.md: self-contained Markdown, figures linked relative to DIR."""
    o = rep.options
    sim, rig = rep.studies["simulation"], rep.studies["rig"]
    counts = {v: sum(c.verdict == v for c in rep.claims) for v in (HOLDS, DOES_NOT_HOLD,
                                                                    INCONCLUSIVE)}  # fmt: skip
    L: list[str] = ["# airsled reproduction report", ""]
    if o.reduced:
        L += [
            f"> **This is a reduced run** ({'--quick: ' if o.quick else ''}"
            f"{len(sim.study.config.seeds)} simulation seeds, {len(rig.study.config.seeds)} rig "
            f"seeds, {o.n_episodes} episodes per run; the paper has {SIM_SEEDS} / {RIG_SEEDS} "
            "seeds and 101 episodes). Its numbers and verdicts check the machinery, not the "
            "paper: run `airsled reproduce` for the full studies.",
            "",
        ]
    L += [
        "Haughn et al., *Autonomous Learning in a Pseudo-Episodic Physical Environment*, "
        "J Intell Robot Syst 104:32 (2022), regenerated in simulation by airsled. The paper's "
        "rig is physical; here its studies run on the `realistic` model of it (SPEC §6).",
        "",
        "## Summary",
        "",
        f"- Command: `{rep.command}`",
        f"- airsled {__version__}; Python {platform.python_version()}, numpy {np.__version__}; "
        f"{os.cpu_count()} CPU cores, {o.n_jobs} parallel runs",
        f"- Started {rep.started}; wall time {rep.wall_s:.1f} s",
        f"- Claims: {counts[HOLDS]} hold, {counts[DOES_NOT_HOLD]} do not hold, "
        f"{counts[INCONCLUSIVE]} inconclusive, of {len(rep.claims)} "
        "(95 % bootstrap CIs over seeds)",
    ]
    rc = rig.control
    best_rig = max(rc, key=lambda k: rc[k]["best"]["combined"])
    sc = sim.control
    best_sim = max(sc, key=lambda k: sc[k]["best"]["combined"])
    sim_ceiling = rep.ceilings["simulation"].values["combined"]
    L += [
        f"- Ceiling (optimal controller, ideal model): combined control-test reward "
        f"{rep.ceilings['simulation'].values['combined']:.2f}. Best learned: "
        f"{variant_label(*best_rig)} on the rig study, {rc[best_rig]['best']['combined']:.2f} "
        f"({rc[best_rig]['best']['combined'] / rep.ceilings['rig'].values['combined']:.2f}× "
        f"the ceiling; the paper's best, {PAPER_CONTROL_TEST['best_combined']:.2f}, is "
        f"{PAPER_CONTROL_TEST['best_combined'] / rep.ceilings['rig'].values['combined']:.2f}×); "
        f"{variant_label(*best_sim)} on the simulation study, "
        f"{sc[best_sim]['best']['combined']:.2f} "
        f"({sc[best_sim]['best']['combined'] / sim_ceiling:.2f}×)",
        "",
    ]
    rows = [
        [
            f"`{s.study.name}`",
            s.study.figure,
            _settings_line(s.study),
            f"`{s.study.train_command(o.rig_profile)}`",
        ]
        for s in rep.studies.values()
    ]
    L += _table(["Study", "Paper", "Settings", "Rerun alone with"], rows, "llll")
    L += [""]

    # ---- claims
    L += [
        "## Claims",
        "",
        "Each claim of the paper is a rule in `airsled.experiments.claims`. A part compares a "
        "measure of the *favoured* variant(s) (those the paper says are better) with the "
        "*others* as one signed **margin**, positive when the paper's ordering is seen. Its "
        f"{CONFIDENCE:.0%} CI is a bootstrap over seeds (BCa, {N_RESAMPLES} resamples, each "
        "variant's seeds resampled independently). A part **holds** if the CI lies above 0, "
        "**does not hold** if it lies below 0, and is *inconclusive* otherwise; a claim holds "
        "if all its parts hold and does not hold if any part does not. Never-events are "
        "censored to rank last (TTBM or σ<4 never reached = the number of test episodes; "
        "never settling = 20 s).",
        "",
    ]
    L += _table(
        ["ID", "Claim (paper's words)", "Source", "Verdict"],
        [[c.spec.id, c.spec.text, c.spec.source, _verdict_md(c.verdict)] for c in rep.claims],
        "llll",
    )
    L += [""]
    for c in rep.claims:
        generic = {p.formula(generic=True) for p in c.spec.parts}
        if len(c.spec.parts) > 1 and len(generic) == 1:
            margin = f"`{generic.pop()}` for each part"
        elif len(c.spec.parts) == 1:
            margin = f"`{c.spec.parts[0].formula()}`"
        else:
            margin = "; ".join(f"{p.label}: `{p.formula()}`" for p in c.spec.parts)
        described = "; ".join(claims_mod.MEASURES[k].description for k in c.spec.measures)
        L += [
            f"### {c.spec.id}: {c.verdict}",
            "",
            f"*{c.spec.text}* ({c.spec.source}; {c.spec.study} study)",
            "",
            f"Measure: {described}. Margin: {margin}.",
        ]
        if c.spec.note:
            L += ["", c.spec.note]
        L += [""]
        rows = []
        for p in c.parts:
            values = "; ".join(
                f"{key_label(k)} {_measure_value(p.comparison.measure, v)}"
                for k, v in p.values.items()
            )
            rows.append(
                [
                    p.comparison.label,
                    values,
                    _signed(p.margin),
                    f"[{_signed(p.low)}, {_signed(p.high)}]",
                    _verdict_md(p.verdict),
                ]
            )
        L += _table(["Part", "Measured", "Margin", "95 % CI", "Verdict"], rows, "llrrl")
        L += [""]

    # ---- simulation
    L += [
        "## Simulation study (Fig. 3)",
        "",
        f"{_settings_line(sim.study)}. Reading: {sim.study.reading}.",
        "",
        f"![Fig. 3]({rep.figures['simulation']})",
        "",
        "Top: mean test return over seeds (±1 std band), the base's max avg. reward dashed. "
        f"Bottom: std across seeds, σ = {SIGMA_THRESHOLD:g} dotted.",
        "",
    ]
    L += _table(_study_header(False), _study_rows(sim, False))
    L += [
        "",
        "The paper gives no numbers for Fig. 3; its claims are SIM-1 to SIM-4 above.",
        "",
    ]

    # ---- selection
    sel = {m: rep.studies[f"selection-{m}"] for m in ("stochastic", "deterministic")}
    L += [
        "## Selection study (Fig. 4)",
        "",
        f"{_settings_line(sel['stochastic'].study).replace('stochastic selection, ', '')}"
        f" per selection mode. Reading: {sel['stochastic'].study.reading}.",
        "",
        f"![Fig. 4]({rep.figures['selection']})",
        "",
        "Line: mean test return over seeds; band: min–max over seeds (as the paper's Fig. 4). "
        + (
            "The deterministic arm's runs are identical to the rig study's PPO base runs "
            "(checked: same settings, same seeds, same test returns)."
            if rep.selection_matches_rig
            else "The deterministic arm's test returns differ from the rig study's PPO base "
            "runs although their settings agree: the runs are not deterministic."
        ),
        "",
    ]
    rows = []
    for mode, res in sel.items():
        s = res.doc["variants"]["ppo"]["base"]
        rows.append(
            [
                f"PPO {mode}",
                f"{s['max_avg_reward']:.2f} {_ci(s['max_avg_reward_ci'])}",
                f"{_early(s):.2f}",
                f"{s['final_mean']:.2f} {_ci(s['final_ci'])}",
            ]
        )
    L += _table(
        ["Selection", "Max avg. reward [95 % CI]", "Early return (tests 1–5)",
         "Final return [95 % CI]"],
        rows,
    )  # fmt: skip
    L += [""]

    # ---- rig
    L += [
        "## Rig study (Fig. 5, Table 2)",
        "",
        f"{_settings_line(rig.study)}. Reading: {rig.study.reading}.",
        "",
        f"![Fig. 5]({rep.figures['rig']})",
        "",
        "Top: mean test return over seeds (±1 std band), the base's max avg. reward dashed. "
        f"Bottom: std across seeds, σ = {SIGMA_THRESHOLD:g} dotted.",
        "",
        "Table 2, measured beside the paper's (paper: the physical rig, 5 seeds). TTBM and σ<4 "
        "are test-episode indices (0–25); – = never.",
        "",
    ]
    L += _table(_study_header(True), _study_rows(rig, True))
    L += [""]

    # ---- control
    L += ["## Control tests (Fig. 6)", ""]
    L += [
        "Each variant's best seed (highest combined reward), greedy, no learning, 400 steps "
        "(20 s) from rest at x = 0.2 m and x = 1.0 m, on its study's own model.",
        "",
        "### Rig study (realistic model)",
        "",
    ]
    L += _control_section(rep, "rig")
    L += ["### Simulation study (ideal model)", ""]
    L += _control_section(rep, "simulation")

    # ---- ceiling
    L += ["## The ceiling: optimal control of the ideal model", ""]
    ceil_rows = []
    shared = rep.ceilings["rig"] is rep.ceilings["simulation"]
    for name, c in rep.ceilings.items():
        if shared and name == "rig":
            continue
        v = c.values
        ceil_rows.append(
            [
                "both studies" if shared else f"{name} study's rig, ideal model",
                f"{v['reward_0.2']:.4f}",
                f"{v['reward_1.0']:.4f}",
                f"{v['combined']:.4f}",
                f"{v['predicted_0.2'] + v['predicted_1.0']:.4f}",
                _settle(c.settling["x0=0.2"]),
                _settle(c.settling["x0=1.0"]),
                f"{int(v['nx'])} × {int(v['nv'])}",
                f"{v['solve_seconds']:.1f} s",
            ]
        )
    L += [
        "Finite-horizon dynamic programming over an (x, v) grid, 11 actions, 400 steps, "
        "γ = 1, the mean thrust (no noise), then the policy verified by simulating it "
        "(`airsled.experiments.optimal`, docs/optimal.md). The rewards below are the "
        "simulated ones; *DP predicted* is the grid's value at the starts (the gap is the "
        "grid's error).",
        "",
    ]
    L += _table(
        ["Ceiling for", "x₀ = 0.2", "x₀ = 1.0", "Combined", "DP predicted", "Settling 0.2",
         "Settling 1.0", "Grid", "Solve"],
        ceil_rows,
    )  # fmt: skip
    L += [
        "",
        "The ceiling is exact for the `ideal` model (the simulation study's). For the rig "
        "study's `realistic` model it is an optimistic bound: that model adds IR-sensor noise "
        "and quantisation, the host's averaging, a one-step actuation latency and the wires' "
        "push near the ends, and a controller that sees the state only through them is not "
        "expected to reach the noise-free optimum (this is a reference, not a proof: the wires "
        "push toward the centre). Settling times count x after each step, as for the learned "
        "controllers.",
        "",
    ]

    # ---- readings
    n_tests = len(sim.study.config.scheme.test_episodes)
    every = sim.study.config.scheme.test_every
    e = claims_mod._early_slice(n_tests)
    early = f"{e.start}–{e.stop - 1}"
    early_ep = f"{e.start * every}–{(e.stop - 1) * every}"
    final_k = max(1, min(FINAL_K, n_tests))
    final_ep = f"{(n_tests - final_k) * every}–{(n_tests - 1) * every}"
    L += [
        "## Readings",
        "",
        "Where the paper is ambiguous, this reproduction reads it as follows "
        "(docs/reproduction.md gives the reasons):",
        "",
        f"- Simulation study: {sim.study.reading}.",
        f"- Rig study: {rig.study.reading}.",
        f"- Selection study: {sel['stochastic'].study.reading}.",
        "- Control tests: each variant's best seed is the one with the highest combined "
        'reward (the paper shows "the random seed of best performance"); the rig policies '
        "are tested on the realistic model, the simulation policies on the ideal model.",
        f"- Early learning: the mean test return over test episodes {early} (episodes "
        f"{early_ep}); final: the mean over the last {final_k} test episodes (episodes "
        f"{final_ep}); both averaged over seeds.",
        "- TTBM of a base is where it first reaches its own maximum (Table 2); TTBM and σ<4 are "
        "test-episode indices (0 = the untrained episode 0); std across seeds with ddof = 0.",
        "- 'Slightly below' (SIM-2) is tested as 'below'; 'much shorter training period' "
        "(SEL-1) as a higher early return.",
        "- CIs are per part at 95 %, without a correction for the number of claims.",
        "",
    ]

    # ---- files
    L += ["## Files", ""]
    L += [f"- `{p}`" for p in rep.figures.values()]
    L += [f"- `{p}`" for p in rep.tables.values()]
    L += [
        "- `studies/<name>/`: each study in the `airsled train` format (config.toml, "
        "episodes.parquet, metrics.json, weights/, figures/, control_test.json for rig and "
        "simulation); `airsled report studies/rig --paper` prints its Table 2.",
        f"- `{MARKER}`: the options, command, version and verdicts of this run.",
        "",
    ]

    # ---- timing
    L += ["## Timing", ""]
    L += _table(
        ["Stage", "Seconds"],
        [[k, f"{v:.2f}"] for k, v in rep.timings.items()]
        + [["**wall time (command start to report)**", f"**{rep.wall_s:.2f}**"]],
    )
    L += [
        "",
        "Numba kernels compile once per machine (cached); a first run adds the compile time.",
        "",
    ]
    return "\n".join(L)
