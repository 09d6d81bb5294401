"""Running the paper's studies: the options, the plan of studies, training, the ceiling.

Shared by ``airsled reproduce`` (:mod:`airsled.studies.reproduce.study`) and ``airsled readings``
(:mod:`airsled.studies.readings.study`). A study is one grid of runs (algorithms × variants ×
seeds) with the paper's settings for one of its figures (:func:`plan_studies`); it runs with as
many seeds as the larger of the paper's count and the *powered* count, so that the verdicts at
the paper's count come from the first seeds of the same runs (:mod:`airsled.experiments.judge`).
"""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from airsled import __version__
from airsled.config import RunConfig, load_profile, save_config
from airsled.experiments.claims import Key
from airsled.metrics import settling_time
from airsled.params import (
    ALGORITHMS,
    SELECTIONS,
    VARIANTS,
    AgentParams,
    ParameterError,
    RigProfile,
    SchemeParams,
)
from airsled.studies.options import (
    PAPER_EPISODES,
    QUICK_EPISODES,
    QUICK_SEEDS,
    StudyError,
    StudyOptions,
)

__all__ = [
    "SIM_SEEDS",
    "RIG_SEEDS",
    "POWERED_SEEDS",
    "QUICK_SEEDS",
    "QUICK_POWERED_SEEDS",
    "QUICK_EPISODES",
    "PIN_X_TOL",
    "PIN_V_TOL",
    "ReproduceError",
    "Options",
    "Study",
    "StudyResult",
    "Ceiling",
    "plan_studies",
    "settings_line",
    "apply_settings",
    "run_study",
    "test_returns",
    "control_rows",
    "solve_ceiling",
    "is_pinned",
    "pinned_share",
]

SIM_SEEDS = 10  # paper §3.3: seeds 0-9 in simulation
RIG_SEEDS = 5  # paper §5: seeds 0-4 on the rig
#: Seeds of the powered verdicts (docs/reproduction.md): every study runs at least this many,
#: and each claim gets a verdict at the paper's count (the first seeds) and at this count.
POWERED_SEEDS = 30
QUICK_POWERED_SEEDS = 5  # --quick: the powered count (machinery only)
DP_GRID = 241  # default (x, v) grid of the optimal controller (docs/optimal.md)
DP_GRID_QUICK = 121  # --quick: 4x fewer nodes, ceiling 0.5 % lower (docs/optimal.md)

#: An episode *ends pinned* at an end of the track when its last true position is within
#: PIN_X_TOL of 0 or of track_length and the sled is not moving away from that end faster than
#: PIN_V_TOL: it rests against the end or presses into it (project definitions, docs/readings.md).
#: The
#: direction matters: under the ``clip`` reading x is held at an end while the velocity into
#: it is kept, and a bounce leaving the end zone is not pinned.
PIN_X_TOL = 0.01  # m
PIN_V_TOL = 0.05  # m/s

MARKER = "reproduce.toml"  # the options, command and verdicts of an airsled reproduce

Progress = Callable[[str, float], None]  # (description, units advanced)


#: An option of a study is wrong (the name of earlier releases; :class:`StudyError` itself).
ReproduceError = StudyError


# --------------------------------------------------------------------------------------
# Options and the plan of studies
# --------------------------------------------------------------------------------------
#: The parameter sections a dotted setting ("rig.track_ends") can name, and their classes.
SECTIONS: dict[str, type] = {"rig": RigProfile, "agent": AgentParams, "scheme": SchemeParams}


def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def apply_settings(
    config: RunConfig, settings: Sequence[tuple[str, Any]], *, model: str | None = None
) -> RunConfig:
    """``config`` with dotted settings (``("rig.track_ends", "bounce")``) applied.

    ``model``: the settings are applied to a study of this rig model (``rig.model`` itself
    cannot be set here: each study has its model). Raises :class:`ReproduceError` naming the
    key and what it accepts.
    """
    changes: dict[str, dict[str, Any]] = {}
    for key, value in settings:
        section, _, name = key.partition(".")
        cls = SECTIONS.get(section)
        if cls is None or name not in _field_names(cls):
            raise ReproduceError(
                f"unknown setting {key!r}; a setting is [rig], [agent] or [scheme] plus a "
                "parameter name (airsled params lists them), e.g. rig.track_ends"
            )
        if key == "rig.model":
            raise ReproduceError("rig.model cannot be set: each study has its own model")
        changes.setdefault(section, {})[name] = value
    out = {"rig": config.rig, "agent": config.agent, "scheme": config.scheme}
    for section, kw in changes.items():
        try:
            out[section] = dataclasses.replace(out[section], **kw)
        except (ParameterError, TypeError, ValueError) as exc:
            names = ", ".join(f"{section}.{k}" for k in kw)
            raise ReproduceError(f"{names}: {exc}") from None
    return dataclasses.replace(config, **out)


@dataclass(frozen=True)
class Options(StudyOptions):
    """The flags of ``airsled reproduce`` (and the study settings ``airsled readings`` varies).

    ``seeds`` (``--seeds``): the seeds every study runs; the paper-count verdicts take the first
    10 (simulation) or 5 (rig), or ``n_seeds`` of them, and the powered verdicts all of them.
    Without ``seeds``, every study runs 0..N-1 for the larger of its paper count (or
    ``n_seeds``, ``--n-seeds``) and the powered count (``n_powered_seeds``: 30 by default).
    """

    sim_selection: str = "stochastic"
    #: seeds of the powered verdicts (default 30, --quick 5; 0 = only the paper's count)
    n_powered_seeds: int | None = None

    name: ClassVar[str] = "reproduce"
    count_within_list: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_powered_seeds is not None and (
            self.n_powered_seeds < 0 or self.n_powered_seeds == 1
        ):
            raise ReproduceError(
                "--n-powered-seeds must be 0 (no powered verdicts) or a number of seeds >= 2, "
                f"got {self.n_powered_seeds}"
            )
        if self.seeds is not None and self.n_powered_seeds is not None:
            raise ReproduceError(
                "--seeds gives every study's seeds, and the powered verdicts use all of them; "
                "drop --n-powered-seeds"
            )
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
            or self.paper_count(SIM_SEEDS) < SIM_SEEDS
            or (self.episodes is not None and self.episodes < PAPER_EPISODES)
        )

    def paper_count(self, paper: int) -> int:
        """Seeds of the paper-count verdicts for a study whose paper count is ``paper``."""
        n = self.n_seeds if self.n_seeds is not None else QUICK_SEEDS if self.quick else paper
        return n if self.seeds is None else min(n, len(self.seeds))

    @property
    def n_powered(self) -> int:
        """Seeds of the powered verdicts (0: none)."""
        if self.seeds is not None:
            return len(self.seeds)
        if self.n_powered_seeds is not None:
            return self.n_powered_seeds
        return QUICK_POWERED_SEEDS if self.quick else POWERED_SEEDS

    def run_seeds(self, paper: int) -> tuple[int, ...]:
        """The seeds a study runs: ``--seeds``, else 0..N-1 for the larger of the paper-count
        and the powered count."""
        if self.seeds is not None:
            return self.seeds
        return tuple(range(max(self.paper_count(paper), self.n_powered)))

    @property
    def dp_grid(self) -> int:
        return DP_GRID_QUICK if self.quick else DP_GRID

    def command(self, out: Path) -> str:
        """The command line that reruns exactly this reproduction."""
        own = []
        if self.n_powered_seeds is not None:
            own += ["--n-powered-seeds", str(self.n_powered_seeds)]
        if self.sim_selection != "stochastic":
            own += ["--sim-selection", self.sim_selection]
        return self.command_line(out, *own)


@dataclass(frozen=True)
class Study:
    """One grid of runs and what it reproduces."""

    name: str
    figure: str  # the paper's figure / table
    config: RunConfig
    reading: str  # how its settings were read from the paper
    paper_seeds: int = 0  # seeds of the paper-count verdicts (the first ones); 0 = all

    @property
    def n_paper(self) -> int:
        """Seeds of the paper-count verdicts: the first ``n_paper`` of ``config.seeds``."""
        n = len(self.config.seeds)
        return min(self.paper_seeds, n) if self.paper_seeds else n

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


def settings_line(study: Study) -> str:
    """A study's settings in one line (its figures' titles and the report's tables)."""
    c = study.config
    return (
        f"{c.rig.model} model, {c.selection} selection, α = {c.agent.alpha:g}, "
        f"{len(c.seeds)} seeds ({c.seeds[0]}–{c.seeds[-1]}), {c.scheme.n_episodes} episodes, "
        f"{study.n_runs} runs"
    )


def _rig_profile(options: Options) -> RigProfile:
    base = RigProfile() if options.rig_profile is None else load_profile(options.rig_profile)
    return base.replace(model="realistic")


def plan_studies(
    options: Options, settings_for: Callable[[str], Sequence[tuple[str, Any]]] | None = None
) -> list[Study]:
    """The four grids of a reproduction, in the order they run.

    Every study runs :meth:`Options.run_seeds` seeds; its first :attr:`Study.n_paper` are the
    paper's count. ``options.settings`` are applied to every study; ``settings_for(model)``
    (``airsled readings``) gives further settings per rig model ("ideal", "realistic").
    """
    agent = AgentParams()
    sim_n, rig_n = options.paper_count(SIM_SEEDS), options.paper_count(RIG_SEEDS)
    sim_seeds = options.run_seeds(SIM_SEEDS)
    rig_seeds = options.run_seeds(RIG_SEEDS)
    rig = _rig_profile(options)

    def config(agent: AgentParams, **kw: Any) -> RunConfig:
        cfg = RunConfig(agent=agent, **kw)
        cfg = dataclasses.replace(cfg, scheme=cfg.scheme.replace(n_episodes=options.n_episodes))
        extra = tuple(settings_for(cfg.rig.model)) if settings_for is not None else ()
        cfg = apply_settings(cfg, (*options.settings, *extra), model=cfg.rig.model)
        return cfg

    def rig_alpha(cfg_agent: AgentParams) -> AgentParams:
        return cfg_agent.replace(alpha=cfg_agent.alpha_rig)

    sim_cfg = config(
        agent,
        algos=ALGORITHMS,
        variants=VARIANTS,
        selection=options.sim_selection,
        seeds=sim_seeds,
        rig=RigProfile(model="ideal"),
    )
    powered = f"; the powered verdicts use {len(sim_seeds)}" if len(sim_seeds) > sim_n else ""
    simulation = Study(
        "simulation",
        "Fig. 3",
        sim_cfg,
        f"{options.sim_selection} selection (the paper brings in deterministic ε-greedy only as "
        "a change for the hardware, §4.2"
        + ("" if options.sim_selection == "stochastic" else "; changed here by --sim-selection")
        + f"), α = {sim_cfg.agent.alpha:g} (Table 1), ideal model (§3.3), {sim_n} seeds "
        f"(paper: {SIM_SEEDS}, seeds 0–9){powered}",
        paper_seeds=sim_n,
    )

    def rig_config(**kw: Any) -> RunConfig:
        cfg = config(agent, rig=rig, seeds=rig_seeds, **kw)
        # α_rig after the settings, so that a setting of agent.alpha_rig is honoured
        return dataclasses.replace(cfg, agent=rig_alpha(cfg.agent))

    rig_powered = f"; the powered verdicts use {len(rig_seeds)}" if len(rig_seeds) > rig_n else ""
    selection = []
    for mode in ("stochastic", "deterministic"):
        cfg = rig_config(algos=("ppo",), variants=("base",), selection=mode)
        selection.append(
            Study(
                f"selection-{mode}",
                "Fig. 4",
                cfg,
                "PPO base; the paper ran Fig. 4 on the rig, so this study takes the rig study's "
                f"settings (realistic model, α_rig = {cfg.agent.alpha:g}, {rig_n} seeds"
                f"{rig_powered}), and its deterministic arm is the rig study's PPO base",
                paper_seeds=rig_n,
            )
        )
    rig_cfg = rig_config(algos=ALGORITHMS, variants=VARIANTS, selection="deterministic")
    rig_study = Study(
        "rig",
        "Fig. 5, Table 2",
        rig_cfg,
        f"deterministic ε-greedy selection (§4.2), α = α_rig = {rig_cfg.agent.alpha:g} (Table 1 "
        "footnote b prints '10e-4', read as 1e-3), the realistic model standing in for the "
        "physical rig"
        + (f" with the rig profile {options.rig_profile}" if options.rig_profile else "")
        + f", {rig_n} seeds (paper: {RIG_SEEDS}, seeds 0–4){rig_powered}",
        paper_seeds=rig_n,
    )
    return [simulation, *selection, rig_study]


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
    pinned: dict[Key, float] = dataclasses.field(default_factory=dict)  # test episodes pinned


@dataclass
class Ceiling:
    """The optimal controller's control test on a profile's ideal model (the ceiling)."""

    profile: RigProfile
    values: dict[str, float]
    trajectories: dict[str, np.ndarray]  # "x0=0.2" -> x after each step (400 samples)
    settling: dict[str, float | None]


def run_study(
    study: Study,
    jobs: int,
    progress: Progress,
    *,
    root: Path | None = None,
    rig_profile: Path | None = None,
    on_episode: Callable[[Study, Any, Any], None] | None = None,
) -> dict[Any, Any]:
    """Train every run of ``study``; ``root``: also write ``root/studies/<name>/config.toml``.
    ``on_episode(study, spec, record)`` after every training episode (TensorBoard)."""
    from airsled.experiments.runner import execute

    if root is not None:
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

    return execute(study.config, None, jobs=jobs, on_episode=episode_done)


def test_returns(runs: Mapping[Any, Any]) -> dict[Key, np.ndarray]:
    """(algo, variant) -> test-episode returns (n_seeds, n_tests), seeds sorted, from finished
    runs in memory (the same arrays :func:`airsled.experiments.rundir.test_returns_by_variant`
    reads back from episodes.parquet)."""
    acc: dict[Key, dict[int, list[float]]] = {}
    for spec, run in runs.items():
        acc.setdefault((spec.algo, spec.variant), {})[spec.seed] = [
            r.ret for r in run.records if r.kind == "test"
        ]
    out = {}
    for key, by_seed in acc.items():
        rows = [by_seed[s] for s in sorted(by_seed)]
        n = min(len(r) for r in rows)
        out[key] = np.array([r[:n] for r in rows], dtype=float)
    return out


def is_pinned(
    end_x: Any, end_v: Any, track_length: float, x_tol: float = PIN_X_TOL, v_tol: float = PIN_V_TOL
) -> np.ndarray:
    """Whether an episode ended pinned at an end of the track (:data:`PIN_X_TOL`,
    :data:`PIN_V_TOL`): its last position within ``x_tol`` of 0 or ``track_length`` and its
    velocity away from that end at most ``v_tol``. Element-wise over arrays."""
    x = np.asarray(end_x, dtype=float)
    v = np.asarray(end_v, dtype=float)
    bottom = (x <= x_tol) & (v <= v_tol)  # away from the bottom end is v > 0
    top = (x >= track_length - x_tol) & (v >= -v_tol)
    return bottom | top


def pinned_share(runs: Mapping[Any, Any], kind: str = "test") -> dict[Key, float]:
    """(algo, variant) -> the share of its ``kind`` episodes (every seed) that end pinned.

    The end state is the model's true one where the record has it (``end_true_x``,
    ``end_true_v``; simulated rigs), else the observed one."""
    acc: dict[Key, list[bool]] = {}
    for spec, run in runs.items():
        recs = [r for r in run.records if r.kind == kind]
        xs = [r.end_x if r.end_true_x is None else r.end_true_x for r in recs]
        vs = [r.end_v if r.end_true_v is None else r.end_true_v for r in recs]
        pinned = is_pinned(xs, vs, run.profile.track_length)
        acc.setdefault((spec.algo, spec.variant), []).extend(pinned.tolist())
    return {k: float(np.mean(v)) if v else float("nan") for k, v in acc.items()}


def control_rows(control: Mapping[Key, Mapping[str, Any]], steps_s: float) -> dict[Key, Any]:
    """Per variant, one row per seed (seeds sorted): combined reward and settling times, a
    settling that never happens censored to ``steps_s``."""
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


def solve_ceiling(profile: RigProfile, grid: int) -> Ceiling:
    """The optimal controller of ``profile``'s ideal model and its control test."""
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
