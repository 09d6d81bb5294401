"""Stable-Baselines3 trains on the env: examples/sb3_ppo.py runs end to end, briefly.

Skipped where the optional ``sb3`` extra is not installed (it pulls torch).
"""

from __future__ import annotations

import importlib.util
import math
import warnings
from pathlib import Path
from types import ModuleType

import pytest

pytest.importorskip(
    "stable_baselines3",
    reason="stable_baselines3 is not installed (the optional sb3 extra: "
    "pip install torch==2.13.0, then pip install -e '.[sb3]')",
)

from stable_baselines3.common.env_checker import check_env  # noqa: E402

from airsled.env import AirSledEnv  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sb3_ppo.py"


def load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("sb3_ppo_example", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("model", ["ideal", "realistic"])
def test_sb3_env_checker_accepts_the_env(model: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(AirSledEnv(model=model))


def test_sb3_ppo_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    example = load_example()
    results = example.main(
        ["--timesteps", "1024", "--n-steps", "512", "--eval-episodes", "1", "--seed", "0"]
    )
    out = capsys.readouterr().out
    assert "before training: mean return" in out and "after 1024 steps" in out
    # One evaluation episode is 400 steps of rewards in [-0.36, 0].
    for key in ("before", "after"):
        assert math.isfinite(results[key])
        assert -0.36 * 400 <= results[key] <= 0.0
