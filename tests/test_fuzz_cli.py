"""A property-based fuzzer over the command line: hostile users stay harmless.

For every command, hypothesis draws flags and values from valid ones and hostile ones (empty,
negative, zero, huge, nan and inf, wrong types, paths into /proc and /sys, existing files,
unreadable files, paths that are not UTF-8 or too long, and damaged run directories,
checkpoints, weights, profiles and CSV files), and every parameter key of a config file, a run
directory's config.toml and ``--set`` at the extremes of its type (0, -1, ±1e308, 1e-300, the
smallest float, 2^31, 2^63, nan, inf, a long string, the wrong type),
runs ``airsled`` on them in-process (``airsled.cli.main(argv)``, catching ``SystemExit``) and
checks that

- the exit code is 0, 2 or 3, never 1 (an unhandled exception);
- no ``Traceback`` is printed;
- after a non-zero exit nothing in the example's workspace changed: no new output, no temporary
  file, and an existing run directory byte for byte as it was. The one exception is a training
  grid in which some runs diverged: its message says where the other runs' results were kept;
- no example runs for ever: one that takes over ``AIRSLED_FUZZ_LIMIT`` s (default 600) stops the
  process with every thread's stack and the example's command line in the file that
  :data:`HANG_REPORT` names (a compiled kernel in an endless loop cannot be interrupted);
- a ``--set`` value a study accepts is a value ``train --config`` runs without a traceback.

Each example works in a fresh folder of copies. The CI run is bounded (about a minute or two on
the project's 2-core machine); ``make fuzz`` runs a longer campaign with
``AIRSLED_FUZZ_EXAMPLES`` examples per command. Hypothesis prints the failing example and the
blob that reproduces it (``@reproduce_failure``); ``--hypothesis-seed=N`` replays a campaign.
"""

from __future__ import annotations

import faulthandler
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from airsled.calibration.data import EXAMPLE_FORCES, EXAMPLE_SENSOR, example_path
from airsled.cli import main
from airsled.params import AgentParams, RigProfile, SchemeParams

CAMPAIGN = int(os.environ.get("AIRSLED_FUZZ_EXAMPLES", "0"))
LIMIT = float(os.environ.get("AIRSLED_FUZZ_LIMIT", "600"))
HANG_REPORT = Path(tempfile.gettempdir()) / "airsled-fuzz-hang.txt"


def fuzz_settings(ci_examples: int) -> settings:
    return settings(
        max_examples=CAMPAIGN or ci_examples,
        deadline=None,
        print_blob=True,
        # slow examples are expected, and capsys (function-scoped) is read around each one
        suppress_health_check=list(HealthCheck),
    )


# ------------------------------------------------------------------------------ the assets
@pytest.fixture(scope="module")
def assets(tmp_path_factory) -> Path:
    """Read-only originals that each example copies: a finished run, profiles, configs, CSVs."""
    root = tmp_path_factory.mktemp("fuzz-assets")
    run = root / "run"
    try:
        main(["train", "--seeds", "0-1", "--episodes", "3", "--variant", "base,er", "--out",
              str(run)])  # fmt: skip
    except SystemExit as exc:
        assert not exc.code
    files = {
        "profile-good.toml": "[rig]\nmass = 0.2\n",
        "profile-inf.toml": "[rig]\nthrust_a_max = inf\n",
        "profile-nan.toml": "[rig]\nmass = nan\n",
        "profile-huge.toml": "[rig]\nthrust_a_max = 1e400\n",
        "profile-weak.toml": "[rig]\nthrust_a_max = 0.3\n",
        "profile-unknown.toml": "[rig]\nmotor = 3\n",
        "profile-type.toml": "[rig]\nmass = 'heavy'\n",
        "profile-int.toml": "[rig]\nn_actions = 99999999999999999\n",
        "config-good.toml": "algo = 'a2c'\nseeds = '0'\nepisodes = 3\n",
        "config-alpha.toml": "seeds = '0'\nepisodes = 3\n[agent]\nalpha = 1e400\n",
        "config-seeds.toml": "seeds = '0-100000'\n",
        "config-episodes.toml": "episodes = 1000000000\nseeds = [0]\n",
        "config-steps.toml": "seeds = [0]\nepisodes = 3\n[scheme]\ntrain_steps = 0\n",
        "config-start.toml": "seeds = [0]\nepisodes = 3\n[scheme]\nstart_x = -1\n",
        "config-empty.toml": "",
        "config-garbage.toml": "\x00\xff\xfe not toml [[[",
        "forces-garbage.csv": "motor,force_n\n10,abc\n",
        "forces-nan.csv": "motor,force_n\n" + "10,nan\n" * 60 + "50,inf\n" * 60,
        "forces-empty.csv": "",
        "forces-huge.csv": "motor,force_n\n" + "1e308,1e308\n" * 60,
        "sensor-garbage.csv": "distance_m,adc\n0.2,x\n",
        "sensor-neg.csv": "distance_m,adc\n" + "".join(f"-{i}.0,{i}\n" for i in range(1, 9)),
        "binary.bin": os.urandom(512).decode("latin-1"),
    }
    for name, text in files.items():
        (root / name).write_text(text, encoding="latin-1")
    (root / "forces-bytes.csv").write_bytes(os.urandom(300))
    shutil.copyfile(example_path(EXAMPLE_FORCES), root / "forces.csv")
    shutil.copyfile(example_path(EXAMPLE_SENSOR), root / "sensor.csv")
    return root


# ------------------------------------------------------------------ damage a run directory
def _flip(path: Path, where: float) -> None:
    blob = bytearray(path.read_bytes())
    if blob:
        blob[min(len(blob) - 1, int(where * len(blob)))] ^= 0xFF
        path.write_bytes(bytes(blob))


def _damage(run: Path, kind: str) -> None:
    ckpts = sorted((run / "checkpoints").glob("*.ckpt"))
    weights = sorted((run / "weights").glob("*.npz"))
    if kind == "none":
        return
    if kind == "flip-parquet":
        _flip(run / "episodes.parquet", 0.5)
    elif kind == "flip-parquet-footer":
        _flip(run / "episodes.parquet", 0.98)
    elif kind == "truncate-parquet":
        p = run / "episodes.parquet"
        p.write_bytes(p.read_bytes()[:100])
    elif kind == "no-parquet":
        (run / "episodes.parquet").unlink()
    elif kind == "parquet-is-dir":
        (run / "episodes.parquet").unlink()
        (run / "episodes.parquet").mkdir()
    elif kind == "metrics-garbage":
        (run / "metrics.json").write_text("{not json")
    elif kind == "metrics-foo":
        (run / "metrics.json").write_text('{"foo": 1}')
    elif kind == "metrics-binary":
        (run / "metrics.json").write_bytes(b"\xff\xfe\x00")
    elif kind == "no-metrics":
        (run / "metrics.json").unlink()
    elif kind == "weights-garbage":
        weights[0].write_bytes(b"PK\x03\x04garbage")
    elif kind == "weights-truncated":
        weights[-1].write_bytes(weights[-1].read_bytes()[:150])
    elif kind == "weights-nan":
        np.savez(weights[0], theta=np.full((11, 16), np.nan), w=np.zeros(16))
    elif kind == "weights-shape":
        np.savez(weights[0], theta=np.zeros((2, 2)), w=np.zeros(3))
    elif kind == "weights-pickle":
        np.savez(weights[0], theta=np.array([object()], dtype=object), w=np.zeros(16))
    elif kind == "no-weights":
        shutil.rmtree(run / "weights")
    elif kind == "flip-checkpoint":
        _flip(ckpts[0], 0.6)
    elif kind == "truncate-checkpoint":
        ckpts[0].write_bytes(ckpts[0].read_bytes()[:50])
    elif kind == "checkpoint-swapped":
        blob = ckpts[0].read_bytes()
        ckpts[0].write_bytes(ckpts[-1].read_bytes())
        ckpts[-1].write_bytes(blob)
    elif kind == "unfinished":  # as if stopped: only the checkpoints remain
        for name in ("episodes.parquet", "metrics.json"):
            (run / name).unlink()
        shutil.rmtree(run / "weights")
    elif kind == "config-garbage":
        (run / "config.toml").write_text("\x00 [[[ not toml")
    elif kind == "config-alpha":
        text = (run / "config.toml").read_text().replace("alpha = 0.01", "alpha = 1e400")
        (run / "config.toml").write_text(text)
    elif kind == "config-thrust":
        text = (
            (run / "config.toml").read_text().replace("thrust_a_max = 0.85", "thrust_a_max = inf")
        )
        (run / "config.toml").write_text(text)
    elif kind == "no-config":
        (run / "config.toml").unlink()
    elif kind == "unreadable":
        (run / "episodes.parquet").chmod(0)
        ckpts[0].chmod(0)
    elif kind.startswith("set:"):  # set:SECTION.KEY=VALUE in config.toml (a TOML value)
        section, _, rest = kind[4:].partition(".")
        key, _, value = rest.partition("=")
        _set_in_config(run / "config.toml", section, key, value)
    else:
        raise AssertionError(kind)


def _set_in_config(path: Path, section: str, key: str, value: str) -> None:
    """Replace ``key``'s line of the ``[section]`` table of a config.toml by ``key = value``."""
    lines, table, done = path.read_text().splitlines(), "", False
    for i, line in enumerate(lines):
        if line.startswith("["):
            table = line.strip("[] ")
        elif table == section and line.split("=")[0].strip() == key:
            lines[i], done = f"{key} = {value}", True
    assert done, (section, key)
    path.write_text("\n".join(lines) + "\n")


DAMAGE = [
    "none", "flip-parquet", "flip-parquet-footer", "truncate-parquet", "no-parquet",
    "parquet-is-dir", "metrics-garbage", "metrics-foo", "metrics-binary", "no-metrics",
    "weights-garbage", "weights-truncated", "weights-nan", "weights-shape", "weights-pickle",
    "no-weights", "flip-checkpoint", "truncate-checkpoint", "checkpoint-swapped", "unfinished",
    "config-garbage", "config-alpha", "config-thrust", "no-config", "unreadable",
]  # fmt: skip


# ------------------------------------------------------------------------- the invariants
def _snapshot(root: Path) -> dict[str, bytes | str]:
    """Every path under ``root`` with its bytes (files), 'dir' or its mode when unreadable."""
    snap: dict[str, bytes | str] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            snap[os.path.relpath(os.path.join(dirpath, d), root)] = "dir"
        for f in filenames:
            p = os.path.join(dirpath, f)
            try:
                with open(p, "rb") as fh:
                    snap[os.path.relpath(p, root)] = fh.read()
            except OSError:
                snap[os.path.relpath(p, root)] = f"mode {os.stat(p).st_mode:o}"
    return snap


class Workspace:
    """A fresh folder for one example; ``path(token)`` turns a drawn token into a real path."""

    def __init__(self, assets: Path):
        self.assets = assets
        self.root = Path(tempfile.mkdtemp(prefix="ex-", dir=assets.parent))
        self.cleanup_modes: list[Path] = []

    def run_dir(self, damage: str) -> Path:
        # A drawn value can be longer than a file name may be: name the copy by its digest.
        target = self.root / f"run-{hashlib.sha256(damage.encode()).hexdigest()[:16]}"
        if not target.exists():
            shutil.copytree(self.assets / "run", target)
            _damage(target, damage)
        return target

    def asset(self, name: str) -> Path:
        target = self.root / name
        if not target.exists():
            shutil.copyfile(self.assets / name, target)
        return target

    def path(self, token: str) -> str:
        kind, _, arg = token.partition(":")
        if kind == "new":
            return str(self.root / "out" / arg) if arg else str(self.root / "out")
        if kind == "run":
            return str(self.run_dir(arg))
        if kind == "asset":
            return str(self.asset(arg))
        if kind == "file":
            p = self.root / "a-file"
            p.write_text("not a run\n")
            return str(p)
        if kind == "dir":
            p = self.root / "a-dir"
            p.mkdir(exist_ok=True)
            (p / "precious.txt").write_text("keep\n")
            return str(p)
        if kind == "under-file":
            p = self.root / "b-file"
            p.write_text("x")
            return str(p / "run")
        if kind == "unreadable":
            p = self.root / "locked.toml"
            p.write_text("[rig]\nmass = 0.2\n")
            p.chmod(0)
            return str(p)
        if kind == "literal":
            return arg
        if kind == "copy":  # copy:ASSET:NAME, an asset under another name
            asset, _, name = arg.partition(":")
            target = self.root / name
            shutil.copyfile(self.assets / asset, target)
            return str(target)
        raise AssertionError(token)

    def close(self) -> None:
        for dirpath, dirnames, filenames in os.walk(self.root):
            for name in dirnames + filenames:
                os.chmod(os.path.join(dirpath, name), 0o700)
        shutil.rmtree(self.root, ignore_errors=True)


def invoke(capsys, argv: list[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    # a hang is a finding too: after LIMIT s the process stops with the stacks (faulthandler's
    # own thread needs no GIL, which a compiled kernel holds) and this example's command line
    report = HANG_REPORT.open("w")
    report.write(f"a fuzz example ran over {LIMIT:g} s: airsled {argv!r}\n")
    report.flush()
    faulthandler.dump_traceback_later(LIMIT, exit=True, file=report)
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        faulthandler.cancel_dump_traceback_later()
        report.close()
        HANG_REPORT.unlink(missing_ok=True)  # it ended: nothing to report
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def check(capsys, ws: Workspace, argv: list[str]) -> tuple[int, str]:
    before = _snapshot(ws.root)
    cwd = os.getcwd()
    os.chdir(ws.root)  # an empty path means '.': it must land in the workspace, not the repo
    try:
        code, stdout, stderr = invoke(capsys, argv)
    finally:
        os.chdir(cwd)
    shown = f"argv={argv}\nrc={code}\nstderr={stderr[-2000:]}"
    # pytest --hypothesis-show-statistics lists how often each outcome came up
    event(f"{argv[0]} rc={code}: {stderr.strip().split(';')[0][:60]}")
    assert code in (0, 2, 3), shown
    assert "Traceback" not in stdout + stderr, shown
    if code != 0:
        assert stderr.strip(), f"a non-zero exit says why\n{shown}"
        if "results are in" not in stderr:  # a grid with diverged runs keeps the others'
            after = _snapshot(ws.root)
            assert after == before, (
                f"{shown}\nchanged: {sorted(set(after.items()) ^ set(before.items()))[:5]}"
            )
    return code, stderr


# ------------------------------------------------------------------------- value pools
HOSTILE_NUMBERS = [
    "", "-1", "0", "-0", "1e400", "-1e400", "nan", "inf", "-inf", "abc", "1.5", "0x10",
    "99999999999999999999999", "1e12", " ", "1,2", "--", "\x00", "1e308", "-1e308", "1e-300",
    "5e-324", "2147483648", "9223372036854775807", "9223372036854775808",
    "-9223372036854775809",
]  # fmt: skip
#: a name that is not UTF-8 (as the shell passes $'bad\xff'), too long, and too deep
NOT_UTF8 = "bad\udcff"
LONG_NAME = "n" * 300
DEEP = "/".join(["d" * 200] * 25)
PATHS = [
    "new:", "new:deep/er/run", "file:", "dir:", "under-file:", "literal:/proc/airsled-fuzz",
    "literal:/sys/kernel/airsled-fuzz", "literal:", "literal:/proc/self/mem",
    "literal:/nonexistent/airsled/deep", f"new:{NOT_UTF8}", f"new:{NOT_UTF8}/deep/run",
    f"new:{LONG_NAME}", f"new:{DEEP}", f"copy:profile-good.toml:{NOT_UTF8}.toml",
]  # fmt: skip
RUNS = [f"run:{d}" for d in DAMAGE]
PROFILES = [
    "asset:profile-good.toml", "asset:profile-inf.toml", "asset:profile-nan.toml",
    "asset:profile-huge.toml", "asset:profile-weak.toml", "asset:profile-unknown.toml",
    "asset:profile-type.toml", "asset:profile-int.toml", "asset:binary.bin", "unreadable:",
    "dir:", "literal:/proc/self/mem", "literal:/nonexistent.toml",
]  # fmt: skip
CONFIGS = [
    "asset:config-good.toml", "asset:config-alpha.toml", "asset:config-seeds.toml",
    "asset:config-episodes.toml", "asset:config-steps.toml", "asset:config-empty.toml",
    "asset:config-start.toml",
    "asset:config-garbage.toml", "asset:binary.bin", "run:none", "dir:", "literal:/proc/self/mem",
]  # fmt: skip


def one_of(*pools: list[str]) -> st.SearchStrategy[str]:
    """A value from one of the pools, each pool about as likely as the others (so the few valid
    values are not drowned by the many hostile ones)."""
    return st.one_of(*(st.sampled_from(pool) for pool in pools))


# flag -> strategy of tokens ("path" tokens start with a kind: and go through Workspace.path)
TRAIN_FLAGS: dict[str, st.SearchStrategy[str]] = {
    "--algo": one_of(["a2c", "ppo", "a2c-lambda", "a2c,ppo", "sac", "", "all,x"]),
    "--variant": one_of(["base", "er", "offpac", "dqn", "", "base,base"]),
    "--selection": one_of(["stochastic", "deterministic", "greedy", ""]),
    "--model": one_of(["ideal", "realistic", "exact", ""]),
    "--alpha": one_of(["0.01", "0.1", "1000", "1e300"], HOSTILE_NUMBERS),
    "--loop": one_of(["compiled", "python", "numba", ""]),
    "--jobs": one_of(["0", "1", "2", "-1", "abc", "1e400", "9223372036854775808"]),
    "--checkpoint-every": one_of(["1", "2", "0", "-3", "nan", "9223372036854775808"]),
    "--rig": one_of(["sim", "serial:", "usb", "", "serial:/nonexistent/tty"]),
    "--config": one_of(CONFIGS, PATHS),
    "--rig-profile": one_of(PROFILES, PATHS),
    "--trajectories": st.just(""),
    "--overwrite": st.just(""),
}
PATH_FLAGS = {"--config", "--rig-profile", "--out", "--resume"}
SWITCHES = {"--trajectories", "--overwrite", "--paper", "--markdown", "--quick"}


def build(ws: Workspace, pairs: list[tuple[str, str]]) -> list[str]:
    argv: list[str] = []
    for flag, token in pairs:
        if flag in SWITCHES:
            argv.append(flag)
        elif flag in PATH_FLAGS or flag == "ARG":
            value = ws.path(token)
            argv.extend([value] if flag == "ARG" else [flag, value])
        else:
            argv.extend([flag, token])
    return argv


def flags(data: st.DataObject, table: dict[str, st.SearchStrategy[str]], n: int) -> list:
    names = data.draw(st.lists(st.sampled_from(sorted(table)), unique=True, max_size=n))
    return [(name, data.draw(table[name], label=name)) for name in names]


# ------------------------------------------------------------------------------ the tests
@fuzz_settings(40)
@given(data=st.data())
def test_fuzz_train(assets, capsys, data):
    ws = Workspace(assets)
    try:
        pairs = flags(data, TRAIN_FLAGS, 5)
        # always a small size (valid or hostile), so that a valid draw runs in well under a second
        pairs.append(("--seeds", data.draw(one_of(["0", "0-1", "1,3", "3-1", "0-100000"],
                                                  HOSTILE_NUMBERS), label="--seeds")))  # fmt: skip
        pairs.append(("--episodes", data.draw(one_of(["1", "3", "5"], HOSTILE_NUMBERS),
                                              label="--episodes")))  # fmt: skip
        resume = data.draw(st.integers(0, 3), label="resume") == 0
        if resume:
            pairs.append(("--resume", data.draw(one_of(RUNS, PATHS), label="--resume")))
            if data.draw(st.integers(0, 3), label="resume only") > 0:
                pairs = [p for p in pairs if p[0] in ("--resume", "--jobs", "--overwrite")]
        if data.draw(st.integers(0, 9), label="out") > (8 if resume else 0):
            pairs.append(("--out", data.draw(one_of(PATHS, RUNS), label="--out")))
        check(capsys, ws, ["train", *build(ws, pairs)])
    finally:
        ws.close()


# ------------------------------------------------------------ parameters at their extremes
#: TOML values at the extremes of each type (and of the others: a parameter of one type is
#: given another's too). 2^63 and 9223372036854775808 do not fit an int64; 5e-324 is the
#: smallest float; a float field takes an integer.
EXTREMES: dict[type, list[str]] = {
    float: ["0.0", "-1.0", "1e308", "-1e308", "1e-300", "5e-324", "nan", "inf", "-inf", "0.5",
            "9223372036854775808"],
    int: ["0", "-1", "2", "2147483648", "9223372036854775807", "-9223372036854775808"],
    str: ['""', '"x"', "'" + "x" * 5000 + "'", "'\u00ff'"],
    bool: ["true", "false"],
}  # fmt: skip
PARAMETERS = [
    (section, f.name, type(f.default))
    for section, cls in (("rig", RigProfile), ("agent", AgentParams), ("scheme", SchemeParams))
    for f in fields(cls)
]


def extreme_settings(data: st.DataObject, n: int) -> list[tuple[str, str, str]]:
    """1..n (section, key, TOML value): each key at an extreme of its type, now and then of
    another type."""
    chosen = data.draw(st.lists(st.sampled_from(PARAMETERS), min_size=1, max_size=n,
                                unique=True), label="keys")  # fmt: skip
    out = []
    for section, key, kind in chosen:
        pool = EXTREMES[kind] if data.draw(st.integers(0, 4), label="own type") else [
            v for values in EXTREMES.values() for v in values
        ]  # fmt: skip
        out.append((section, key, data.draw(st.sampled_from(pool), label=key)))
    return out


def config_text(settings: list[tuple[str, str, str]], realistic: bool) -> str:
    tables: dict[str, list[str]] = {}
    for section, key, value in settings:
        tables.setdefault(section, []).append(f"{key} = {value}")
    head = 'model = "realistic"\n' if realistic else ""
    return head + "".join(f"[{t}]\n" + "\n".join(rows) + "\n" for t, rows in tables.items())


@fuzz_settings(30)
@given(data=st.data())
def test_fuzz_config_keys_at_their_extremes(assets, capsys, data):
    """Every parameter of a config file (and of a rig profile) at an extreme: a value out of
    its range is one line and exit 2, one inside runs (start_x = -1 was a traceback, v_max = 0
    a ZeroDivisionError, thrust_sample_rate = 2^63 a step that never ended)."""
    ws = Workspace(assets)
    try:
        settings = extreme_settings(data, 2)
        realistic = data.draw(st.booleans(), label="realistic")
        profile = data.draw(st.integers(0, 3), label="as a profile") == 0
        if profile:
            rig = [s for s in settings if s[0] == "rig"] or [("rig", "v_max", "0")]
            path = ws.root / "profile.toml"
            path.write_text(config_text(rig, False))
            argv = ["train", "--rig-profile", str(path)]
            if realistic:
                argv += ["--model", "realistic"]
        else:
            path = ws.root / "config.toml"
            path.write_text(config_text(settings, realistic))
            argv = ["train", "--config", str(path)]
        argv += ["--seeds", "0", "--episodes", data.draw(st.sampled_from(["1", "3"])), "--out",
                 ws.path("new:")]  # fmt: skip
        check(capsys, ws, argv)
    finally:
        ws.close()


@fuzz_settings(12)
@given(data=st.data())
def test_fuzz_run_directories_holding_extremes(assets, capsys, data):
    """A run directory a user was sent, its config.toml edited to an extreme: control-test,
    report and --resume refuse it in one line or run it, and never stall (thrust_sample_rate
    = 2^63 made control-test hang)."""
    ws = Workspace(assets)
    try:
        section, key, value = extreme_settings(data, 1)[0]
        run = ws.run_dir(f"set:{section}.{key}={value}")
        command = data.draw(st.sampled_from(["control-test", "report", "resume"]))
        if command == "resume":
            argv = ["train", "--resume", str(run)]
        else:
            argv = [command, str(run)] + (["--steps", "20"] if command == "control-test" else [])
        check(capsys, ws, argv)
    finally:
        ws.close()


@fuzz_settings(20)
@given(data=st.data())
def test_fuzz_set_at_the_extremes(assets, capsys, data):
    """``--set KEY=VALUE`` at an extreme of its type. The study is cut short by an unknown
    reading (checked after the settings), and a value it accepts must then run in ``train
    --config`` without a traceback: ``--set scheme.start_x=-1`` was accepted and crashed."""
    ws = Workspace(assets)
    try:
        section, key, value = extreme_settings(data, 1)[0]
        text = value.strip("'\"") if value.startswith(("'", '"')) else value
        argv = ["readings", "--set", f"{section}.{key}={text}", "--only", "no-such-reading",
                "--out", ws.path("new:")]  # fmt: skip
        code, stderr = check(capsys, ws, argv)
        assert code == 2, stderr
        if "no-such-reading" in stderr:  # the setting was accepted: it must run too
            cfg = ws.root / "set.toml"
            cfg.write_text(config_text([(section, key, value)], False))
            check(capsys, ws, ["train", "--config", str(cfg), "--seeds", "0", "--episodes", "1",
                               "--out", ws.path("new:run")])  # fmt: skip
    finally:
        ws.close()


@fuzz_settings(15)
@given(data=st.data())
def test_fuzz_tune_space_bounds_at_the_extremes(assets, capsys, data):
    """A tune space whose ends are extremes: refused in one line before any trial, or run
    (``[alpha] low = 0.5, high = 1e308`` ran diverging trials)."""
    pytest.importorskip("optuna", reason="the tune extra is not installed")
    ws = Workspace(assets)
    try:
        tunable = [p for p in PARAMETERS if p[0] in ("agent", "scheme") and p[2] in (int, float)]
        section, key, kind = data.draw(st.sampled_from(tunable), label="key")
        low, high = (data.draw(st.sampled_from(EXTREMES[kind]), label=end) for end in "lh")
        space = ws.root / "space.toml"
        space.write_text(f"[{key}]\nlow = {low}\nhigh = {high}\n")
        argv = ["tune", "--space", str(space), "--trials", "1", "--seeds", "0", "--episodes",
                "3", "--algo", "a2c", "--out", ws.path("new:")]  # fmt: skip
        check(capsys, ws, argv)
    finally:
        ws.close()


@fuzz_settings(30)
@given(data=st.data())
def test_fuzz_report_and_control_test(assets, capsys, data):
    ws = Workspace(assets)
    try:
        command = data.draw(st.sampled_from(["report", "control-test"]), label="command")
        pairs = [("ARG", data.draw(one_of(RUNS, PATHS), label="RUN_DIR"))]
        if command == "report" and data.draw(st.booleans()):
            pairs.append(("--paper", ""))
        if command == "control-test" and data.draw(st.booleans()):
            pairs.append(("--steps", data.draw(one_of(["1", "50"], HOSTILE_NUMBERS))))
        check(capsys, ws, [command, *build(ws, pairs)])
    finally:
        ws.close()


CAL_INPUT = [
    "asset:forces.csv", "asset:sensor.csv", "asset:forces-garbage.csv", "asset:forces-nan.csv",
    "asset:forces-empty.csv", "asset:forces-huge.csv", "asset:forces-bytes.csv",
    "asset:sensor-garbage.csv", "asset:sensor-neg.csv", "asset:binary.bin", "dir:",
    "literal:/proc/self/mem", "literal:/nonexistent.csv", "unreadable:",
]  # fmt: skip
CAL_OUT = [
    "new:rig.toml", "new:", "asset:profile-good.toml", "file:", "dir:", "under-file:",
    "literal:/proc/airsled.toml", "literal:/sys/kernel/airsled.toml", "literal:",
]  # fmt: skip
CAL_FLAGS: dict[str, st.SearchStrategy[str]] = {
    "--base-profile": one_of(PROFILES),
    "--overwrite": st.just(""),
}
THRUST_FLAGS = {
    **CAL_FLAGS,
    "--mass": one_of(["0.17", "0.5"], HOSTILE_NUMBERS),
    "--motor-scale": one_of(["1", "2.5"], HOSTILE_NUMBERS),
    "--figure": one_of(
        ["new:f.png", "new:f.svg", "new:f.jpg", "new:f", "file:", "dir:", "literal:/proc/f.png"]
    ),  # fmt: skip
}
SENSOR_FLAGS = {**CAL_FLAGS, "--header": one_of(["new:cal.h", "file:", "dir:", "under-file:"])}
PATH_FLAGS |= {"--base-profile", "--figure", "--header"}


@fuzz_settings(30)
@given(data=st.data())
def test_fuzz_calibrate(assets, capsys, data):
    ws = Workspace(assets)
    try:
        command = data.draw(st.sampled_from(["thrust", "sensor", "example"]), label="command")
        if command == "example":
            pairs = [("ARG", data.draw(one_of(PATHS, ["asset:forces.csv"]), label="DIR"))]
            if data.draw(st.booleans()):
                pairs.append(("--overwrite", ""))
            if data.draw(st.booleans(), label="twice"):  # the second copy must be refused
                check(capsys, ws, ["calibrate", "example", *build(ws, pairs)])
        else:
            pairs = [("ARG", data.draw(one_of(CAL_INPUT), label="INPUT"))]
            pairs += flags(data, THRUST_FLAGS if command == "thrust" else SENSOR_FLAGS, 3)
            pairs.append(("--out", data.draw(one_of(CAL_OUT), label="--out")))
        check(capsys, ws, ["calibrate", command, *build(ws, pairs)])
    finally:
        ws.close()


@fuzz_settings(15)
@given(data=st.data())
def test_fuzz_params_and_unknown_flags(assets, capsys, data):
    ws = Workspace(assets)
    try:
        command = data.draw(st.sampled_from(["params", "train", "report", "calibrate", "nope"]))
        junk = data.draw(
            st.lists(
                one_of(
                    ["--markdown", "--bogus", "-x", "--help", "--", "=", "\x00", "--out"],
                    HOSTILE_NUMBERS,
                ),
                max_size=3,
            )  # fmt: skip
        )
        code, _ = check(capsys, ws, [command, *junk])
        assert code in (0, 2)
    finally:
        ws.close()


REPRODUCE_INVALID = {
    "--seeds": one_of(["3-1", "-1", "abc", "", "1e400"]),  # "0" is the seed 0 now
    "--episodes": one_of(["0", "1", "4", "-5", "nan"]),
    "--jobs": one_of(["-1", "x"]),
    "--sim-selection": one_of(["greedy", ""]),
    "--rig-profile": one_of(PROFILES[1:4] + PROFILES[5:9] + ["dir:", "literal:/nonexistent.t"]),
}
REPRODUCE_ANY = {
    "--quick": st.just(""),
    "--overwrite": st.just(""),
    "--out": one_of(PATHS, ["run:none"]),
    "--n-seeds": one_of(["1", "2"]),
    "--episodes": one_of(["5", "9"]),
}


@fuzz_settings(15)
@given(data=st.data())
def test_fuzz_reproduce_refuses_before_running(assets, capsys, data):
    """Only the validation paths: every draw holds at least one value reproduce must refuse."""
    ws = Workspace(assets)
    try:
        bad = flags(data, REPRODUCE_INVALID, 2) or [("--episodes", "0")]
        names = {n for n, _ in bad}
        extra = [p for p in flags(data, REPRODUCE_ANY, 3) if p[0] not in names]
        code, stderr = check(capsys, ws, ["reproduce", *build(ws, bad + extra)])
        assert code == 2, stderr
    finally:
        ws.close()


SUBPROCESS_SAMPLE = [
    ["train", "--rig", "serial:", "--out", "new:"],
    ["train", "--seeds", "0", "--episodes", "1", "--out", f"new:{NOT_UTF8}"],
    ["train", "--config", "asset:config-start.toml", "--out", "new:"],
    ["train", "--out", "literal:/proc/airsled-fuzz", "--seeds", "0", "--episodes", "1"],
    ["train", "--alpha", "inf", "--out", "new:"],
    ["train", "--rig-profile", "asset:profile-inf.toml", "--out", "new:"],
    ["train", "--seeds", "0", "--episodes", "1", "--out", "new:deep/run"],
    ["report", "run:flip-parquet"],
    ["control-test", "run:weights-garbage"],
    ["calibrate", "example", "run:none"],
]


@pytest.mark.parametrize("tokens", SUBPROCESS_SAMPLE, ids=lambda t: " ".join(t)[:40])
def test_fuzz_sample_as_a_real_process(assets, tokens):
    """A sample as the user runs it (a fresh interpreter, the real stdout/stderr and argv)."""
    ws = Workspace(assets)
    try:
        argv = [ws.path(t) if ":" in t and not t.startswith("serial") else t for t in tokens]
        before = _snapshot(ws.root)
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
        proc = subprocess.run(
            [sys.executable, "-m", "airsled.cli", *argv],
            capture_output=True,
            text=True,
            env=env,
            cwd=ws.root,
        )
        shown = f"{argv}: rc={proc.returncode}\n{proc.stderr[-2000:]}"
        assert proc.returncode in (0, 2, 3) and "Traceback" not in proc.stderr, shown
        if proc.returncode:
            assert len(proc.stderr.strip().splitlines()) == 1, shown
            assert _snapshot(ws.root) == before, shown
    finally:
        ws.close()
