"""The kernels' compile cache follows every kernel module, not only the compiled function's own
file (numba's ``cache=True`` alone kept running a callee's old code after an edit of its file)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import airsled
from airsled import jit

SRC = Path(airsled.__file__).resolve().parent

TD_ERROR = (
    "import numpy as np; from airsled.agents.a2c import td_error; "
    "print(td_error(np.ones(3), np.ones(3), np.zeros(3), 1.0, 1.0))"
)


def _copy_package(tmp_path: Path) -> Path:
    dest = tmp_path / "src" / "airsled"
    shutil.copytree(SRC, dest, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def _run(src: Path, cache: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(src.parent), "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run(
        [sys.executable, "-c", TD_ERROR], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_an_edited_callee_in_another_file_is_compiled_afresh(tmp_path):
    pkg = _copy_package(tmp_path)
    cache = tmp_path / "cache"
    assert _run(pkg, cache) == "-2.0"  # R + v(S') - v(S) = 1 + 0 - 3
    assert _run(pkg, cache) == "-2.0"  # from the cache
    # td_error (a2c.py) calls value (policy.py): edit value only
    policy = pkg / "agents" / "policy.py"
    text = policy.read_text()
    assert "    return acc\n" in text
    policy.write_text(text.replace("    return acc\n", "    return 2.0 * acc\n", 1))
    assert _run(pkg, cache) == "-5.0"  # 1 + 0 - 6: the new value(), not the cached one
    assert len(list(cache.glob("airsled-kernels-*"))) == 2


def test_the_fingerprint_covers_the_kernel_modules_and_nothing_else(tmp_path):
    pkg = _copy_package(tmp_path)
    sources = {p.relative_to(pkg).as_posix() for p in jit.kernel_sources(pkg)}
    assert {"jit.py", "params.py", "scheme.py", "agents/ppo.py", "rig/kernels.py"} <= sources
    assert "cli.py" not in sources and "tune/study.py" not in sources
    before = jit.fingerprint(pkg)
    (pkg / "cli.py").write_text((pkg / "cli.py").read_text() + "\n# a comment\n")
    jit.fingerprint.cache_clear()
    assert jit.fingerprint(pkg) == before
    ppo = pkg / "agents" / "ppo.py"
    ppo.write_text(ppo.read_text() + "\n# a comment\n")
    jit.fingerprint.cache_clear()
    assert jit.fingerprint(pkg) != before


def test_old_fingerprint_folders_are_pruned_but_recent_ones_kept(tmp_path):
    root = tmp_path
    old = []
    for i in range(6):
        p = root / f"airsled-kernels-{i:016x}"
        p.mkdir()
        t = 1_000_000 + i  # long ago
        os.utime(p, (t, t))
        old.append(p)
    recent = root / "airsled-kernels-recent"
    recent.mkdir()
    current = root / "airsled-kernels-current"
    current.mkdir()
    jit._prune(root, "airsled-kernels-", current)
    left = {p.name for p in root.iterdir()}
    # the current one, the recent one (used within the hour), and the newest old ones up to KEEP
    assert "airsled-kernels-current" in left and "airsled-kernels-recent" in left
    assert len(left) == jit.KEEP
    assert old[0].name not in left and old[-1].name in left


def test_an_unwritable_cache_folder_falls_back_to_the_temporary_directory(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the cache folder would go")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(jit.tempfile, "tempdir", None)  # re-read TMPDIR
    jit.cache_dir.cache_clear()
    try:
        path = jit.cache_dir()
        assert path.is_dir() and path.parent.parent == tmp_path / "tmp"
        assert path.name == f"kernels-{jit.fingerprint()}"
    finally:
        jit.cache_dir.cache_clear()
