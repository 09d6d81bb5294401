"""The paper's measures (§5, Table 2) on hand-made arrays whose answers are worked out here."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from airsled import metrics
from airsled.metrics import (
    PAPER_TABLE2,
    bootstrap_ci,
    bootstrap_statistic,
    curve,
    format_table2,
    max_avg_reward,
    settling_time,
    sigma_below,
    summarise,
    table2,
    ttbm,
    variant_summary,
)
from airsled.params import ALGORITHMS, VARIANTS

FAST = {"n_resamples": 499}  # small bootstrap for speed; conclusions hold at 9999 too


# --- curve ---------------------------------------------------------------------------
def test_curve_is_mean_and_population_std_across_seeds():
    returns = np.array([[0.0, 10.0], [2.0, 10.0], [4.0, 16.0]])
    mean, std = curve(returns)
    np.testing.assert_allclose(mean, [2.0, 12.0])
    # column 0: deviations -2, 0, 2 -> var 8/3 (ddof 0); column 1: -2, -2, 4 -> var 24/3
    np.testing.assert_allclose(std, [math.sqrt(8 / 3), math.sqrt(8.0)])
    assert metrics.STD_DDOF == 0


def test_curve_ddof_one_is_the_sample_std():
    returns = np.array([[0.0], [2.0], [4.0]])
    _, std = curve(returns, ddof=1)
    np.testing.assert_allclose(std, [2.0])


def test_curve_single_seed_with_ddof_one_is_nan_not_an_error():
    _, std = curve(np.array([[1.0, 2.0]]), ddof=1)
    assert np.isnan(std).all()


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((0, 3)), np.array([[1.0, np.nan]])])
def test_curve_rejects_what_is_not_seeds_by_tests(bad):
    with pytest.raises(ValueError):
        curve(bad)


# --- max avg. reward and TTBM ----------------------------------------------------------
def test_max_avg_reward_is_the_best_mean():
    assert max_avg_reward([-30.0, -12.5, -20.0]) == -12.5


def test_ttbm_is_the_first_index_that_surpasses_the_base_max():
    base_max = -10.0
    variant = [-50.0, -30.0, -10.0, -9.0, -20.0, -5.0]  # -10 equals, does not surpass
    assert ttbm(variant, base_max) == 3


def test_ttbm_none_when_the_variant_never_surpasses():
    assert ttbm([-50.0, -20.0, -10.0], -10.0) is None
    assert ttbm([-50.0, -20.0], None) is None


def test_ttbm_of_the_base_is_where_its_own_maximum_first_occurs():
    # Table 2: A2C's TTBM 22 is the test episode of its max avg. reward.
    base = [-50.0, -20.0, -8.0, -9.0, -8.0]
    assert ttbm(base, None, is_base=True) == 2
    assert ttbm(base, max_avg_reward(base), is_base=True) == 2


# --- σ < 4 -----------------------------------------------------------------------------
def test_sigma_below_with_a_spike():
    # below from index 2, a spike at 5, below again from 6 to the end (paper: ER's spikes).
    std = [9.0, 6.0, 3.0, 2.0, 3.5, 7.0, 3.9, 1.0, 0.5]
    assert sigma_below(std) == (6, 6)


def test_sigma_below_is_strict():
    assert sigma_below([5.0, 4.0, 3.0]) == (2, 1)


def test_sigma_below_never_settling_prints_as_dash():
    # A2C in Table 2: "– (4)" -- some episodes below 4, but not the last one.
    std = [2.0, 3.0, 9.0, 1.0, 1.0, 8.0]
    assert sigma_below(std) == (None, 4)


def test_sigma_below_all_below_and_all_above():
    assert sigma_below([1.0, 2.0, 3.0]) == (0, 3)
    assert sigma_below([5.0, 6.0]) == (None, 0)


def test_sigma_below_other_threshold_and_nan():
    assert sigma_below([3.0, 1.5, 0.5], threshold=1.0) == (2, 1)
    assert sigma_below([1.0, np.nan]) == (None, 1)


@given(hnp.arrays(float, st.integers(1, 30), elements=st.floats(0, 10)), st.floats(0.1, 10))
def test_sigma_below_properties(std, threshold):
    first, total = sigma_below(std, threshold)
    n = len(std)
    assert 0 <= total <= n
    if first is None:
        assert not std[-1] < threshold
    else:
        assert 0 <= first <= n - 1
        assert np.all(std[first:] < threshold)
        assert first == 0 or not std[first - 1] < threshold
        assert total >= n - first


# --- settling time ---------------------------------------------------------------------
def test_settling_time_into_ten_percent_of_the_target():
    target, dt = 0.6, 0.05  # band = ±0.06 m
    x = [0.2, 0.4, 0.55, 0.7, 0.58, 0.61, 0.62, 0.6]
    # index 3 (0.7) is the last outside; settled from index 4 -> 4 * 0.05 s
    assert settling_time(x, target, dt) == pytest.approx(0.2)


def test_settling_time_none_when_it_ends_outside_and_zero_when_always_inside():
    assert settling_time([0.2, 0.6, 0.9], 0.6, 0.05) is None
    assert settling_time([0.6, 0.61, 0.59], 0.6, 0.05) == 0.0


def test_settling_time_band_edge_counts_as_inside():
    assert settling_time([1.0, 0.66, 0.54], 0.6, 1.0) == 1.0


# --- bootstrap ---------------------------------------------------------------------------
def _learning_returns(n_seeds: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    trend = -40.0 * np.exp(-np.arange(26) / 6.0) - 5.0
    return trend + rng.normal(0.0, 3.0, size=(n_seeds, 26))


def test_bootstrap_ci_contains_the_mean():
    returns = _learning_returns(5)
    low, high = bootstrap_ci(returns, **FAST)
    mean, _ = curve(returns)
    assert np.all(low <= mean) and np.all(mean <= high)
    assert np.all(low < high)


def test_bootstrap_ci_shrinks_with_more_seeds():
    few = bootstrap_ci(_learning_returns(5), **FAST)
    many = bootstrap_ci(_learning_returns(80), **FAST)
    assert np.mean(many[1] - many[0]) < 0.5 * np.mean(few[1] - few[0])


def test_bootstrap_ci_is_reproducible_from_its_seed():
    returns = _learning_returns(5)
    a = bootstrap_ci(returns, seed=3, **FAST)
    b = bootstrap_ci(returns, seed=3, **FAST)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_bootstrap_ci_degenerate_inputs():
    # constant column -> the point; one seed -> nan
    returns = np.array([[1.0, 7.0], [3.0, 7.0], [2.0, 7.0]])
    low, high = bootstrap_ci(returns, **FAST)
    assert low[1] == high[1] == 7.0
    assert low[0] < 2.0 < high[0]
    low1, high1 = bootstrap_ci(np.array([[1.0, 2.0]]), **FAST)
    assert np.isnan(low1).all() and np.isnan(high1).all()


@settings(max_examples=25, deadline=None)
@given(
    hnp.arrays(float, st.tuples(st.integers(2, 8), st.integers(1, 4)), elements=st.floats(-100, 0))
)
def test_bootstrap_ci_brackets_the_mean(returns):
    low, high = bootstrap_ci(returns, n_resamples=199)
    mean, _ = curve(returns)
    ok = np.isfinite(low)
    tol = 1e-9 * (1 + np.abs(mean))
    assert np.all(low[ok] <= mean[ok] + tol[ok])
    assert np.all(mean[ok] <= high[ok] + tol[ok])


def test_bootstrap_statistic_of_the_seed_set():
    returns = _learning_returns(6)
    point, low, high = bootstrap_statistic(
        returns, lambda r: max_avg_reward(r.mean(axis=0)), **FAST
    )
    assert point == max_avg_reward(curve(returns)[0])
    assert low <= point <= high and low < high


def test_bootstrap_statistic_on_one_number_per_seed_and_degenerate_cases():
    point, low, high = bootstrap_statistic([1.0, 2.0, 3.0, 4.0], np.mean, **FAST)
    assert point == 2.5 and 1.0 <= low < 2.5 < high <= 4.0
    assert bootstrap_statistic(np.full(5, -3.0), np.mean, **FAST) == (-3.0, -3.0, -3.0)
    point1, low1, high1 = bootstrap_statistic([2.0], np.mean, **FAST)
    assert point1 == 2.0 and math.isnan(low1) and math.isnan(high1)


# --- summaries and Table 2 ---------------------------------------------------------------
def _hand_made_grid() -> dict[tuple[str, str], np.ndarray]:
    # Two seeds, five test episodes; answers below by hand.
    base = np.array([[-50.0, -30.0, -20.0, -12.0, -14.0], [-50.0, -30.0, -20.0, -8.0, -10.0]])
    # base mean -50 -30 -20 -10 -12: max -10 at index 3; std 0 0 0 2 2
    er = np.array([[-40.0, -20.0, -5.0, -4.0, -6.0], [-20.0, -20.0, -9.0, -6.0, -4.0]])
    # er mean -30 -20 -7 -5 -5: surpasses -10 at index 2; std 10 0 2 1 1
    return {("a2c", "base"): base, ("a2c", "er"): er, ("ppo", "offpac"): er}


def test_summarise_against_the_same_algorithms_base():
    s = summarise(_hand_made_grid(), **FAST)
    assert list(s) == ["a2c", "ppo"] and list(s["a2c"]) == ["base", "er"]
    base, er = s["a2c"]["base"], s["a2c"]["er"]
    assert base["max_avg_reward"] == -10.0 and base["ttbm"] == 3 and base["is_base"]
    assert (base["sigma4_first"], base["sigma4_total"]) == (0, 5)
    assert er["mean"] == [-30.0, -20.0, -7.0, -5.0, -5.0]
    assert er["std"] == [10.0, 0.0, 2.0, 1.0, 1.0]
    assert er["max_avg_reward"] == -5.0 and er["ttbm"] == 2 and not er["is_base"]
    assert er["base_max_avg_reward"] == -10.0
    assert (er["sigma4_first"], er["sigma4_total"]) == (1, 4)
    assert er["n_seeds"] == 2 and er["n_tests"] == 5 and er["ddof"] == 0
    # a variant without its base: no TTBM
    assert s["ppo"]["offpac"]["ttbm"] is None
    assert s["ppo"]["offpac"]["base_max_avg_reward"] is None


def test_summary_is_strict_json():
    s = variant_summary(np.array([[1.0, 2.0]]), **FAST)  # one seed: nan CIs become None
    text = json.dumps(s, allow_nan=False)
    back = json.loads(text)
    assert back["ci_low"] == [None, None] and back["max_avg_reward"] == 2.0


def test_summary_ci_lists_bracket_the_mean():
    s = variant_summary(_learning_returns(5), **FAST)
    assert len(s["ci_low"]) == len(s["mean"]) == 26
    assert all(
        lo <= m <= hi for lo, m, hi in zip(s["ci_low"], s["mean"], s["ci_high"], strict=True)
    )
    lo, hi = s["max_avg_reward_ci"]
    assert lo <= s["max_avg_reward"] <= hi


def test_table2_rows_and_text():
    rows = table2(summarise(_hand_made_grid(), **FAST))
    assert [r.label for r in rows] == ["A2C", "A2C ER", "PPO Off-PAC"]
    assert rows[1] == ("a2c", "er", -5.0, 2, 1, 4)
    text = format_table2(rows)
    assert "TTBM" in text and "σ<4 (total)" in text
    assert "A2C ER" in text and "1 (4)" in text
    # a never-settling variant prints the paper's dash
    assert "– (4)" in format_table2([PAPER_TABLE2[0]])


def test_format_table2_next_to_the_paper():
    rows = table2(summarise(_hand_made_grid(), **FAST))
    text = format_table2(rows, paper=PAPER_TABLE2)
    a2c_er = next(line for line in text.splitlines() if line.startswith("A2C ER"))
    assert "-5.85" in a2c_er and "21 (13)" in a2c_er
    assert text.splitlines()[0].count("paper") == 3


def test_paper_table2_is_the_papers():
    assert len(PAPER_TABLE2) == 9
    assert {(r.algorithm, r.variant) for r in PAPER_TABLE2} == {
        (a, v) for a in ALGORITHMS for v in VARIANTS
    }
    ppo_er = next(r for r in PAPER_TABLE2 if (r.algorithm, r.variant) == ("ppo", "er"))
    assert ppo_er == ("ppo", "er", -3.78, 2, 5, 24)


def test_labels_cover_the_code_names():
    assert set(metrics.ALGORITHM_LABELS) == set(ALGORITHMS)
    assert set(metrics.VARIANT_LABELS) == set(VARIANTS)
    assert metrics.variant_label("a2c-lambda", "offpac") == "A2C(λ) Off-PAC"
    assert metrics.variant_label("ppo", "base") == "PPO"


def test_bootstrap_ci_below_floating_resolution_falls_back_to_percentile():
    # BCa's acceleration underflows to 0/0 here; the interval must still be finite.
    returns = np.array([[0.0], [0.0], [0.0], [-1e-300]])
    low, high = bootstrap_ci(returns, **FAST)
    assert np.isfinite(low).all() and low[0] <= -2.5e-301 <= high[0]
