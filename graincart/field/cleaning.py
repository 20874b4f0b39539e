"""Cleaning raw yield-monitor rows into a :class:`~graincart.field.track.Track`.

Every row that does not become a fix of its own is counted by reason, with its source row
number, in a :class:`CleaningReport`; every interpretation (derived or re-timed time,
units, sorting) is a note in it. The steps, in order:

1. time: the file's, or derived from a stated logging interval or speed (never guessed);
2. sort by time; drop exact duplicate rows;
3. merge rows sharing a time stamp that lie across the track (one per header section):
   positions averaged, flow and swath summed, heading averaged on the circle;
4. split the track into parts at logging gaps longer than ``max_gap_s``;
5. re-time stamps rounded so that neighbours share one, within the rounding;
6. optionally drop rows with the header raised (splitting the track there);
7. collapse standstills to their first and last fix;
8. drop speed spikes and heading spikes; split the track at sustained position jumps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from graincart.field.projection import project
from graincart.field.readers import RawTable, TrackError

if TYPE_CHECKING:
    from graincart.field.track import Track

SUMMED_COLUMNS = ("flow", "swath")
CIRCULAR_COLUMNS = ("heading",)
FIRST_COLUMNS = ("pass", "row", "part")
ANY_COLUMNS = ("harvesting",)
SECTION_COLUMN = "section"

# Lateral RMS spread [m] of same-stamp rows that marks them as header sections.
MIN_SECTION_SPREAD_M = 0.5
MAX_SECTION_SPREAD_M = 10.0
RETIME_HALF_WINDOW = 7  # half width of the moving average re-timing rounded stamps [rows]
# Stamps are rounded when neighbours share one, or when this share of the steps is twice
# the usual step (stamps coarser than the logging interval alternate between 1 and 2 steps).
JITTER_SHARE = 0.05
OUTLIER_LOOKAHEAD = 3  # rows checked for a return to the track after an implausible fix
MIN_JUMP_PART = 3  # parts shorter than this between position jumps are outliers [fixes]

Origin = str | tuple[float, float]


@dataclass(frozen=True)
class CleaningReport:
    """What cleaning did to one file.

    Attributes:
        source: the file.
        row_label: what row numbers count ("line" or "record").
        n_read: rows in the file, including ones the reader could not use.
        n_kept: fixes in the cleaned track.
        removed: reason -> 1-based source rows removed or merged into another row.
        splits: reason -> number of places the track was split into parts.
        notes: interpretations made (time source, units, re-timing, sorting).
    """

    source: str
    row_label: str
    n_read: int
    n_kept: int
    removed: dict[str, tuple[int, ...]] = field(default_factory=dict)
    splits: dict[str, int] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def counts(self) -> dict[str, int]:
        """Number of rows removed or merged, by reason."""
        return {reason: len(rows) for reason, rows in self.removed.items()}

    @property
    def n_removed(self) -> int:
        """Rows that did not become a fix of their own."""
        return sum(self.counts().values())

    def summary(self) -> str:
        """A readable multi-line account of the cleaning."""
        lines = [f"{self.source}: {self.n_read} {self.row_label}s read, {self.n_kept} fixes kept"]
        for reason, rows in self.removed.items():
            shown = ", ".join(str(r) for r in rows[:5]) + (", ..." if len(rows) > 5 else "")
            lines.append(f"  removed {len(rows)}: {reason} ({self.row_label}s {shown})")
        for reason, count in self.splits.items():
            lines.append(f"  split at {count} places: {reason}")
        lines.extend(f"  note: {note}" for note in self.notes)
        return "\n".join(lines)


class _Rows:
    """The rows being cleaned: time [s], position [m], source rows and attribute columns."""

    def __init__(self, t: np.ndarray, x: np.ndarray, y: np.ndarray, columns: dict) -> None:
        self.t, self.x, self.y, self.columns = t, x, y, columns
        self.removed: dict[str, list[int]] = {}
        self.splits: dict[str, int] = {}

    def __len__(self) -> int:
        return len(self.t)

    @property
    def rows(self) -> np.ndarray:
        return self.columns["row"]

    @property
    def part(self) -> np.ndarray:
        return self.columns["part"]

    def take(self, index: np.ndarray) -> None:
        """Keep the rows at ``index`` (a boolean mask or indices), in that order."""
        self.t, self.x, self.y = self.t[index], self.x[index], self.y[index]
        self.columns = {k: v[index] for k, v in self.columns.items()}

    def drop(self, mask: np.ndarray, reason: str) -> None:
        """Remove the rows in ``mask``, recording their source rows under ``reason``."""
        if mask.any():
            self.removed.setdefault(reason, []).extend(int(r) for r in self.rows[mask])
            self.take(~mask)

    def split(self, starts: np.ndarray, reason: str) -> None:
        """Start a new part at every row flagged in ``starts`` (within a part)."""
        starts = starts & self.same_part_as_previous()
        if starts.any():
            self.splits[reason] = self.splits.get(reason, 0) + int(starts.sum())
            self.columns["part"] = _renumber(self.part, starts)

    def same_part_as_previous(self) -> np.ndarray:
        return np.r_[False, self.part[1:] == self.part[:-1]]


def clean_track(
    raw: RawTable,
    *,
    max_speed_m_s: float = 10.0,
    max_gap_s: float = 10.0,
    standstill_radius_m: float = 0.3,
    spike_angle_rad: float = 2.6,
    spike_leg_m: float = 1.5,
    drop_header_up: bool = False,
    assume_interval_s: float | None = None,
    assume_speed_m_s: float | None = None,
    origin: Origin = "first",
) -> tuple[Track, CleaningReport]:
    """Project, clean and package ``raw`` as a Track; return ``(track, report)``.

    Args:
        raw: rows from :func:`graincart.field.readers.read_raw`.
        max_speed_m_s: fastest plausible motion between fixes [m/s].
        max_gap_s: logging gaps longer than this split the track [s].
        standstill_radius_m: fixes within this distance of the last kept one are standing
            still [m].
        spike_angle_rad: a turn sharper than this between two legs of at least
            ``spike_leg_m`` [m] that comes back is a heading spike [rad].
        drop_header_up: drop rows with the header raised (and split the track there)
            instead of keeping them flagged in the ``harvesting`` column.
        assume_interval_s: for files without time: the logging interval [s]; time follows
            from the order of the rows.
        assume_speed_m_s: for files without time: a constant speed [m/s]; time follows from
            the distance column (or the distance between fixes).
        origin: "first" (first kept fix), "centroid", or (x, y) in the projected CRS [m];
            subtracted from the coordinates.
    """
    from graincart.field.track import Track  # deferred: track.py imports this module

    _check_positive(
        max_speed_m_s=max_speed_m_s,
        max_gap_s=max_gap_s,
        standstill_radius_m=standstill_radius_m,
        spike_angle_rad=spike_angle_rad,
        spike_leg_m=spike_leg_m,
    )
    projected = project(raw)
    notes = list(raw.notes)
    t = _time(raw, projected.x, projected.y, assume_interval_s, assume_speed_m_s, notes)
    columns = {k: np.asarray(v) for k, v in raw.columns.items()}
    columns["row"] = raw.rows.copy()
    columns["part"] = np.zeros(len(raw), dtype=int)
    state = _Rows(t, projected.x, projected.y, columns)
    for reason, rows in raw.skipped.items():
        state.removed[reason] = list(rows)

    _sort(state, notes)
    _drop_duplicates(state)
    _merge_shared_stamps(state, notes)
    state.split(np.r_[False, np.diff(state.t) > max_gap_s], f"logging gap > {max_gap_s:g} s")
    _retime_rounded(state, notes)
    _header_raised(state, drop_header_up, notes)
    _drop_standstill(state, standstill_radius_m)
    _drop_speed_outliers(state, max_speed_m_s)
    _drop_heading_spikes(state, spike_angle_rad, spike_leg_m)
    state.columns["part"] = _renumber(state.part, np.zeros(len(state), dtype=bool))

    report = CleaningReport(
        source=raw.source,
        row_label=raw.row_label,
        n_read=len(raw) + sum(len(r) for r in raw.skipped.values()),
        n_kept=len(state),
        removed={k: tuple(sorted(v)) for k, v in state.removed.items()},
        splits=dict(state.splits),
        notes=tuple(notes),
    )
    if len(state) < 2:
        raise TrackError(
            f"{raw.source}: {len(state)} fix(es) left after cleaning, a track needs 2\n"
            + report.summary()
        )
    x0, y0 = _origin(origin, state.x, state.y, raw.source)
    track = Track(
        t=state.t - state.t[0],
        x=state.x - x0,
        y=state.y - y0,
        columns=state.columns,
        crs=projected.crs,
        origin=(x0, y0),
        source=raw.source,
        swath_width_m=swath_width(state.columns),
        report=report,
    )
    return track, report


def swath_width(columns: dict[str, np.ndarray]) -> float | None:
    """Median swath [m] of the harvesting fixes with a positive swath; None if unknown."""
    swath = columns.get("swath")
    if swath is None:
        return None
    use = swath > 0
    if "harvesting" in columns:
        use &= columns["harvesting"] > 0
    return float(np.median(swath[use])) if use.any() else None


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise TrackError(f"{name} must be a positive finite number, got {value!r}")


def _time(
    raw: RawTable,
    x: np.ndarray,
    y: np.ndarray,
    interval: float | None,
    speed: float | None,
    notes: list[str],
) -> np.ndarray:
    """Time [s] of each row: the file's, or derived from a stated interval or speed."""
    stated = {"assume_interval_s": interval, "assume_speed_m_s": speed}
    given = {k: v for k, v in stated.items() if v is not None}
    if raw.time is not None:
        if given:
            raise TrackError(
                f"{raw.source}: has the time column {raw.used.get('time')!r}; "
                f"{', '.join(given)} applies only to files without time"
            )
        return np.asarray(raw.time, dtype=float)
    if len(given) != 1:
        problem = "give only one of" if given else "it has no time column; pass"
        raise TrackError(
            f"{raw.source}: {problem} assume_interval_s=... (logging interval [s]) or "
            f"assume_speed_m_s=... (constant speed [m/s]) to derive time"
        )
    _check_positive(**given)
    if interval is not None:
        notes.append(
            f"no time column: time derived from the row order at a stated logging "
            f"interval of {interval:g} s"
        )
        return np.arange(len(raw), dtype=float) * interval
    if "distance" in raw.columns:
        steps = np.r_[0.0, np.asarray(raw.columns["distance"][1:], dtype=float)]
        source = f"the distance column {raw.used.get('distance')!r}"
    else:
        steps = np.r_[0.0, np.hypot(np.diff(x), np.diff(y))]
        source = "the distance between fixes"
    notes.append(
        f"no time column: time derived from {source} at a stated speed of {speed:g} m/s "
        f"(rows taken in file order)"
    )
    return np.cumsum(steps) / speed


def _sort(state: _Rows, notes: list[str]) -> None:
    backwards = int(np.count_nonzero(np.diff(state.t) < 0))
    if backwards:
        notes.append(f"time goes back at {backwards} places in the file; rows sorted by time")
        state.take(np.argsort(state.t, kind="stable"))


def _drop_duplicates(state: _Rows) -> None:
    """Drop rows equal to an earlier row in time, position and every attribute."""
    keys = [state.t, state.x, state.y] + [
        v for k, v in state.columns.items() if k not in ("row", "part")
    ]
    order = np.lexsort(keys[::-1])  # the last key sorts first: time
    same = np.ones(len(order) - 1, dtype=bool)
    for key in keys:
        ordered = key[order]
        same &= ordered[1:] == ordered[:-1]
    duplicate = np.zeros(len(state), dtype=bool)
    duplicate[order[1:][same]] = True
    state.drop(duplicate, "exact duplicate of an earlier row")


def _merge_shared_stamps(state: _Rows, notes: list[str]) -> None:
    """Merge same-stamp rows that lie across the track (header sections) into one fix."""
    starts = np.r_[True, state.t[1:] != state.t[:-1]]
    group = np.cumsum(starts) - 1
    size = np.bincount(group)
    if size.max() == 1:
        return
    sections = _section_groups(state, group, size)
    merged_row = sections[group] & ~starts
    if not merged_row.any():
        return
    first = ~merged_row
    fix = np.cumsum(first) - 1
    n_stamps = int(np.count_nonzero(sections))
    folded = state.rows[merged_row]
    counts = np.bincount(fix)
    section = state.columns.pop(SECTION_COLUMN, None)
    if section is None:
        state.x = np.bincount(fix, state.x) / counts
        state.y = np.bincount(fix, state.y) / counts
        position = "positions averaged"
    else:
        state.x, state.y = _header_centre(state, section, fix, counts, first)
        position = "position: the header centre fitted along the section ids"
    state.columns = {k: _reduce(k, v, fix, counts, first) for k, v in state.columns.items()}
    state.t = state.t[first]
    state.removed.setdefault("merged: several rows (header sections) per time stamp", []).extend(
        int(r) for r in folded
    )
    notes.append(
        f"{len(folded) + n_stamps} rows at {n_stamps} shared time stamps merged into one fix "
        f"each ({position}; {'/'.join(SUMMED_COLUMNS)} summed, heading averaged on the circle)"
    )


def _section_groups(state: _Rows, group: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Per time-stamp group: do its rows lie across the direction of travel?

    They do where the group has several section ids, or where its rows spread across the
    heading (the ``heading`` column, else the way to the neighbouring stamps) more than
    along it, by MIN_SECTION_SPREAD_M to MAX_SECTION_SPREAD_M (RMS).
    """
    n = len(size)
    cx = np.bincount(group, state.x) / size
    cy = np.bincount(group, state.y) / size
    if "heading" in state.columns:
        heading = state.columns["heading"]
        dx, dy = np.bincount(group, np.cos(heading)), np.bincount(group, np.sin(heading))
    else:
        ahead = np.minimum(np.arange(n) + 1, n - 1)
        behind = np.maximum(np.arange(n) - 1, 0)
        dx, dy = cx[ahead] - cx[behind], cy[ahead] - cy[behind]
    norm = np.hypot(dx, dy)
    norm[norm == 0] = 1.0
    ux, uy = dx / norm, dy / norm
    ox, oy = state.x - cx[group], state.y - cy[group]
    along = np.bincount(group, (ox * ux[group] + oy * uy[group]) ** 2) / size
    across = np.bincount(group, (ox * uy[group] - oy * ux[group]) ** 2) / size
    spread = np.sqrt(across)
    lateral = (spread > MIN_SECTION_SPREAD_M) & (spread < MAX_SECTION_SPREAD_M) & (across > along)
    if SECTION_COLUMN in state.columns:
        section, starts = state.columns[SECTION_COLUMN], np.cumsum(np.r_[0, size[:-1]])
        lateral |= np.maximum.reduceat(section, starts) > np.minimum.reduceat(section, starts)
    return lateral & (size > 1)


def _header_centre(
    state: _Rows, section: np.ndarray, fix: np.ndarray, counts: np.ndarray, first: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Centre of the full header per fix from its section rows.

    Section rows lie on a line across the header, one section width apart per section
    id; a least-squares line through them, evaluated at the middle id of the file's
    sections, is the centre even where only some sections cut. Fixes with a single
    section row take the across-header step of the fix with several nearest in time.
    """
    offset = section - (section.min() + section.max()) / 2
    mean_s = np.bincount(fix, offset) / counts
    ds = offset - mean_s[fix]
    spread = np.bincount(fix, ds * ds)
    several = np.flatnonzero(spread > 0)
    nearest = _nearest(state.t[first][several], state.t[first])
    centre = []
    for values in (state.x, state.y):
        mean_v = np.bincount(fix, values) / counts
        step = np.zeros_like(mean_v)
        if several.size:
            fitted = np.bincount(fix, ds * (values - mean_v[fix]))[several] / spread[several]
            step = fitted[nearest]
        centre.append(mean_v - mean_s * step)
    return centre[0], centre[1]


def _nearest(sorted_times: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index into ``sorted_times`` of the entry nearest each of ``times``."""
    if sorted_times.size == 0:
        return np.zeros(len(times), dtype=int)
    after = np.clip(np.searchsorted(sorted_times, times), 0, len(sorted_times) - 1)
    before = np.maximum(after - 1, 0)
    closer = np.abs(sorted_times[before] - times) <= np.abs(sorted_times[after] - times)
    return np.where(closer, before, after)


def _reduce(
    name: str, values: np.ndarray, fix: np.ndarray, counts: np.ndarray, first: np.ndarray
) -> np.ndarray:
    """Combine the rows of each fix: sum, circular mean, first, any, or mean."""
    if name in FIRST_COLUMNS:
        return values[first]
    if name in ANY_COLUMNS:
        return (np.bincount(fix, values > 0) > 0).astype(values.dtype)
    if name in SUMMED_COLUMNS:
        return np.bincount(fix, values)
    if name in CIRCULAR_COLUMNS:
        return np.arctan2(np.bincount(fix, np.sin(values)), np.bincount(fix, np.cos(values)))
    return np.bincount(fix, values) / counts


def _retime_rounded(state: _Rows, notes: list[str]) -> None:
    """Spread stamps rounded so that neighbours share one, within the rounding step."""
    step = np.diff(state.t)
    within = state.same_part_as_previous()[1:]
    shared = within & (step == 0)
    positive = np.round(step[within & (step > 0)], 3)
    if positive.size == 0:
        return
    values, counts = np.unique(positive, return_counts=True)
    resolution = float(values[np.argmax(counts)])
    double = np.count_nonzero(np.isclose(positive, 2 * resolution)) / positive.size
    if not shared.any() and double < JITTER_SHARE:
        return
    half = resolution / 2
    smoothed = np.empty_like(state.t)
    for lo, hi in _part_bounds(state.part):
        smoothed[lo:hi] = _centred_mean(state.t[lo:hi], RETIME_HALF_WINDOW)
    smoothed = np.clip(smoothed, state.t - half, state.t + half)
    tiny = resolution * 1e-3
    index = np.arange(len(smoothed))
    smoothed = np.maximum.accumulate(smoothed - index * tiny) + index * tiny
    changed = int(np.count_nonzero(np.abs(smoothed - state.t) > 1e-9))
    notes.append(
        f"time stamps rounded to {resolution:g} s ({int(shared.sum())} rows share a stamp "
        f"with the previous one, {double:.0%} of the steps are double): {changed} rows "
        f"re-timed within +/-{half:g} s by a {2 * RETIME_HALF_WINDOW + 1}-row moving average"
    )
    state.t = smoothed


def _centred_mean(values: np.ndarray, half: int) -> np.ndarray:
    """Moving average over i-h..i+h, h shrinking symmetrically at the ends."""
    n = len(values)
    h = np.minimum(half, np.minimum(np.arange(n), n - 1 - np.arange(n)))
    total = np.r_[0.0, np.cumsum(values - values[0])]
    i = np.arange(n)
    return values[0] + (total[i + h + 1] - total[i - h]) / (2 * h + 1)


def _header_raised(state: _Rows, drop: bool, notes: list[str]) -> None:
    harvesting = state.columns.get("harvesting")
    if harvesting is None:
        return
    raised = harvesting == 0
    if not raised.any():
        return
    if not drop:
        notes.append(
            f"{int(raised.sum())} rows with the header raised kept (harvesting = 0); "
            f"drop_header_up=True removes them"
        )
        return
    kept = np.flatnonzero(~raised)
    state.drop(raised, "header raised (drop_header_up=True)")
    state.split(np.r_[False, np.diff(kept) > 1], "header raised")


def _drop_standstill(state: _Rows, radius: float) -> None:
    """Keep the first and last fix of every stay within ``radius`` of a kept fix."""
    keep = np.ones(len(state), dtype=bool)
    x, y = state.x.tolist(), state.y.tolist()
    r2 = radius * radius
    for lo, hi in _part_bounds(state.part):
        anchor = lo
        for i in range(lo + 1, hi):
            if (x[i] - x[anchor]) ** 2 + (y[i] - y[anchor]) ** 2 >= r2:
                anchor = i
            elif i + 1 < hi and (x[i + 1] - x[anchor]) ** 2 + (y[i + 1] - y[anchor]) ** 2 < r2:
                keep[i] = False
    state.drop(~keep, f"standstill (within {radius:g} m of a kept fix; first and last kept)")


def _drop_speed_outliers(state: _Rows, max_speed: float) -> None:
    """Drop fixes implausibly far from the track that it returns from; split at jumps."""
    keep = np.ones(len(state), dtype=bool)
    jump = np.zeros(len(state), dtype=bool)
    t, x, y = state.t.tolist(), state.x.tolist(), state.y.tolist()

    def plausible(a: int, b: int) -> bool:
        return math.hypot(x[b] - x[a], y[b] - y[a]) <= max_speed * (t[b] - t[a])

    for lo, hi in _part_bounds(state.part):
        last = lo
        for i in range(lo + 1, hi):
            if plausible(last, i):
                last = i
            elif any(plausible(last, j) for j in range(i + 1, min(i + 1 + OUTLIER_LOOKAHEAD, hi))):
                keep[i] = False
            else:
                jump[i] = True
                last = i
    state.drop(~keep, f"outlier: speed above {max_speed:g} m/s, then back on track")
    jump = jump[keep]
    state.split(jump, f"position jump (speed above {max_speed:g} m/s)")
    _drop_short_jump_parts(state, jump)


def _drop_short_jump_parts(state: _Rows, jump: np.ndarray) -> None:
    """Parts of fewer than MIN_JUMP_PART fixes that begin or end at a jump are outliers."""
    bounds = list(_part_bounds(state.part))
    jump_starts = {lo for lo, _ in bounds if jump[lo]}
    short = np.zeros(len(state), dtype=bool)
    for lo, hi in bounds:
        if hi - lo < MIN_JUMP_PART and (lo in jump_starts or hi in jump_starts):
            short[lo:hi] = True
    state.drop(short, f"outlier: fewer than {MIN_JUMP_PART} fixes between position jumps")


def _drop_heading_spikes(state: _Rows, max_angle: float, min_leg: float) -> None:
    """Drop fixes where the track turns back sharply between two long legs and returns."""
    for _ in range(3):
        prev = state.same_part_as_previous()
        interior = prev & np.r_[prev[1:], False]
        ax, ay = np.diff(state.x, prepend=np.nan), np.diff(state.y, prepend=np.nan)
        bx, by = np.r_[ax[1:], np.nan], np.r_[ay[1:], np.nan]
        a, b = np.hypot(ax, ay), np.hypot(bx, by)
        with np.errstate(invalid="ignore"):
            cos = (ax * bx + ay * by) / (a * b)
            back = np.hypot(ax + bx, ay + by) < np.minimum(a, b)
            spike = interior & (a >= min_leg) & (b >= min_leg) & back
            spike &= np.arccos(np.clip(cos, -1, 1)) > max_angle
        if not spike.any():
            return
        state.drop(spike, f"outlier: heading spike (turn > {math.degrees(max_angle):.0f} deg)")


def _part_bounds(part: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index ranges of the runs of equal part id."""
    edges = np.flatnonzero(np.diff(part)) + 1
    starts = np.r_[0, edges]
    stops = np.r_[edges, len(part)]
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def _renumber(part: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Part ids 0, 1, ... that change where ``part`` changes or ``starts`` is set."""
    change = np.r_[False, part[1:] != part[:-1]] | starts
    return np.cumsum(change).astype(int)


def _origin(origin: Origin, x: np.ndarray, y: np.ndarray, source: str) -> tuple[float, float]:
    if isinstance(origin, str):
        if origin == "first":
            return float(x[0]), float(y[0])
        if origin == "centroid":
            return float(np.mean(x)), float(np.mean(y))
    elif isinstance(origin, Sequence) and len(origin) == 2:
        ox, oy = (float(v) for v in origin)
        if math.isfinite(ox) and math.isfinite(oy):
            return ox, oy
    raise TrackError(
        f"{source}: origin must be 'first', 'centroid' or a finite (x, y) pair, got {origin!r}"
    )
