"""Per-episode benchmark metrics from the env's per-step ``info`` dicts.

Feed an :class:`EpisodeAccumulator` each step's ``info`` with the step's control period and the
wall-clock time the policy took to choose that step's action; :meth:`episode_metrics` then returns
one value per key of :data:`METRICS`.

Conventions:

* each step's state counts for that step's control period ``dt_s``, so means, fractions and the
  95th percentile are over simulated time (equal to per-step statistics when ``dt_s`` is constant);
* cumulative counters (grain masses, collisions) are read from the last step;
* undefined values are ``None``, never NaN: the ``spout_*`` metrics are ``None`` exactly when
  ``unloading_time_s == 0`` (the auger never ran), and ``transferred_pct``/``spilled_pct`` are
  ``None`` exactly when ``unloaded_kg == 0``;
* cart tracking error is in metres, not in % of the nominal formation offset: the ``info`` dict
  carries no offset, and metres compare directly with the cart's bin-circle radius, which is what
  decides whether grain lands in the cart.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from graincart.envs.task import CYCLE_METRICS


class MetricsError(ValueError):
    """An ``info`` dict or a step argument is invalid; the message names the step and field."""


class MetricSpec(NamedTuple):
    """How to read one metric: its unit, what it measures, and which direction is better.

    ``higher_is_better`` is ``None`` for informational metrics with no preferred direction.
    """

    unit: str
    description: str
    higher_is_better: bool | None


METRICS: dict[str, MetricSpec] = {
    "spout_dist_mean_m": MetricSpec(
        "m", "mean spout-point to cart-bin-centre distance while unloading", False
    ),
    "spout_dist_p95_m": MetricSpec(
        "m", "95th percentile (over unloading time) of the spout-to-cart distance", False
    ),
    "spout_dist_max_m": MetricSpec("m", "maximum spout-to-cart distance while unloading", False),
    "spout_inside_frac": MetricSpec(
        "fraction", "fraction of unloading time with the spout over the cart bin", True
    ),
    "unloading_time_s": MetricSpec("s", "time with the unloading auger running", None),
    "transferred_kg": MetricSpec("kg", "grain that landed in the cart", True),
    "spilled_kg": MetricSpec("kg", "grain that missed the cart", False),
    "unloaded_kg": MetricSpec("kg", "grain unloaded by the auger: transferred + spilled", None),
    "transferred_pct": MetricSpec("%", "transferred grain, in % of the unloaded grain", True),
    "spilled_pct": MetricSpec("%", "spilled grain, in % of the unloaded grain", False),
    "collisions": MetricSpec("count", "collision events in the episode", False),
    "min_clearance_m": MetricSpec(
        "m", "smallest gap between vehicles in the episode (+inf if the env reports none)", True
    ),
    "steer_violation_s": MetricSpec("s", "time with the steering-angle limit violated", False),
    "hitch_violation_s": MetricSpec("s", "time with the hitch-angle limit violated", False),
    "cart_error_x_mean_abs_m": MetricSpec(
        "m", "mean |cart - nominal formation position| along the combine's x axis", False
    ),
    "cart_error_y_mean_abs_m": MetricSpec(
        "m", "mean |cart - nominal formation position| along the combine's y axis", False
    ),
    "compute_ms_per_step": MetricSpec(
        "ms", "mean wall-clock time to compute one action (per step, not time-weighted)", False
    ),
    "episode_length_s": MetricSpec("s", "simulated episode length: sum of control periods", None),
    "combine_idle_s": MetricSpec(
        "s", "time the combine stood with a full tank (approach, depart: crop-grid tasks)", False
    ),
    "crop_run_over_m2": MetricSpec(
        "m^2", "standing crop under tractor and cart wheels (approach, depart)", False
    ),
    "merge_time_s": MetricSpec(
        "s", "approach: time from the staged start until the spout is over the bin", False
    ),
    "depart_time_s": MetricSpec(
        "s", "depart: time from the auger's stop until the cart is 15 m clear", False
    ),
    "fill_evenness": MetricSpec(
        "fraction", "even-fill: 1 - total-variation distance of the bin's fill from level", True
    ),
}

CYCLE_KEYS = CYCLE_METRICS
"""Unload-cycle metrics: read from the last step's info as they are (None where the task
does not define them, or the info has no such key)."""

_FLOAT_KEYS = (
    "spout_to_cart_m",
    "transferred_kg",
    "spilled_kg",
    "min_clearance_m",
    "cart_error_x_m",
    "cart_error_y_m",
)
_BOOL_KEYS = ("spout_inside_cart", "unloading", "steer_violation", "hitch_violation")
_COUNT_KEYS = ("collisions",)
_CUMULATIVE_KEYS = ("transferred_kg", "spilled_kg", "collisions")
# Keys that may be +inf: the env reports an infinite gap when no other vehicle is in range.
_MAY_BE_INFINITE = ("min_clearance_m",)


def _is_real(value: Any) -> bool:
    """Whether ``value`` is a Python or NumPy int or float (bools excluded)."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def _read_float(info: Mapping[str, Any], key: str, step: int) -> float:
    """``info[key]`` as a float; finite unless ``key`` may be +inf."""
    value = info[key]
    if not _is_real(value):
        raise MetricsError(f"step {step}: info[{key!r}] must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not (key in _MAY_BE_INFINITE and value > 0)):
        raise MetricsError(f"step {step}: info[{key!r}] must be finite, got {value}")
    return value


def _read_bool(info: Mapping[str, Any], key: str, step: int) -> bool:
    """``info[key]`` as a bool (Python or NumPy)."""
    value = info[key]
    if not isinstance(value, bool | np.bool_):
        raise MetricsError(f"step {step}: info[{key!r}] must be a bool, got {value!r}")
    return bool(value)


def _read_count(info: Mapping[str, Any], key: str, step: int) -> int:
    """``info[key]`` as a non-negative int."""
    value = info[key]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value < 0:
        raise MetricsError(f"step {step}: info[{key!r}] must be an int >= 0, got {value!r}")
    return int(value)


_READERS = (
    *((key, _read_float) for key in _FLOAT_KEYS),
    *((key, _read_bool) for key in _BOOL_KEYS),
    *((key, _read_count) for key in _COUNT_KEYS),
)


def _check_duration(name: str, value: float, step: int, *, allow_zero: bool) -> float:
    """``value`` [s] as a finite float, > 0 (or >= 0 with ``allow_zero``)."""
    if (
        not _is_real(value)
        or not math.isfinite(value)
        or value < 0
        or (value == 0 and not allow_zero)
    ):
        bound = ">= 0" if allow_zero else "> 0"
        raise MetricsError(f"step {step}: {name} must be a finite number {bound} s, got {value!r}")
    return float(value)


class EpisodeAccumulator:
    """Collects one episode's steps and computes its :data:`METRICS`.

    Stores each step's values (O(n) memory) and computes everything once in
    :meth:`episode_metrics` with vectorised NumPy, so an episode costs O(n) work.
    """

    def __init__(self) -> None:
        self._columns: dict[str, list] = {key: [] for key, _ in _READERS}
        self._dt_s: list[float] = []
        self._compute_s: list[float] = []
        self._cycle: dict[str, float | None] = dict.fromkeys(CYCLE_KEYS)

    @property
    def n_steps(self) -> int:
        """Number of steps added so far."""
        return len(self._dt_s)

    def add_step(self, info: Mapping[str, Any], dt_s: float, compute_s: float) -> None:
        """Add one env step: its ``info``, control period ``dt_s`` [s] and policy time [s].

        Raises :class:`MetricsError` for a missing or mistyped ``info`` key, a non-positive
        ``dt_s``, a negative ``compute_s``, or a cumulative counter that decreased (``info``
        dicts of two episodes fed to one accumulator).
        """
        step = self.n_steps
        dt_s = _check_duration("dt_s", dt_s, step, allow_zero=False)
        compute_s = _check_duration("compute_s", compute_s, step, allow_zero=True)
        missing = [key for key, _ in _READERS if key not in info]
        if missing:
            raise MetricsError(f"step {step}: info lacks key(s) {missing}")
        values = {key: read(info, key, step) for key, read in _READERS}
        for key in _CUMULATIVE_KEYS:
            column = self._columns[key]
            if column and values[key] < column[-1]:
                raise MetricsError(
                    f"step {step}: cumulative info[{key!r}] decreased from {column[-1]} to "
                    f"{values[key]}; were steps of two episodes fed to one accumulator?"
                )
        for key, value in values.items():
            self._columns[key].append(value)
        for key in CYCLE_KEYS:
            value = info.get(key)
            self._cycle[key] = None if value is None else _read_float(info, key, step)
        self._dt_s.append(dt_s)
        self._compute_s.append(compute_s)

    def episode_metrics(self) -> dict[str, float | int | None]:
        """The episode's metrics, one per :data:`METRICS` key (``None`` where undefined)."""
        if not self._dt_s:
            raise MetricsError("episode_metrics() needs at least one step; none were added")
        dt_s = np.asarray(self._dt_s)
        column = {key: np.asarray(values) for key, values in self._columns.items()}
        unloading = column["unloading"]
        transferred_kg = float(column["transferred_kg"][-1])
        spilled_kg = float(column["spilled_kg"][-1])
        unloaded_kg = transferred_kg + spilled_kg
        return {
            **_spout_metrics(
                column["spout_to_cart_m"][unloading],
                column["spout_inside_cart"][unloading],
                dt_s[unloading],
            ),
            "unloading_time_s": float(dt_s[unloading].sum()),
            "transferred_kg": transferred_kg,
            "spilled_kg": spilled_kg,
            "unloaded_kg": unloaded_kg,
            "transferred_pct": 100.0 * transferred_kg / unloaded_kg if unloaded_kg > 0 else None,
            "spilled_pct": 100.0 * spilled_kg / unloaded_kg if unloaded_kg > 0 else None,
            "collisions": int(column["collisions"][-1]),
            "min_clearance_m": float(column["min_clearance_m"].min()),
            "steer_violation_s": float(dt_s[column["steer_violation"]].sum()),
            "hitch_violation_s": float(dt_s[column["hitch_violation"]].sum()),
            "cart_error_x_mean_abs_m": float(
                np.average(np.abs(column["cart_error_x_m"]), weights=dt_s)
            ),
            "cart_error_y_mean_abs_m": float(
                np.average(np.abs(column["cart_error_y_m"]), weights=dt_s)
            ),
            "compute_ms_per_step": 1000.0 * float(np.mean(self._compute_s)),
            "episode_length_s": float(dt_s.sum()),
            **self._cycle,
        }


def _spout_metrics(
    spout_dist_m: np.ndarray, spout_inside: np.ndarray, unloading_dt_s: np.ndarray
) -> dict[str, float | None]:
    """The ``spout_*`` metrics from the unloading steps' distances [m], flags and periods [s].

    All ``None`` when there are no unloading steps.
    """
    if spout_dist_m.size == 0:
        return dict.fromkeys(
            ("spout_dist_mean_m", "spout_dist_p95_m", "spout_dist_max_m", "spout_inside_frac")
        )
    return {
        "spout_dist_mean_m": float(np.average(spout_dist_m, weights=unloading_dt_s)),
        "spout_dist_p95_m": float(
            np.percentile(spout_dist_m, 95, weights=unloading_dt_s, method="inverted_cdf")
        ),
        "spout_dist_max_m": float(spout_dist_m.max()),
        "spout_inside_frac": float(np.average(spout_inside, weights=unloading_dt_s)),
    }
