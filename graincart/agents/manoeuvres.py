"""The planner baseline's manoeuvres for the unload-cycle tasks (``graincart.envs.cycle``):
flat reference trajectories for the tractor, tracked by Samson's law like the formation's.

* **Route** (approach, depart): a forward route over harvested ground within the turning
  radius and hitch limit (:func:`graincart.planners.routes.plan_route`), timed by a speed
  profile (:func:`timed_route`): accelerate from the start speed, at most ``CRUISE_M_S`` and
  ``sqrt(LATERAL_ACCEL_M_S2 / curvature)`` in turns, braking to the end speed.
* **Merge** (approach): from wherever the route left the tractor, a flat output: the
  formation slot's reference point shifted back by the remaining gap and out to the left,
  both closing with a smoothstep (the lateral offset sooner), heading and speed from that
  point's path (:class:`Merge`). The slot moves with the combine (and stands while it waits
  with a full tank).
* **Peel** (depart): a route from the tractor's pose to ``PEEL_AHEAD_M`` ahead and
  ``PEEL_OUT_M`` left (the harvested side), braking to a stop there while the combine drives
  on.
* **Front-to-back** (even-fill): the slot's reference shifted along the combine's heading so
  that the spout meets the task's aim point instead of the bin centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from graincart.envs.cycle.ground import FULL_SCALE_HEADER_M
from graincart.field.dubins import dubins_path, dubins_paths
from graincart.planners.routes import (
    STEP,
    CartRoute,
    RouteError,
    cart_turn_radius,
    check_route,
    plan_route,
)
from graincart.planners.tracking import SamsonGains, VehicleReference

CRUISE_M_S = 6.0
"""Top speed on routes [m/s] (full-scale tractor: 8 m/s)."""
ACCEL_M_S2 = 0.8
"""Speed change along routes [m/s^2] (the tractor can 1.5)."""
LATERAL_ACCEL_M_S2 = 1.2
"""Lateral acceleration allowed in a route's turns [m/s^2]."""
MERGE_BACK_M = 25.0
"""The approach route ends this far behind the formation slot [m] ..."""
MERGE_OUT_M = 6.0
"""... and this far left of it (clear of the standing crop and the combine) [m]; where no
route reaches that goal, ``MERGE_OUT_RETRIES`` times as far."""
MERGE_OUT_RETRIES = (1.0, 1.5, 2.0)
MERGE_CLOSE_M_S = 1.5
"""Mean closing speed of the merge [m/s]; at least ``MERGE_MIN_S`` seconds."""
MERGE_MIN_S = 8.0
DOCK_SHORT_M = 2.0
"""A dock aims this far short of the slot [m]: the spout still lands in the bin (2.5 m either
side), and an overshoot of up to 4.5 m does too."""
DOCK_CRUISE_M_S = 4.0
"""Top speed of a dock [m/s] (full-scale)."""
MERGE_OUT_SHARE = 0.7
"""Share of the merge over which the lateral offset closes."""
FLAT_DT_S = 0.2
"""Time step of the merge reference's finite differences [s]."""
PEEL_AHEAD_M = 20.0
"""The peel route ends this far ahead of the tractor [m] ..."""
PEEL_OUT_M = 18.0
"""... and this far to its left [m]."""
MANOEUVRE_GAINS = SamsonGains(k1=0.5, k2=0.1, k3=0.8)
"""Samson gains on routes and merges: metres of error there, not the formation's
centimetres, so a softer cross-track gain (the formation keeps the paper's 0.5)."""
COMBINE_KEEPOUT_M = 5.0
"""Routes stay this far from the combine's outline at planning time [m]."""


def smoothstep(s: float) -> tuple[float, float]:
    """(3 s^2 - 2 s^3, its derivative) for s clipped to [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s)


def timed_route(route: CartRoute, t0: float, v0: float, v_end: float, cruise: float):
    """The route as a :class:`VehicleReference` from time ``t0`` [s]: speed from ``v0`` to
    ``v_end`` [m/s] within ``ACCEL_M_S2``, at most ``cruise`` and the turn limit."""
    s = route.arc
    kappa = np.abs(route.curvature())  # per interval; a sample takes its sharper side
    kappa = np.maximum(np.r_[kappa[:1], kappa], np.r_[kappa, kappa[-1:]])
    v = np.minimum(cruise, np.sqrt(LATERAL_ACCEL_M_S2 / np.maximum(kappa, 1e-9)))
    v[0] = min(v[0], max(v0, 0.0))
    v[-1] = min(v[-1], v_end)
    ds = np.diff(s)
    for i in range(1, len(v)):  # accelerate
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2.0 * ACCEL_M_S2 * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):  # brake
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * ACCEL_M_S2 * ds[i]))
    mean = np.maximum(0.5 * (v[1:] + v[:-1]), 0.05)
    t = t0 + np.r_[0.0, np.cumsum(ds / mean)]
    theta = np.unwrap(route.poses[:, 2])
    omega = np.gradient(theta, t)
    return VehicleReference.from_arrays(t, route.poses[:, 0], route.poses[:, 1], theta, v, omega)


def shifted(ref, back: float, out: float):
    """A reference pose (x, y, theta) moved ``back`` [m] behind along its heading and ``out``
    [m] to its left."""
    x, y, th = ref
    c, s = math.cos(th), math.sin(th)
    return x - back * c - out * s, y - back * s + out * c, th


def offsets(pose, ref) -> tuple[float, float]:
    """(back, out) [m] of ``pose`` from the reference pose ``ref`` (:func:`shifted`)."""
    dx, dy = pose[0] - ref[0], pose[1] - ref[1]
    c, s = math.cos(ref[2]), math.sin(ref[2])
    return -(dx * c + dy * s), -dx * s + dy * c


@dataclass
class Merge:
    """The merge from ``(back, out)`` off the slot at time ``t0`` [s] over ``seconds``."""

    t0: float
    back: float
    out: float
    seconds: float

    @classmethod
    def start(cls, t0: float, pose, slot_ref, scale: float) -> Merge:
        back, out = offsets(pose, slot_ref)
        seconds = max(MERGE_MIN_S * math.sqrt(scale), math.hypot(back, out) / MERGE_CLOSE_M_S)
        return cls(t0, back, out, seconds)

    def point(self, t: float, slot_pose) -> tuple[float, float]:
        """The merge's reference point at time ``t`` for the slot's pose then: the lateral
        offset closes over the first ``MERGE_OUT_SHARE`` of the merge, the gap behind over
        all of it, so the tractor ends straight behind and then on the slot."""
        s = (t - self.t0) / self.seconds
        out, _ = smoothstep(s / MERGE_OUT_SHARE)
        back, _ = smoothstep(s)
        x, y, _ = shifted(slot_pose, self.back * (1.0 - back), self.out * (1.0 - out))
        return x, y

    def reference(self, t: float, slot_at):
        """(pose, v_ref, w_ref) at time ``t``; ``slot_at(dt)`` is the slot's pose ``dt``
        seconds from now. A flat output: heading, speed and yaw rate from the point's
        path (central differences over ``FLAT_DT_S``), the slot's heading where it stands."""
        h = FLAT_DT_S
        p = [self.point(t + k * h, slot_at(k * h)) for k in (-1, 0, 1)]
        slot = slot_at(0.0)

        def heading(a, b):
            dx, dy = b[0] - a[0], b[1] - a[1]
            return math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-3 * h else slot[2]

        th0, th1 = heading(p[0], p[1]), heading(p[1], p[2])
        v = math.hypot(p[2][0] - p[0][0], p[2][1] - p[0][1]) / (2.0 * h)
        w = math.remainder(th1 - th0, 2.0 * math.pi) / h
        return (p[1][0], p[1][1], heading(p[0], p[2])), v, w

    def done(self, t: float) -> bool:
        return t >= self.t0 + self.seconds


def dock_reference(
    t0: float, pose, v0: float, slot_pose, vehicles, cruise: float
) -> VehicleReference | None:
    """From ``pose`` at speed ``v0`` to a stop at ``slot_pose`` (the slot where the combine
    will wait with a full tank) less ``DOCK_SHORT_M``: the shortest Dubins path at up to
    ``cruise`` [m/s], braking to rest at its end; None
    when that path turns round (too little room ahead: merge instead)."""
    radius = cart_turn_radius(vehicles)
    short = DOCK_SHORT_M * vehicles.combine.header_width / FULL_SCALE_HEADER_M
    goal = shifted(slot_pose, short, 0.0)
    route = CartRoute(dubins_path(pose, goal, radius).sample(STEP), radius)
    if np.abs(np.diff(np.unwrap(route.poses[:, 2]))).sum() > 0.5 * math.pi:
        return None
    return timed_route(route, t0, v0, 0.0, cruise)


def keep_clear(allowed, vehicles, combine_pose, margin: float):
    """``allowed`` ground less the combine's outline at ``combine_pose`` grown by ``margin``."""
    x, y, th = combine_pose
    c, s = math.cos(th), math.sin(th)
    outline = vehicles.combine.outline()
    corners = [(x + c * a - s * b, y + s * a + c * b) for k in outline for a, b in outline[k]]
    return allowed.difference(shapely.MultiPoint(corners).convex_hull.buffer(margin))


def without_loops(route: CartRoute) -> CartRoute:
    """``route`` with its full circles cut out: a Dubins piece that must stay inside the
    allowed ground may turn round once or twice on the spot; where the route comes back to
    the same pose (within 0.3 m, the nearest of 0.5 m samples, and 0.05 rad) the loop
    between is dropped."""
    poses = route.poses
    i = 0
    while i < len(poses):
        d = np.hypot(*(poses[i + 1 :, :2] - poses[i, :2]).T)
        turn = np.abs(np.unwrap(poses[i:, 2])[1:] - poses[i, 2])
        same = np.flatnonzero(
            (d < 0.3) & (turn > math.pi) & (np.abs(np.remainder(turn + 0.05, 2 * math.pi)) < 0.1)
        )
        if same.size:
            poses = np.vstack([poses[: i + 1], poses[i + 2 + same[-1] :]])
        i += 1
    return CartRoute(poses, route.radius)


def direct_or_planned(start, goal, allowed, vehicles) -> CartRoute:
    """The shortest Dubins path from ``start`` to ``goal`` that passes
    :func:`~graincart.planners.routes.check_route` on ``allowed``, else
    :func:`~graincart.planners.routes.plan_route`'s route (loops cut out)."""
    radius = cart_turn_radius(vehicles)
    for path in dubins_paths(start, goal, radius):
        route = CartRoute(path.sample(STEP), radius)
        if not check_route(route, allowed, vehicles, radius):
            return route
    return without_loops(plan_route(start, goal, allowed, vehicles))


def approach_route(task, tractor_pose, slot_reference, scale: float) -> CartRoute:
    """The route from the staged ``tractor_pose`` to the merge start ``MERGE_BACK_M`` behind
    and ``MERGE_OUT_M`` left of the slot where the combine will be on arrival, or where it
    will stop with a full tank if that is sooner (three fixed-point rounds of arrival time
    and route length); ``slot_reference(tau)`` is the slot's tractor pose at track time
    ``tau``."""
    s = task.state
    allowed = keep_clear(
        task.allowed_ground(),
        task.vehicles,
        (s.combine_x, s.combine_y, s.combine_theta),
        COMBINE_KEEPOUT_M * scale,
    )
    cruise = CRUISE_M_S * math.sqrt(scale)
    failure = None
    for widen in MERGE_OUT_RETRIES:  # a goal further out where a waypoint leg is too tight
        back, out, t = MERGE_BACK_M * scale, MERGE_OUT_M * widen * scale, 0.0
        try:
            for _ in range(3):
                goal = shifted(slot_reference(min(s.tau + t, task.full_tank_tau())), back, out)
                route = direct_or_planned(tractor_pose, goal, allowed, task.vehicles)
                t = float(timed_route(route, 0.0, 0.0, s.combine_speed, cruise).t[-1])
            return route
        except RouteError as err:
            failure = failure or err
    raise failure


def peel_route(task, tractor_pose, scale: float) -> CartRoute:
    """The route from ``tractor_pose`` to ``PEEL_AHEAD_M`` ahead, ``PEEL_OUT_M`` left, over
    the harvested ground now (the tractor's own spot beside the header counts as allowed:
    the route turns away from the crop)."""
    start = shapely.Point(tractor_pose[:2]).buffer(max(task.vehicles.cart.body_width, 3.0))
    allowed = shapely.union(task.allowed_ground(), start)  # it starts beside the header
    goal = shifted(tractor_pose, -PEEL_AHEAD_M * scale, PEEL_OUT_M * scale)
    return direct_or_planned(tractor_pose, goal, allowed, task.vehicles)
