"""The command line starts at once: what ``--help``, ``params`` and bad input import.

Each case runs the CLI in a fresh interpreter that writes its ``sys.modules`` on exit; the heavy
libraries must not be among them (they belong to the commands that run). What is imported is
checked, not how long it takes (benchmarks/bench_cli_startup.py measures that).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: Never imported for --help, params or a bad flag (the commands that need them import them).
HEAVY = (
    "numba",
    "numpy",
    "scipy",
    "matplotlib",
    "pyarrow",
    "serial",
    "gymnasium",
    "optuna",
    "tensorboardX",
    "torch",
    "PIL",
    "ray",
)

PROBE = """
import atexit, json, sys
atexit.register(lambda: open(sys.argv[1], "w").write(json.dumps(sorted(sys.modules))))
from airsled.cli import main
main(sys.argv[2:])
"""


def imported(tmp_path: Path, *args: str) -> tuple[int, set[str], str]:
    """Run ``airsled ARGS`` in a fresh interpreter; returns (exit code, modules, stderr)."""
    record = tmp_path / "modules.json"
    record.unlink(missing_ok=True)
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, str(record), *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    modules = set(json.loads(record.read_text()))
    return proc.returncode, modules, proc.stderr


def heavy_in(modules: set[str], allowed: tuple[str, ...] = ()) -> list[str]:
    return sorted(m for m in modules if m.split(".")[0] in HEAVY and m.split(".")[0] not in allowed)


def all_commands() -> list[list[str]]:
    """Every command and sub-command the CLI mounts (later issues' commands included)."""
    from airsled import cli

    cli._mount_subcommands()
    found: list[list[str]] = []
    for c in cli.app.registered_commands:
        found.append([c.name or c.callback.__name__.replace("_", "-")])
    for g in cli.app.registered_groups:
        found.append([g.name])
        for c in g.typer_instance.registered_commands:
            found.append([g.name, c.name or c.callback.__name__.replace("_", "-")])
    return found


def test_every_command_is_listed() -> None:
    names = {" ".join(c) for c in all_commands()}
    for name in ("train", "report", "control-test", "params", "reproduce", "virtual-rig"):
        assert name in names
    assert "calibrate thrust" in names


def test_top_level_help_imports_nothing_heavy(tmp_path: Path) -> None:
    code, modules, err = imported(tmp_path, "--help")
    assert code == 0, err
    assert "airsled.cli" in modules
    assert heavy_in(modules) == []


#: The modules of the commands mounted on demand (cli._SUBCOMMANDS), by command.
OWN_MODULES = {
    "reproduce": "airsled.studies.reproduce.command",
    "virtual-rig": "airsled.hardware.virtual_rig_cli",
    "rig-fit": "airsled.studies.rigfit.command",
    "tune": "airsled.tune.cli",
    "readings": "airsled.studies.readings.command",
    "calibrate": "airsled.calibration.cli",
    "generalize": "airsled.studies.generalize.command",
}


@pytest.mark.parametrize("first", ["train", "tune"])
def test_a_command_mounts_only_its_own_module(tmp_path: Path, first: str) -> None:
    code, modules, err = imported(tmp_path, first, "--help")
    assert code == 0, err
    mounted = {name for name, module in OWN_MODULES.items() if module in modules}
    assert mounted == ({first} & set(OWN_MODULES))


@pytest.mark.parametrize("args", [["--help"], ["--help", "train"]], ids=" ".join)
def test_the_top_level_help_lists_every_command(tmp_path: Path, args: list[str]) -> None:
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from airsled.cli import main; main(sys.argv[1:])"]
        + args,
        capture_output=True,
        text=True,
        env={**env, "COLUMNS": "200"},
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("train", "report", "control-test", "params", *OWN_MODULES):
        assert f" {name} " in proc.stdout, name


@pytest.mark.parametrize("args", [["--help"], ["train", "--help"], ["calibrate", "--help"]])
def test_help_is_plain_text_and_imports_no_rich(tmp_path: Path, args: list[str]) -> None:
    """The help is click's plain text: typer's rich help (panels, markdown) and rich's console
    cost 0.1 s of start-up (docs/performance.md, "Command-line start-up")."""
    code, modules, err = imported(tmp_path, *args)
    assert code == 0, err
    assert "typer.rich_utils" not in modules
    assert not {m for m in modules if m.split(".")[0] == "rich"}


@pytest.mark.parametrize("command", all_commands(), ids=" ".join)
def test_command_help_imports_nothing_heavy(tmp_path: Path, command: list[str]) -> None:
    code, modules, err = imported(tmp_path, *command, "--help")
    assert code == 0, err
    assert heavy_in(modules) == [], command


def test_params_imports_nothing_heavy(tmp_path: Path) -> None:
    code, modules, err = imported(tmp_path, "params")
    assert code == 0, err
    assert "airsled.params" in modules
    assert heavy_in(modules) == []


BAD_INPUT = [
    ["train"],
    ["train", "--out", "run", "--episodes", "0"],
    ["train", "--out", "run", "--algo", "bogus"],
    ["train", "--out", "run", "--jobs", "-1"],
    ["train", "--out", "run", "--rig", "usb"],
    ["train", "--out", "run", "--tensorboard", "/proc/airsled-tb"],
    ["train", "--out", "run", "--live"],
    ["train", "--out", "run", "--bogus-flag"],
    ["report", "no-such-run"],
    ["control-test", "no-such-run"],
    ["control-test", "no-such-run", "--steps", "x"],
    ["virtual-rig", "--speed", "-1"],
    ["calibrate", "thrust", "no-such.csv"],
    ["generalize", "--out", "run", "--n-seeds", "1"],
    ["generalize", "--out", "run", "--seeds", "9-0"],
    ["generalize", "--out", "run", "--jobs", "-1"],
    ["generalize", "--out", "run", "--budget", "0"],
]


@pytest.mark.parametrize("args", BAD_INPUT, ids=" ".join)
def test_bad_input_imports_nothing_heavy(tmp_path: Path, args: list[str]) -> None:
    code, modules, err = imported(tmp_path, *args)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert heavy_in(modules) == [], args
    assert not (tmp_path / "run").exists()


def test_reproduce_bad_input_imports_no_compiled_or_plotting_library(tmp_path: Path) -> None:
    """reproduce checks its options in its own module (numpy, for its tables, is allowed)."""
    code, modules, err = imported(tmp_path, "reproduce", "--n-seeds", "0")
    assert code == 2, err
    assert heavy_in(modules, allowed=("numpy",)) == []


def _python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )


@pytest.mark.parametrize(
    "code",
    [
        # Gymnasium's convention: the module before the colon is imported, and registers
        "import gymnasium as gym\nenv = gym.make('airsled:airsled/AirSled-v0')\n",
        "import airsled.env, gymnasium as gym\nenv = gym.make('airsled/AirSled-v0')\n",
        "import airsled, gymnasium as gym\nairsled.register_envs()\n"
        "env = gym.make('airsled/AirSled-v0')\n",
    ],
    ids=["airsled: prefix", "import airsled.env", "register_envs()"],
)
def test_the_env_registers_by_gymnasiums_convention(code: str) -> None:
    proc = _python(
        code + "obs, _ = env.reset(seed=0)\n"
        "import airsled\nassert airsled.AirSledEnv is type(env.unwrapped)\nprint('ok')\n"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_importing_airsled_is_light_and_installs_no_import_hook() -> None:
    proc = _python(
        "import sys\nhooks = list(sys.meta_path)\nimport airsled\n"
        "assert 'gymnasium' not in sys.modules and 'numba' not in sys.modules\n"
        "assert sys.meta_path == hooks, sys.meta_path\nprint('ok')\n"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"
