"""The run directory that ``airsled train`` writes and ``airsled report`` reads.

DIR/config.toml          everything needed to rerun it (flags, every parameter, version)
DIR/episodes.parquet     one row per run × episode (tidy)
DIR/metrics.json         per variant: test-episode curves, max avg. reward, TTBM, σ<4, CIs
DIR/weights/ALGO-VARIANT-seedN.npz   learned theta (actor) and w (critic) of each run
DIR/plans/ALGO-VARIANT-seedN.json    a model-based run's models, one per exploration episode, and
                         the last one, which the control test plans on (docs/model_based.md)
DIR/figures/*.png        Fig. 5-like learning curves (mean ± std; std with the σ = 4 line)
DIR/checkpoints/*.ckpt   per-run checkpoints (resume)
DIR/steps.parquet        every step of every episode (--steps; on by default on a rig), written
                         while running to DIR/steps/RUN/part-*.arrows (airsled.experiments.steplog)
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from airsled import __version__
from airsled.config import RunConfig, load_config
from airsled.experiments.runner import RunSpec
from airsled.io import atomic_write_bytes, atomic_write_text, make_folder
from airsled.scheme import TRAJECTORY_COLUMNS, Run

EPISODE_COLUMNS = (
    "algo",
    "variant",
    "selection",
    "model",
    "seed",
    "episode",
    "kind",
    "return",
    "steps",
    "safety_overrides",
    "ppo_clips",
    "start_x",
    "start_v",
    "end_x",
    "end_v",
)


class RunDirError(RuntimeError):
    """A run directory is missing, incomplete or malformed."""


def episodes_table(config: RunConfig, runs: dict[RunSpec, Run]) -> pa.Table:
    cols: dict[str, list[Any]] = {c: [] for c in EPISODE_COLUMNS}
    for spec, run in runs.items():
        for rec in run.records:
            row = rec.row()
            row.update(
                algo=spec.algo,
                variant=spec.variant,
                selection=config.selection,
                model=config.rig.model,
                seed=spec.seed,
            )
            for c in EPISODE_COLUMNS:
                cols[c].append(row[c])
    return pa.table(cols, schema=episodes_table_schema())


def episodes_table_schema() -> pa.Schema:
    """The columns of episodes.parquet and their types."""
    return pa.schema(
        [
            ("algo", pa.string()),
            ("variant", pa.string()),
            ("selection", pa.string()),
            ("model", pa.string()),
            ("seed", pa.int64()),
            ("episode", pa.int64()),
            ("kind", pa.string()),
            ("return", pa.float64()),
            ("steps", pa.int64()),
            ("safety_overrides", pa.int64()),
            ("ppo_clips", pa.int64()),
            ("start_x", pa.float64()),
            ("start_v", pa.float64()),
            ("end_x", pa.float64()),
            ("end_v", pa.float64()),
        ]
    )


def trajectories_table(runs: dict[RunSpec, Run]) -> pa.Table:
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("algo", "variant", "seed", "episode", "step", *TRAJECTORY_COLUMNS)
    }
    for spec, run in runs.items():
        for rec in run.records:
            if rec.trajectory is None:
                continue
            n = rec.trajectory.shape[0]
            parts["algo"].append(np.full(n, spec.algo))
            parts["variant"].append(np.full(n, spec.variant))
            parts["seed"].append(np.full(n, spec.seed))
            parts["episode"].append(np.full(n, rec.episode))
            parts["step"].append(np.arange(n))
            for j, c in enumerate(TRAJECTORY_COLUMNS):
                parts[c].append(rec.trajectory[:, j])
    return pa.table({k: (np.concatenate(v) if v else np.array([])) for k, v in parts.items()})


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = io.BytesIO()
    pq.write_table(table, sink)
    return sink.getvalue()


def test_returns_by_variant(table: pa.Table) -> dict[tuple[str, str], np.ndarray]:
    """(algo, variant) -> returns of the test episodes, shape (n_seeds, n_tests), seeds sorted."""
    d = table.to_pydict()
    acc: dict[tuple[str, str], dict[int, list[tuple[int, float]]]] = {}
    for a, v, s, e, k, r in zip(
        d["algo"], d["variant"], d["seed"], d["episode"], d["kind"], d["return"], strict=True
    ):
        if k == "test":
            acc.setdefault((a, v), {}).setdefault(s, []).append((e, r))
    out = {}
    for key, by_seed in acc.items():
        rows = [[r for _, r in sorted(by_seed[s])] for s in sorted(by_seed)]
        n = min(len(r) for r in rows)
        out[key] = np.array([r[:n] for r in rows], dtype=float)
    return out


def compute_metrics(table: pa.Table) -> dict[str, Any]:
    from airsled import metrics

    returns = test_returns_by_variant(table)
    return {"airsled_version": __version__, "variants": metrics.summarise(returns)}


def draw_figures(out: Path, metrics_doc: dict[str, Any], title: str = "") -> list[Path]:
    from airsled.experiments.figures import plot_learning_curves

    fig_dir = out / "figures"
    make_folder(fig_dir)
    return [
        plot_learning_curves(
            metrics_doc["variants"], fig_dir / "learning_curves.png", title=title or None
        )
    ]


def write_results(
    out: Path,
    config: RunConfig,
    runs: dict[RunSpec, Run],
    trajectories: bool = False,
    title: str = "",
    diverged: list[Any] | None = None,
    steps: bool = False,
) -> dict[str, Any]:
    """Write every result file of a finished grid into ``out`` (each file atomically).

    ``diverged``: runs stopped because they diverged (:class:`~airsled.experiments.runner.
    Divergence`); they are left out of the results and listed in metrics.json.
    ``trajectories``: the steps the runs kept in memory, as trajectories.parquet. ``steps``: the
    step logs of ``out/steps`` become steps.parquet, the finished runs' episodes exactly
    (:func:`airsled.experiments.steplog.consolidate`).
    """
    table = episodes_table(config, runs)
    if steps:  # first: a log that lacks an episode stops here, before any result is written
        from airsled.experiments.steplog import consolidate

        consolidate(out, [(spec.label, run.episode) for spec, run in runs.items()])
    atomic_write_bytes(out / "episodes.parquet", _parquet_bytes(table))
    if trajectories:
        atomic_write_bytes(out / "trajectories.parquet", _parquet_bytes(trajectories_table(runs)))
    wdir = out / "weights"
    make_folder(wdir)
    for spec, run in runs.items():
        buf = io.BytesIO()
        np.savez(buf, **run.weights())  # type: ignore[arg-type]  # (numpy's stubs: allow_pickle)
        atomic_write_bytes(wdir / f"{spec.label}.npz", buf.getvalue())
    for spec, run in runs.items():
        if getattr(run, "model", None) is not None:
            write_plan(out, spec, run.model)
    doc = compute_metrics(table)
    if diverged:
        doc["diverged"] = [d.to_dict() for d in diverged]
    atomic_write_text(out / "metrics.json", json.dumps(doc, indent=1))
    draw_figures(out, doc, title)
    return doc


PLANS_DIR = "plans"


def write_plan(out: Path, spec: RunSpec, model: Any) -> None:
    """``DIR/plans/LABEL.json``: what a model-based run identified (docs/model_based.md)."""
    make_folder(out / PLANS_DIR)
    doc = {
        "variant": spec.variant,
        "model": model.changes,  # the fields of config.toml's [rig] the last fit changed
        "model_episode": model.model_episode,
        "log": model.log,
    }
    atomic_write_text(out / PLANS_DIR / f"{spec.label}.json", json.dumps(doc, indent=1))


def load_plan(out: Path, spec: RunSpec) -> dict[str, Any]:
    """A model-based run's ``plans/LABEL.json`` (:func:`write_plan`), checked."""
    path = out / PLANS_DIR / f"{spec.label}.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunDirError(f"{path}: no plan for {spec.label}") from None
    except (OSError, ValueError) as exc:
        raise RunDirError(
            f"{path}: damaged plan file ({exc}); restore it or retrain this run"
        ) from None
    import dataclasses

    from airsled.params import RigProfile

    names = {f.name for f in dataclasses.fields(RigProfile)}
    model = doc.get("model") if isinstance(doc, dict) else None
    if model is not None and not (
        isinstance(model, dict)
        and all(k in names and isinstance(v, int | float) for k, v in model.items())
    ):
        raise RunDirError(f"{path}: its model is not a table of rig profile numbers; restore it")
    return doc


def redraw(out: Path) -> tuple[dict[str, Any], list[Path], str]:
    """``airsled report``: the metrics of ``out`` from episodes.parquet, metrics.json rebuilt
    when it does not hold them (what train recorded beside them, the diverged runs, kept), and
    the figures redrawn. Returns (metrics, figures, why metrics.json was rebuilt or '')."""
    table = read_episodes(out)
    doc = compute_metrics(table)
    problem = metrics_problem(out, doc)
    if problem:
        old = out / "metrics.json"
        if old.exists():
            try:
                previous = json.loads(old.read_text())
                if isinstance(previous, dict) and isinstance(previous.get("diverged"), list):
                    doc["diverged"] = previous["diverged"]
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                pass
        try:
            atomic_write_text(old, json.dumps(doc, indent=1))
        except OSError as exc:
            raise RunDirError(
                f"{old}: cannot write ({exc.strerror}); metrics.json stays {problem}"
            ) from None
    try:
        paths = draw_figures(out, doc)
    except OSError as exc:
        raise RunDirError(
            f"{exc.filename or out / 'figures'}: cannot write ({exc.strerror})"
        ) from None
    return doc, paths, problem


def metrics_problem(out: Path, doc: dict[str, Any]) -> str:
    """Why ``out/metrics.json`` does not hold the metrics ``doc`` computed from episodes.parquet
    ('' when it does): 'missing', 'not valid JSON', or 'out of date'."""
    path = out / "metrics.json"
    if not path.exists():
        return "missing"
    try:
        saved = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError):
        return "not valid JSON"
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    same = isinstance(saved, dict) and json.dumps(saved.get("variants"), sort_keys=True) == (
        json.dumps(json.loads(json.dumps(doc["variants"])), sort_keys=True)
    )  # compared as text, so that a NaN equals a NaN
    if not same:
        return "out of date (it does not match episodes.parquet)"
    return ""


def read_episodes(out: Path) -> pa.Table:
    path = out / "episodes.parquet"
    if not path.exists():
        hint = (
            (f" (the run did not finish: resume it with airsled train --resume {out})")
            if (out / "checkpoints").exists()
            else ""
        )
        raise RunDirError(f"{out}: no episodes.parquet{hint}")
    try:
        table = pq.read_table(path)
    except Exception as exc:  # arrow's messages run over several lines: keep the first
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunDirError(
            f"{path}: unreadable Parquet ({first}); it is damaged: rerun the training "
            f"(airsled train --config {out / 'config.toml'} --out NEW)"
        ) from None
    missing = [c for c in EPISODE_COLUMNS if c not in table.column_names]
    if missing:
        raise RunDirError(f"{path}: missing columns {', '.join(missing)}")
    problem = _episodes_problem(table)
    if problem:
        raise RunDirError(
            f"{path}: damaged ({problem}); rerun the training "
            f"(airsled train --config {out / 'config.toml'} --out NEW)"
        )
    return table


def _episodes_problem(table: pa.Table) -> str:
    """What is wrong with the contents of an episodes table ('' when nothing is)."""
    expected = episodes_table_schema()
    for name in EPISODE_COLUMNS:
        if table.schema.field(name).type != expected.field(name).type:
            return (
                f"column {name} is {table.schema.field(name).type}, not {expected.field(name).type}"
            )
    if table.num_rows == 0:
        return "no episodes"
    from airsled.learners.registry import learner_names, variant_names

    d = table.select(["algo", "variant", "kind", "return", "seed", "episode"]).to_pydict()
    algos, variants = learner_names(), variant_names()
    if any(a not in algos for a in d["algo"]) or any(v not in variants for v in d["variant"]):
        return "an unknown algorithm or variant"
    if any(k not in ("train", "test", "explore") for k in d["kind"]):
        return "a kind other than train, test or explore"
    if any(r is None or not np.isfinite(r) for r in d["return"]):
        return "a return that is not a finite number"
    if any(v is None or v < 0 for v in d["seed"] + d["episode"]):
        return "a negative or missing seed or episode"
    return ""


def read_config(out: Path) -> RunConfig:
    if not (out / "config.toml").exists():
        raise RunDirError(f"{out}: not a run directory (no config.toml)")
    return load_config(out / "config.toml")


def load_weights(
    out: Path, spec: RunSpec, shapes: dict[str, tuple[int, ...]] | None = None
) -> dict[str, np.ndarray]:
    """A run's learned weights, checked: readable, finite and (given ``shapes``) of the names
    and shapes the run's learner gives (default: an actor-critic's theta and w); anything else
    is a :class:`RunDirError`."""
    path = out / "weights" / f"{spec.label}.npz"
    if not path.exists():
        raise RunDirError(f"{path}: no weights for {spec.label}")
    try:
        with np.load(path, allow_pickle=False) as npz:
            weights = {k: npz[k] for k in npz.files}
    except Exception as exc:  # BadZipFile, a truncated member, a pickle, not an npz at all
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunDirError(
            f"{path}: damaged weights file ({first}); restore it or retrain this run"
        ) from None
    for name in shapes if shapes is not None else ("theta", "w"):
        a = weights.get(name)
        if a is None or a.dtype.kind != "f" or not np.isfinite(a).all():
            raise RunDirError(f"{path}: weights {name} are missing or not finite numbers")
        if shapes is not None and name in shapes and a.shape != shapes[name]:
            raise RunDirError(
                f"{path}: weights {name} have shape {a.shape}, but config.toml gives "
                f"{shapes[name]}; restore the file or retrain this run"
            )
    return weights


def remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
