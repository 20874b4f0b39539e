"""The combines' harvest plan of a :class:`~graincart.field.boundaries.Field`.

Geometry (all in the field's local metres, shapely):

* **Headlands.** ``headland_passes`` rings round the boundary and round every hole, one
  swath width apart, the k-th centred (k + 1/2) swath widths inside, smoothed by opening and
  closing with the combine's turning radius so that no corner, convex or concave, is
  tighter than that radius (see :func:`_headland_rings`). Outer rings run clockwise: the
  harvested side (the field edge) is on the combine's left, where its unloading auger is.
  Hole rings run whichever way the combine enters them more easily.
* **Swaths.** Parallel lines one swath width apart across the region inside the headlands,
  at ``angle`` (default: along the longest boundary edge; ``"min_turns"`` picks the angle with
  the fewest swaths), cut where the region is (holes and concave bays split a line).
* **Lands.** ``"skip"``: the swaths, in order across the field, split into ``combines``
  contiguous lands of about equal length. ``"casing"``: the combines share the field (see
  :func:`_casing_routes`); a combine's land is the swaths it happens to take. Headland rings
  go to the combines in turn (outermost ring to combine 0, the next to combine 1, ...).
* **Routes.** Each combine harvests its rings (outermost first, all starting at one place:
  the combines open the field in echelon, each a ring further in), then its land. The next
  swath is the one with the shortest Dubins turn (curvature <= 1 / turn radius) that stays on
  the headlands, inside the field and off the holes; the turn is checked against that region.
  With ``"casing"`` only swaths with harvested ground on the combine's auger (left) side
  count: a combine never opens a swath between two stands of crop, where no cart could
  reach its auger.

Progress along a route is its arc length ``s`` [m]. :meth:`CombineRoute.harvested` gives
the area harvested once the combine has reached ``s``; :meth:`HarvestPlan.harvested` that of
the whole fleet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from shapely import affinity, ops
from shapely.geometry import LineString, Point, Polygon
from shapely.prepared import prep

from graincart.field.boundaries import Field, FieldError
from graincart.field.dubins import dubins_paths
from graincart.field.trajectory import Trajectory
from graincart.vehicles import Combine, full_scale

COMBINE_TURN_RADIUS = 8.0
"""Tightest headland-turn radius of a combine [m] (as in :mod:`graincart.field.synthetic`)."""
SAMPLE_STEP = 1.0
"""Spacing of route polyline vertices on turns [m]."""
MIN_SWATH_LENGTH = 1.0
"""Swath pieces shorter than this [m] are dropped."""
_ANGLE_STEP = math.radians(5.0)
"""Resolution of the ``"min_turns"`` angle search [rad]."""
SMOOTHING_MARGIN = 1.05
"""The headland rings are smoothed with this times the turning radius: where offset arcs of
different centres meet, the polygons bend up to ~4 % tighter than the smoothing radius."""
GRID = 1e-3
"""Precision grid [m] of the unions of header strips: GEOS's floating unions of many nearly
parallel strips can drop a whole strip; snapped to 1 mm they do not."""
ARC_SEGMENTS = 16
"""Segments per quarter circle of the headland rings' arcs."""
MAX_TURN_TRIES = 200
"""Turns tried (shortest first) before the shortest is taken although it leaves the ground."""
_EPS = 0.05
"""Slack of geometric containment checks [m]."""
LEAD_M = 100.0
"""Casing: a neighbouring swath counts as harvested beside a combine that starts at least
this far [m of route] behind the other combine's header (cut the same way) or after it is
done."""
TURN_SLOWDOWN = 1.3
"""Casing: turns count this many times their length on a combine's clock (the fleet drives
swaths at 1.92 m/s, turns at 1.5 m/s)."""

KINDS = ("headland", "swath", "turn")
PATTERNS = ("skip", "casing")


class CoverageError(ValueError):
    """The harvest plan cannot be made; the message names the parameter or the place."""


@dataclass(frozen=True, eq=False)
class RouteSegment:
    """One piece of a combine route.

    Attributes:
        kind: ``"headland"`` (a ring pass), ``"swath"`` or ``"turn"`` (no cutting).
        xy: (N, 2) polyline [m].
        index: the ring or swath number in the plan (-1 for turns).
        on_ground: for turns, whether the turn stays where it may: a turn into a swath on
            the headlands and the combine's harvested swaths; a lane change into a headland
            ring (None; the header cuts as it goes) in the field, off the holes. False: no
            such turn was found and the shortest is used (see ``turns_off_ground``).
    """

    kind: str
    xy: np.ndarray
    index: int = -1
    on_ground: bool | None = None

    @cached_property
    def line(self) -> LineString:
        return LineString(self.xy)

    @property
    def length(self) -> float:
        """Arc length [m]."""
        return float(self.line.length)

    @property
    def harvesting(self) -> bool:
        """Whether the header cuts on this piece."""
        return self.kind != "turn"


@dataclass(frozen=True, eq=False)
class CombineRoute:
    """The ordered route of one combine.

    Attributes:
        combine: index of the combine.
        segments: headland passes, swaths and the turns between them, in driving order.
        swath_width: cut width [m].
    """

    combine: int
    segments: tuple[RouteSegment, ...]
    swath_width: float

    @cached_property
    def starts(self) -> np.ndarray:
        """Arc length [m] at the start of each segment, and the total at the end."""
        return np.r_[0.0, np.cumsum([seg.length for seg in self.segments])]

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.starts[-1])

    def segment_at(self, s: float) -> int:
        """Index of the segment holding arc length ``s`` [m] (clipped to the route)."""
        k = int(np.searchsorted(self.starts, s, side="right")) - 1
        return min(max(k, 0), len(self.segments) - 1)

    def pose(self, s: float) -> np.ndarray:
        """(x, y, heading) [m, m, rad] at arc length ``s`` [m]."""
        k = self.segment_at(s)
        line = self.segments[k].line
        local = float(np.clip(s - self.starts[k], 0.0, line.length))
        a = line.interpolate(max(local - 0.5, 0.0))
        b = line.interpolate(min(local + 0.5, line.length))
        here = line.interpolate(local)
        return np.array([here.x, here.y, math.atan2(b.y - a.y, b.x - a.x)])

    @cached_property
    def strips(self) -> tuple[Polygon | None, ...]:
        """Header strip [m] of each segment (None for turns)."""
        return tuple(
            _strip(seg.line, self.swath_width) if seg.harvesting else None for seg in self.segments
        )

    @cached_property
    def _prefix(self) -> list:
        """Union of the strips of segments 0..k-1, for k = 0..n."""
        out = [Polygon()]
        for strip in self.strips:
            out.append(out[-1] if strip is None else _union([out[-1], strip]))
        return out

    def harvested(self, s: float):
        """Area harvested [m] once the combine has driven ``s`` [m] of its route."""
        s = float(np.clip(s, 0.0, self.length))
        k = self.segment_at(s)
        done = self._prefix[k]
        seg = self.segments[k]
        local = s - self.starts[k]
        if not seg.harvesting or local <= 0.0:
            return done
        part = ops.substring(seg.line, 0.0, local)
        if part.length <= 0.0:
            return done
        return _union([done, _strip(part, self.swath_width)])

    def durations(self, speed: float, turn_speed: float | None = None) -> np.ndarray:
        """Time [s] on each segment at ``speed`` [m/s] (``turn_speed`` on turns)."""
        speed = _positive("speed", speed)
        turn = speed if turn_speed is None else _positive("turn_speed", turn_speed)
        return np.array(
            [seg.length / (turn if seg.kind == "turn" else speed) for seg in self.segments]
        )

    def arc_at_time(self, t, speed: float, turn_speed: float | None = None) -> np.ndarray:
        """Arc length [m] reached at times ``t`` [s] from the start at the given speeds."""
        times = np.r_[0.0, np.cumsum(self.durations(speed, turn_speed))]
        return np.interp(t, times, self.starts)

    def trajectory(self, speed: float, turn_speed: float | None = None) -> Trajectory:
        """The route as a :class:`Trajectory` driven at ``speed`` [m/s] (``turn_speed`` in
        turns), starting at t = 0."""
        durations = self.durations(speed, turn_speed)
        ts, xys = [], []
        t0 = 0.0
        for seg, duration in zip(self.segments, durations, strict=True):
            line = seg.line
            n = max(2, math.ceil(line.length / SAMPLE_STEP) + 1)
            s = np.linspace(0.0, line.length, n)
            pts = np.array([line.interpolate(v).coords[0] for v in s])
            tt = t0 + s / line.length * duration
            if ts:
                pts, tt = pts[1:], tt[1:]
            ts.append(tt)
            xys.append(pts)
            t0 += duration
        return Trajectory.from_samples(
            np.concatenate(ts), np.vstack(xys), name=f"combine {self.combine}"
        )


@dataclass(frozen=True, eq=False)
class HarvestPlan:
    """Headlands, swaths, lands and one route per combine for a field.

    Attributes:
        field: the field.
        swath_width: cut width [m].
        turn_radius: the combines' turning radius [m].
        angle: swath direction [rad, counter-clockwise from +x].
        pattern: swath order within a land's cells (see :func:`plan_harvest`).
        headland_passes: rings round the boundary and round each hole.
        headlands: ring centre lines [m], outermost first per level (closed lines).
        headland_level: pass number (0 = next to the edge or hole) of each ring.
        headland_owner: the combine that harvests each ring.
        headland_hole: the hole each ring goes round (index into ``field.holes``), -1 for
            rings round the outer edge.
        swaths: swath centre lines [m], in order across the field.
        lands: swath indices of each combine's land.
        routes: one route per combine.
        inner: the region inside the headlands that the swaths cover [m].
        turn_region: where turns between swaths may run [m].
    """

    field: Field
    swath_width: float
    turn_radius: float
    angle: float
    pattern: str
    headland_passes: int
    headlands: tuple[LineString, ...]
    headland_level: tuple[int, ...]
    headland_owner: tuple[int, ...]
    headland_hole: tuple[int, ...]
    swaths: tuple[LineString, ...]
    lands: tuple[tuple[int, ...], ...]
    routes: tuple[CombineRoute, ...]
    inner: object
    turn_region: object = field(repr=False)

    @cached_property
    def covered(self):
        """Union of every header strip, clipped to the field [m]."""
        strips = [s for route in self.routes for s in route.strips if s is not None]
        return _union(strips).intersection(self.field.polygon)

    @property
    def turns_off_ground(self) -> list[tuple[int, int]]:
        """(combine, segment) of every turn that leaves where it may run (see
        :attr:`RouteSegment.on_ground`)."""
        return [
            (route.combine, k)
            for route in self.routes
            for k, seg in enumerate(route.segments)
            if seg.on_ground is False
        ]

    @property
    def coverage_fraction(self) -> float:
        """Share of the field area that the plan harvests."""
        return float(self.covered.area / self.field.area_m2)

    def harvested(self, progress) -> object:
        """Area harvested [m] when combine i has driven ``progress[i]`` [m] of its route."""
        if len(progress) != len(self.routes):
            raise CoverageError(
                f"progress has {len(progress)} values, the plan has {len(self.routes)} combines"
            )
        parts = [route.harvested(s) for route, s in zip(self.routes, progress, strict=True)]
        return _union(parts).intersection(self.field.polygon)


def _positive(name: str, value: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not value > 0
        or not math.isfinite(value)
    ):
        raise CoverageError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _union(geometries):
    """Union of polygons snapped to the ``GRID``, keeping only its polygonal parts (snapping
    can collapse a sliver to a line, which a later overlay refuses)."""
    merged = shapely.union_all(geometries, grid_size=GRID)
    if merged.geom_type == "GeometryCollection":
        merged = shapely.union_all(
            [g for g in merged.geoms if g.geom_type in ("Polygon", "MultiPolygon")]
        )
    return merged


def _strip(line: LineString, width: float) -> Polygon:
    return line.buffer(width / 2.0, cap_style="flat", quad_segs=4)


# --------------------------------------------------------------------------- planning


def plan_harvest(
    field: Field,
    combines: int = 1,
    *,
    combine: Combine | None = None,
    swath_width: float | None = None,
    turn_radius: float = COMBINE_TURN_RADIUS,
    angle: float | str = "longest_edge",
    headland_passes: int | None = None,
    pattern: str = "skip",
) -> HarvestPlan:
    """Plan the harvest of ``field`` by ``combines`` combines.

    Args:
        field: the field (local metres).
        combines: number of combines (each gets one land).
        combine: the combine; its header width is the swath width (default: the full-scale
            preset's 9.14 m header).
        swath_width: overrides the header width [m].
        turn_radius: tightest turn of the combine [m].
        angle: swath direction [rad], ``"longest_edge"`` or ``"min_turns"``.
        pattern: order of the swaths: ``"skip"`` (in each cell of a land, every other
            swath out, the ones between back: short U-turns; on the way out both
            neighbours still stand) or ``"casing"`` (the combines share the field, each
            next swath one with harvested ground or the headland on the auger side when
            the combine gets there, see :func:`_casing_routes`: the field is worked from
            its edges inwards, circling clockwise, for unloading on the go; turns run along
            the headland across the unharvested rest; next to holes a few turns may find
            no way on the ground: see ``turns_off_ground``).
        headland_passes: rings round the edge and holes; default ceil((2 turn_radius +
            width / 2) / width), at least 2: a combine leaving a swath that meets the edge
            obliquely swings out up to 2 radii before it runs along the headland. With
            ``"casing"`` the default is rounded up to a multiple of ``combines`` (where that
            leaves room for swaths), so that every combine opens the field with as many
            rings and none waits for the innermost one.

    Raises:
        CoverageError: bad parameters, more combines than swaths, or no room for swaths.
    """
    if isinstance(combines, bool) or not isinstance(combines, int) or combines < 1:
        raise CoverageError(f"combines must be an integer >= 1, got {combines!r}")
    if pattern not in PATTERNS:
        raise CoverageError(f"pattern={pattern!r}: expected one of {PATTERNS}")
    width = _positive(
        "swath_width",
        swath_width if swath_width is not None else (combine or full_scale().combine).header_width,
    )
    radius = _positive("turn_radius", turn_radius)
    if headland_passes is None:
        headland_passes = max(2, math.ceil((2.0 * radius + width / 2.0) / width))
        rounded = combines * math.ceil(headland_passes / combines)
        if pattern == "casing" and _room_inside(field.polygon, rounded, width):
            headland_passes = rounded
    elif (
        isinstance(headland_passes, bool)
        or not isinstance(headland_passes, int)
        or headland_passes < 1
    ):
        raise CoverageError(f"headland_passes must be an integer >= 1, got {headland_passes!r}")
    try:
        field.check_headland(width)
    except FieldError as err:
        raise CoverageError(str(err)) from err
    polygon = field.polygon
    rings, levels, around = _headland_rings(
        polygon, width, SMOOTHING_MARGIN * radius, headland_passes
    )
    inner = polygon.buffer(-headland_passes * width)
    if not _room_inside(polygon, headland_passes, width):
        raise CoverageError(
            f"{field.source}: no room for swaths inside {headland_passes} headland passes of "
            f"{width:g} m; lower headland_passes"
        )
    theta = _swath_angle(polygon, inner, width, angle)
    swaths, bands = _swaths(inner, width, theta, polygon.buffer(-width / 2.0))
    if combines > len(swaths):
        raise CoverageError(
            f"combines={combines} is more than the {len(swaths)} swath(s) of {field.source}"
        )
    lands = _split_lands(swaths, combines)
    turn_region = polygon.buffer(-width / 2.0).difference(inner.buffer(-width / 2.0))
    region = prep(turn_region.buffer(_EPS))
    in_field = prep(polygon.buffer(-width / 2.0 + _EPS))
    owner = _ring_owners(rings, levels, around, swaths, lands)
    if pattern == "casing":
        routes = _casing_routes(
            rings,
            levels,
            around,
            owner,
            (swaths, bands, theta),
            combines,
            width,
            radius,
            region,
            in_field,
        )
        lands = [sorted(s.index for s in r.segments if s.kind == "swath") for r in routes]
    else:
        routes = [
            _route(
                i,
                rings,
                levels,
                around,
                owner,
                (swaths, bands, theta),
                lands[i],
                width,
                radius,
                region,
                in_field,
            )
            for i in range(combines)
        ]
    return HarvestPlan(
        field=field,
        swath_width=width,
        turn_radius=radius,
        angle=theta,
        pattern=pattern,
        headland_passes=headland_passes,
        headlands=tuple(rings),
        headland_level=tuple(levels),
        headland_owner=tuple(owner),
        headland_hole=tuple(around),
        swaths=tuple(swaths),
        lands=tuple(tuple(land) for land in lands),
        routes=tuple(routes),
        inner=inner,
        turn_region=turn_region,
    )


def _room_inside(polygon: Polygon, passes: int, width: float) -> bool:
    """Whether ``passes`` headland passes of ``width`` [m] leave room for a swath."""
    inner = polygon.buffer(-passes * width)
    return not inner.is_empty and inner.area >= width * width


def _closed(region, radius: float):
    """Closing by ``radius``: no concave corner of the result is tighter than it."""
    return region.buffer(radius, quad_segs=ARC_SEGMENTS).buffer(-radius, quad_segs=ARC_SEGMENTS)


def _headland_rings(polygon: Polygon, width: float, radius: float, passes: int):
    """Closed ring centre lines, their pass numbers and the hole each one surrounds (-1:
    the outer edge); outer rings run clockwise, hole rings counter-clockwise.

    Ring k bounds the field eroded by (k + 1/2) widths, opened and closed by the turning
    radius: no corner is tighter than it, and each ring hugs the corners as closely as its
    radius allows (neighbouring rings are not concentric there: a thin sliver of crop is
    left between them at sharp corners)."""
    holes = [Polygon(ring) for ring in polygon.interiors]
    # Centre lines stay half a swath off every hole, and no farther than that outside the
    # field: at a notch sharper than a turn the header may overhang the edge.
    inside = polygon.buffer(width / 2.0).difference(
        shapely.unary_union([h.buffer(width / 2.0) for h in holes])
    )
    rings, levels, around = [], [], []
    for level in range(passes):
        eroded = polygon.buffer(-(level + 0.5) * width, quad_segs=ARC_SEGMENTS)
        opened = eroded.buffer(-radius, quad_segs=ARC_SEGMENTS).buffer(
            radius, quad_segs=ARC_SEGMENTS
        )
        region = _closed(opened, radius).intersection(inside)
        for part in getattr(region, "geoms", [region]):
            if part.is_empty or part.geom_type != "Polygon":
                continue
            rings.append(_oriented(LineString(part.exterior.coords), clockwise=True))
            levels.append(level)
            around.append(-1)
            for interior in part.interiors:
                ring = LineString(interior.coords)
                rings.append(_oriented(ring, clockwise=False))
                levels.append(level)
                ringed = Polygon(interior)
                around.append(min(range(len(holes)), key=lambda h: holes[h].distance(ringed)))
    return rings, levels, around


def _oriented(ring: LineString, clockwise: bool) -> LineString:
    ccw = shapely.LinearRing(ring.coords).is_ccw
    return LineString(ring.coords[::-1]) if ccw == clockwise else ring


def _swath_angle(polygon: Polygon, inner, width: float, angle) -> float:
    if angle == "longest_edge":
        xy = np.asarray(polygon.exterior.coords)
        edges = np.diff(xy, axis=0)
        k = int(np.argmax(np.hypot(*edges.T)))
        return math.atan2(edges[k, 1], edges[k, 0]) % math.pi
    if angle == "min_turns":
        candidates = np.arange(0.0, math.pi, _ANGLE_STEP)
        counts = [len(_swaths(inner, width, a)[0]) for a in candidates]
        return float(candidates[int(np.argmin(counts))])
    if isinstance(angle, bool) or not isinstance(angle, int | float) or not math.isfinite(angle):
        raise CoverageError(f"angle must be radians, 'longest_edge' or 'min_turns', got {angle!r}")
    return float(angle) % math.pi


def _swaths(inner, width: float, theta: float, drivable=None) -> tuple[list[LineString], list[int]]:
    """Swath centre lines across ``inner`` at ``theta``, ordered by band then along it.

    With ``drivable`` (where the header stays in the field), each swath is lengthened until
    its whole header strip has left the crop of its band (at an edge met obliquely, the
    centre line reaches the edge before the strip's far side does), but no farther than
    ``drivable`` allows."""
    rotated = affinity.rotate(inner, -theta, origin=(0, 0), use_radians=True)
    drive = (
        None
        if drivable is None
        else affinity.rotate(drivable, -theta, origin=(0, 0), use_radians=True)
    )
    minx, miny, maxx, maxy = rotated.bounds
    n = max(1, math.ceil((maxy - miny) / width - 1e-9))
    offsets = miny + width / 2.0 + width * np.arange(n)
    offsets[-1] = min(offsets[-1], maxy - width / 2.0) if n > 1 else (miny + maxy) / 2.0
    swaths, bands = [], []
    for band, y in enumerate(offsets):
        cut = LineString([(minx - 1.0, y), (maxx + 1.0, y)]).intersection(rotated)
        pieces = getattr(cut, "geoms", [cut])
        pieces = [p for p in pieces if p.geom_type == "LineString" and p.length >= MIN_SWATH_LENGTH]
        strip = None
        if drive is not None:
            strip = shapely.box(minx - 1.0, y - width / 2.0, maxx + 1.0, y + width / 2.0)
            strip = strip.intersection(rotated)
        for piece in sorted(pieces, key=lambda p: p.bounds[0]):
            x0, _, x1, _ = piece.bounds
            if strip is not None:
                x0, x1 = _lengthened(piece, strip, drive, y)
            swaths.append(
                affinity.rotate(
                    LineString([(x0, y), (x1, y)]), theta, origin=(0, 0), use_radians=True
                )
            )
            bands.append(band)
    return swaths, bands


def _lengthened(piece: LineString, strip, drive, y: float) -> tuple[float, float]:
    """x-range of ``piece`` grown to the crop of its band ``strip`` it lies in, within the
    part of the line at ``y`` inside ``drive``."""
    x0, _, x1, _ = piece.bounds
    mid = piece.interpolate(0.5, normalized=True)
    crop = [g for g in getattr(strip, "geoms", [strip]) if g.distance(mid) < 1e-6]
    if crop:
        x0 = min(x0, min(g.bounds[0] for g in crop))
        x1 = max(x1, max(g.bounds[2] for g in crop))
    line = LineString([(x0, y), (x1, y)]).intersection(drive)
    for part in getattr(line, "geoms", [line]):
        if part.geom_type == "LineString" and part.distance(mid) < 1e-6:
            return part.bounds[0], part.bounds[2]
    return piece.bounds[0], piece.bounds[2]


def _split_lands(swaths: list[LineString], combines: int) -> list[list[int]]:
    """Contiguous runs of swath indices with about equal total length, none empty."""
    lengths = np.array([s.length for s in swaths])
    cumulative = np.cumsum(lengths) - lengths / 2.0
    cuts = [0]
    for i in range(1, combines):
        k = int(np.searchsorted(cumulative, lengths.sum() * i / combines))
        cuts.append(min(max(k, cuts[-1] + 1), len(swaths) - (combines - i)))
    cuts.append(len(swaths))
    return [list(range(a, b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def _end_pose(xy: np.ndarray) -> tuple[float, float, float]:
    (x0, y0), (x1, y1) = xy[-2], xy[-1]
    return (float(x1), float(y1), math.atan2(y1 - y0, x1 - x0))


def _start_pose(xy: np.ndarray) -> tuple[float, float, float]:
    (x0, y0), (x1, y1) = xy[0], xy[1]
    return (float(x0), float(y0), math.atan2(y1 - y0, x1 - x0))


def _ring_from(ring: LineString, s0: float) -> np.ndarray:
    """The closed ring's vertices, starting and ending at arc length ``s0`` [m]."""
    s0 %= ring.length
    head = ops.substring(ring, s0, ring.length)
    tail = ops.substring(ring, 0.0, s0)
    parts = [np.asarray(g.coords) for g in (head, tail) if g.geom_type == "LineString"]
    xy = np.vstack(parts)
    keep = np.r_[True, np.hypot(*np.diff(xy, axis=0).T) > 1e-9]
    return xy[keep]


def _turn(start, goal, radius: float, region=None) -> tuple[np.ndarray | None, float]:
    """Shortest Dubins path polyline (N, 2) from ``start`` to ``goal`` that stays in
    ``region`` (a :class:`_Ground`; any path if None), and its length; (None, inf) if none does."""
    for path in dubins_paths(start, goal, radius):
        xy = path.sample(SAMPLE_STEP)[:, :2]
        if region is None or region.allows(LineString(xy)):
            return xy, path.length
    return None, math.inf


def _ring_owners(rings, levels, around, swaths, lands) -> list[int]:
    """Combine of each ring: outer rings in turn by pass number, the rings round a hole to
    the combine whose land comes nearest to the hole."""
    combines = len(lands)
    owner = []
    for k, ring in enumerate(rings):
        if around[k] < 0:
            owner.append(levels[k] % combines)
        else:
            hole = Polygon(ring)
            owner.append(
                min(range(combines), key=lambda i: min(swaths[j].distance(hole) for j in lands[i]))
            )
    return owner


def _drive_rings(segments, pose, todo, rings, radius, field_ground, either_way=False, start=None):
    """Append the rings ``todo`` (in order) to ``segments`` from ``pose``; each is joined
    3-8 radii ahead of the nearest point by the shortest lane change (S-bend) that keeps the
    header in the field and off the holes (``field_ground``), in the ring's direction or,
    with ``either_way``, the other way round if that is shorter. Without a ``pose`` the
    first ring starts at its point nearest ``start`` (a Point; None: the ring's own start).
    Returns the final pose and the last ring's polyline (it ends where it started)."""
    xy = None
    for k in todo:
        if pose is None:
            xy = _ring_from(rings[k], 0.0 if start is None else rings[k].project(start))
        else:
            ways = [rings[k], LineString(rings[k].coords[::-1])] if either_way else [rings[k]]
            best = None
            for way in ways:
                nearest = way.project(Point(pose[:2]))
                for m in range(3, 9):
                    ring_xy = _ring_from(way, nearest + m * radius)
                    turn, length = _turn(pose, _start_pose(ring_xy), radius, field_ground)
                    if turn is not None:
                        if best is None or length < best[0]:
                            best = (length, ring_xy, turn, None)
                        break
            if best is None:
                ring_xy = _ring_from(rings[k], rings[k].project(Point(pose[:2])) + 3.0 * radius)
                best = (0.0, ring_xy, _turn(pose, _start_pose(ring_xy), radius)[0], False)
            _, xy, turn, on_ground = best
            segments.append(RouteSegment("turn", turn, on_ground=on_ground))
        segments.append(RouteSegment("headland", xy, k))
        pose = _end_pose(xy)
    return pose, xy


class _Ground:
    """Where a combine may turn: the headland region plus the swaths it has harvested."""

    def __init__(self, region, width: float) -> None:
        self.region, self.width = region, width
        self.strips: list[Polygon] = []
        self._union = None

    def add(self, line: LineString) -> None:
        self.strips.append(_strip(line, self.width).buffer(_EPS))
        self._union = None

    def allows(self, path: LineString) -> bool:
        if self.region.covers(path):
            return True
        if not self.strips:
            return False
        if self._union is None:
            self._union = prep(_union(self.strips))
        rest = path.difference(self.region.context)
        return rest.is_empty or self._union.covers(rest)


def _oriented_swaths(k: int, swaths):
    """The swath's polyline both ways: along the swath direction (sign +1), against it."""
    xy = np.asarray(swaths[k].coords)
    return [xy, xy[::-1]]


def _sign(k: int, xy: np.ndarray, swaths) -> int:
    """+1 if the polyline ``xy`` runs along swath k's direction, else -1."""
    return 1 if np.allclose(xy[0], swaths[k].coords[0]) else -1


def _options(pose, remaining, swaths, radius):
    """(Dubins length, swath, oriented polyline) of every remaining swath, shortest first."""
    options = []
    for k in remaining:
        for forward in _oriented_swaths(k, swaths):
            options.append((dubins_paths(pose, _start_pose(forward), radius)[0].length, k, forward))
    return sorted(options, key=lambda o: o[0])


def _ring_exits(ring_xy: np.ndarray, remaining, swaths, radius):
    """(cost, swath, oriented polyline, ring run-on [m]) for leaving a just-driven ring
    towards a swath: drive on along the ring to a point 1-6 radii before the one nearest
    the swath start, then turn in; cost = run-on + Dubins length. Cheapest first."""
    ring = LineString(ring_xy)
    options = []
    for k in remaining:
        for forward in _oriented_swaths(k, swaths):
            start = _start_pose(forward)
            nearest = ring.project(Point(start[:2]))
            for m in range(1, 7):
                run = (nearest - m * radius) % ring.length
                pose = _pose_on(ring, run)
                length = dubins_paths(pose, start, radius)[0].length
                options.append((run + length, k, forward, run))
    return sorted(options, key=lambda o: o[0])


def _pose_on(line: LineString, s: float) -> tuple[float, float, float]:
    a = line.interpolate(max(s - 0.5, 0.0))
    b = line.interpolate(min(s + 0.5, line.length))
    here = line.interpolate(s)
    return (here.x, here.y, math.atan2(b.y - a.y, b.x - a.x))


def _next_swath(segments, pose, ring_xy, candidates, swaths, radius, ground, rings, ready=None):
    """Append the turn to the next swath (one of ``candidates``, either way round) and the
    swath itself; returns the swath and the new pose, or None (nothing appended) if
    ``ready`` is given and no swath it accepts can be reached on the ground.

    ``ready(k, sign, turn_m)``: whether swath k, driven along its direction (sign +1) or
    against it (-1) after a turn of ``turn_m`` [m], may be harvested then. From a ring
    (``ring_xy`` not None) the combine may drive on along it first. The first option whose
    turn ``ground`` allows (and ``ready`` accepts) wins; else the combine drives round on a
    headland ring (:func:`_via_headland`); if that fails too (and without ``ready``), the
    shortest turn is taken (it shows in :attr:`HarvestPlan.turns_off_ground`)."""
    if ring_xy is not None:
        options = _ring_exits(ring_xy, candidates, swaths, radius)
    else:
        options = [(c, k, f, 0.0) for c, k, f in _options(pose, candidates, swaths, radius)]
    if ready is not None:  # an option's cost is the shortest its turn can be
        options = [o for o in options if ready(o[1], _sign(o[1], o[2], swaths), o[0])]
    chosen = None
    for _, k, forward, run in options[:MAX_TURN_TRIES]:
        start = _ring_pose(ring_xy, run) if run > 0 else pose
        turn, length = _turn(start, _start_pose(forward), radius, ground)
        if turn is not None and (
            ready is None or ready(k, _sign(k, forward, swaths), run + length)
        ):
            chosen = (k, forward, run, turn, True)
            break
    if chosen is not None:
        k, forward, run, turn, on_ground = chosen
        if run > 0:
            on = ops.substring(LineString(ring_xy), 0.0, run)
            turn = np.vstack([np.asarray(on.coords), turn[1:]])
    else:
        via = _via_headland(pose, options, rings, radius, ground)
        if via is not None and ready is not None:
            k, forward, turn = via
            if not ready(k, _sign(k, forward, swaths), LineString(turn).length):
                via = None
        if via is not None:
            k, forward, turn = via
            on_ground = True
        elif ready is not None:
            return None
        else:
            _, k, forward, run = options[0]
            start = _ring_pose(ring_xy, run) if run > 0 else pose
            turn, on_ground = _turn(start, _start_pose(forward), radius)[0], False
    segments += [
        RouteSegment("turn", turn, on_ground=on_ground),
        RouteSegment("swath", forward, k),
    ]
    ground.add(swaths[k])
    return k, _end_pose(forward)


def _cells(land, swaths, bands, theta) -> list[list[int]]:
    """The land's swaths grouped into boustrophedon cells: runs of consecutive bands in
    which each band has one swath overlapping (along the swath direction) the previous
    band's one and no other; a split or merge (a hole, a bay) starts new cells."""
    direction = np.array([math.cos(theta), math.sin(theta)])
    span = {k: np.sort(np.asarray(swaths[k].coords) @ direction) for k in land}

    def overlap(a: int, b: int) -> bool:
        return span[a][0] < span[b][1] and span[b][0] < span[a][1]

    cells: list[list[int]] = []
    open_cells: list[list[int]] = []
    previous_band = None
    for band in sorted({bands[k] for k in land}):
        row = [k for k in land if bands[k] == band]
        if previous_band is None or band != previous_band + 1:
            open_cells = []
        grown = []
        for k in row:
            touching = [c for c in open_cells if overlap(c[-1], k)]
            if len(touching) == 1 and sum(overlap(touching[0][-1], j) for j in row) == 1:
                touching[0].append(k)
                grown.append(touching[0])
            else:
                cells.append([k])
                grown.append(cells[-1])
        open_cells, previous_band = grown, band
    return cells


def _skip_order(cell: list[int]) -> list[int]:
    """Every other swath out, the ones between on the way back: 0, 2, 4, ..., 5, 3, 1, so
    that consecutive swaths are two widths apart and each turn is a plain U-turn."""
    return cell[0::2] + cell[1::2][::-1]


def _via_headland(pose, options, rings, radius, ground, tries: int = 12):
    """(swath, oriented polyline, path) that reaches one of the first ``tries`` swath
    ``options`` by turning onto a headland ring (either way round), driving along it and
    turning off it into the swath, both turns allowed by ``ground``; the shortest, or None."""
    best = None
    for ring in rings:
        for way in (ring, LineString(ring.coords[::-1])):
            entry = way.project(Point(pose[:2]))
            entries = []
            for m in (1, 2, 3, 4):
                s_in = (entry + m * radius) % way.length
                turn, length = _turn(pose, _pose_on(way, s_in), radius, ground)
                if turn is not None:
                    entries.append((s_in, turn, length))
            for _, k, forward, _ in options[:tries]:
                start = _start_pose(forward)
                target = way.project(Point(start[:2]))
                for m in (1, 2, 3, 4, 6):
                    s_out = (target - m * radius) % way.length
                    runs = [
                        (length + (s_out - s_in) % way.length, s_in, turn)
                        for s_in, turn, length in entries
                    ]
                    if not runs:
                        break
                    total, s_in, turn_in = min(runs, key=lambda r: r[0])
                    if best is not None and total >= best[0]:
                        continue
                    turn_out, length_out = _turn(_pose_on(way, s_out), start, radius, ground)
                    if turn_out is None or (best is not None and total + length_out >= best[0]):
                        continue
                    run = (s_out - s_in) % way.length
                    on = ops.substring(LineString(_ring_from(way, s_in)), 0.0, run)
                    path = np.vstack([turn_in, np.asarray(on.coords)[1:], turn_out[1:]])
                    best = (total + length_out, k, forward, path)
    return None if best is None else best[1:]


def _ring_pose(ring_xy, run):
    return _pose_on(LineString(ring_xy), run)


def _route(
    index: int,
    rings: list[LineString],
    levels: list[int],
    around: list[int],
    owner: list[int],
    swath_set: tuple[list[LineString], list[int], float],
    land: list[int],
    width: float,
    radius: float,
    region,
    field_region,
) -> CombineRoute:
    """Combine ``index`` (``"skip"`` pattern): its outer rings (see :func:`_open_field`),
    then its land's swaths cell by cell, each next cell the one with the shortest turn on
    the headlands or its harvested swaths. The rings round a hole are harvested (outermost
    first) when the combine first comes within 1.5 swath widths of them, so that it never
    crosses standing crop to reach them."""
    swaths, bands, theta = swath_set
    opened = _open_field(index, rings, levels, around, owner, width, region, field_region, radius)
    segments, pose, ring_xy, holes, headland, ground, in_field = opened
    cells = _cells(land, swaths, bands, theta)
    order = _skip_order
    queue: list[int] = []
    if pose is None:
        first = _oriented_swaths(cells[0][0], swaths)[0]
        segments.append(RouteSegment("swath", first, cells[0][0]))
        ground.add(swaths[cells[0][0]])
        queue = order(cells.pop(0))[1:]
        pose = _end_pose(first)
    while cells or queue or holes:
        here = Point(pose[:2])
        near = [h for h, ks in holes.items() if rings[ks[0]].distance(here) <= 1.5 * width]
        if near or not (cells or queue):
            h = near[0] if near else next(iter(holes))
            pose, ring_xy = _drive_rings(
                segments, pose, holes.pop(h), rings, radius, in_field, either_way=True
            )
            continue
        if queue:
            candidates = [queue.pop(0)]
        else:
            candidates = [k for cell in cells for k in {cell[0], cell[-1]}]
        k, pose = _next_swath(segments, pose, ring_xy, candidates, swaths, radius, ground, headland)
        ring_xy = None
        if not queue and any(k in cell for cell in cells):
            cell = next(c for c in cells if k in c)
            cells.remove(cell)
            queue = order(cell if cell[0] == k else cell[::-1])[1:]
    return CombineRoute(index, tuple(segments), width)


def _open_field(index, rings, levels, around, owner, width, region, field_region, radius):
    """Combine ``index``'s outer rings (outermost first, the first one from its point nearest
    the start of the fleet's outermost ring, so that the combines open the field in echelon).
    Returns its segments, pose and last ring polyline after them (None, None without rings),
    its hole rings to come ({hole: rings, outermost first}), the innermost outer rings (where
    it may drive round to a swath), where it may turn onto a swath (:class:`_Ground`) and
    where onto a ring."""
    segments: list[RouteSegment] = []
    outer = sorted(
        (k for k in range(len(rings)) if owner[k] == index and around[k] < 0),
        key=lambda k: levels[k],
    )
    holes: dict[int, list[int]] = {}
    for k in sorted(range(len(rings)), key=lambda k: -levels[k]):
        if owner[k] == index and around[k] >= 0:
            holes.setdefault(around[k], []).append(k)
    top = max((levels[k] for k in range(len(rings)) if around[k] < 0), default=0)
    headland = [rings[k] for k in range(len(rings)) if around[k] < 0 and levels[k] == top]
    ground = _Ground(region, width)
    in_field = _Ground(field_region, width)
    outermost = min(
        (k for k in range(len(rings)) if around[k] < 0), key=lambda k: levels[k], default=None
    )
    start = None if outermost is None else Point(rings[outermost].coords[0])
    pose, ring_xy = _drive_rings(segments, None, outer, rings, radius, in_field, start=start)
    return segments, pose, ring_xy, holes, headland, ground, in_field


def _gap(ring: LineString, here: Point | None) -> float:
    """Distance [m] from ``here`` to a ring (0 if nowhere yet)."""
    return 0.0 if here is None else ring.distance(here)


def _auger_sides(swaths, bands, theta, rings, width):
    """What lies on the combine's left (auger) side of each swath driven either way (+1:
    along the swath direction, the next band on the left; -1: against it, the previous
    band): {(swath, sign): (the swaths of that band overlapping it along the swath
    direction, the rings running along it)}. A ring runs along a swath where the line a
    swath width to its left, its ends trimmed by 1.5 widths, comes within 0.75 widths."""
    direction = np.array([math.cos(theta), math.sin(theta)])
    span = [np.sort(np.asarray(line.coords) @ direction) for line in swaths]
    by_band: dict[int, list[int]] = {}
    for k, band in enumerate(bands):
        by_band.setdefault(band, []).append(k)
    sides = {}
    for k, band in enumerate(bands):
        for sign in (1, -1):
            beside = [
                j
                for j in by_band.get(band + sign, [])
                if span[j][0] < span[k][1] and span[k][0] < span[j][1]
            ]
            left = swaths[k].offset_curve(sign * width)
            if left.length > 3.0 * width:
                left = ops.substring(left, 1.5 * width, left.length - 1.5 * width)
            along = [r for r, ring in enumerate(rings) if ring.distance(left) < 0.75 * width]
            sides[k, sign] = (beside, along)
    return sides


@dataclass
class _Combine:
    """A combine while :func:`_casing_routes` plans: its route so far, where it is, its hole
    rings to come, the swaths it may turn over (``ground``; ``turns_over``: the other
    combines' among them), and its clock (the length of its route so far [m], turns counted
    ``TURN_SLOWDOWN`` times)."""

    index: int
    segments: list
    pose: tuple | None
    ring_xy: np.ndarray | None
    holes: dict
    headland: list
    ground: _Ground
    in_field: _Ground
    clock: float = 0.0
    counted: int = 0
    turns_over: set = field(default_factory=set)

    def advance(self, ring_done: dict) -> float:
        """Move the clock over the segments appended since the last call, noting in
        ``ring_done`` the clock at the end of each ring; returns the clock at the start of
        the last segment."""
        start = self.clock
        for seg in self.segments[self.counted :]:
            start = self.clock
            self.clock += seg.length * (TURN_SLOWDOWN if seg.kind == "turn" else 1.0)
            if seg.kind == "headland":
                ring_done[seg.index] = self.clock
        self.counted = len(self.segments)
        return start


def _casing_routes(
    rings, levels, around, owner, swath_set, combines, width, radius, region, field_region
) -> list[CombineRoute]:
    """Routes of combines sharing the field so that the auger (left) side of every swath
    faces harvested ground or the field edge when the combine drives it.

    The combines open the field (:func:`_open_field`); then, with each combine's clock the
    length of its route so far (see :class:`_Combine`), the one with the earliest clock
    takes the next swath: of the swaths whose auger side is ready, the one with the shortest
    turn (:func:`_next_swath`). A side is ready when every ring along it is done and every
    swath beside it is done, or is being cut the same way at least ``LEAD_M`` ahead of where
    this one starts. Worked alone this circles the field from its edges inwards (casing);
    combines together work it in echelon, each beside the swath the one before it cut. A
    combine with no ready swath harvests its hole rings first, else takes the nearest swath
    (an opening pass between standing crop: only where the holes and the pass count leave no
    other)."""
    swaths, bands, theta = swath_set
    sides = _auger_sides(swaths, bands, theta, rings, width)
    fleet = []
    ring_done: dict[int, float] = {}
    for i in range(combines):
        opened = _open_field(i, rings, levels, around, owner, width, region, field_region, radius)
        fleet.append(_Combine(i, *opened))
        fleet[-1].advance(ring_done)
    cut: dict[int, tuple[float, float, int]] = {}  # swath: (start, end clock [m], sign)
    remaining = set(range(len(swaths)))

    def ready(k: int, sign: int, clock: float, lead: float = LEAD_M) -> bool:
        """Whether swath k driven ``sign`` from ``clock`` has its auger side harvested."""
        beside, along = sides[k, sign]
        if any(ring_done.get(r, math.inf) > clock for r in along):
            return False
        xy = np.asarray(swaths[k].coords)
        start = Point(xy[0] if sign > 0 else xy[-1])
        for j in beside:
            if j not in cut:
                return False
            begun, ended, way = cut[j]
            if ended + lead <= clock:
                continue
            line = swaths[j] if way > 0 else LineString(swaths[j].coords[::-1])
            if way != sign or begun + line.project(start) + lead > clock:
                return False
        return True

    def circle_hole(c, hole) -> None:
        """Combine ``c`` drives the rings round ``hole`` (the nearer way) next."""
        c.pose, c.ring_xy = _drive_rings(
            c.segments, c.pose, c.holes.pop(hole), rings, radius, c.in_field, either_way=True
        )
        c.advance(ring_done)

    while remaining or any(c.holes for c in fleet):
        c = min((c for c in fleet if remaining or c.holes), key=lambda c: (c.clock, c.index))
        here = None if c.pose is None else Point(c.pose[:2])
        near = [h for h, ks in c.holes.items() if _gap(rings[ks[0]], here) <= 1.5 * width]
        if c.holes and (near or not remaining):
            circle_hole(c, (near or list(c.holes))[0])
            continue
        for j, (_, ended, _) in cut.items():
            if j not in c.turns_over and ended + LEAD_M <= c.clock:
                c.ground.add(swaths[j])  # it may turn over what the others harvested
                c.turns_over.add(j)
        picked = None
        for lead in (LEAD_M, 0.0, None):  # None: nothing is ready, an opening pass
            if lead is None and c.holes:
                break  # its hole rings first: they may make a swath ready
            if c.pose is None:  # no rings: it starts on a swath, no turn
                picked = next(
                    (
                        (k, xy)
                        for k in sorted(remaining)
                        for xy in _oriented_swaths(k, swaths)
                        if lead is None or ready(k, _sign(k, xy, swaths), c.clock, lead)
                    ),
                    None,
                )
                if picked is not None:
                    c.segments.append(RouteSegment("swath", picked[1], picked[0]))
                    c.ground.add(swaths[picked[0]])
                    c.pose = _end_pose(picked[1])
            else:
                at = c.clock

                def accept(k, sign, turn_m, lead=lead, at=at):
                    return ready(k, sign, at + TURN_SLOWDOWN * turn_m, lead)

                picked = _next_swath(
                    c.segments,
                    c.pose,
                    c.ring_xy,
                    sorted(remaining),
                    swaths,
                    radius,
                    c.ground,
                    c.headland,
                    None if lead is None else accept,
                )
            if picked is not None:
                break
        if picked is None:
            circle_hole(c, next(iter(c.holes)))
            continue
        k, c.pose = picked[0], _end_pose(c.segments[-1].xy)
        c.ring_xy = None
        c.turns_over.add(k)
        begun = c.advance(ring_done)
        cut[k] = (begun, c.clock, _sign(k, c.segments[-1].xy, swaths))
        remaining.discard(k)
    return [CombineRoute(c.index, tuple(c.segments), width) for c in fleet]
