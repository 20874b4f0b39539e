"""Tests for graincart.bench.stats: bootstrap CIs, IQM, normalised scores, stratified IQM."""

import numpy as np
import pytest
from scipy import stats as scipy_stats

from graincart.bench.stats import (
    StatsError,
    bootstrap_ci,
    iqm,
    normalized_score,
    stratified_bootstrap_iqm,
    stratified_bootstrap_mean,
)


def test_iqm_of_one_to_eight_is_mean_of_middle_four():
    assert iqm(np.arange(1, 9)) == pytest.approx(np.mean([3, 4, 5, 6]))
    assert iqm(np.arange(1, 9)) == pytest.approx(4.5)


def test_iqm_cuts_int_quarter_from_each_end_like_trim_mean():
    # n = 10: int(2.5) = 2 values cut from each end, leaving the 3rd..8th smallest.
    values = [100.0, -50.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 1.0, 2.0]
    assert iqm(values) == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0, 6.0, 7.0]))
    assert iqm(values) == pytest.approx(scipy_stats.trim_mean(values, 0.25))


def test_iqm_is_robust_to_one_outlier():
    assert iqm([1.0, 2.0, 3.0, 1e9]) == pytest.approx(2.5)


def test_bootstrap_ci_of_a_constant_is_degenerate():
    mean, low, high = bootstrap_ci([0.1] * 7)
    assert low == mean == high
    assert mean == pytest.approx(0.1)


def test_bootstrap_ci_of_one_value_is_that_value():
    assert bootstrap_ci([3.0]) == (3.0, 3.0, 3.0)


def test_bootstrap_ci_two_point_case_matches_enumerated_distribution():
    # Resampling [0, 1] twice gives means 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4.
    # The central 40 % interval lies within the 0.5 mass (CDF 0.25 -> 0.75); the central 90 %
    # interval reaches into both tails (5th percentile in the 0 mass, 95th in the 1 mass).
    assert bootstrap_ci([0.0, 1.0], confidence=0.4) == (0.5, 0.5, 0.5)
    assert bootstrap_ci([0.0, 1.0], confidence=0.9) == (0.5, 0.0, 1.0)


def test_bootstrap_ci_brackets_the_mean_and_is_deterministic():
    values = np.random.default_rng(1).normal(10.0, 2.0, size=12)
    mean, low, high = bootstrap_ci(values, seed=3)
    assert mean == pytest.approx(values.mean())
    assert low < mean < high
    assert bootstrap_ci(values, seed=3) == (mean, low, high)
    assert bootstrap_ci(values, seed=4) != (mean, low, high)


def test_bootstrap_ci_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(2021)
    n_repetitions, true_mean = 400, 5.0
    covered = 0
    for repetition in range(n_repetitions):
        _, low, high = bootstrap_ci(
            rng.normal(true_mean, 1.0, size=30), n_boot=500, seed=repetition
        )
        covered += low <= true_mean <= high
    # The percentile bootstrap under-covers slightly at n = 30 (about 0.935); the binomial
    # standard error of the coverage over 400 repetitions is about 0.011.
    assert 0.90 <= covered / n_repetitions <= 0.98


@pytest.mark.parametrize(
    ("values", "kwargs"),
    [
        ([], {}),
        ([[1.0, 2.0]], {}),
        ([1.0, float("nan")], {}),
        ([1.0, 2.0], {"n_boot": 0}),
        ([1.0, 2.0], {"confidence": 1.0}),
    ],
)
def test_bootstrap_ci_rejects_bad_input(values, kwargs):
    with pytest.raises(StatsError):
        bootstrap_ci(values, **kwargs)


def test_normalized_score_is_one_at_the_baseline_and_larger_when_better():
    assert normalized_score(80.0, 80.0, higher_is_better=True) == 1.0
    assert normalized_score(40.0, 80.0, higher_is_better=True) == pytest.approx(0.5)
    assert normalized_score(2.0, 2.0, higher_is_better=False) == 1.0
    assert normalized_score(0.0, 2.0, higher_is_better=False) == pytest.approx(2.0)
    assert normalized_score(4.0, 2.0, higher_is_better=False) == pytest.approx(0.0)


def test_normalized_score_with_a_negative_baseline_keeps_better_above_one():
    assert normalized_score(-5.0, -10.0, higher_is_better=True) == pytest.approx(1.5)


def test_normalized_score_rejects_a_zero_baseline():
    with pytest.raises(StatsError, match="baseline of 0"):
        normalized_score(1.0, 0.0, higher_is_better=True)


def test_stratified_bootstrap_keeps_each_scenarios_run_count():
    # Every stratified replicate holds four 0s and four 1s, so its IQM is always 0.5;
    # an unstratified bootstrap over the pooled eight runs would vary.
    scores = {"a": np.zeros(4), "b": np.ones(4)}
    assert stratified_bootstrap_iqm(scores) == (0.5, 0.5, 0.5)


def test_stratified_bootstrap_iqm_point_estimate_is_the_pooled_iqm():
    rng = np.random.default_rng(7)
    scores = {
        "a": rng.normal(1.0, 0.1, 5),
        "b": rng.normal(0.8, 0.2, 7),
        "c": rng.normal(1.2, 0.1, 5),
    }
    value, low, high = stratified_bootstrap_iqm(scores, n_boot=500, seed=1)
    assert value == pytest.approx(iqm(np.concatenate([scores["a"], scores["b"], scores["c"]])))
    assert low < value < high


def test_stratified_bootstrap_iqm_is_deterministic_and_independent_of_dict_order():
    rng = np.random.default_rng(8)
    scores = {"b": rng.normal(size=5), "a": rng.normal(size=5)}
    reordered = {"a": scores["a"], "b": scores["b"]}
    assert stratified_bootstrap_iqm(scores, seed=5) == stratified_bootstrap_iqm(reordered, seed=5)
    assert stratified_bootstrap_iqm(scores, seed=5) != stratified_bootstrap_iqm(scores, seed=6)


def test_stratified_bootstrap_iqm_rejects_empty_input_naming_the_scenario():
    with pytest.raises(StatsError, match="empty"):
        stratified_bootstrap_iqm({})
    with pytest.raises(StatsError, match="'b'"):
        stratified_bootstrap_iqm({"a": [1.0], "b": []})


def test_stratified_bootstrap_mean_is_the_pooled_mean_and_sees_the_worst_quarter():
    scores = {
        "a": [1.0, 1.0, 1.0],
        "b": [1.0, 1.0, 1.0],
        "c": [1.0, 1.0, 1.0],
        "d": [0.0, 0.0, 0.0],
    }
    mean, low, high = stratified_bootstrap_mean(scores, n_boot=500)
    assert mean == pytest.approx(0.75) and low == high == pytest.approx(0.75)
    assert stratified_bootstrap_iqm(scores, n_boot=500)[0] == pytest.approx(1.0)
    noisy = {"a": [0.0, 1.0, 2.0, 3.0], "b": [10.0, 11.0]}
    mean, low, high = stratified_bootstrap_mean(noisy, n_boot=2000, seed=1)
    assert mean == pytest.approx(27.0 / 6.0) and low < mean < high
