"""Routes for a tractor and grain cart over allowed ground (harvested area, headlands, edge).

:func:`plan_route` finds a forward path from a start pose to a goal pose that

* keeps the tractor and the cart (its axle path simulated from the hitch kinematics) half
  their widths inside ``allowed``, a shapely polygon the caller builds (e.g. with
  :func:`allowed_ground`: harvested area and a strip along the field edge, never standing
  crop or holes), and
* turns no tighter than :func:`cart_turn_radius`: the tractor's steering limit and the
  radius at which the steady-state hitch angle reaches its limit (with a margin).

Method: the shortest polyline through a visibility graph of the allowed region eroded by
the clearance and a margin (Dijkstra, scipy.sparse.csgraph), then Dubins paths between its
waypoints (heading at a waypoint: the mean of its legs, else the one leg or the other),
each the shortest of the six words that stays inside; a leg with none is split at its
midpoint (up to ``MAX_SPLITS`` times).
The result is checked sample by sample (:func:`check_route`: both bodies on the allowed
ground, curvature, hitch angle) and a failure raises :class:`RouteError` naming where the
route is blocked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Point
from shapely.prepared import prep

from graincart.field.dubins import dubins_paths
from graincart.field.trajectory import Trajectory
from graincart.vehicles import VehicleSet

STEP = 0.5
"""Spacing of route samples [m]."""
HITCH_MARGIN = 0.85
"""Steady-state hitch angle allowed in turns, as a share of the hitch limit."""
MAX_SPLITS = 4
"""Times a waypoint leg may be halved to fit its Dubins path inside the allowed ground."""
SIMPLIFY = 1.0
"""Tolerance [m] of the region outline whose vertices are the graph nodes."""
_EPS = 1e-6


class RouteError(ValueError):
    """No route: the message says which end or which place blocks it."""


def _rig_hitch_angle(vehicles: VehicleSet, radius: float) -> float:
    """Steady-state |hitch angle| [rad] with the tractor's rear axle on a circle ``radius``."""
    b, length = vehicles.hitch_offset, vehicles.cart.hitch_length
    hitch_radius = math.hypot(radius, b)
    if hitch_radius <= length:
        return math.pi
    return math.asin(length / hitch_radius) + math.atan2(b, radius)


def cart_turn_radius(vehicles: VehicleSet, hitch_margin: float = HITCH_MARGIN) -> float:
    """Tightest turn radius [m] of the tractor's rear axle for routes: the larger of the
    steering limit (car model: wheelbase / tan(max_steer)) and the radius whose steady
    hitch angle is ``hitch_margin`` times the hitch limit."""
    limit = hitch_margin * vehicles.max_hitch
    lo, hi = 1e-3, 1e3
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rig_hitch_angle(vehicles, mid) > limit else (lo, mid)
    steer = 0.0
    if vehicles.tractor_model == "car":
        steer = vehicles.tractor.wheelbase / math.tan(vehicles.tractor.max_steer)
    return max(hi, steer)


def cart_clearance(vehicles: VehicleSet, radius: float | None = None) -> float:
    """Distance [m] the tractor's path keeps from the edge of the allowed ground: half the
    widest body, plus, with ``radius``, how far the cart axle runs inside the tractor's
    path on that radius (its off-tracking)."""
    half = max(vehicles.tractor.body_width, vehicles.cart.body_width) / 2.0
    if radius is None:
        return half
    hitch_radius = math.hypot(radius, vehicles.hitch_offset)
    inside = radius - math.sqrt(max(hitch_radius**2 - vehicles.cart.hitch_length**2, 0.0))
    return half + max(inside, 0.0)


@dataclass(frozen=True, eq=False)
class CartRoute:
    """A forward route of the tractor's rear-axle midpoint.

    Attributes:
        poses: (N, 3) samples (x [m], y [m], heading [rad]) every ~``STEP`` m.
        radius: the turning radius it was planned with [m].
    """

    poses: np.ndarray
    radius: float

    @cached_property
    def arc(self) -> np.ndarray:
        """Arc length [m] at each sample."""
        return np.r_[0.0, np.cumsum(np.hypot(*np.diff(self.poses[:, :2], axis=0).T))]

    @property
    def length(self) -> float:
        """Total length [m]."""
        return float(self.arc[-1])

    @property
    def line(self) -> LineString:
        return LineString(self.poses[:, :2])

    def curvature(self) -> np.ndarray:
        """Signed curvature [1/m] between samples: an arc turning by dtheta spans the chord
        2 sin(dtheta / 2) / kappa."""
        chord = np.hypot(*np.diff(self.poses[:, :2], axis=0).T)
        turn = np.diff(np.unwrap(self.poses[:, 2]))
        return 2.0 * np.sin(turn / 2.0) / np.maximum(chord, _EPS)

    def hitch_angles(self, vehicles: VehicleSet) -> np.ndarray:
        """Hitch angle [rad] along the route, the cart starting straight behind: the cart
        heading psi follows d psi / ds = (dh/ds . n(psi)) / l with h the hitch point."""
        b, length = vehicles.hitch_offset, vehicles.cart.hitch_length
        x, y, theta = self.poses.T
        hx, hy = x - b * np.cos(theta), y - b * np.sin(theta)
        psi = np.empty(len(x))
        psi[0] = theta[0]
        for i in range(1, len(x)):
            dx, dy = hx[i] - hx[i - 1], hy[i] - hy[i - 1]
            psi[i] = psi[i - 1] + (-dx * math.sin(psi[i - 1]) + dy * math.cos(psi[i - 1])) / length
        return np.angle(np.exp(1j * (theta - psi)))

    def cart_axle(self, vehicles: VehicleSet) -> np.ndarray:
        """(N, 2) positions [m] of the cart axle midpoint along the route (see
        :meth:`hitch_angles`)."""
        b, length = vehicles.hitch_offset, vehicles.cart.hitch_length
        x, y, theta = self.poses.T
        psi = theta - self.hitch_angles(vehicles)
        hx, hy = x - b * np.cos(theta), y - b * np.sin(theta)
        return np.column_stack([hx - length * np.cos(psi), hy - length * np.sin(psi)])

    def trajectory(self, speed: float, name: str = "cart route") -> Trajectory:
        """The route driven at a constant ``speed`` [m/s] from t = 0."""
        if not (isinstance(speed, int | float) and math.isfinite(speed) and speed > 0):
            raise RouteError(f"speed must be a positive number [m/s], got {speed!r}")
        keep = np.r_[True, np.diff(self.arc) > _EPS]
        return Trajectory.from_samples(self.arc[keep] / speed, self.poses[keep, :2], name=name)


def check_route(route: CartRoute, allowed, vehicles: VehicleSet, radius: float) -> list[str]:
    """Every way ``route`` breaks a limit, empty if none: the tractor (half its width) or
    the cart axle (half the cart's width) off ``allowed``, a curvature above 1 /
    ``radius``, or a hitch angle beyond the vehicles' limit."""
    problems = []
    checks = (
        ("tractor", route.poses[:, :2], vehicles.tractor.body_width / 2.0),
        ("cart", route.cart_axle(vehicles), vehicles.cart.body_width / 2.0),
    )
    for name, xy, half in checks:
        region = prep(allowed.buffer(-half + 1e-3))
        outside = [p for p in xy if not region.covers(Point(p))]
        if outside:
            x, y = outside[0]
            problems.append(
                f"{len(outside)} {name} samples off the allowed ground, first at "
                f"({x:.1f}, {y:.1f}) m"
            )
    kappa = np.abs(route.curvature())
    if kappa.size and kappa.max() > (1.0 + 1e-3) / radius:
        i = int(np.argmax(kappa))
        x, y = route.poses[i, :2]
        problems.append(
            f"curvature {kappa[i]:.3f} 1/m above 1/{radius:.2f} m at ({x:.1f}, {y:.1f}) m"
        )
    beta = np.abs(route.hitch_angles(vehicles))
    if beta.max() > vehicles.max_hitch:
        i = int(np.argmax(beta))
        x, y = route.poses[i, :2]
        problems.append(
            f"hitch angle {np.degrees(beta[i]):.1f} deg beyond "
            f"{np.degrees(vehicles.max_hitch):.1f} deg at ({x:.1f}, {y:.1f}) m"
        )
    return problems


def plan_route(
    start,
    goal,
    allowed,
    vehicles: VehicleSet,
    *,
    radius: float | None = None,
) -> CartRoute:
    """A forward route from ``start`` to ``goal`` (x, y, heading) [m, m, rad] over
    ``allowed`` turning no tighter than ``radius`` (default :func:`cart_turn_radius`).

    The tractor's path is planned half the widest body inside ``allowed``; if the cart's
    off-tracking then takes it off the allowed ground, it is planned again with the
    off-tracking added to that clearance. Every sample of the result passes
    :func:`check_route`.

    Raises:
        RouteError: an end off the allowed ground, or no route fits (names the place).
    """
    radius = cart_turn_radius(vehicles) if radius is None else float(radius)
    start, goal = _pose("start", start), _pose("goal", goal)
    route = _plan(start, goal, allowed, radius, cart_clearance(vehicles))
    problems = check_route(route, allowed, vehicles, radius)
    if not problems:
        return route
    try:
        route = _plan(start, goal, allowed, radius, cart_clearance(vehicles, radius))
    except RouteError as err:
        raise RouteError(f"route check failed: {problems[0]}; with off-tracking: {err}") from err
    later = check_route(route, allowed, vehicles, radius)
    if later:
        raise RouteError(f"route check failed: {later[0]}")
    return route


def _plan(start, goal, allowed, radius: float, clearance: float) -> CartRoute:
    """The tractor's rear-axle route ``clearance`` inside ``allowed`` (see
    :func:`plan_route`)."""
    free = allowed.buffer(-clearance)
    for name, pose in (("start", start), ("goal", goal)):
        if not free.covers(Point(pose[:2])):
            raise RouteError(
                f"{name} ({pose[0]:.1f}, {pose[1]:.1f}) m is not on allowed ground with "
                f"{clearance:.1f} m clearance (standing crop, a hole or outside the field)"
            )
    region = prep(free.buffer(1e-3))
    # Approach and leave along the end headings, so the waypoints leave room to turn.
    lead_in, lead_out = _lead(start, radius, region, 1.0), _lead(goal, radius, region, -1.0)
    waypoints = _shortest_polyline(lead_in[:2], lead_out[:2], free, radius)
    points = [start[:2], *waypoints, goal[:2]]
    points = [p for k, p in enumerate(points) if k == 0 or np.hypot(*(p - points[k - 1])) > 1e-3]
    pieces, pose = [], start
    for k in range(1, len(points)):
        if k == len(points) - 1:
            headings = [goal[2]]
        else:
            a, b = points[k] - points[k - 1], points[k + 1] - points[k]
            into, out = math.atan2(a[1], a[0]), math.atan2(b[1], b[0])
            headings = [into + 0.5 * math.remainder(out - into, 2 * math.pi), into, out]
        piece = None
        for heading in headings:
            target = np.array([*points[k], heading])
            piece = _fit(pose, target, radius, region, MAX_SPLITS)
            if piece is not None:
                break
        if piece is None:
            raise RouteError(
                f"no route within the turning radius {radius:.1f} m between ({pose[0]:.1f}, "
                f"{pose[1]:.1f}) and ({points[k][0]:.1f}, {points[k][1]:.1f}) m on the allowed "
                "ground"
            )
        pieces.append(piece if not pieces else piece[1:])
        pose = piece[-1]
    return CartRoute(np.vstack(pieces), radius)


def _pose(name: str, value) -> np.ndarray:
    try:
        pose = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError) as err:
        raise RouteError(f"{name} must be (x, y, heading), got {value!r}") from err
    if not np.all(np.isfinite(pose)):
        raise RouteError(f"{name} {tuple(pose)} is not finite")
    return pose


def _lead(pose: np.ndarray, radius: float, region, sign: float) -> np.ndarray:
    """The point 2 radii ahead of (sign +1) or behind (-1) ``pose`` if the straight to it is
    allowed, else ``pose``."""
    direction = np.array([math.cos(pose[2]), math.sin(pose[2])])
    point = pose[:2] + sign * 2.0 * radius * direction
    if region.covers(LineString([pose[:2], point])):
        return np.array([*point, pose[2]])
    return pose


def _shortest_polyline(a: np.ndarray, b: np.ndarray, free, radius: float) -> list[np.ndarray]:
    """Waypoints from ``a`` to ``b`` (ends included): shortest path in a visibility graph
    whose nodes are the vertices of ``free`` eroded by half a radius."""
    inner = free.buffer(-0.5 * radius).simplify(SIMPLIFY)
    visible = prep(free.buffer(1e-3))
    nodes = [a, b]
    for part in getattr(inner, "geoms", [inner]):
        if part.is_empty or part.geom_type != "Polygon":
            continue
        for ring in (part.exterior, *part.interiors):
            nodes += list(np.asarray(ring.coords)[:-1])
    nodes = np.array(nodes)
    n = len(nodes)
    rows, cols, weights = [], [], []
    for i in range(n):
        for j in range(i + 1, n):
            segment = LineString([nodes[i], nodes[j]])
            if visible.covers(segment):
                rows.append(i)
                cols.append(j)
                weights.append(max(segment.length, _EPS))
    graph = csr_array((weights, (rows, cols)), shape=(n, n))
    dist, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not math.isfinite(dist[1]):
        raise RouteError(
            f"no route: ({b[0]:.1f}, {b[1]:.1f}) m cannot be reached from ({a[0]:.1f}, "
            f"{a[1]:.1f}) m over allowed ground (it is cut off by standing crop or holes)"
        )
    path, k = [], 1
    while k != 0:
        path.append(nodes[k])
        k = pred[k]
    path.append(nodes[0])
    return path[::-1]


def _fit(a: np.ndarray, b: np.ndarray, radius: float, region, splits: int) -> np.ndarray | None:
    """Samples of the shortest Dubins path from pose ``a`` to ``b`` inside ``region``; if
    none fits, the leg is halved (heading along the chord) up to ``splits`` times."""
    for path in dubins_paths(a, b, radius):
        poses = path.sample(STEP)
        if region.covers(LineString(poses[:, :2])):
            return poses
    if splits <= 0:
        return None
    mid_xy = 0.5 * (a[:2] + b[:2])
    chord = b[:2] - a[:2]
    if np.hypot(*chord) < radius:
        return None
    mid = np.array([*mid_xy, math.atan2(chord[1], chord[0])])
    first = _fit(a, mid, radius, region, splits - 1)
    second = _fit(mid, b, radius, region, splits - 1) if first is not None else None
    if first is None or second is None:
        return None
    return np.vstack([first, second[1:]])


def allowed_ground(harvested, field_polygon, edge_width: float = 0.0):
    """Ground a cart may drive on: ``harvested`` (a shapely area [m]), plus a strip
    ``edge_width`` [m] wide along the outside of the field's outer edge, minus the holes."""
    ground = harvested
    if edge_width > 0:
        outer = shapely.Polygon(field_polygon.exterior)
        ground = ground.union(outer.buffer(edge_width).difference(outer))
    # Close the hairline cracks where areas only touch (the strip meets the harvest).
    ground = ground.buffer(0.01).buffer(-0.01)
    holes = [shapely.Polygon(r) for r in field_polygon.interiors]
    return ground.difference(shapely.unary_union(holes)) if holes else ground


_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))
"""Half of the 8-neighbourhood (dy, dx): each undirected grid edge once."""


def grid_graph(free: np.ndarray, cell_m: float) -> csr_array:
    """The 8-connected graph of the ``free`` cells of a (ny, nx) bool grid: node ``i * nx +
    j`` is cell (i, j); edges (each once, for an undirected search) join free neighbours,
    weighted by their centre distance [m] (``cell_m`` or ``sqrt(2) cell_m``). Built for the
    free cells only, nothing kept between calls: memory is a few times the grid's cells."""
    free = np.asarray(free, bool)
    ny, nx = free.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, weights = [], [], []
    for dy, dx in _NEIGHBOURS:
        a = (slice(0, ny - dy), slice(max(0, -dx), nx - max(0, dx)))
        b = (slice(dy, ny), slice(max(0, dx), nx - max(0, -dx)))
        ok = free[a] & free[b]
        rows.append(idx[a][ok])
        cols.append(idx[b][ok])
        weights.append(np.full(rows[-1].size, math.hypot(dx, dy) * cell_m))
    return csr_array(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(ny * nx, ny * nx),
    )
