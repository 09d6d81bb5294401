"""The one rule for what a command writes: its ``--out`` folder (and its output files).

Every command that writes (``train``, ``train --resume``, ``report``, ``control-test``,
``reproduce``, ``readings``, ``rig-fit``, ``tune``, ``calibrate``) goes through this module:

* **New or owned.** ``--out DIR`` names a folder that does not exist yet (it is created, with any
  missing parents), or one that this command wrote: DIR holds the marker :data:`OWNER` naming
  the command and the files it wrote (a folder of an earlier airsled: the command's own marker
  file, such as ``config.toml`` of ``train``). ``--overwrite`` replaces only such a folder, and
  only while it holds nothing but those files; anything else is refused, listing what it holds.
* **Complete before it replaces.** With ``--overwrite`` the new result is written into a
  staging folder beside DIR (``.DIR.partial``) and swapped into place only once it is complete:
  a command that fails or is killed leaves the old DIR as it was, and the next command on DIR
  removes what a killed one left beside it (:func:`recover`).
* **Locked.** While a command writes DIR it holds the lock ``.DIR.lock`` beside it
  (:func:`airsled.io.take_lock`, with its PID); a second writer stops with one line naming the
  first (:class:`FolderInUse`, exit code 3).
* **Outputs are never inputs.** :func:`check_outputs` refuses a command whose output file is
  one of its input files, or two outputs that are one file.

Only the standard library and :mod:`airsled.io` are imported here, so that a bad ``--out`` is
refused before any heavy library loads. A new command declares what it writes as a
:class:`Kind` and calls :func:`new_output` (or :func:`open_output` for a folder it continues)::

    IDENTIFY = Kind("airsled identify", ("IDENTIFY.md", "tables/*", "figures/*"))
    output = new_output(out, IDENTIFY, overwrite=overwrite)   # checks, locks, stages
    try:
        ...write into output.work...
    except BaseException:
        output.discard()           # the old folder (if any) stays as it was
        raise
    output.finish()                # the marker, then the swap into place
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import os
import shutil
import threading
import tomllib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from airsled.io import FileLock, LockHeld, atomic_write_text, take_lock

__all__ = [
    "OWNER",
    "Kind",
    "Output",
    "OutDirError",
    "FolderInUse",
    "TRAIN",
    "TUNE",
    "check_new",
    "check_outputs",
    "folder_files",
    "lock_path",
    "lock_file",
    "new_output",
    "open_output",
    "writing",
    "read_owner",
    "recover",
    "settle_all",
    "staging_path",
]

#: The marker an airsled command leaves in every folder it writes: the command and its files.
OWNER = ".airsled-owner.toml"
#: How many of a folder's foreign files a refusal lists by name.
LISTED = 5


class OutDirError(ValueError):
    """An output folder or file cannot be written as asked; the message says how to fix it."""


class FolderInUse(RuntimeError):
    """Another process is writing the folder (exit code 3); the message names its PID."""


@dataclass(frozen=True)
class Kind:
    """What one command writes into its folder.

    ``files``: the folder's contents, as patterns relative to it (``*`` matches across ``/``:
    ``studies/*`` is everything under ``studies``). ``legacy``: the marker file by which an
    earlier airsled recognised the folder as this command's (its ``command`` key names airsled).
    ``always_stage``: write even a new folder beside it first (a study: an interrupted run
    leaves no half-written folder), not only one that replaces an old one.
    """

    command: str
    files: tuple[str, ...]
    legacy: str = ""
    always_stage: bool = False

    def writes(self, name: str) -> bool:
        """Whether ``name`` (relative, with ``/``) is a file this command writes, or the
        temporary of one (:func:`airsled.io.atomic_write_bytes`: ``.NAME.XXXXXXXX``)."""
        folder, _, base = name.rpartition("/")
        candidates = [name]
        if base.startswith(".") and base.count(".") >= 2:
            real = base[1:].rsplit(".", 1)[0]
            candidates.append(f"{folder}/{real}" if folder else real)
        return any(fnmatch.fnmatchcase(c, p) for c in candidates for p in self.files)


#: ``airsled train`` (and ``--resume``, ``report`` and ``control-test``, which write into its
#: run directory; experiments/rundir.py lists the files).
TRAIN = Kind(
    "airsled train",
    (
        "config.toml",
        "episodes.parquet",
        "trajectories.parquet",
        "steps.parquet",  # --steps: every step of every run (experiments/steplog.py)
        "steps/*",  # the per-run step logs while the runs go
        "metrics.json",
        "control_test.json",
        "weights/*.npz",
        "figures/*.png",
        "checkpoints/*.ckpt",
        "timing-*",  # a rig run's step timing (hardware/timing.py): parquet and its parts
        "rig-*.json",
    ),
    legacy="config.toml",
)
#: ``airsled tune``: its study file (embedded storage), its report and held-out runs.
TUNE = Kind(
    "airsled tune",
    (
        "tune.toml",
        "study.journal",
        "study.journal.*",  # Optuna's journal lock files
        "best.toml",
        "TUNING.md",
        "heldout.json",
        "trials.csv",
        "figures/*",
        "heldout/*",
    ),
    legacy="tune.toml",
)


# --------------------------------------------------------------------------------------
# Where things go
# --------------------------------------------------------------------------------------
def _absolute(path: Path) -> Path:
    """``path`` absolute and normalised (``..`` resolved by name, symlinks left as they are)."""
    return Path(os.path.abspath(path))


def staging_path(path: Path) -> Path:
    """The staging folder beside ``path`` that a replacing command writes into first."""
    p = _absolute(path)
    return p.parent / f".{p.name}.partial"


def _old_path(path: Path) -> Path:
    p = _absolute(path)
    return p.parent / f".{p.name}.old"


def lock_path(path: Path) -> Path:
    """The lock file beside ``path`` (a folder or a file) that a writer holds."""
    p = _absolute(path)
    return p.parent / f".{p.name}.lock"


def folder_files(folder: Path) -> list[str]:
    """Every file under ``folder`` (relative, with ``/``; symlinks listed, never followed),
    the marker :data:`OWNER` left out."""
    out = []
    for root, dirs, files in os.walk(folder, followlinks=False):
        rel = Path(root).relative_to(folder)
        for name in files + [d for d in dirs if (Path(root) / d).is_symlink()]:
            out.append((rel / name).as_posix())
    return sorted(f for f in out if f != OWNER)


# --------------------------------------------------------------------------------------
# The marker
# --------------------------------------------------------------------------------------
def _plain(text: str) -> str:
    """A string that TOML can hold (a non-UTF-8 file name's bytes are replaced)."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "replace")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        if not value:
            return "[]"
        return "[\n" + "".join(f"  {_toml_value(v)},\n" for v in value) + "]"
    return json.dumps(_plain(str(value)))  # a JSON string (ASCII escapes) is a TOML string


def write_owner(folder: Path, command: str, files: Iterable[str], **meta: Any) -> None:
    """Write the marker :data:`OWNER` into ``folder`` (atomically)."""
    from airsled import __version__

    doc = {"command": command, "airsled_version": __version__, **meta, "files": sorted(files)}
    text = (
        "# Written by airsled: this folder is the output of the command below, and these are\n"
        "# the files it wrote. --overwrite replaces the folder only while it holds nothing else.\n"
    )
    text += "".join(f"{k} = {_toml_value(v)}\n" for k, v in doc.items())
    atomic_write_text(folder / OWNER, text)


def read_owner(folder: Path) -> dict[str, Any] | None:
    """The marker of ``folder`` (None when it has none or it cannot be read)."""
    try:
        doc = tomllib.loads((folder / OWNER).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    return doc if isinstance(doc.get("command"), str) else None


def _legacy_owner(folder: Path, kind: Kind) -> bool:
    """Whether ``folder`` holds the marker an earlier airsled wrote for ``kind``."""
    if not kind.legacy:
        return False
    try:
        doc = tomllib.loads((folder / kind.legacy).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    command = doc.get("command", "")
    return isinstance(command, str) and command.startswith(kind.command.split()[0] + " ")


def _listing(names: Sequence[str]) -> str:
    shown = ", ".join(names[:LISTED])
    more = len(names) - LISTED
    return shown + (f" and {more} more" if more > 0 else "")


def foreign_files(folder: Path, kind: Kind) -> list[str]:
    """The files of ``folder`` that ``kind``'s command did not write; raises
    :class:`OutDirError` when the folder is not that command's at all."""
    files = folder_files(folder)
    owner = read_owner(folder)
    if owner is not None:
        if owner["command"] != kind.command:
            raise OutDirError(
                f"{folder} was written by {owner['command']}, not by {kind.command}; choose "
                "another folder"
            )
        listed = {f for f in owner.get("files", []) if isinstance(f, str)}
    elif _legacy_owner(folder, kind) or not files:
        listed = set()
    else:
        raise OutDirError(
            f"{folder} exists and was not written by {kind.command} (it holds "
            f"{_listing(files)}); refusing to replace it: choose another folder"
        )
    return [f for f in files if f not in listed and not kind.writes(f)]


# --------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------
def _check_parent(path: Path, flag: str) -> None:
    probe = _absolute(path).parent
    while not probe.exists() and probe != probe.parent:
        if probe.is_symlink():
            raise OutDirError(f"{probe} is a broken symbolic link; choose another {flag}")
        probe = probe.parent
    if not probe.is_dir():
        raise OutDirError(f"cannot write into {probe}: it is not a folder; choose another {flag}")
    if not os.access(probe, os.W_OK):
        raise OutDirError(f"cannot write into {probe}; choose a writable {flag}")


def check_new(
    path: Path, kind: Kind, overwrite: bool, *, flag: str = "--out", hint: str = ""
) -> bool:
    """Check that ``path`` can take ``kind``'s new result; True when it replaces a folder.

    A new folder needs a writable parent. An existing one needs ``overwrite``, and must be
    ``kind``'s and hold nothing else (:func:`foreign_files`). ``hint``: a further way out,
    said when ``overwrite`` is missing (e.g. "continue it with airsled train --resume DIR")."""
    if _absolute(path).name in ("", "/"):
        raise OutDirError(f"{flag} {path}: give a folder below the file system's root")
    if path.is_symlink() and not path.exists():
        raise OutDirError(f"{path} is a broken symbolic link; choose another {flag}")
    if not path.exists():
        _check_parent(path, flag)
        return False
    if not path.is_dir():
        raise OutDirError(f"{path} exists and is not a folder; choose another {flag}")
    if path.is_symlink():
        raise OutDirError(f"{path} is a symbolic link; give the folder itself, or another {flag}")
    if not overwrite:
        more = f", {hint}" if hint else ""
        raise OutDirError(
            f"{path} already exists; choose another {flag}{more}, or pass --overwrite to replace it"
        )
    foreign = foreign_files(path, kind)
    if foreign:
        raise OutDirError(
            f"{path} holds files that {kind.command} did not write ({_listing(foreign)}); "
            f"--overwrite would delete them: move them away or choose another {flag}"
        )
    _check_parent(path, flag)
    return True


def check_outputs(outputs: dict[str, Path | None], inputs: dict[str, Path | None]) -> None:
    """Refuse an output that is one of the inputs, or two outputs that are one file (the
    names are the flags, e.g. ``{"--out": p}``); symlinks and ``..`` are seen through."""

    def same(a: Path, b: Path) -> bool:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return os.path.realpath(a) == os.path.realpath(b)

    outs = [(k, v) for k, v in outputs.items() if v is not None]
    for name, out in outs:
        for what, src in inputs.items():
            if src is not None and same(out, src):
                raise OutDirError(
                    f"{name} {out} is the input {what} {src}; an output never replaces an input: "
                    f"give {name} another file"
                )
    for i, (name, out) in enumerate(outs):
        for other, out2 in outs[i + 1 :]:
            if same(out, out2):
                raise OutDirError(f"{name} and {other} are the same file {out}; give two files")


# --------------------------------------------------------------------------------------
# Locks
# --------------------------------------------------------------------------------------
def lock_file(path: Path, doing: str) -> FileLock:
    """Take the lock of ``path`` (a folder or file being written) or raise :class:`FolderInUse`
    naming the process that holds it."""
    try:
        return take_lock(lock_path(path), doing, remove=True)
    except LockHeld as exc:
        raise FolderInUse(
            f"{path} is being written by {exc.holder}; wait for it to finish, or write elsewhere"
        ) from None


# --------------------------------------------------------------------------------------
# The output of one command
# --------------------------------------------------------------------------------------
@dataclass
class Output:
    """A folder one command is writing: ``work`` is where it writes now (``path`` itself, or the
    staging folder beside it), until :meth:`finish` or :meth:`discard`."""

    path: Path
    kind: Kind
    work: Path
    staged: bool
    created: Path | None  # the top folder this command created in place (None: none)
    meta: dict[str, Any] = field(default_factory=dict)  # further keys of the marker
    _lock: FileLock | None = None
    _mutex: threading.Lock = field(default_factory=threading.Lock)
    settled: bool = False  # finished, kept or discarded

    def __post_init__(self) -> None:
        _OPEN.append(self)

    @property
    def replaces(self) -> bool:
        """Whether this output replaces an existing folder when it finishes."""
        return self.staged and self.path.exists()

    def record(self) -> None:
        """Write the marker: the command and every file of its folder it wrote so far."""
        with self._mutex:
            old = read_owner(self.work) or {}
            listed = {f for f in old.get("files", []) if isinstance(f, str)}
            files = [f for f in folder_files(self.work) if f in listed or self.kind.writes(f)]
            if self.staged or self.created is not None:
                files = folder_files(self.work)  # a folder this command made holds only its own
            meta = {
                k: v for k, v in old.items() if k not in ("command", "airsled_version", "files")
            }
            write_owner(self.work, self.kind.command, files, **(meta | self.meta))

    def finish(self) -> None:
        """The result is complete: record it, then (staged) swap it into place."""
        if self.settled:
            return
        self.settled = True
        try:
            self.record()
            if self.staged:
                _swap(self.work, self.path)
                self.work = _absolute(self.path)
        finally:
            self.release()

    def keep(self) -> None:
        """Stop here keeping what was written in place (its marker updated); a staged result
        is discarded, since it would replace a complete one."""
        if self.staged:
            self.discard()
            return
        if self.settled:
            return
        self.settled = True
        try:
            with contextlib.suppress(OSError):
                self.record()
        finally:
            self.release()

    def discard(self) -> None:
        """Nothing of this command's result is kept: a staging folder, and the folders it
        created, are removed; an existing folder written in place is left as it is."""
        if self.settled:
            return
        self.settled = True
        try:
            if self.staged:
                shutil.rmtree(self.work, ignore_errors=True)
            if self.created is not None:
                shutil.rmtree(self.created, ignore_errors=True)
        finally:
            self.release()

    def release(self) -> None:
        """Free the lock (idempotent); the folder stays as it is."""
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.release()
        with contextlib.suppress(ValueError):
            _OPEN.remove(self)


#: The outputs of this process not yet settled (:func:`settle_all`).
_OPEN: list[Output] = []


def settle_all() -> None:
    """At a command's end, settle every output it left open: one written in place keeps what
    it holds (:meth:`Output.keep`), a staged one is discarded, so that a command that stops
    on an error never replaces a complete result nor leaves a lock or a staging folder."""
    for output in list(_OPEN):
        output.keep()


def _swap(staging: Path, out: Path) -> None:
    """Replace ``out`` by ``staging``; the old ``out`` is removed only after the rename."""
    old = _old_path(out)
    if old.exists():
        shutil.rmtree(old)
    if out.exists():
        out.rename(old)
    staging.rename(out)
    if old.exists():
        shutil.rmtree(old)


def _recover(path: Path) -> None:
    """Tidy what a killed writer of ``path`` left beside it (the caller holds its lock, so no
    live writer is using them): a swap killed between its two renames left ``.DIR.old`` and no
    DIR, and the old folder goes back, so that nothing complete is lost; a staging folder
    ``.DIR.partial``, and a ``.DIR.old`` whose removal was cut short, are removed."""
    old = _old_path(path)
    if old.is_dir() and not path.exists():
        old.rename(path)
    for left in (staging_path(path), old):
        _remove(left)


def recover(path: Path, doing: str = "airsled") -> None:
    """Tidy what a killed command left beside the folder ``path`` (:func:`_recover`), unless
    another command is writing it now; a command that decides by what ``path`` holds (``tune``:
    continue a study, or start one) calls this first. ``doing``: what the lock says meanwhile."""
    if not _absolute(path).parent.is_dir():
        return
    try:
        lock = lock_file(path, doing)
    except (FolderInUse, OSError):
        return  # a live writer's leftovers are its own; new_output says who holds the folder
    with lock, contextlib.suppress(OSError):  # what cannot be tidied, new_output reports
        _recover(path)


def new_output(
    path: Path,
    kind: Kind,
    *,
    overwrite: bool = False,
    doing: str = "",
    flag: str = "--out",
    hint: str = "",
    meta: dict[str, Any] | None = None,
) -> Output:
    """Claim ``path`` for ``kind``'s new result: checked (:func:`check_new`), locked, and a
    folder to write in (``path`` itself when new, else the staging folder beside it).

    ``doing``: what the lock says this process does (default: the command). ``meta``: further
    keys of the marker (``train``: the configuration's digest)."""
    check_new(path, kind, overwrite, flag=flag, hint=hint)
    target = _absolute(path)
    created: Path | None = None
    if not target.parent.exists():  # the missing parents first: the lock file goes there
        created = target.parent
        while not created.parent.exists():
            created = created.parent
        try:
            target.parent.mkdir(parents=True)
        except OSError as exc:
            raise OutDirError(
                f"cannot create {path} ({exc.strerror or exc}); choose a writable {flag}"
            ) from None
    try:
        lock = lock_file(path, doing or kind.command)
    except BaseException:
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)
        raise
    output = Output(path, kind, target, False, created, dict(meta or {}), lock)
    try:
        _recover(path)
        replaces = check_new(path, kind, overwrite, flag=flag, hint=hint)  # again, now locked
        if replaces or kind.always_stage:
            output.staged = True
            output.work = staging_path(path)
        elif output.created is None:
            output.created = target
        try:
            output.work.mkdir()
        except OSError as exc:
            raise OutDirError(
                f"cannot create {path} ({exc.strerror or exc}); choose a writable {flag}"
            ) from None
        output.record()
    except BaseException:
        output.discard()
        raise
    return output


def _remove(path: Path) -> None:
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.exists():
        shutil.rmtree(path)


def open_output(path: Path, kind: Kind, *, doing: str = "", what: str = "folder") -> Output:
    """Claim the existing folder ``path`` of ``kind`` to write into it in place (``--resume``,
    ``report``, ``control-test``, a ``tune`` study continued): locked while it is written."""
    if not path.is_dir() and not _old_path(path).is_dir():
        raise OutDirError(f"{path}: no such {what}")
    lock = lock_file(path, doing or kind.command)
    try:
        _recover(path)  # what a killed writer left beside it
        if not path.is_dir():
            raise OutDirError(f"{path}: no such {what}")
    except BaseException:
        lock.release()
        raise
    return Output(path, kind, _absolute(path), False, None, {}, lock)


@contextlib.contextmanager
def writing(path: Path, kind: Kind, *, doing: str = "", what: str = "folder") -> Iterator[Output]:
    """Write into the existing folder ``path`` of ``kind`` in place, locked (``report``,
    ``control-test``); a marker it holds then lists the new files too."""
    output = open_output(path, kind, doing=doing, what=what)
    try:
        yield output
        if read_owner(output.work) is not None:
            with contextlib.suppress(OSError):
                output.record()
    finally:
        output.release()
