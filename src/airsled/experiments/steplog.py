"""Per-step transition logs of a run directory: every step of every episode, kept exactly once.

While a run goes, each run (algorithm × variant × seed) appends one Arrow IPC record batch per
completed episode to its own file ``DIR/steps/RUN/part-NNNNN.arrows`` and flushes it, so that a
killed process (Ctrl-C, SIGKILL, a rig fault) leaves every completed episode's steps on disk;
the file is also synced to the disk before each checkpoint of the run, so a checkpoint never
counts an episode whose steps a power cut could lose. A batch cut short by a kill is never read
(an Arrow stream reads up to its last whole batch).

``--resume`` first cuts each run's log back to the episodes its checkpoint holds (those a killed
run logged beyond its checkpoint are run again, and logged again), so that no episode appears
twice and none is missing. When the grid finishes, the logs become one ``DIR/steps.parquet``
(the same rows, the runs in grid order) and ``DIR/steps/`` is removed.

Columns (:data:`STEP_SCHEMA`): the run (algo, variant, seed), the episode and its kind, the step,
the measured state before and after the step (x, v, x_next, v_next), the action, the reward, the
safety override, and on a simulated rig the model's true state before and after the step
(``true_*``; NaN where the rig cannot know it, as on a physical rig).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc
import pyarrow.parquet as pq

from airsled.scheme import TRAJECTORY_COLUMNS

__all__ = [
    "STEPS_DIR",
    "STEPS_FILE",
    "STEP_SCHEMA",
    "NoStepLogs",
    "StepLog",
    "StepLogError",
    "consolidate",
    "has_step_logs",
    "read_steps",
    "step_bytes",
]

STEPS_DIR = "steps"
STEPS_FILE = "steps.parquet"
STEP_SCHEMA = pa.schema(
    [
        ("algo", pa.string()),
        ("variant", pa.string()),
        ("seed", pa.int64()),
        ("episode", pa.int64()),
        ("kind", pa.string()),
        ("step", pa.int32()),
        ("x", pa.float64()),
        ("v", pa.float64()),
        ("action", pa.int16()),
        ("reward", pa.float64()),
        ("safety_override", pa.int8()),
        ("x_next", pa.float64()),
        ("v_next", pa.float64()),
        ("true_x", pa.float64()),
        ("true_v", pa.float64()),
        ("true_x_next", pa.float64()),
        ("true_v_next", pa.float64()),
    ]
)
_COL = {name: i for i, name in enumerate(TRAJECTORY_COLUMNS)}
#: bytes one step takes: in steps.parquet (zstd) and in the Arrow IPC parts while running
#: (measured on 10 runs x 101 episodes of the default scheme on the realistic model, 304,000
#: steps: 85.5 and 122.6; a small run's Parquet file takes more a step, its footer being fixed)
PARQUET_BYTES_PER_STEP = 86.0
IPC_BYTES_PER_STEP = 123.0


class NoStepLogs(FileNotFoundError):
    """The run directory holds no step logs."""


class StepLogError(RuntimeError):
    """A run's step log does not hold the episodes its checkpoint says were completed."""


def step_bytes(steps: int) -> float:
    """Disk the step logs of ``steps`` steps take at most at once (the parts and the Parquet file
    they are consolidated into exist together for a moment)."""
    return steps * (IPC_BYTES_PER_STEP + PARQUET_BYTES_PER_STEP)


def _label(spec: Any) -> str:
    return str(spec.label)


def episode_batch(spec: Any, rec: Any, true_start: tuple[float, float]) -> pa.RecordBatch:
    """One episode's steps as a record batch of :data:`STEP_SCHEMA`."""
    traj = rec.trajectory
    n = traj.shape[0]

    def col(name: str) -> np.ndarray:
        return traj[:, _COL[name]]

    true_next_x = col("true_x_next") if "true_x_next" in _COL else np.full(n, np.nan)
    true_next_v = col("true_v_next") if "true_v_next" in _COL else np.full(n, np.nan)
    true_x = np.r_[true_start[0], true_next_x[:-1]]
    true_v = np.r_[true_start[1], true_next_v[:-1]]
    arrays = [
        pa.array(np.full(n, spec.algo), pa.string()),
        pa.array(np.full(n, spec.variant), pa.string()),
        pa.array(np.full(n, spec.seed, dtype=np.int64)),
        pa.array(np.full(n, rec.episode, dtype=np.int64)),
        pa.array(np.full(n, rec.kind), pa.string()),
        pa.array(np.arange(n, dtype=np.int32)),
        pa.array(col("x")),
        pa.array(col("v")),
        pa.array(col("action").astype(np.int16)),
        pa.array(col("reward")),
        pa.array(col("safety_override").astype(np.int8)),
        pa.array(col("x_next")),
        pa.array(col("v_next")),
        pa.array(true_x),
        pa.array(true_v),
        pa.array(true_next_x),
        pa.array(true_next_v),
    ]
    return pa.record_batch(arrays, schema=STEP_SCHEMA)


def _read_part(path: Path) -> list[pa.RecordBatch]:
    """The whole batches of one part file (a batch cut short by a kill, or a file whose header
    never got written, is left out)."""
    batches: list[pa.RecordBatch] = []
    try:
        with pa.OSFile(str(path), "rb") as f:
            reader = ipc.open_stream(f)
            if reader.schema != STEP_SCHEMA:
                return []
            while True:
                try:
                    batches.append(reader.read_next_batch())
                except StopIteration:
                    break
    except (OSError, pa.ArrowInvalid):
        pass  # the tail of a killed write: the batches before it were read
    return batches


def _parts(run_dir: Path) -> list[Path]:
    return sorted(run_dir.glob("part-*.arrows"))


def _episodes_of(batches: list[pa.RecordBatch]) -> dict[int, pa.RecordBatch]:
    """Episode -> its batch, the first one logged where an episode appears twice (a resume's
    cut interrupted between writing the cut log and removing the old parts: both are equal)."""
    out: dict[int, pa.RecordBatch] = {}
    for b in batches:
        if b.num_rows == 0:
            continue
        e = int(b.column("episode")[0].as_py())
        out.setdefault(e, b)
    return out


class StepLog:
    """The step logs of one grid in ``out/steps``, one writer per run (thread-safe per run)."""

    def __init__(self, out: Path, labels: list[str], kept: dict[str, int], resume: bool):
        self.root = Path(out) / STEPS_DIR
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._open: dict[str, tuple[Any, Any, Path]] = {}
        if resume:
            for label in labels:
                self._cut(label, kept.get(label, 0))

    def _cut(self, label: str, keep: int) -> None:
        """Keep only episodes 0 ... keep-1 of a run's log (what its checkpoint holds)."""
        run_dir = self.root / label
        parts = _parts(run_dir)
        if not parts:
            if keep:
                raise StepLogError(
                    f"{run_dir}: no step log for the {keep} episode(s) the checkpoint holds "
                    "(resume without --steps to go on unlogged)"
                )
            return
        episodes = _episodes_of([b for p in parts for b in _read_part(p)])
        missing = [e for e in range(keep) if e not in episodes]
        if missing:
            raise StepLogError(
                f"{run_dir}: the step log lacks episode {missing[0]} of the {keep} the "
                f"checkpoint holds; it was left as is (resume without --steps to go on unlogged)"
            )
        kept = [episodes[e] for e in sorted(episodes) if e < keep]
        if len(kept) == len(episodes) and len(parts) == 1:
            return  # nothing beyond the checkpoint: the log stays as it is
        new = run_dir / f"part-{_next_index(parts):05d}.arrows"
        tmp = run_dir / f".{new.name}.tmp"
        with pa.OSFile(str(tmp), "wb") as f:
            writer = ipc.new_stream(f, STEP_SCHEMA)
            for b in kept:
                writer.write_batch(b)
            writer.close()
        _fsync(tmp)
        os.replace(tmp, new)
        _fsync_dir(run_dir)
        for p in parts:
            p.unlink(missing_ok=True)

    def _writer(self, label: str) -> tuple[Any, Any, Path]:
        with self._lock:
            if label not in self._open:
                run_dir = self.root / label
                run_dir.mkdir(parents=True, exist_ok=True)
                path = run_dir / f"part-{_next_index(_parts(run_dir)):05d}.arrows"
                sink = pa.OSFile(str(path), "wb")
                self._open[label] = (sink, ipc.new_stream(sink, STEP_SCHEMA), path)
            return self._open[label]

    def append(self, spec: Any, rec: Any, true_start: tuple[float, float]) -> None:
        """Log a completed episode (its record must carry its trajectory) and flush it to the
        operating system: a killed process keeps it."""
        sink, writer, _ = self._writer(_label(spec))
        writer.write_batch(episode_batch(spec, rec, true_start))
        sink.flush()

    def sync(self, spec: Any) -> None:
        """Put a run's log on the disk (before its checkpoint is written)."""
        opened = self._open.get(_label(spec))
        if opened is not None:
            opened[0].flush()
            _fsync(opened[2])

    def close(self) -> None:
        with self._lock:
            for sink, writer, path in self._open.values():
                with contextlib.suppress(OSError, pa.ArrowException):
                    writer.close()
                    sink.close()
                    _fsync(path)
            self._open.clear()


def consolidate(out: Path, runs: list[tuple[str, int]]) -> Path:
    """Write ``out/steps.parquet`` from the logs of ``runs`` ((label, episodes completed), in
    grid order: exactly those episodes, each once), atomically, then remove ``out/steps``.
    Raises :class:`StepLogError` (nothing written) when a run's log lacks an episode."""
    root = Path(out) / STEPS_DIR
    target = Path(out) / STEPS_FILE
    tmp = target.parent / f".{target.name}.tmp-{os.getpid()}"
    try:
        with pq.ParquetWriter(str(tmp), STEP_SCHEMA, compression="zstd") as writer:
            for label, n_episodes in runs:
                episodes = _episodes_of([b for p in _parts(root / label) for b in _read_part(p)])
                missing = [e for e in range(n_episodes) if e not in episodes]
                if missing:
                    raise StepLogError(
                        f"{root / label}: the step log lacks episode {missing[0]} of the "
                        f"{n_episodes} the run completed; the logs were left as they are"
                    )
                for e in range(n_episodes):
                    writer.write_batch(episodes[e])
        _fsync(tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    shutil.rmtree(root, ignore_errors=True)
    return target


def _next_index(parts: list[Path]) -> int:
    if not parts:
        return 0
    return int(parts[-1].stem.split("-")[1]) + 1


def _fsync(path: Path) -> None:
    fd = os.open(str(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system syncs a folder
        _fsync(path)


def has_step_logs(out: Path) -> bool:
    out = Path(out)
    return (out / STEPS_FILE).exists() or (out / STEPS_DIR).is_dir()


def read_steps(out: Path) -> pa.Table:
    """The step logs of run directory ``out``: ``steps.parquet`` of a finished run, or the parts
    of one still running or interrupted (each completed episode once). Raises
    :class:`NoStepLogs` when there are none."""
    out = Path(out)
    path = out / STEPS_FILE
    if path.exists():
        return pq.read_table(path)
    root = out / STEPS_DIR
    if not root.is_dir():
        raise NoStepLogs(str(out))
    batches: list[pa.RecordBatch] = []
    for run_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        episodes = _episodes_of([b for p in _parts(run_dir) for b in _read_part(p)])
        batches += [episodes[e] for e in sorted(episodes)]
    return pa.Table.from_batches(batches, schema=STEP_SCHEMA)
