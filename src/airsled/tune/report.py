"""The results of a study: the best configuration as a TOML file, and TUNING.md.

``DIR/best.toml``       the best trial's configuration, which ``airsled train --config``
                        accepts unchanged; its seeds are the held-out seeds
``DIR/TUNING.md``       optimisation history, parameter importances, the best parameters, and
                        the held-out evaluation
``DIR/figures/``        ``history.png``, ``importances.png``
``DIR/heldout/tuned``   the best configuration retrained on the held-out seeds (a run directory)
``DIR/heldout/paper``   the study's base configuration (the paper's settings) on the same seeds
``DIR/trials.csv``      every trial: number, state, value, parameters

The search seeds' values choose the configuration; every number TUNING.md prints about it comes
from the held-out seeds, which no trial saw.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from airsled import __version__
from airsled.config import RunConfig, atomic_write_text, save_config
from airsled.tune.select import Selection, select
from airsled.tune.storage import redact
from airsled.tune.study import TuneStudy, commands_of, config_of, finished_trials

__all__ = ["HeldoutDiverged", "write_report", "write_best_config", "heldout_evaluation"]


class HeldoutDiverged(RuntimeError):
    """The chosen configuration (or the baseline) diverged on a held-out seed: the held-out
    evaluation has no number for it, and ``TUNING.md`` is not written."""


def write_best_config(
    ts: TuneStudy,
    out_dir: Path,
    heldout: tuple[int, ...],
    command: str,
    selection: Selection | None = None,
    storage_url: str | None = None,
) -> tuple[Any, RunConfig]:
    """``DIR/best.toml``: the chosen trial's configuration on the held-out seeds (the best
    in-search trial without a ``selection``); no password of ``storage_url`` is written."""
    best = ts.study.best_trial if selection is None else selection.trial
    config = dataclasses.replace(config_of(ts, best.params), seeds=heldout)
    path = out_dir / "best.toml"
    save_config(config, path, airsled_version=__version__)
    how = ""
    if selection is not None and selection.validated:
        how = (
            f"\n# Chosen of the {len(selection.candidates)} candidates (the best in-search trials "
            f"and the paper's settings) by its value on validation seeds {_seeds(selection.seeds)}."
        )
    header = (
        f"# The best configuration of study {ts.study.study_name!r} (trial {best.number} of "
        f"{len(ts.study.trials)}), found by:\n#   {command}{how}\n# Its seeds are the held-out "
        "seeds; train it with: airsled train --config FILE --out DIR\n"
    )
    atomic_write_text(path, redact(header + path.read_text(), storage_url))
    return best, config


def _control_by_variant(config: RunConfig, runs: dict[Any, Any]) -> dict[str, dict[str, Any]]:
    from airsled.experiments.control import control_test_runs

    weights = {spec: run.weights() for spec, run in runs.items()}
    res = control_test_runs(config, weights)
    return {
        f"{a}/{v}": {
            "seeds": {s: r["combined"] for s, r in e["seeds"].items()},
            "best_seed": e["best_seed"],
        }
        for (a, v), e in res.items()
    }


def _median_ci(values: np.ndarray) -> tuple[float, float, float]:
    from airsled.metrics import bootstrap_statistic

    return bootstrap_statistic(
        values, lambda x: float(np.median(x)), batched=lambda b: np.median(b, axis=1)
    )


def heldout_runs(config: RunConfig, jobs: int, what: str) -> dict[Any, Any]:
    """Train ``config`` (its seeds are the held-out ones); :class:`HeldoutDiverged` names
    ``what`` diverged."""
    from airsled.experiments.runner import Diverged, execute

    try:
        return execute(config, None, jobs=jobs)
    except Diverged as exc:
        raise HeldoutDiverged(
            f"{what} diverged in the held-out evaluation ({exc}); TUNING.md is not written: "
            "prefer a more robust configuration (more search seeds, --aggregate min, or a "
            "narrower --space)"
        ) from None


def heldout_evaluation(
    config: RunConfig,
    out: Path | None,
    jobs: int,
    title: str,
    runs: dict[Any, Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """Train ``config`` (its seeds are the held-out ones; or take its ``runs``), write it as a
    run directory in ``out``, and measure each variant: max avg. and final return with CIs,
    control tests."""
    from airsled.experiments import rundir
    from airsled.metrics import summarise

    if runs is None:
        runs = heldout_runs(config, jobs, title)
    if out is not None:
        rundir.remove_tree(out)
        out.mkdir(parents=True)
        save_config(config, out / "config.toml", airsled_version=__version__)
        rundir.write_results(out, config, runs, title=title)
    returns = rundir.test_returns_by_variant(rundir.episodes_table(config, runs))
    summary = summarise(returns)
    control = _control_by_variant(config, runs)
    result: dict[str, dict[str, Any]] = {}
    for algo, by_var in summary.items():
        for var, s in by_var.items():
            key = f"{algo}/{var}"
            values = np.array(list(control[key]["seeds"].values()))
            med, lo, hi = _median_ci(values)
            result[key] = {
                "max_avg_reward": s["max_avg_reward"],
                "max_avg_reward_ci": s["max_avg_reward_ci"],
                "final_mean": s["final_mean"],
                "final_ci": s["final_ci"],
                "control_median": med,
                "control_median_ci": [lo, hi],
                "control_best": float(values.max()),
                "control_best_seed": control[key]["best_seed"],
                "control_worst": float(values.min()),
            }
    return result


def _fmt(x: float | None, digits: int = 2) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _ci(pair: list[float | None]) -> str:
    return f"[{_fmt(pair[0])}, {_fmt(pair[1])}]"


def _figures(ts: TuneStudy, fig_dir: Path) -> list[Path]:
    """Optuna's matplotlib optimisation history and parameter importances."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as ovm

    fig_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        ax = ovm.plot_optimization_history(ts.study)
        ax.set_title(f"Optimisation history of {ts.study.study_name} (search seeds)")
        path = fig_dir / "history.png"
        ax.figure.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(ax.figure)
        paths.append(path)
        complete = finished_trials(ts.study)
        varying = [n for n in ts.space.names if len({t.params.get(n) for t in complete}) > 1]
        if len(complete) >= 2 and varying:
            ax = ovm.plot_param_importances(
                ts.study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
            )
            path = fig_dir / "importances.png"
            ax.figure.savefig(path, dpi=110, bbox_inches="tight")
            plt.close(ax.figure)
            paths.append(path)
    return paths


def _trials_csv(ts: TuneStudy, path: Path) -> None:
    names = list(ts.space.names)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["number", "state", "value", "duration_s", *names])
    for t in ts.study.get_trials(deepcopy=False):
        dur = t.duration.total_seconds() if t.duration is not None else ""
        w.writerow([t.number, t.state.name, t.value, dur, *(t.params.get(n, "") for n in names)])
    atomic_write_text(path, buf.getvalue())


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_report(
    ts: TuneStudy,
    out_dir: Path,
    *,
    heldout: tuple[int, ...],
    jobs: int,
    command: str,
    wall_s: float | None = None,
    validate: int = 0,
    validation_seeds: tuple[int, ...] = (),
    reported_by: str | None = None,
    storage_url: str | None = None,
) -> Path:
    """best.toml, figures, trials.csv, the held-out runs and TUNING.md in ``out_dir``.

    With ``validate`` = k > 0 the configuration is chosen by :func:`airsled.tune.select.select`
    (the k best in-search trials and the paper's settings re-scored on ``validation_seeds``);
    otherwise it is the best in-search trial. The held-out runs are trained before anything is
    written: when one diverges, :class:`HeldoutDiverged` is raised and no file is written. No
    password of ``storage_url`` is written."""
    from optuna.trial import TrialState

    from airsled.metrics import variant_label

    study = ts.study
    complete = finished_trials(study)
    if not complete:
        raise ValueError(f"study {study.study_name!r} has no complete trial yet")
    t0 = time.perf_counter()
    selection = select(ts, validate, validation_seeds, jobs)
    chosen = dataclasses.replace(config_of(ts, selection.trial.params), seeds=heldout)
    paper = dataclasses.replace(ts.base, seeds=heldout)
    tuned_runs = heldout_runs(
        chosen, jobs, f"the chosen configuration (trial {selection.trial.number})"
    )
    paper_runs = heldout_runs(paper, jobs, "the baseline configuration")
    best, tuned = write_best_config(ts, out_dir, heldout, command, selection, storage_url)
    figs = _figures(ts, out_dir / "figures")
    _trials_csv(ts, out_dir / "trials.csv")
    ev_tuned = heldout_evaluation(
        tuned, out_dir / "heldout" / "tuned", jobs, "tuned, held-out", tuned_runs
    )
    ev_paper = heldout_evaluation(
        paper, out_dir / "heldout" / "paper", jobs, "paper, held-out", paper_runs
    )
    ceiling = None
    if tuned.rig.model == "ideal":
        from airsled.experiments.optimal import control_test_ceiling

        ceiling = control_test_ceiling(tuned.rig)["combined"]

    states = {s.name: 0 for s in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)}
    for t in study.get_trials(deepcopy=False):
        states[t.state.name] = states.get(t.state.name, 0) + 1
    s = ts.settings
    seeds = ts.base.seeds
    trained = ", ".join(variant_label(a, v) for a in ts.base.algos for v in ts.base.variants)
    lines = [
        f"# Tuning: study `{study.study_name}`",
        "",
        f"Written by airsled {__version__} on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
        f" from `{command}`" + (f" (this report by `{reported_by}`)" if reported_by else "") + ".",
        "",
        f"- Storage: {ts.storage_label}",
        f"- Trials: {len(study.trials)} ({states.get('COMPLETE', 0)} complete, "
        f"{states.get('PRUNED', 0)} pruned, {states.get('FAIL', 0)} failed"
        + (f", {states['RUNNING']} running" if states.get("RUNNING") else "")
        + ")",
        f"- Trained: {trained} on the `{ts.base.rig.model}` model, "
        f"{ts.base.scheme.n_episodes} episodes (Algorithm 1, no resets)",
        f"- Objective: `{s.objective}` per variant, the {s.aggregate} over the "
        f"{len(seeds)} search seeds ({_seeds(seeds)}), then the {s.across} over the variants",
        f"- Held-out seeds: {_seeds(heldout)} (no trial trained on them)",
        (
            f"- Validation seeds: {_seeds(selection.seeds)} (the choice among the "
            f"{len(selection.candidates)} candidates; neither searched nor held out)"
            if selection.validated
            else "- Chosen: the best in-search trial (no validation)"
        ),
        f"- Search space: {ts.space.source}",
        _sampler_seeds(study),
        "",
        "## The best configuration",
        "",
        f"Trial {best.number}"
        + (
            (
                " (the paper's settings: no candidate beat them on the validation seeds)"
                if selection.validated
                else " (the paper's settings: no trial beat them on the search seeds)"
            )
            if best.user_attrs.get("baseline")
            else ""
        )
        + ". `best.toml` holds it with the held-out seeds; rerun it with "
        "`airsled train --config best.toml --out DIR`.",
        "",
        "| parameter | range | paper | best |",
        "|---|---|---|---|",
    ]
    chooser = _selection_lines(selection, ts.settings)
    baseline = ts.space.baseline(ts.base)
    for d in ts.space.dimensions:
        cur = baseline.get(d.name, "(outside)")
        lines.append(
            f"| `{d.name}` | {d.describe()} | {_value(cur)} | {_value(best.params.get(d.name))} |"
        )
    lines += chooser
    lines += [
        "",
        "## Held-out evaluation",
        "",
        f"Both configurations retrained on seeds {_seeds(heldout)}. Max avg. reward (Table 2) and "
        f"final return (mean of the last 5 test returns) are means over seeds with 95 % "
        "bootstrap CIs; control: the combined control-test reward (x0 = 0.2 m plus 1.0 m, "
        "paper §5) of each seed's final greedy policy, median over seeds [95 % bootstrap CI], "
        "and the best seed.",
        "",
        "| variant | max avg. paper | max avg. tuned | final paper | final tuned | "
        "control median paper | control median tuned | best seed paper | best seed tuned |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, t in ev_tuned.items():
        p = ev_paper[key]
        algo, var = key.split("/")
        lines.append(
            f"| {variant_label(algo, var)} "
            f"| {_fmt(p['max_avg_reward'])} {_ci(p['max_avg_reward_ci'])} "
            f"| {_fmt(t['max_avg_reward'])} {_ci(t['max_avg_reward_ci'])} "
            f"| {_fmt(p['final_mean'])} {_ci(p['final_ci'])} "
            f"| {_fmt(t['final_mean'])} {_ci(t['final_ci'])} "
            f"| {_fmt(p['control_median'])} {_ci(p['control_median_ci'])} "
            f"| {_fmt(t['control_median'])} {_ci(t['control_median_ci'])} "
            f"| {_fmt(p['control_best'])} | {_fmt(t['control_best'])} |"
        )
    if ceiling is not None:
        lines += [
            "",
            f"The optimal controller of this (ideal) model scores {ceiling:.2f} combined "
            "(finite-horizon DP, `airsled.experiments.optimal`); best tuned variant median: "
            + _fmt(max(t["control_median"] for t in ev_tuned.values()))
            + ", worst tuned variant median: "
            + _fmt(min(t["control_median"] for t in ev_tuned.values()))
            + ".",
        ]
    lines += [
        "",
        "The run directories are `heldout/tuned` and `heldout/paper` (`airsled report` and "
        "`airsled control-test` read them).",
        "",
        "## Optimisation history",
        "",
        "In-search values (search seeds); they chose the configuration and are not a measure "
        "of it.",
        "",
    ]
    for f in figs:
        lines.append(f"![{f.stem}](figures/{f.name})")
        lines.append("")
    if len(figs) > 1:
        lines.insert(
            len(lines) - 2,
            "Parameter importances: Optuna's PED-ANOVA over the complete trials.\n",
        )
    report_s = time.perf_counter() - t0
    lines += [
        "## Files",
        "",
        "- `best.toml`: the best configuration (held-out seeds)",
        "- `trials.csv`: every trial",
        "- `figures/`: the figures above",
        "- `heldout/tuned`, `heldout/paper`: the held-out runs",
        "",
        f"Held-out evaluation and report: {report_s:.1f} s"
        + (f"; this command's trials: {wall_s:.1f} s" if wall_s is not None else "")
        + ".",
        "",
    ]
    lines += _commands(study)
    path = out_dir / "TUNING.md"
    atomic_write_text(path, redact("\n".join(lines), storage_url))
    import json

    atomic_write_text(
        out_dir / "heldout.json",
        json.dumps(
            {
                "tuned": ev_tuned,
                "paper": ev_paper,
                "ceiling": ceiling,
                "selection": selection.to_dict(),
            },
            indent=1,
        ),
    )
    return path


def _sampler_seeds(study: Any) -> str:
    """The bullet that names the sampler seed of every command that ran trials."""
    seeds = [str(c.get("sampler_seed")) for c in commands_of(study)]
    if not seeds:
        return "- Sampler seeds: not recorded (the study's trials ran before airsled recorded them)"
    return (
        f"- Sampler seeds: {', '.join(seeds)}, one per command that ran trials (below); "
        "`--sampler-seed N` repeats a command's proposals"
    )


def _commands(study: Any) -> list[str]:
    """The commands that ran trials, each with its start and sampler seed."""
    commands = commands_of(study)
    if not commands:
        return []
    lines = [
        "## Commands that ran trials",
        "",
        "| started | sampler seed | command |",
        "|---|---|---|",
    ]
    for c in commands:
        command = str(c.get("command", "")).replace("|", "\\|")
        lines.append(f"| {c.get('started', '')} | {c.get('sampler_seed')} | `{command}` |")
    return [*lines, ""]


def _selection_lines(selection: Selection, settings: Any) -> list[str]:
    """How the configuration was chosen: each candidate's in-search and validation value."""
    if not selection.validated:
        return []
    lines = [
        "",
        "## How it was chosen",
        "",
        f"The {len(selection.candidates)} candidates below, the best complete trials in search "
        "and the paper's settings, were each retrained on the validation seeds "
        f"{_seeds(selection.seeds)} and scored with the study's objective (`{settings.objective}`"
        f", {settings.aggregate} over seeds). The best there is reported; its in-search value "
        "alone is an optimistic estimate (the best of many noisy trials).",
        "",
        "| trial | in search | validation | |",
        "|---|---|---|---|",
    ]
    for c in selection.candidates:
        mark = "**chosen**" if c.number == selection.trial.number else ""
        name = f"{c.number} (paper's settings)" if c.baseline else str(c.number)
        val = _fmt(c.validation_value, 3) if c.validation_value is not None else "–"
        lines.append(f"| {name} | {_fmt(c.search_value, 3)} | {val} | {mark} |")
    return lines


def _seeds(seeds: tuple[int, ...]) -> str:
    s = sorted(seeds)
    if s == list(range(s[0], s[-1] + 1)) and len(s) > 2:
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))
