"""Benchmark reporting: per-episode metrics, statistics, results files and the leaderboard.

Pure data, statistics and plotting; nothing here imports the envs or agents:

* :mod:`~graincart.bench.metrics`: :class:`EpisodeAccumulator` turns per-step ``info`` dicts into
  the episode's :data:`METRICS`;
* :mod:`~graincart.bench.stats`: bootstrap CIs over seeds, IQM, normalised scores and the
  stratified-bootstrap IQM of rliable;
* :mod:`~graincart.bench.results`: the versioned JSON results schema, atomic writes, validated
  reads;
* :mod:`~graincart.bench.leaderboard`: ``LEADERBOARD.md`` with PNG charts.
"""

from graincart.bench.leaderboard import LeaderboardError, render_leaderboard
from graincart.bench.metrics import METRICS, EpisodeAccumulator, MetricsError, MetricSpec
from graincart.bench.results import (
    SCHEMA_VERSION,
    ResultsError,
    build_result,
    read_results,
    validate_result,
    write_result,
)
from graincart.bench.stats import (
    StatsError,
    bootstrap_ci,
    iqm,
    normalized_score,
    stratified_bootstrap_iqm,
    stratified_bootstrap_mean,
)

__all__ = [
    "METRICS",
    "SCHEMA_VERSION",
    "EpisodeAccumulator",
    "LeaderboardError",
    "MetricSpec",
    "MetricsError",
    "ResultsError",
    "StatsError",
    "bootstrap_ci",
    "build_result",
    "iqm",
    "normalized_score",
    "read_results",
    "render_leaderboard",
    "stratified_bootstrap_iqm",
    "stratified_bootstrap_mean",
    "validate_result",
    "write_result",
]
