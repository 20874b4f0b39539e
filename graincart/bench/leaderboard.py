"""Render benchmark results as ``LEADERBOARD.md`` with PNG charts.

Per scenario: a table of policies x :data:`MAIN_METRICS`, each cell the mean over seeds with its
95 % percentile-bootstrap CI (a seed's value is the mean over its episodes), a bar chart of
:data:`CHART_METRICS` and the commands that reproduce each entry. Aggregates: the IQM of the
:data:`SCORE_METRIC` score normalised to the baseline policy per scenario, with a stratified
bootstrap CI (:mod:`graincart.bench.stats`), and the same for :data:`ACCURACY_METRIC`.

A policy entry with several training runs (results with distinct ``policy.train_seed``) is
scored per run, as rliable does: a run's value in a scenario is its mean over the evaluation
seeds, and the CIs resample runs (within each scenario for the aggregates), so they show the
spread over training seeds. Other entries are scored per evaluation seed. The
markdown depends only on the results (sorted, fixed float formats, fixed bootstrap seed), so
rendering the same results twice gives the same bytes.
"""

from __future__ import annotations

import json
import math
import re
import shlex
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from graincart.bench.metrics import CYCLE_KEYS, METRICS
from graincart.bench.results import SCHEMA_VERSION, run_key, validate_result
from graincart.bench.stats import (
    StatsError,
    bootstrap_ci,
    normalized_score,
    stratified_bootstrap_iqm,
    stratified_bootstrap_mean,
)

MAIN_METRICS = (
    "transferred_kg",
    "transferred_pct",
    "spilled_pct",
    "collisions",
    "spout_inside_frac",
    "spout_dist_mean_m",
    "spout_dist_p95_m",
    "min_clearance_m",
    "cart_error_y_mean_abs_m",
    "compute_ms_per_step",
)
"""Metrics tabulated per scenario."""

CHART_METRICS = ("transferred_pct", "spilled_pct", "collisions")
"""Metrics charted per scenario (a subset of :data:`MAIN_METRICS`)."""


def _scenario_metrics(by_policy: Mapping[str, _Entry]) -> tuple[str, ...]:
    """:data:`MAIN_METRICS` and the unload-cycle metrics (:data:`CYCLE_KEYS`) some entry of
    the scenario defines."""
    cycle = [m for m in CYCLE_KEYS if any(e.seed_values(m).size for e in by_policy.values())]
    return (*MAIN_METRICS, *cycle)


SCORE_METRIC = "transferred_kg"
"""Metric normalised to the baseline for the aggregate IQM: grain delivered into the cart. It
falls with spills and with episodes cut short by a collision or jackknife (unlike
``transferred_pct``, which a policy crashing after a clean start still scores 100 on)."""

ACCURACY_METRIC = "spout_dist_mean_m"
"""Metric of the second aggregate, formation accuracy: where every policy delivers all the
grain, the spout's mean distance from the bin centre still tells them apart."""

N_BOOT = 2000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95
CHART_DIR = "charts"
LEADERBOARD_FILE = "LEADERBOARD.md"
AGGREGATE_CHART = "aggregate_iqm.png"
ACCURACY_NOTE = (
    f"Formation accuracy: the same IQM for `{ACCURACY_METRIC}` (lower is better, so the "
    "normalised score is 1 - (value - baseline) / |baseline|), over the seeds where the auger "
    "ran; read it with the grain score above, since a run that ends before unloading has no "
    "spout distance."
)
ACCURACY_CHART = "aggregate_accuracy_iqm.png"
SCORE_DECIMALS = 3
_DECIMALS_BY_UNIT = {
    "%": 1,
    "m": 2,
    "m^2": 1,
    "kg": 0,
    "s": 1,
    "ms": 2,
    "count": 2,
    "fraction": 3,
}
_ARROW = {True: "↑", False: "↓", None: ""}


class LeaderboardError(ValueError):
    """The results cannot be ranked (no baseline, inconsistent scenarios, ...)."""


Interval = tuple[float, float, float]
"""``(mean or IQM, CI low, CI high)``."""


@dataclass(frozen=True)
class _Entry:
    """One policy's runs in one scenario: episode metrics by training seed (None: untrained)
    and evaluation seed."""

    metrics_by_run: dict[int | None, dict[int, list[Mapping[str, Any]]]]
    commands: tuple[str, ...]

    @property
    def per_training_run(self) -> bool:
        """Whether the entry is scored per training run (it has several) or per seed."""
        return len(self.metrics_by_run) > 1

    @property
    def n_units(self) -> int:
        """How many values :meth:`seed_values` can have: training runs or evaluation seeds."""
        if self.per_training_run:
            return len(self.metrics_by_run)
        return sum(len(by_seed) for by_seed in self.metrics_by_run.values())

    def units_label(self) -> str:
        """The Seeds cell: ``10``, or ``5 runs x 10`` for training runs x evaluation seeds."""
        if not self.per_training_run:
            return str(self.n_units)
        seeds = sorted({len(by_seed) for by_seed in self.metrics_by_run.values()})
        return f"{len(self.metrics_by_run)} runs x {'/'.join(map(str, seeds))}"

    def seed_values(self, metric: str) -> np.ndarray:
        """The scored values of ``metric``: per evaluation seed the mean over its episodes, or
        for several training runs per run the mean of those over its seeds. Seeds (runs) with
        no finite value are left out."""
        by_run = [
            _seed_means(self.metrics_by_run[run], metric)
            for run in sorted(self.metrics_by_run, key=lambda seed: -1 if seed is None else seed)
        ]
        if not self.per_training_run:
            return np.concatenate(by_run)
        return np.asarray([values.mean() for values in by_run if values.size])


def _seed_means(metrics_by_seed: Mapping[int, list[Mapping[str, Any]]], metric: str) -> np.ndarray:
    """Per evaluation seed, the mean over episodes of ``metric``; undefined seeds left out."""
    values = []
    for seed in sorted(metrics_by_seed):
        defined = [
            episode[metric]
            for episode in metrics_by_seed[seed]
            if episode[metric] is not None and math.isfinite(episode[metric])
        ]
        if defined:
            values.append(float(np.mean(defined)))
    return np.asarray(values)


@dataclass(frozen=True)
class _Board:
    """Validated results grouped for rendering."""

    entries: dict[str, dict[str, _Entry]]  # scenario -> policy -> entry, both sorted by name
    scenarios: dict[str, Mapping[str, Any]]  # scenario name -> the results' scenario field
    kinds: dict[str, str]  # policy name -> kind
    graincart_versions: tuple[str, ...]
    n_results: int


def _group(results: Iterable[Mapping[str, Any]]) -> _Board:
    """Validate ``results`` and group them by scenario and policy."""
    results = list(results)
    runs: dict[tuple[str, str], dict[int | None, dict[int, list]]] = {}
    commands: dict[tuple[str, str], set[str]] = {}
    kinds: dict[str, str] = {}
    scenarios: dict[str, Mapping[str, Any]] = {}
    index_by_run: dict[tuple, int] = {}
    for index, result in enumerate(results):
        source = f"results[{index}]"
        validate_result(result, source=source)
        policy, scenario = result["policy"], result["scenario"]
        run = run_key(result)
        if index_by_run.setdefault(run, index) != index:
            raise LeaderboardError(
                f"{source}: duplicates (policy, train seed, scenario, seed, episode) {run} of "
                f"results[{index_by_run[run]}]"
            )
        if scenarios.setdefault(scenario["name"], scenario) != scenario:
            raise LeaderboardError(
                f"{source}: scenario {scenario['name']!r} has version/env_kwargs {scenario}, "
                f"but earlier results have {scenarios[scenario['name']]}"
            )
        if kinds.setdefault(policy["name"], policy["kind"]) != policy["kind"]:
            raise LeaderboardError(
                f"{source}: policy {policy['name']!r} has kind {policy['kind']!r}, "
                f"but earlier results have {kinds[policy['name']]!r}"
            )
        key = (scenario["name"], policy["name"])
        by_seed = runs.setdefault(key, {}).setdefault(policy["train_seed"], {})
        by_seed.setdefault(result["seed"], []).append(result["metrics"])
        commands.setdefault(key, set()).add(shlex.join(result["command"]))
    entries: dict[str, dict[str, _Entry]] = {}
    for (scenario_name, policy_name), metrics_by_run in sorted(runs.items()):
        entries.setdefault(scenario_name, {})[policy_name] = _Entry(
            metrics_by_run, tuple(sorted(commands[scenario_name, policy_name]))
        )
    versions = tuple(sorted({result["graincart_version"] for result in results}))
    return _Board(entries, scenarios, kinds, versions, len(results))


def _check_baseline(board: _Board, baseline: str) -> None:
    """Raise :class:`LeaderboardError` unless every scenario has ``baseline`` results."""
    if not board.entries:
        raise LeaderboardError("no results to render")
    missing = sorted(name for name, by_policy in board.entries.items() if baseline not in by_policy)
    if missing:
        raise LeaderboardError(
            f"baseline policy {baseline!r} has no results in scenario(s) {missing}; "
            f"policies present: {sorted(board.kinds)}"
        )


def _ordered(policies: Iterable[str], baseline: str) -> list[str]:
    """Policy names: the baseline first, then the others sorted."""
    return [baseline, *sorted(set(policies) - {baseline})]


def _seed_interval(entry: _Entry, metric: str) -> Interval | None:
    """Mean over seeds of ``metric`` with its bootstrap CI, or None if no seed defines it."""
    values = entry.seed_values(metric)
    if values.size == 0:
        return None
    return bootstrap_ci(values, n_boot=N_BOOT, confidence=CONFIDENCE, seed=BOOTSTRAP_SEED)


@dataclass(frozen=True)
class _Aggregate:
    """One policy's aggregate over its scenarios' seeds: IQM (and mean) of the normalised
    score, each with its stratified-bootstrap CI."""

    interval: Interval
    n_scenarios: int
    n_seeds: int
    mean: Interval
    per_training_run: bool = False

    def units_label(self) -> str:
        """The Seeds cell: the number of scored values, ``N runs`` for training runs."""
        return f"{self.n_seeds} runs" if self.per_training_run else str(self.n_seeds)


def _aggregate(
    board: _Board, baseline: str, metric: str = SCORE_METRIC
) -> dict[str, _Aggregate | None]:
    """Per policy (baseline first), the stratified-bootstrap IQM of ``metric`` normalised to
    the baseline per scenario. None for a policy with no ``metric`` value in any scenario.
    """
    higher_is_better = METRICS[metric].higher_is_better
    scores: dict[str, dict[str, np.ndarray]] = {}
    per_run = {
        policy
        for by_policy in board.entries.values()
        for policy, entry in by_policy.items()
        if entry.per_training_run
    }
    for scenario, by_policy in board.entries.items():
        baseline_values = by_policy[baseline].seed_values(metric)
        if baseline_values.size == 0:
            raise LeaderboardError(
                f"scenario {scenario!r}: baseline {baseline!r} has no {metric!r} value"
            )
        baseline_mean = float(baseline_values.mean())
        for policy, entry in by_policy.items():
            try:
                normalised = [
                    normalized_score(value, baseline_mean, higher_is_better=higher_is_better)
                    for value in entry.seed_values(metric)
                ]
            except StatsError as error:
                raise LeaderboardError(f"scenario {scenario!r}, {metric}: {error}") from error
            if normalised:
                scores.setdefault(policy, {})[scenario] = np.asarray(normalised)
    boot = {"n_boot": N_BOOT, "confidence": CONFIDENCE, "seed": BOOTSTRAP_SEED}
    return {
        policy: _Aggregate(
            stratified_bootstrap_iqm(scores[policy], **boot),
            len(scores[policy]),
            sum(values.size for values in scores[policy].values()),
            stratified_bootstrap_mean(scores[policy], **boot),
            policy in per_run,
        )
        if policy in scores
        else None
        for policy in _ordered(board.kinds, baseline)
    }


def _code(text: str) -> str:
    """``text`` as a markdown code span (a double-backtick span if it contains a backtick)."""
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def _format_interval(interval: Interval, decimals: int) -> str:
    """``centre [low, high]`` with ``decimals`` decimals."""
    centre, low, high = interval
    return f"{centre:.{decimals}f} [{low:.{decimals}f}, {high:.{decimals}f}]"


def _metric_decimals(metric: str) -> int:
    """Decimals shown for ``metric``, by its unit."""
    return _DECIMALS_BY_UNIT[METRICS[metric].unit]


def _metric_label(metric: str) -> str:
    """``key [unit] arrow``, e.g. ``spilled_pct [%] ↓``."""
    spec = METRICS[metric]
    return f"{metric} [{spec.unit}] {_ARROW[spec.higher_is_better]}".rstrip()


def _metric_cell(entry: _Entry, metric: str, interval: Interval | None) -> str:
    """A table cell: mean [CI], with ``(k/n)`` when only k of n seeds define the metric."""
    if interval is None:
        return "n/a"
    text = _format_interval(interval, _metric_decimals(metric))
    n_defined, n_seeds = entry.seed_values(metric).size, entry.n_units
    return text if n_defined == n_seeds else f"{text} ({n_defined}/{n_seeds})"


def _table(header: list[str], align: list[str], rows: list[list[str]]) -> list[str]:
    """Markdown table lines, with ``|`` in cells escaped."""
    return [
        "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"
        for cells in (header, align, *rows)
    ]


def _header_lines(board: _Board, baseline: str) -> list[str]:
    """Title, provenance and how to read the cells."""
    return [
        "# GrainCart leaderboard",
        "",
        f"{board.n_results} runs (results schema v{SCHEMA_VERSION}, graincart "
        f"{', '.join(board.graincart_versions)}); baseline policy {_code(baseline)}.",
        "",
        f"Each cell is the mean over seeds and its {CONFIDENCE:.0%} percentile-bootstrap CI "
        f"[low, high] ({N_BOOT} resamples, seed {BOOTSTRAP_SEED}); a seed's value is the mean "
        "over its episodes. ↑/↓: higher/lower is better. (k/n): only k of the n seeds define "
        "the metric (e.g. no grain was unloaded); n/a: none does. An entry with several "
        "training runs (Seeds: runs x evaluation seeds) is scored per run, as rliable does: a "
        "run's value is its mean over the evaluation seeds, and its CIs resample runs, so they "
        "show the spread over training seeds. Metric definitions are at the end.",
    ]


def _aggregate_lines(
    board: _Board,
    aggregate: Mapping[str, _Aggregate | None],
    baseline: str,
    metric: str = SCORE_METRIC,
    chart: str = AGGREGATE_CHART,
    heading: str = "Aggregate",
    note: tuple[str, ...] = (),
) -> list[str]:
    """An aggregate section: ``## heading``, the ``note`` paragraphs, IQM table and chart."""
    rows = []
    for policy, result in aggregate.items():
        cells = (
            ["0", "0", "n/a", "n/a"]
            if result is None
            else [
                str(result.n_scenarios),
                result.units_label(),
                _format_interval(result.interval, SCORE_DECIMALS),
                _format_interval(result.mean, SCORE_DECIMALS),
            ]
        )
        rows.append([_code(policy), board.kinds[policy], *cells])
    return [
        "",
        f"## {heading}",
        *(line for paragraph in note for line in ("", paragraph)),
        "",
        f"Interquartile mean (IQM) over all seeds of all scenarios of the {_code(metric)} "
        f"score normalised to {_code(baseline)} per scenario: 1 + (value - baseline) / |baseline| "
        "when higher is better, 1 - (value - baseline) / |baseline| when lower is better, "
        f"baseline = {_code(baseline)}'s mean over seeds, so 1 = {_code(baseline)} and more is "
        f"better. {CONFIDENCE:.0%} CI from a stratified bootstrap (seeds resampled within each "
        "scenario; Agarwal et al. 2021, rliable). The IQM drops the best and worst quarter "
        "of the runs; the mean, with the same bootstrap, counts them (a policy failing on a "
        "few scenarios shows there). A policy's aggregate covers the scenarios where it has "
        "a score (Scenarios column).",
        "",
        *_table(
            [
                "Policy",
                "Kind",
                "Scenarios",
                "Seeds",
                f"IQM [{CONFIDENCE:.0%} CI]",
                f"Mean [{CONFIDENCE:.0%} CI]",
            ],
            ["---", "---", "---:", "---:", "---:", "---:"],
            rows,
        ),
        "",
        f"![IQM of the normalised {metric} score]({CHART_DIR}/{chart})",
    ]


def _scenario_lines(
    board: _Board,
    scenario: str,
    intervals: Mapping[str, Mapping[str, Interval | None]],
    chart_file: str,
) -> list[str]:
    """One scenario's section: description, metrics table, chart and reproduce commands."""
    by_policy = board.entries[scenario]
    metrics = _scenario_metrics(by_policy)
    rows = [
        [
            _code(policy),
            board.kinds[policy],
            by_policy[policy].units_label(),
            *(_metric_cell(by_policy[policy], m, intervals[policy][m]) for m in metrics),
        ]
        for policy in intervals
    ]
    description = board.scenarios[scenario]
    commands = {policy: by_policy[policy].commands for policy in intervals}
    shared = set.intersection(*(set(c) for c in commands.values()))
    reproduce = [f"- all: {_code(command)}" for command in sorted(shared)] + [
        line
        for policy, own in commands.items()
        if set(own) - shared
        for line in (
            f"- {_code(policy)}:",
            *(f"  - {_code(command)}" for command in own if command not in shared),
        )
    ]
    return [
        "",
        f"## Scenario {_code(scenario)}",
        "",
        f"Version {_code(str(description['version']))}; env kwargs "
        f"{_code(json.dumps(description['env_kwargs'], sort_keys=True))}.",
        "",
        *_table(
            ["Policy", "Kind", "Seeds", *map(_metric_label, metrics)],
            ["---", "---", "---:", *["---:"] * len(metrics)],
            rows,
        ),
        "",
        f"![{scenario}: {', '.join(CHART_METRICS)}]({CHART_DIR}/{chart_file})",
        "",
        "Reproduce:",
        "",
        *reproduce,
    ]


def _legend_lines() -> list[str]:
    """The metric definitions from :data:`METRICS`."""
    rows = [
        [_code(key), spec.unit, _ARROW[spec.higher_is_better] or "-", spec.description]
        for key, spec in METRICS.items()
    ]
    return [
        "",
        "## Metrics",
        "",
        *_table(["Metric", "Unit", "Better", "Description"], ["---"] * 4, rows),
    ]


def _chart_file_names(scenarios: Iterable[str]) -> dict[str, str]:
    """A distinct, filesystem-safe PNG file name per scenario."""
    names = {
        scenario: "scenario_" + re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario) + ".png"
        for scenario in scenarios
    }
    clashing = sorted(
        scenario for scenario, name in names.items() if list(names.values()).count(name) > 1
    )
    if clashing:
        raise LeaderboardError(f"scenario names {clashing} map to the same chart file name")
    return names


def _error_bar(interval: Interval) -> np.ndarray:
    """Asymmetric error-bar lengths as matplotlib wants them: [[centre - low], [high - centre]]."""
    centre, low, high = interval
    return np.array([[centre - low], [high - centre]])


def _bar_panel(
    ax, intervals: Mapping[str, Interval | None], colours: Mapping[str, str], decimals: int
) -> None:
    """A bar per policy at its interval's centre with a CI error bar, labelled with its value.

    Policies without an interval keep their slot and are labelled "n/a".
    """
    for position, (policy, interval) in enumerate(intervals.items()):
        if interval is None:
            ax.annotate(
                "n/a", (position, 0), xytext=(0, 3), textcoords="offset points", ha="center"
            )
            continue
        centre, _, high = interval
        ax.bar(position, centre, yerr=_error_bar(interval), color=colours[policy], capsize=4)
        ax.annotate(
            f"{centre:.{decimals}f}",
            (position, high),
            xytext=(0, 3),
            textcoords="offset points",
            ha="center",
            va="bottom",
        )
    ax.set_xticks(range(len(intervals)), list(intervals), rotation=20, ha="right")
    ax.set_xlim(-0.6, len(intervals) - 0.4)
    ax.margins(y=0.15)
    highest = max((interval[2] for interval in intervals.values() if interval), default=0.0)
    ax.set_ylim(0, None if highest > 0 else 1)


def _scenario_chart(
    path: Path,
    scenario: str,
    intervals: Mapping[str, Mapping[str, Interval | None]],
    colours: Mapping[str, str],
) -> None:
    """Save a bar panel per :data:`CHART_METRICS` metric to ``path``."""
    figure = Figure(figsize=(4.5 * len(CHART_METRICS), 4.5), layout="constrained")
    for ax, metric in zip(figure.subplots(1, len(CHART_METRICS)), CHART_METRICS, strict=True):
        by_policy = {policy: by_metric[metric] for policy, by_metric in intervals.items()}
        _bar_panel(ax, by_policy, colours, _metric_decimals(metric))
        ax.set_title(_metric_label(metric))
    figure.suptitle(f"Scenario {scenario}: mean over seeds, {CONFIDENCE:.0%} bootstrap CI")
    figure.savefig(path, dpi=100)


MIN_SCORE_SPAN = 0.01
"""The aggregate charts' x axis spans at least this much normalised score (1 % of the
baseline), so differences of 1e-5 are not drawn as if they spanned the axis."""


def _score_axis_limits(intervals: Iterable[Interval]) -> tuple[float, float]:
    """x limits holding 1 (the baseline) and every interval, at least :data:`MIN_SCORE_SPAN`
    wide, with a 10 % margin."""
    values = [1.0, *(v for interval in intervals for v in (interval[1], interval[2]))]
    low, high = min(values), max(values)
    pad = max(MIN_SCORE_SPAN - (high - low), 0.0) / 2
    low, high = low - pad, high + pad
    margin = 0.1 * (high - low)
    return low - margin, high + margin


def _aggregate_chart(
    path: Path,
    aggregate: Mapping[str, _Aggregate | None],
    colours: Mapping[str, str],
    baseline: str,
    metric: str = SCORE_METRIC,
) -> Figure:
    """Save each policy's IQM normalised score as a point with its CI, values to the right;
    returns the figure."""
    figure = Figure(figsize=(8, 1.4 + 0.5 * len(aggregate)), layout="constrained")
    ax = figure.subplots()
    for position, (policy, result) in enumerate(aggregate.items()):
        if result is not None:
            ax.errorbar(
                result.interval[0],
                position,
                xerr=_error_bar(result.interval),
                fmt="o",
                color=colours[policy],
                capsize=5,
            )
        ax.annotate(
            "n/a" if result is None else _format_interval(result.interval, SCORE_DECIMALS),
            (1.02, position),
            xycoords=("axes fraction", "data"),
            va="center",
        )
    ax.axvline(1.0, color="grey", linestyle="--", linewidth=1)
    ax.set_yticks(range(len(aggregate)), list(aggregate))
    ax.set_ylim(len(aggregate) - 0.5, -0.5)
    ax.set_xlim(*_score_axis_limits([r.interval for r in aggregate.values() if r is not None]))
    ax.ticklabel_format(axis="x", style="plain", useOffset=False)  # no "1e-5+9.9999e-1"
    ax.set_xlabel(f"normalised {metric} score (dashed: {baseline} = 1)")
    ax.set_title(f"IQM over all scenarios and seeds, {CONFIDENCE:.0%} stratified-bootstrap CI")
    figure.savefig(path, dpi=100)
    return figure


def render_leaderboard(
    results: Iterable[Mapping[str, Any]],
    out_dir: str | Path,
    *,
    baseline_policy: str = "planner",
) -> Path:
    """Write ``LEADERBOARD.md`` and its PNG charts (in ``charts/``) to ``out_dir``; return its path.

    Raises :class:`LeaderboardError` if there are no results, a scenario lacks results or a
    :data:`SCORE_METRIC` value of ``baseline_policy``, results disagree on a scenario's
    version/env kwargs or on a policy's kind, two results are the same run, or the baseline's
    score is 0; ResultsError for a result that breaks the schema. Nothing is written on error.
    """
    board = _group(results)
    _check_baseline(board, baseline_policy)
    chart_files = _chart_file_names(board.entries)
    aggregate = _aggregate(board, baseline_policy)
    accuracy = _aggregate(board, baseline_policy, ACCURACY_METRIC)
    out_dir = Path(out_dir)
    chart_dir = out_dir / CHART_DIR
    chart_dir.mkdir(parents=True, exist_ok=True)
    colours = {
        policy: f"C{index % 10}"
        for index, policy in enumerate(_ordered(board.kinds, baseline_policy))
    }
    _aggregate_chart(chart_dir / AGGREGATE_CHART, aggregate, colours, baseline_policy)
    _aggregate_chart(
        chart_dir / ACCURACY_CHART, accuracy, colours, baseline_policy, ACCURACY_METRIC
    )
    lines = [
        *_header_lines(board, baseline_policy),
        *_aggregate_lines(board, aggregate, baseline_policy),
        *_aggregate_lines(
            board,
            accuracy,
            baseline_policy,
            ACCURACY_METRIC,
            ACCURACY_CHART,
            heading=f"Aggregate: {ACCURACY_METRIC}",
            note=(ACCURACY_NOTE,),
        ),
    ]
    for scenario, chart_file in chart_files.items():
        by_policy = board.entries[scenario]
        intervals = {
            policy: {
                metric: _seed_interval(by_policy[policy], metric)
                for metric in _scenario_metrics(by_policy)
            }
            for policy in _ordered(by_policy, baseline_policy)
        }
        _scenario_chart(chart_dir / chart_file, scenario, intervals, colours)
        lines += _scenario_lines(board, scenario, intervals, chart_file)
    lines += _legend_lines()
    path = out_dir / LEADERBOARD_FILE
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
