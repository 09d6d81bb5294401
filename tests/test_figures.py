"""The figures (Fig. 3-6) draw from small synthetic inputs and cope with missing variants."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from airsled.experiments import figures
from airsled.metrics import summarise
from airsled.params import ALGORITHMS, SELECTIONS, VARIANTS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_png(path) -> bool:
    data = path.read_bytes()
    return len(data) > 1000 and data.startswith(PNG_MAGIC)


def _returns(rng: np.random.Generator, tau: float, n_seeds: int = 3, n_tests: int = 26):
    t = np.arange(n_tests)
    return -40.0 * np.exp(-t / tau) - 5.0 + rng.normal(0.0, 2.0, size=(n_seeds, n_tests))


@pytest.fixture
def grid() -> dict[tuple[str, str], np.ndarray]:
    rng = np.random.default_rng(0)
    taus = {"base": 8.0, "offpac": 4.0, "er": 3.0}
    return {(a, v): _returns(rng, taus[v]) for a in ALGORITHMS for v in VARIANTS}


def test_learning_curves_all_nine_variants(grid, tmp_path):
    s = summarise(grid, n_resamples=99)
    for band in ("std", "ci", "none"):
        out = figures.plot_learning_curves(s, tmp_path / f"fig5_{band}.png", title="t", band=band)
        assert out == tmp_path / f"fig5_{band}.png" and _is_png(out)


def test_learning_curves_with_some_algorithms_and_variants_missing(grid, tmp_path):
    partial = {k: v for k, v in grid.items() if k[0] != "a2c" and k != ("ppo", "base")}
    s = summarise(partial, n_resamples=99)
    assert "a2c" not in s and "base" not in s["ppo"]
    out = figures.plot_learning_curves(s, tmp_path / "sub" / "fig3.png", title="partial")
    assert _is_png(out)


def test_learning_curves_read_back_from_json(grid, tmp_path):
    # metrics.json holds None for nan (one seed: no CI); the figure must still draw.
    one_seed = {k: v[:1] for k, v in grid.items() if k[0] == "ppo"}
    s = json.loads(json.dumps(summarise(one_seed, n_resamples=99), allow_nan=False))
    assert _is_png(figures.plot_learning_curves(s, tmp_path / "f.png", title="x", band="ci"))


def test_learning_curves_reject_nothing_and_unknown_band(grid, tmp_path):
    with pytest.raises(ValueError):
        figures.plot_learning_curves({}, tmp_path / "f.png")
    s = summarise({("a2c", "base"): grid[("a2c", "base")]}, n_resamples=99)
    with pytest.raises(ValueError):
        figures.plot_learning_curves(s, tmp_path / "f.png", band="iqr")


def test_selection_figure(grid, tmp_path):
    by_mode = {"stochastic": grid[("ppo", "base")] - 10.0, "deterministic": grid[("ppo", "er")]}
    assert set(by_mode) == set(SELECTIONS)
    assert _is_png(figures.plot_selection(by_mode, tmp_path / "fig4.png"))
    only_one = {"deterministic": grid[("ppo", "er")]}
    assert _is_png(figures.plot_selection(only_one, tmp_path / "fig4b.png", title="one"))


def _trajectory(x0: float, n: int = 401, dt: float = 0.05) -> np.ndarray:
    t = np.arange(n) * dt
    return 0.6 + (x0 - 0.6) * np.exp(-t / 1.5) * np.cos(1.5 * t)


def test_control_test_figure(tmp_path):
    traj = {
        (a, v): {
            "x0=0.2": {"x": _trajectory(0.2), "reward": -5.0, "settling_time": 2.5},
            "x0=1.0": {"x": _trajectory(1.0), "reward": -6.0, "settling_time": None},
        }
        for a in ALGORITHMS
        for v in VARIANTS
    }
    assert _is_png(figures.plot_control_test(traj, tmp_path / "fig6.png", title="Fig. 6"))


def test_control_test_with_missing_variant_start_and_settling_time(tmp_path):
    traj = {
        "PPO Off-PAC": {"x0=0.2": {"x": _trajectory(0.2), "reward": -5.0}},
        ("a2c", "er"): {
            "x0=0.2": {"x": _trajectory(0.2), "reward": -5.0},
            "x0=1.0": {"x": np.full(401, 1.0), "reward": -64.0},
        },
    }
    assert _is_png(figures.plot_control_test(traj, tmp_path / "fig6.png"))
    with pytest.raises(ValueError):
        figures.plot_control_test({}, tmp_path / "none.png")


def test_colours_cover_the_code_names():
    assert set(figures.VARIANT_COLORS) == set(VARIANTS)
    assert set(figures.SELECTION_COLORS) == set(SELECTIONS)


def test_importing_figures_leaves_pyplot_alone():
    # Figures draw on bare Figure objects: no global backend switch for the user's session.
    code = "import sys, airsled.experiments.figures; assert 'matplotlib.pyplot' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
