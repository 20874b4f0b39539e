"""Cart routes: on allowed ground only, within the turning radius and the hitch limit."""

import math

import numpy as np
import pytest
from shapely.geometry import Point

from graincart.field.boundaries import default_field
from graincart.field.coverage import plan_harvest
from graincart.planners.routes import (
    RouteError,
    _rig_hitch_angle,
    allowed_ground,
    cart_clearance,
    cart_turn_radius,
    check_route,
    grid_graph,
    plan_route,
)
from graincart.vehicles import full_scale


@pytest.fixture(scope="module")
def scene():
    """The default field once the rings round its edge are harvested (not yet those round
    the pond), with a 10 m strip along the edge."""
    field = default_field()
    plan = plan_harvest(field, 2)
    progress = []
    for route in plan.routes:
        rings = [
            k
            for k, seg in enumerate(route.segments)
            if seg.kind == "headland" and plan.headland_hole[seg.index] == -1
        ]
        progress.append(route.starts[rings[-1] + 1] if rings else 0.0)
    allowed = allowed_ground(plan.harvested(progress), field.polygon, edge_width=10.0)
    return field, plan, allowed


def independent_check(route, allowed, vehicles):
    """Re-check a route without the planner's helpers: bodies inside, curvature, hitch."""
    for xy, half in (
        (route.poses[:, :2], vehicles.tractor.body_width / 2),
        (route.cart_axle(vehicles), vehicles.cart.body_width / 2),
    ):
        inner = allowed.buffer(-half + 1e-3)
        assert all(inner.covers(Point(p)) for p in xy[::4])
    chord = np.hypot(*np.diff(route.poses[:, :2], axis=0).T)
    turn = np.abs(np.diff(np.unwrap(route.poses[:, 2])))
    keep = chord > 1e-6
    radius = chord[keep] / np.maximum(2 * np.sin(turn[keep] / 2), 1e-12)
    assert radius.min() >= route.radius * (1 - 1e-3)
    assert np.abs(route.hitch_angles(vehicles)).max() <= vehicles.max_hitch


def test_turn_radius_puts_the_steady_hitch_angle_at_its_margin():
    for mount in ("kingpin", "off_axle"):
        vehicles = full_scale(mount=mount)
        radius = cart_turn_radius(vehicles)
        assert _rig_hitch_angle(vehicles, radius) == pytest.approx(
            0.85 * vehicles.max_hitch, abs=1e-6
        )
    # Kingpin: the cart axle is l behind the tractor axle, sin(beta) = l / R.
    vehicles = full_scale()
    radius = cart_turn_radius(vehicles)
    assert radius == pytest.approx(vehicles.cart.hitch_length / math.sin(0.85 * math.pi / 3))
    assert cart_clearance(vehicles, radius) > cart_clearance(vehicles)


def test_route_from_the_truck_to_the_headland_stays_on_harvested_ground(scene):
    field, plan, allowed = scene
    vehicles = full_scale()
    truck = field.edge_point((300.0, -12.0))
    start = np.array([*truck, math.pi])
    # The far side of the field, on the innermost headland ring.
    ring = max(plan.headlands, key=lambda r: r.length)
    far = ring.interpolate(0.6, normalized=True)
    ahead = ring.interpolate(0.6 * ring.length + 1.0)
    goal = np.array([far.x, far.y, math.atan2(ahead.y - far.y, ahead.x - far.x)])
    route = plan_route(start, goal, allowed, vehicles)
    assert check_route(route, allowed, vehicles, route.radius) == []
    independent_check(route, allowed, vehicles)
    assert np.allclose(route.poses[0], start) and np.allclose(route.poses[-1, :2], goal[:2])
    assert route.length >= np.hypot(*(goal[:2] - start[:2]))
    # Never over the standing crop inside the headlands.
    crop = field.polygon.difference(plan.harvested([0.0, 0.0]).union(allowed))
    assert route.line.intersection(crop).length == pytest.approx(0.0, abs=1e-6)
    traj = route.trajectory(5.0)
    assert traj.duration == pytest.approx(route.length / 5.0, rel=1e-3)


def test_every_route_found_between_random_headland_poses_passes_the_checks(scene):
    _, _, allowed = scene
    vehicles = full_scale()
    rng = np.random.default_rng(2)
    free = allowed.buffer(-cart_clearance(vehicles))
    minx, miny, maxx, maxy = free.bounds
    poses = []
    while len(poses) < 24:
        q = rng.uniform([minx, miny], [maxx, maxy])
        if free.contains(Point(q)):
            poses.append(np.array([*q, rng.uniform(-math.pi, math.pi)]))
    found = 0
    for a, b in zip(poses[::2], poses[1::2], strict=True):
        try:
            route = plan_route(a, b, allowed, vehicles)
        except RouteError as err:
            assert "\n" not in str(err)
            continue
        found += 1
        independent_check(route, allowed, vehicles)
    assert found >= 8


def test_blocked_ends_give_one_line_errors(scene):
    field, plan, allowed = scene
    vehicles = full_scale()
    truck = field.edge_point((300.0, -12.0))
    in_crop = np.array([300.0, 150.0, 0.0])
    with pytest.raises(RouteError, match="goal .* is not on allowed ground"):
        plan_route(np.array([*truck, 0.0]), in_crop, allowed, vehicles)
    pond_ring = next(r for r, h in zip(plan.headlands, plan.headland_hole, strict=True) if h == 0)
    # Round the pond the rings are harvested but cut off from the edge by standing crop.
    p = pond_ring.interpolate(0.0)
    q = pond_ring.interpolate(1.0)
    goal = np.array([p.x, p.y, math.atan2(q.y - p.y, q.x - p.x)])
    with pytest.raises(RouteError, match="cannot be reached|not on allowed ground"):
        plan_route(np.array([*truck, 0.0]), goal, allowed, vehicles)
    with pytest.raises(RouteError, match="start must be"):
        plan_route("here", goal, allowed, vehicles)


def test_grid_graph_gives_8_connected_shortest_paths_over_free_cells():
    import heapq

    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(3)
    free = rng.random((12, 17)) > 0.3
    free[0, 0] = True
    cell = 0.5
    dist = dijkstra(grid_graph(free, cell), directed=False, indices=0)
    # an independent Dijkstra on the cells themselves
    best = {(0, 0): 0.0}
    heap = [(0.0, (0, 0))]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if d > best[(i, j)]:
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                k = (i + di, j + dj)
                if (di or dj) and 0 <= k[0] < 12 and 0 <= k[1] < 17 and free[k] and free[i, j]:
                    nd = d + math.hypot(di, dj) * cell
                    if nd < best.get(k, math.inf) - 1e-12:
                        best[k] = nd
                        heapq.heappush(heap, (nd, k))
    expected = np.full(free.size, np.inf)
    for (i, j), d in best.items():
        expected[i * 17 + j] = d
    assert np.allclose(dist, expected)
    assert np.isfinite(dist).sum() > 20  # the random grid does connect a good part


def test_grid_graph_joins_exactly_the_8_connected_components():
    """CartRoutes skips the search where ndimage.label says start and goal lie apart."""
    from scipy import ndimage
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(0)
    for _ in range(100):
        free = rng.random((30, 40)) < rng.uniform(0.4, 0.8)
        labels, _ = ndimage.label(free, structure=np.ones((3, 3), bool))
        a, b = rng.choice(np.flatnonzero(free.ravel()), 2, replace=False)
        reached = np.isfinite(dijkstra(grid_graph(free, 1.0), directed=False, indices=a)[b])
        assert reached == (labels.ravel()[a] == labels.ravel()[b])
