"""Checkpoints of a run: everything needed to continue it bit for bit, in one verified file.

A checkpoint holds the learner's arrays (weights, traces, replay buffer), the random streams'
states, the schedule position, the rig's state when it has one, and the episode records so far.
The file is ``MAGIC``, the SHA-256 of the payload, and the payload (a NumPy ``.npz``); it is
written to a temporary file, flushed to disk and renamed, so a crash leaves the previous
checkpoint whole. A file that fails its check raises :class:`CheckpointError` and is left as is.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from airsled.io import atomic_write_bytes

MAGIC = b"AIRSLED-CHECKPOINT-1\n"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, corrupted or from another run."""


def _encode(state: dict[str, Any], meta: dict[str, Any]) -> bytes:
    arrays = {f"agent.{k}": v for k, v in state["agent"].items()}
    rig = state.get("rig")
    if rig is not None:
        arrays["rig.state"] = rig["state"]
    doc = {
        "episode": state["episode"],
        "rng": state["rng"],
        "rig_rng": None if rig is None else rig["rng"],
        "has_rig": rig is not None,
        "records": state["records"],
        "meta": meta,
    }
    model = state.get("model")
    if model is not None:  # a model-based update's transitions and model (docs/model_based.md)
        arrays.update({f"model.{k}": v for k, v in model["arrays"].items()})
        doc["model"] = model["doc"]
    arrays["json"] = np.frombuffer(json.dumps(doc).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def save_checkpoint(
    path: str | os.PathLike[str], state: dict[str, Any], meta: dict[str, Any]
) -> None:
    """Write ``state`` (from :meth:`airsled.scheme.Run.get_state`) atomically with a checksum."""
    payload = _encode(state, meta)
    digest = hashlib.sha256(payload).hexdigest().encode()
    atomic_write_bytes(path, MAGIC + digest + b"\n" + payload)


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read and verify a checkpoint; returns (state for Run.set_state, meta)."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint there") from None
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint ({exc.strerror})") from None
    head = len(MAGIC)
    if not blob.startswith(MAGIC) or len(blob) < head + 65 or blob[head + 64 : head + 65] != b"\n":
        raise CheckpointError(f"{path}: not an airsled checkpoint (bad header); it was left as is")
    digest, payload = blob[head : head + 64], blob[head + 65 :]
    if hashlib.sha256(payload).hexdigest().encode() != digest:
        raise CheckpointError(
            f"{path}: checkpoint is corrupted (checksum mismatch); it was left as is — "
            "restore it from a backup or start the run again with a new --out"
        )
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        doc = json.loads(arrays.pop("json").tobytes().decode())
    except Exception as exc:  # a valid checksum over an unreadable payload: a writer bug
        raise CheckpointError(f"{path}: checkpoint payload unreadable ({exc})") from None
    state = {
        "episode": doc["episode"],
        "agent": {k.removeprefix("agent."): v for k, v in arrays.items() if k.startswith("agent.")},
        "rng": doc["rng"],
        "rig": {"state": arrays["rig.state"], "rng": doc["rig_rng"]} if doc["has_rig"] else None,
        "records": doc["records"],
    }
    if doc.get("model") is not None:
        state["model"] = {
            "arrays": {
                k.removeprefix("model."): v for k, v in arrays.items() if k.startswith("model.")
            },
            "doc": doc["model"],
        }
    return state, doc["meta"]
