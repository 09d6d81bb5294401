"""The shared process pool of the studies (airsled.experiments.processes)."""

from __future__ import annotations

import math
import operator
import os

import pytest

from airsled.experiments.processes import THREAD_VARIABLES, run_in_processes


@pytest.mark.parametrize("jobs", [1, 2])
def test_results_come_back_in_the_order_of_the_items_with_progress_for_each(jobs):
    seen: list[tuple[int, int]] = []
    items = list(range(7))
    out = run_in_processes(
        operator.neg, items, jobs, on_result=lambda r, done, total: seen.append((done, total))
    )
    assert out == [-i for i in items]
    assert [d for d, _ in seen] == list(range(1, 8)) and {t for _, t in seen} == {7}


def test_each_worker_runs_one_thread_per_numerical_library():
    assert run_in_processes(os.getenv, list(THREAD_VARIABLES), jobs=2) == ["1"] * 3


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_run_that_raises_is_raised_in_the_parent(jobs):
    with pytest.raises(ValueError, match="math domain error"):
        run_in_processes(math.sqrt, [4.0, -1.0, 9.0], jobs)


def test_no_items_no_workers():
    assert run_in_processes(math.sqrt, [], jobs=2) == []
