"""``@kernel``: numba's ``njit`` for airsled's compiled kernels, with a cache that cannot go stale.

numba's on-disk cache (``cache=True``) checks only the file of the function it compiled. A
kernel that calls kernels of other files has their code compiled into its own, so after an edit
of ``agents/ppo.py`` the cached ``scheme.episode_kernel`` still runs the *old* ``ppo_update``:
silently wrong results (numba documents this: "Cache invalidation fails to recognize changes in
functions defined in a different file"). A researcher who edits an agent would see results of
code that no longer exists.

So every airsled kernel is cached in a folder named by a fingerprint of the source of all the
kernel modules (every file that imports this module, this module, and ``params.py``, whose
named tuples the kernels read): change any of them and every kernel compiles afresh. The folder
is ``$NUMBA_CACHE_DIR/airsled-kernels-FINGERPRINT`` when ``NUMBA_CACHE_DIR`` is set, else
``$XDG_CACHE_HOME/airsled/kernels-FINGERPRINT`` (``~/.cache/airsled/...``). The folders of
older fingerprints are pruned, keeping the most recent few.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar, overload

__all__ = ["cache_dir", "fingerprint", "kernel"]

F = TypeVar("F", bound=Callable[..., Any])


PACKAGE = Path(__file__).resolve().parent
MARK = b"from airsled.jit import kernel"
ALWAYS = ("jit.py", "params.py")  # relative to the package
KEEP = 4  # fingerprint folders kept (the current one included)
PRUNE_AFTER_S = 3600.0  # a folder unused this long may be pruned


def kernel_sources(root: Path = PACKAGE) -> list[Path]:
    """The source files whose code the kernels are compiled from, sorted."""
    out = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel in ALWAYS or MARK in path.read_bytes():
            out.append(path)
    return out


@functools.cache
def fingerprint(root: Path = PACKAGE) -> str:
    """A hash of the contents of :func:`kernel_sources` (16 hex digits)."""
    h = hashlib.sha256()
    for path in kernel_sources(root):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def cache_root() -> tuple[Path, str]:
    """The folder the fingerprint folders live in, and their name prefix."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user), "airsled-kernels-"
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = str(Path.home() / ".cache")
        except (RuntimeError, KeyError):  # no home directory to be found
            return _fallback_root(), "kernels-"
    return Path(base) / "airsled", "kernels-"


def _fallback_root() -> Path:
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"airsled-{uid}"


@functools.cache
def cache_dir() -> Path:
    """This source's kernel cache folder (created, marked as used now, older ones pruned).

    Where the usual folder cannot be written (a read-only home), a folder in the temporary
    directory is used instead, so that the cache still follows every kernel module."""
    root, prefix = cache_root()
    for where in (root, _fallback_root()):
        path = where / f"{prefix}{fingerprint()}"
        try:
            path.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=path).close()  # writable, as numba will need it
            os.utime(path)  # "used now": what pruning goes by
        except OSError:
            continue
        _prune(where, prefix, path)
        return path
    return path  # neither writable: numba then falls back to its own locations


def _prune(root: Path, prefix: str, current: Path) -> None:
    """Remove all but the ``KEEP`` most recently used fingerprint folders, sparing any used in
    the last hour (a process of another version may still be compiling into it)."""
    others = []
    for p in root.glob(f"{prefix}*"):
        if p != current and p.is_dir():
            with contextlib.suppress(OSError):
                others.append((p.stat().st_mtime, p))
    others.sort(reverse=True)
    now = time.time()
    for mtime, p in others[KEEP - 1 :]:
        if now - mtime > PRUNE_AFTER_S:
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def _cache_dir_set() -> Iterator[None]:
    """numba picks a function's cache folder when it is decorated, from ``config.CACHE_DIR``:
    point it at :func:`cache_dir` for the decoration only (other numba code is left alone)."""
    from numba.core import config

    # numba.core.config sets CACHE_DIR at import from the environment: not in its annotations
    saved = config.CACHE_DIR  # type: ignore[attr-defined]
    config.CACHE_DIR = str(cache_dir())  # type: ignore[attr-defined]
    try:
        yield
    finally:
        config.CACHE_DIR = saved  # type: ignore[attr-defined]


@overload
def kernel(func: F, /) -> F: ...


@overload
def kernel(func: None = None, /, **options: Any) -> Callable[[F], F]: ...


def kernel(func: F | None = None, /, **options: Any) -> F | Callable[[F], F]:
    """``numba.njit(cache=True, nogil=True, **options)``, cached under :func:`cache_dir`.

    Use as ``@kernel`` or ``@kernel(parallel=True)``. A module that uses it must import it as
    ``from airsled.jit import kernel`` (that line is how :func:`kernel_sources` finds it).
    To a type checker the compiled kernel has its Python function's signature (numba's
    dispatcher is called as the function is; its own attributes are reached by ``getattr``).
    """
    import numba

    opts = {"cache": True, "nogil": True, **options}

    def decorate(f: F) -> F:
        with _cache_dir_set():
            compiled: F = numba.njit(**opts)(f)
            return compiled

    return decorate(func) if func is not None else decorate
