"""The IQM and its stratified bootstrap confidence interval (rliable's method)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from gym_trairl.analysis.uncertainty import describe, interval, iqm


def test_the_iqm_is_the_mean_of_the_middle_half():
    assert iqm(range(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm([1.0, 2.0, 30.0]) == pytest.approx(11.0)  # 3 seeds: nothing trimmed
    assert iqm([0.0, 0.0, 0.0, 100.0]) == pytest.approx(0.0)


def test_the_interval_holds_its_point_and_is_reproducible():
    scores = [0.2, 0.5, 0.6, 0.7, 0.75, 0.8, 0.95, 1.1]
    cell = interval(scores, seed=3)
    assert cell["ci_low"] < cell["iqm"] < cell["ci_high"]
    assert interval(scores, seed=3) == cell
    assert describe(cell).startswith(f"{cell['iqm']:.2f} [")


def test_one_task_agrees_with_scipys_percentile_bootstrap():
    scores = np.random.default_rng(0).normal(1.0, 0.3, size=12)
    mine = interval(scores, resamples=20_000)
    theirs = stats.bootstrap(
        (scores,),
        lambda x, axis: stats.trim_mean(x, 0.25, axis=axis),
        n_resamples=20_000,
        method="percentile",
        rng=np.random.default_rng(1),
    ).confidence_interval
    assert mine["ci_low"] == pytest.approx(theirs.low, abs=0.03)
    assert mine["ci_high"] == pytest.approx(theirs.high, abs=0.03)


def test_the_bootstrap_is_stratified_by_task():
    # Each task keeps its own seeds: three zeros and three ones in every resample, so the
    # pooled IQM never moves. A pooled (unstratified) bootstrap draws 0-6 ones.
    cell = interval({"a": [0.0] * 3, "b": [1.0] * 3})
    assert cell["tasks"] == 2 and cell["seeds"] == 6
    assert cell["ci_low"] == cell["iqm"] == cell["ci_high"] == pytest.approx(0.5)
    pooled = interval([0.0] * 3 + [1.0] * 3)
    assert pooled["ci_low"] < 0.5 < pooled["ci_high"]


def test_a_single_seed_gives_the_point():
    cell = interval([0.7])
    assert cell["iqm"] == cell["ci_low"] == cell["ci_high"] == 0.7


@pytest.mark.parametrize(
    ("scores", "kwargs", "match"),
    [
        ([], {}, "at least one score"),
        ({}, {}, "at least one task"),
        ({"a": [1.0], "b": []}, {}, "scores of 'b'"),
        ([1.0, float("nan")], {}, "finite"),
        ([1.0, 2.0], {"confidence": 1.5}, "confidence"),
    ],
)
def test_bad_scores_are_refused(scores, kwargs, match):
    with pytest.raises(ValueError, match=match):
        interval(scores, **kwargs)
