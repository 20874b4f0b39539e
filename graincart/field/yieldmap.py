"""Grain yield over a field [kg/m^2] (1 kg/m^2 = 10 t/ha), from a yield file or procedural.

:func:`yield_from_file` reads a yield-monitor file of the field (any format
:func:`graincart.field.readers.read_raw` reads), turns every fix into a wet yield and
interpolates it by inverse-distance weighting of the nearest fixes; where no fix lies within
``MAX_GAP`` (a partly logged field) the map gives the file's median yield. The yield of a fix comes
from, in this order: a ``yield`` column [kg/ha]; the grain ``flow`` [kg/s] times the logging
interval (an ``interval`` column, else the median time step, else ``interval_s``) over the
``distance`` [m] driven in it times the ``swath`` [m]; or ``yield_bu_ac`` times
``bushel_kg``. Fixes at standstill (under 0.2 m per interval) and yields outside
(0, 3] kg/m^2 are dropped (counted in ``notes``).

:func:`procedural_yield` is a smooth random map (Gaussian bumps) with a given mean, the same
for the same seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pyproj import CRS, Transformer
from scipy.spatial import cKDTree
from shapely import contains_xy
from shapely.geometry import LineString

from graincart.field.boundaries import Field
from graincart.field.projection import project
from graincart.field.readers import TrackError, read_raw

KG_M2_PER_T_HA = 0.1
"""1 t/ha = 0.1 kg/m^2."""
MAX_YIELD = 3.0
"""Largest plausible wet yield [kg/m^2] (30 t/ha); larger fixes are monitor errors."""
MIN_DISTANCE = 0.2
"""Fixes that moved less than this in their interval [m] are standstill and dropped."""
NEIGHBOURS = 8
"""Fixes averaged by the inverse-distance interpolation."""
MAX_GAP = 20.0
"""Farther than this [m] from every fix, the map gives the median yield of the file."""
CHUNK = 32768
"""Points evaluated at a time by :meth:`YieldMap.at` (bounds its memory: ~30 MB a chunk)."""
MIN_INSIDE = 0.5
"""Share of the fixes that must lie in the field (or within MAX_GAP of it)."""
OVERLAP_GRID = 10.0
"""Spacing [m] of the points that measure the overlap."""


class YieldError(ValueError):
    """A yield file cannot give a yield map of the field; the message names the file."""


@dataclass(frozen=True, eq=False)
class YieldMap:
    """Wet grain yield at any point of a field.

    Attributes:
        source: the yield file, or ``"procedural (seed s)"``.
        xy: (N, 2) positions of the fixes [m, field-local]; empty for procedural maps.
        values: (N,) yield of each fix [kg/m^2].
        default: yield where no fix is near [kg/m^2].
        bumps: procedural maps only: (M, 4) rows of centre x, y [m], radius [m], weight.
        mean: procedural maps only: the mean yield [kg/m^2].
        variation: procedural maps only: relative amplitude of the bumps.
        notes: what was read and dropped.
    """

    source: str
    xy: np.ndarray
    values: np.ndarray
    default: float
    bumps: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    mean: float = 0.0
    variation: float = 0.0
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if len(self.xy):
            object.__setattr__(self, "_tree", cKDTree(self.xy))

    def at(self, xy) -> np.ndarray:
        """Yield [kg/m^2] at (N, 2) points (or one (x, y) point -> shape (1,)), in chunks of
        ``CHUNK`` points (a crop grid of a 100 ha field has ~2 M cells: one (N, bumps)
        array would take GBs)."""
        pts = np.atleast_2d(np.asarray(xy, dtype=float))
        at = self._procedural if not len(self.xy) else self._interpolated
        if len(pts) <= CHUNK:
            return at(pts)
        return np.concatenate([at(pts[k : k + CHUNK]) for k in range(0, len(pts), CHUNK)])

    def _interpolated(self, pts: np.ndarray) -> np.ndarray:
        k = min(NEIGHBOURS, len(self.xy))
        dist, idx = self._tree.query(pts, k=k, distance_upper_bound=MAX_GAP)
        dist, idx = dist.reshape(len(pts), k), idx.reshape(len(pts), k)
        found = np.isfinite(dist)
        weight = np.where(found, 1.0 / np.maximum(dist, 0.5) ** 2, 0.0)
        vals = self.values[np.minimum(idx, len(self.values) - 1)]
        total = weight.sum(axis=1)
        out = np.full(len(pts), self.default)
        has = total > 0
        out[has] = (weight * vals).sum(axis=1)[has] / total[has]
        return out

    def t_ha(self, xy) -> np.ndarray:
        """Yield [t/ha] at (N, 2) points."""
        return self.at(xy) / KG_M2_PER_T_HA

    def _procedural(self, pts: np.ndarray) -> np.ndarray:
        cx, cy, radius, weight = self.bumps.T
        d2 = (pts[:, None, 0] - cx) ** 2 + (pts[:, None, 1] - cy) ** 2
        bumps = (weight * np.exp(-d2 / (2.0 * radius**2))).sum(axis=1)
        return self.mean * (1.0 + self.variation * np.tanh(bumps))

    def mass_along(self, line: LineString, width: float, step: float = 1.0) -> np.ndarray:
        """Cumulative grain [kg] cut by a header ``width`` [m] along ``line``, every ``step``
        [m] of it (first value 0, last at its end): yield times width times distance."""
        n = max(2, math.ceil(line.length / step) + 1)
        s = np.linspace(0.0, line.length, n)
        pts = np.array([line.interpolate(v).coords[0] for v in s])
        rate = self.at(pts) * width
        return np.r_[0.0, np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(s))]

    def route_mass(self, route, step: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """Grain [kg] a combine has cut by arc length s [m] along a
        :class:`~graincart.field.coverage.CombineRoute`: arrays (s, kg), kg non-decreasing,
        flat on turns. Every harvesting segment counts its full header width, so where a
        swath end overlaps a headland the grain there counts twice (about 1 % of a field);
        a world that needs mass conserved exactly integrates over newly harvested area."""
        arcs, masses, total = [0.0], [0.0], 0.0
        for start, seg in zip(route.starts[:-1], route.segments, strict=True):
            if seg.harvesting:
                cut = self.mass_along(seg.line, route.swath_width, step)
                s = np.linspace(0.0, seg.length, len(cut))
                arcs += list(start + s[1:])
                masses += list(total + cut[1:])
                total += float(cut[-1])
            else:
                arcs.append(start + seg.length)
                masses.append(total)
        return np.array(arcs), np.array(masses)


def procedural_yield(
    field: Field,
    mean_t_ha: float = 8.0,
    variation: float = 0.2,
    seed: int = 0,
    patch_m: float = 60.0,
) -> YieldMap:
    """A smooth random yield map of ``field``: mean ``mean_t_ha`` [t/ha], patches about
    ``patch_m`` [m] across, within +-``variation`` of the mean (tanh of a sum of Gaussian
    bumps of random sign), deterministic for a seed."""
    for name, value in (("mean_t_ha", mean_t_ha), ("patch_m", patch_m)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise YieldError(f"procedural yield: {name} must be positive, got {value!r}")
    if not (isinstance(variation, int | float) and 0 <= variation < 1):
        raise YieldError(f"procedural yield: variation must be in [0, 1), got {variation!r}")
    rng = np.random.default_rng(seed)
    minx, miny, maxx, maxy = field.polygon.bounds
    count = max(4, round((maxx - minx) * (maxy - miny) / patch_m**2 / 4))
    bumps = np.column_stack(
        [
            rng.uniform(minx, maxx, count),
            rng.uniform(miny, maxy, count),
            rng.uniform(0.5, 1.5, count) * patch_m,
            rng.normal(0.0, 1.0, count),
        ]
    )
    mean = mean_t_ha * KG_M2_PER_T_HA
    return YieldMap(
        f"procedural (seed {seed})", np.zeros((0, 2)), np.zeros(0), mean, bumps, mean, variation
    )


def yield_from_file(
    path: str | Path,
    field: Field,
    *,
    crs: str | None = None,
    interval_s: float | None = None,
    bushel_kg: float | None = None,
) -> YieldMap:
    """The yield map of ``field`` from the yield-monitor file ``path``.

    Args:
        path: the file.
        field: the field it was logged on (needs its CRS).
        crs: CRS of the file's coordinates, overriding what it says.
        interval_s: logging interval [s] for files without time or interval columns.
        bushel_kg: mass of a bushel [kg] (wheat 27.2) to read ``yield_bu_ac`` when the file
            has neither ``yield`` nor ``flow``.

    Raises:
        YieldError: unreadable file, no usable yield, or too little of the field covered.
    """
    try:
        raw = read_raw(path, crs=crs)
        projected = project(raw)
    except TrackError as err:
        raise YieldError(str(err)) from err
    if not field.crs:
        raise YieldError(f"{path}: {field.source} has no CRS to place the yield file on")
    values, notes = _fix_yields(raw, interval_s, bushel_kg)
    x, y = projected.x, projected.y
    if CRS.from_user_input(projected.crs) != CRS.from_user_input(field.crs):
        x, y = Transformer.from_crs(projected.crs, field.crs, always_xy=True).transform(x, y)
    xy = np.column_stack([np.asarray(x) - field.origin[0], np.asarray(y) - field.origin[1]])
    good = np.isfinite(values) & (values > 0) & (values <= MAX_YIELD)
    if (~good).any():
        notes.append(f"{int((~good).sum())} fixes with a yield outside (0, {MAX_YIELD:g}] kg/m^2")
    xy, values = xy[good], values[good]
    if not len(values):
        raise YieldError(f"{path}: no fix has a plausible yield (0 to {MAX_YIELD:g} kg/m^2)")
    near = field.polygon.buffer(MAX_GAP)
    inside = float(np.mean(contains_xy(near, xy[:, 0], xy[:, 1])))
    if inside < MIN_INSIDE:
        raise YieldError(
            f"{path}: the yield file does not overlap {field.source}: "
            f"{100 * inside:.0f} % of its {len(values)} fixes lie within {MAX_GAP:g} m of "
            f"the field (at least {100 * MIN_INSIDE:.0f} % needed)"
        )
    share = _overlap(field, xy)
    notes.append(
        f"{100 * share:.0f} % of the field within {MAX_GAP:g} m of a fix (elsewhere the "
        "median yield of the file)"
    )
    return YieldMap(str(path), xy, values, float(np.median(values)), notes=tuple(notes))


def _fix_yields(raw, interval_s, bushel_kg) -> tuple[np.ndarray, list[str]]:
    """Wet yield [kg/m^2] of every fix of ``raw`` and how it was derived."""
    c = raw.columns
    if "yield" in c:
        return c["yield"] / 1e4, [f"yield from column {raw.used['yield']!r} [kg/ha]"]
    if {"flow", "distance", "swath"} <= c.keys():
        if "interval" in c:
            interval, how = c["interval"], f"column {raw.used['interval']!r}"
        elif raw.time is not None and len(np.unique(raw.time)) > 1:
            step = np.diff(np.unique(raw.time))
            interval, how = float(np.median(step)), "the median time step"
        elif interval_s is not None:
            interval, how = float(interval_s), "interval_s"
        else:
            raise YieldError(
                f"{raw.source}: grain flow without time or interval columns; pass "
                "interval_s=... (logging interval [s])"
            )
        moving = c["distance"] >= MIN_DISTANCE
        area = c["distance"] * c["swath"]
        flow = np.where(moving & (area > 0), c["flow"], np.nan)
        notes = [
            f"yield = flow x interval ({how}) / (distance x swath)",
            f"{int((~moving).sum())} fixes at standstill dropped",
        ]
        return flow * interval / np.where(area > 0, area, 1.0), notes
    if "yield_bu_ac" in c:
        if bushel_kg is None:
            raise YieldError(
                f"{raw.source}: only a volumetric yield [bu/ac]; pass bushel_kg=... "
                "(kg per bushel of the crop, wheat 27.2)"
            )
        return c["yield_bu_ac"] * bushel_kg / 4046.8564224, ["yield from bu/ac x bushel_kg"]
    raise YieldError(
        f"{raw.source}: no yield, flow (with distance and swath) or bu/ac column; found "
        f"{list(raw.fields)}"
    )


def _overlap(field: Field, xy: np.ndarray) -> float:
    """Share of grid points of the field within MAX_GAP of a fix."""
    minx, miny, maxx, maxy = field.polygon.bounds
    gx, gy = np.meshgrid(
        np.arange(minx, maxx, OVERLAP_GRID) + OVERLAP_GRID / 2,
        np.arange(miny, maxy, OVERLAP_GRID) + OVERLAP_GRID / 2,
    )
    gx, gy = gx.ravel(), gy.ravel()
    inside = contains_xy(field.polygon, gx, gy)
    if not inside.any():
        return 0.0
    dist, _ = cKDTree(xy).query(np.column_stack([gx[inside], gy[inside]]), k=1)
    return float(np.mean(dist <= MAX_GAP))
