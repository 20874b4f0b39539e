"""Harvest plans: coverage of the field, turning radius, lands, progress and bad inputs."""

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon
from test_boundaries import FIELDS, REAL, real

from graincart.field.boundaries import Field, default_field, load_field
from graincart.field.coverage import CoverageError, plan_harvest
from graincart.field.maps import save_plan_map

RADIUS = 8.0


def min_radius(xy: np.ndarray, spacing: float = 2.0) -> float:
    """Smallest circumradius of point triples ``spacing`` [m] apart along a polyline."""
    line = LineString(xy)
    n = int(line.length // spacing)
    if n < 3:
        return math.inf
    pts = np.array([line.interpolate(k * spacing).coords[0] for k in range(n + 1)])
    a, b, c = pts[:-2], pts[1:-1], pts[2:]
    ab, bc, ca = (np.hypot(*(q - p).T) for p, q in ((a, b), (b, c), (c, a)))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore"):
        return float(np.min(ab * bc * ca / (2.0 * cross)))


def check_plan(plan):
    field = plan.field
    assert plan.coverage_fraction >= 0.98
    assert plan.turns_off_ground == []
    # Every swath lies in the field and off every hole, its header strip too (to 5 cm).
    clear = field.polygon.buffer(0.05)
    for swath in plan.swaths:
        assert clear.covers(swath.buffer(plan.swath_width / 2.0, cap_style="flat"))
    # Lands split the swaths: every swath in exactly one land, every land driven once.
    assert sorted(k for land in plan.lands for k in land) == list(range(len(plan.swaths)))
    for route, land in zip(plan.routes, plan.lands, strict=True):
        driven = [seg.index for seg in route.segments if seg.kind == "swath"]
        assert sorted(driven) == sorted(land)
        # Consecutive segments join up: the route is one continuous path.
        for prev, nxt in zip(route.segments[:-1], route.segments[1:], strict=True):
            assert np.hypot(*(prev.xy[-1] - nxt.xy[0])) < 1e-6
        # No turn or headland pass is tighter than the turning radius (1 %: the arcs are
        # polygons of 5.6 degree steps, sampled every 2 m).
        for seg in route.segments:
            if seg.kind != "swath":
                assert min_radius(seg.xy) >= 0.99 * RADIUS, (route.combine, seg.kind)
    # Headland centre lines stay in the field (to 1 m at notches sharper than a turn).
    for ring in plan.headlands:
        assert field.outer.buffer(1.0).covers(ring)
    # Each ring is harvested by one combine exactly once.
    rings = sorted(seg.index for r in plan.routes for seg in r.segments if seg.kind == "headland")
    assert rings == list(range(len(plan.headlands)))


@pytest.mark.shared_data
@pytest.mark.parametrize("name", REAL)
def test_real_fields_are_covered_with_feasible_turns(name, tmp_path):
    plan = plan_harvest(load_field(real(name)), 2)
    check_plan(plan)
    path = save_plan_map(plan, tmp_path / "plan.png")
    assert path.stat().st_size > 10_000


@pytest.mark.parametrize("combines", [1, 3])
def test_default_field_with_its_pond(combines):
    plan = plan_harvest(default_field(), combines)
    check_plan(plan)
    pond = plan.field.holes[0]
    # Headland rings go round the pond, and no vehicle path enters it.
    around = [
        ring for ring, hole in zip(plan.headlands, plan.headland_hole, strict=True) if hole == 0
    ]
    assert len(around) == plan.headland_passes
    assert all(Polygon(ring).contains(pond) for ring in around)
    for route in plan.routes:
        for seg in route.segments:
            assert seg.line.distance(pond) >= plan.swath_width / 2.0 - 0.05


def test_harvested_area_grows_to_the_covered_area():
    plan = plan_harvest(default_field(), 2)
    route = plan.routes[0]
    s = np.linspace(0.0, route.length, 9)
    areas = [route.harvested(v).area for v in s]
    assert areas[0] == 0.0 and np.all(np.diff(areas) >= -1e-6)
    # Half-way along a swath, half of its strip is harvested (its ends overlap headlands).
    k = next(i for i, seg in enumerate(route.segments) if seg.kind == "swath")
    seg = route.segments[k]
    mid = route.starts[k] + seg.length / 2.0
    inside = Point(seg.line.interpolate(seg.length / 4.0).coords[0])
    ahead = Point(seg.line.interpolate(seg.length * 3.0 / 4.0).coords[0])
    assert route.harvested(mid).contains(inside) and not route.harvested(mid).contains(ahead)
    total = plan.harvested([r.length for r in plan.routes])
    assert total.area == pytest.approx(plan.covered.area, rel=1e-4)


def test_timing_and_trajectory_follow_the_route():
    plan = plan_harvest(default_field(), 1)
    route = plan.routes[0]
    durations = route.durations(2.0, turn_speed=1.0)
    turns = sum(seg.length for seg in route.segments if seg.kind == "turn")
    assert durations.sum() == pytest.approx((route.length - turns) / 2.0 + turns / 1.0)
    first = route.segments[0]
    stretch = type(route)(0, (first,), route.swath_width)
    traj = stretch.trajectory(2.0)
    assert traj.duration == pytest.approx(first.length / 2.0, rel=1e-6)
    t = np.linspace(traj.t_start, traj.t_end, 50)
    s = stretch.arc_at_time(t, 2.0)
    expected = np.array([stretch.pose(v)[:2] for v in s])
    assert np.max(np.hypot(*(traj.position(t) - expected).T)) < 0.5


def test_min_turns_angle_needs_no_more_swaths_than_the_longest_edge():
    field = default_field()
    assert len(plan_harvest(field, 1, angle="min_turns").swaths) <= len(
        plan_harvest(field, 1).swaths
    )
    across = plan_harvest(field, 1, angle=math.pi / 2)
    assert abs(math.cos(across.angle)) < 1e-9 and across.coverage_fraction >= 0.98


def test_bad_inputs_give_one_line_errors():
    field = default_field()
    narrow = Field(Polygon([(0, 0), (400, 0), (400, 70), (0, 70)]), source="narrow")
    with pytest.raises(CoverageError, match=r"combines=9 is more than the \d swath\(s\)"):
        plan_harvest(narrow, 9, angle=0.0)
    with pytest.raises(CoverageError, match="combines must be an integer"):
        plan_harvest(field, 0)
    with pytest.raises(CoverageError, match="turn_radius must be a positive"):
        plan_harvest(field, 1, turn_radius=-1.0)
    with pytest.raises(CoverageError, match="angle must be radians"):
        plan_harvest(field, 1, angle="diagonal")
    tiny = Field(Polygon([(0, 0), (15, 0), (15, 15), (0, 15)]), source="tiny")
    with pytest.raises(CoverageError, match="too small for one 9.14 m headland"):
        plan_harvest(tiny, 1)
    slim = Field(Polygon([(0, 0), (400, 0), (400, 50), (0, 50)]), source="slim")
    with pytest.raises(CoverageError, match="no room for swaths"):
        plan_harvest(slim, 1)


def test_fields_folder_is_where_the_real_files_are():
    if not FIELDS.is_dir():
        pytest.skip(f"../shared/data not found: {FIELDS}")
    assert sorted(p.name for p in FIELDS.glob("*.zip")) == sorted(
        n for n in REAL if n.endswith(".zip")
    )


def auger_side_harvested(plan, offset=6.6):
    """Share of swath length whose ground ``offset`` m to the left of the combine (the
    full-scale spout) is harvested, or outside the field, when the combine drives there."""
    route = plan.routes[0]
    field = plan.field.polygon
    done = total = 0.0
    for k, seg in enumerate(route.segments):
        if seg.kind != "swath":
            continue
        left = seg.line.offset_curve(offset)
        ground = route.harvested(route.starts[k]).buffer(0.01)
        total += left.length
        done += left.intersection(ground).length + left.difference(field).length
    return done / total


def test_casing_keeps_the_auger_side_over_harvested_ground():
    # Without the pond one cell: casing has harvested ground left of every swath; skip
    # only on the way back (about half).
    field = Field(default_field().outer, source="default field without its pond")
    casing = plan_harvest(field, 1, pattern="casing")
    skip = plan_harvest(field, 1)
    check_plan(casing)
    assert casing.pattern == "casing"
    assert auger_side_harvested(casing) >= 0.99
    assert auger_side_harvested(skip) < 0.6
    # With the pond, the swaths that face it before its rings are cut (or the next cell)
    # have crop on the auger side.
    assert auger_side_harvested(plan_harvest(default_field(), 1, pattern="casing")) > 0.85
    with pytest.raises(CoverageError, match="pattern='spiral'"):
        plan_harvest(field, 1, pattern="spiral")


@pytest.mark.parametrize("name", ["default", *REAL])
def test_combines_open_the_field_in_echelon(name):
    # Each combine's first ring starts beside the last one's start, a ring further in: the
    # inner one then trails the outer one with the harvested ring on its auger side.
    field = default_field() if name == "default" else load_field(real(name))
    plan = plan_harvest(field, 3, pattern="casing")
    starts = [np.asarray(route.segments[0].xy[0]) for route in plan.routes]
    assert all(route.segments[0].kind == "headland" for route in plan.routes)
    for i in (1, 2):
        gap = float(np.hypot(*(starts[i] - starts[i - 1])))
        assert gap < 2.5 * plan.swath_width, (i, gap)


def auger_side_ready(plan, offset=6.6, step=10.0, speed=1.92, turn_speed=1.5):
    """Per combine, for each of its swaths in driving order: the share of the points
    ``offset`` m to the combine's left (the full-scale spout), every ``step`` m along the
    swath, that are harvested (inside a header strip cut earlier) or outside the field when
    the combine passes, every combine driving its route from t = 0 at ``speed`` [m/s]
    (``turn_speed`` on turns), as the fleet world does."""
    cuts, passes = [], []  # (strip, line, start time); (combine, points, times)
    for route in plan.routes:
        starts = np.r_[0.0, np.cumsum(route.durations(speed, turn_speed))]
        for seg, strip, t0 in zip(route.segments, route.strips, starts, strict=False):
            if strip is None:
                continue
            cuts.append((strip, seg.line, t0))
            if seg.kind == "swath":
                s = np.arange(0.5 * step, seg.length, step)
                left = seg.line.offset_curve(offset)
                pts = np.array(
                    [left.interpolate(v / seg.length, normalized=True).coords[0] for v in s]
                )
                passes.append((route.combine, pts, t0 + s / speed))
    pts = np.vstack([p for _, p, _ in passes])
    cut_at = np.full(len(pts), np.inf)
    for strip, line, t0 in cuts:
        inside = shapely.contains_xy(strip, pts[:, 0], pts[:, 1])
        if inside.any():
            along = line.project(shapely.points(pts[inside]))
            cut_at[inside] = np.minimum(cut_at[inside], t0 + along / speed)
    outside = ~shapely.contains_xy(plan.field.polygon, pts[:, 0], pts[:, 1])
    ready = outside | (cut_at < np.concatenate([t for _, _, t in passes]))
    shares = {route.combine: [] for route in plan.routes}
    k = 0
    for combine, p, _ in passes:
        shares[combine].append(float(ready[k : k + len(p)].mean()))
        k += len(p)
    return shares


CONSTRUCTED = {
    "box": Polygon([(0, 0), (420, 0), (420, 300), (0, 300)]),
    "L": Polygon([(0, 0), (520, 0), (520, 650), (260, 650), (260, 210), (0, 210)]),
    "oblique": Polygon([(0, 0), (460, 30), (400, 380), (30, 330)]),
}


@pytest.mark.parametrize("combines", [1, 2, 3])
@pytest.mark.parametrize("name", sorted(CONSTRUCTED))
def test_casing_lands_start_and_run_beside_harvested_ground(name, combines):
    # Carts reach a combine only over harvested ground, beside its auger (left): every
    # combine's first swath after the headland rings, and every swath after it, must have
    # harvested ground (or the field edge) on its left when the combine gets there. (The
    # earlier plan split the swaths into contiguous lands: a land began on the line
    # between two lands, standing crop on both sides, and its combine stood full for good.)
    plan = plan_harvest(Field(CONSTRUCTED[name], source=name), combines, pattern="casing")
    check_plan(plan)  # the whole field, every swath by one combine exactly once
    assert plan.headland_passes % combines == 0  # every combine opens with as many rings
    shares = auger_side_ready(plan)
    for combine, share in shares.items():
        assert share, f"combine {combine} has no swath"
        assert share[0] >= 0.95, (combine, share[0])
        assert min(share) >= 0.9, (combine, int(np.argmin(share)), min(share))


@pytest.mark.shared_data
@pytest.mark.parametrize("name", [n for n in REAL if n.endswith(".zip")])
def test_casing_on_the_montana_fields_keeps_every_auger_side_harvested(name):
    plan = plan_harvest(load_field(real(name)), 2, pattern="casing")
    assert plan.coverage_fraction >= 0.98
    assert sorted(k for land in plan.lands for k in land) == list(range(len(plan.swaths)))
    for combine, share in auger_side_ready(plan).items():
        assert share[0] >= 0.95 and min(share) >= 0.9, (combine, min(share))
