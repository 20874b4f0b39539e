"""Statistics for the benchmark: bootstrap CIs over seeds and rliable-style aggregates.

Follows Agarwal et al. (2021), "Deep RL at the Edge of the Statistical Precipice" (rliable):
the interquartile mean (IQM) of per-run scores normalised per scenario, with a percentile
confidence interval from a bootstrap stratified by scenario. Every function is deterministic
given its ``seed``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import trim_mean

IQM_CUT = 0.25
"""Fraction cut from each end of the sorted sample for the IQM (scipy ``trim_mean`` semantics)."""


class StatsError(ValueError):
    """A sample or a statistics parameter is invalid; the message says which and why."""


def _as_sample(values: ArrayLike, name: str = "values") -> np.ndarray:
    """``values`` as a non-empty 1-D array of finite floats."""
    sample = np.asarray(values, dtype=float)
    if sample.ndim != 1 or sample.size == 0:
        raise StatsError(f"{name} must be a non-empty 1-D sample, got shape {sample.shape}")
    if not np.all(np.isfinite(sample)):
        raise StatsError(f"{name} must be finite, got {sample.tolist()}")
    return sample


def _check_bootstrap_args(n_boot: int, confidence: float) -> None:
    """Raise :class:`StatsError` unless ``n_boot`` >= 1 and 0 < ``confidence`` < 1."""
    if isinstance(n_boot, bool) or not isinstance(n_boot, int) or n_boot < 1:
        raise StatsError(f"n_boot must be an int >= 1, got {n_boot!r}")
    if not 0 < confidence < 1:
        raise StatsError(f"confidence must be in (0, 1), got {confidence!r}")


def _percentile_interval(replicates: np.ndarray, confidence: float) -> tuple[float, float]:
    """Central ``confidence`` interval of bootstrap ``replicates`` (NumPy's linear percentiles)."""
    tail_pct = 50.0 * (1.0 - confidence)
    low, high = np.percentile(replicates, [tail_pct, 100.0 - tail_pct])
    return float(low), float(high)


def bootstrap_ci(
    values: ArrayLike, *, n_boot: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """Mean of ``values`` with its percentile-bootstrap CI: ``(mean, low, high)``.

    Resamples ``values`` (e.g. one per seed) with replacement ``n_boot`` times and takes the
    central ``confidence`` interval of the resampled means. Uses ``n_boot * len(values)`` floats.
    """
    sample = _as_sample(values)
    _check_bootstrap_args(n_boot, confidence)
    rng = np.random.default_rng(seed)
    resampled_means = sample[rng.integers(0, sample.size, size=(n_boot, sample.size))].mean(axis=1)
    return (float(sample.mean()), *_percentile_interval(resampled_means, confidence))


def iqm(values: ArrayLike) -> float:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean(x, 0.25)``).

    As in rliable, ``int(0.25 * n)`` values are cut from each end, so for n = 8 the IQM is the
    mean of the 3rd to 6th smallest values.
    """
    return float(trim_mean(_as_sample(values), IQM_CUT))


def normalized_score(value: float, baseline: float, *, higher_is_better: bool) -> float:
    """``value`` relative to ``baseline`` so that 1 = baseline and larger is always better.

    ``1 + (value - baseline) / |baseline|`` when higher is better and
    ``1 - (value - baseline) / |baseline|`` when lower is better. For a positive baseline that is
    ``value / baseline`` and ``2 - value / baseline``: e.g. 0 spill scores 2 against a planner
    that spills, twice the planner's spill scores 0. The score is linear in ``value``, so IQMs
    and CIs transform consistently. A zero baseline has no scale to normalise by and raises
    :class:`StatsError`: choose a score metric whose baseline value is non-zero.
    """
    if not (math.isfinite(value) and math.isfinite(baseline)):
        raise StatsError(f"value and baseline must be finite, got {value!r} and {baseline!r}")
    if baseline == 0:
        raise StatsError(
            f"cannot normalise {value!r} by a baseline of 0: the score would be unbounded"
        )
    relative_gain = (value - baseline) / abs(baseline)
    return 1.0 + relative_gain if higher_is_better else 1.0 - relative_gain


def stratified_bootstrap_iqm(
    scores_by_scenario: Mapping[str, ArrayLike],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """IQM over all runs of all scenarios with a stratified-bootstrap CI: ``(iqm, low, high)``.

    ``scores_by_scenario`` maps each scenario to its runs' normalised scores. Each bootstrap
    replicate resamples runs with replacement *within* each scenario (so every replicate keeps
    each scenario's number of runs) and takes the IQM of the pooled runs, as rliable does.
    Scenarios are visited in sorted order, so the result does not depend on the dict's order.
    """
    return _stratified_bootstrap(
        scores_by_scenario,
        lambda x, axis: trim_mean(x, IQM_CUT, axis=axis),
        n_boot,
        confidence,
        seed,
    )


def stratified_bootstrap_mean(
    scores_by_scenario: Mapping[str, ArrayLike],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """As :func:`stratified_bootstrap_iqm` with the mean: unlike the IQM it counts the worst
    quarter of the runs, so it shows a policy that fails on a few scenarios."""
    return _stratified_bootstrap(scores_by_scenario, np.mean, n_boot, confidence, seed)


def _stratified_bootstrap(scores_by_scenario, statistic, n_boot, confidence, seed):
    if not scores_by_scenario:
        raise StatsError("scores_by_scenario is empty: need at least one scenario")
    _check_bootstrap_args(n_boot, confidence)
    samples = [
        _as_sample(scores_by_scenario[name], f"scores of scenario {name!r}")
        for name in sorted(scores_by_scenario)
    ]
    rng = np.random.default_rng(seed)
    replicates = np.concatenate(
        [sample[rng.integers(0, sample.size, size=(n_boot, sample.size))] for sample in samples],
        axis=1,
    )
    point = float(statistic(np.concatenate(samples), axis=0))
    return (point, *_percentile_interval(statistic(replicates, axis=1), confidence))
