"""A fleet world for a whole field: the combines' harvest plan, the crop grid from the
yield map, trucks on the field edge and the carts staged beside them.

The combines drive their :func:`~graincart.field.coverage.plan_harvest` routes (the
``"casing"`` pattern: the auger side faces harvested ground, so carts can unload them on the
go) at
``HARVEST_SPEED_FRACTION`` of their top speed (turns at ``TURN_SPEED_M_S``); the tanks fill
from the yield map through the world's crop grid. Trucks stand on the field edge, spread
evenly along it (or at given edge points); the carts start staged outside the field next to
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from graincart.envs.crop import CropGrid
from graincart.envs.world import Truck, World
from graincart.field.boundaries import Field, FieldError
from graincart.field.coverage import HarvestPlan, plan_harvest
from graincart.field.yieldmap import YieldMap, procedural_yield
from graincart.vehicles import VehicleSet, preset

HARVEST_SPEED_FRACTION = 0.8
"""Combines harvest at this fraction of ``combine.max_speed`` (2.4 m/s full-scale)."""
TURN_SPEED_M_S = 1.5
"""Combine speed on headland turns [m/s]."""
EDGE_MARGIN_M = 40.0
"""Ground round the field the carts may drive on (the field edge) [m]."""
TIME_LIMIT_FACTOR = 3.0
"""A whole-field run stops at this many times the no-wait field time (plus
``TIME_LIMIT_EXTRA_S`` [s])."""
TIME_LIMIT_EXTRA_S = 1800.0
STAGING_OUT_M = 12.0
"""Carts stage this far outside the field edge, beside a truck [m]."""
STAGING_GAP_M = 18.0
"""Spacing of staged carts along the edge [m]."""


class HarvestError(ValueError):
    """The fleet cannot be set up; the message names the parameter or file."""


@dataclass
class FleetSetup:
    """A reset fleet world and what it was built from.

    Attributes:
        world: the world (reset with the seed); plan: the combines' harvest plan;
        staging: each cart's parking pose (x, y, theta) [m, rad]; lower_bound_s: the
        field time if no combine ever waited (its longest route) [s]; opening_s: each
        combine's track time at the end of its headland rings [s].
    """

    world: World
    plan: HarvestPlan
    staging: list
    lower_bound_s: float
    opening_s: list


def _count(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise HarvestError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def edge_points(field_: Field, n: int) -> list[np.ndarray]:
    """``n`` points spread evenly along the field's outer edge [m]."""
    ring = field_.polygon.exterior
    return [
        np.asarray(ring.interpolate((k + 0.25) / n, normalized=True).coords[0]) for k in range(n)
    ]


def _outward(field_: Field, xy: np.ndarray) -> np.ndarray:
    """Unit vector from the field edge at ``xy`` away from the field."""
    ring = field_.polygon.exterior
    s = ring.project(shapely.Point(xy))
    a = np.asarray(ring.interpolate(s - 1.0).coords[0])
    b = np.asarray(ring.interpolate(s + 1.0).coords[0])
    t = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    n = np.array([t[1], -t[0]])
    probe = shapely.Point(*(xy + 2.0 * n))
    return -n if field_.polygon.contains(probe) else n


def build_fleet(
    field_: Field,
    yield_map: YieldMap | None = None,
    *,
    combines: int = 2,
    carts: int = 2,
    trucks: int = 1,
    truck_points=None,
    seed: int = 0,
    vehicles: VehicleSet | None = None,
    control_dt: float = 0.1,
) -> FleetSetup:
    """The fleet world of ``field_`` (see the module docstring), reset with ``seed``.

    Args:
        field_: the field; yield_map: its yield (default: procedural, seeded by ``seed``).
        combines, carts, trucks: fleet sizes; ``truck_points`` (x, y) [m] on the field edge
            replace the evenly spread ones.
        seed: the world's random seed (and the procedural yield's).
        vehicles: the vehicle set (default full-scale); control_dt: control period [s].
    """
    combines = _count("combines", combines, 1)
    carts = _count("carts", carts, 1)
    trucks = _count("trucks", trucks, 1)
    v = vehicles or preset("full-scale")
    if yield_map is None:
        yield_map = procedural_yield(field_, seed=seed)
    plan = plan_harvest(field_, combines, combine=v.combine, pattern="casing")
    speed = HARVEST_SPEED_FRACTION * v.combine.max_speed
    trajectories = [route.trajectory(speed, TURN_SPEED_M_S) for route in plan.routes]
    lower_bound = max(t.t_end - t.t_start for t in trajectories)
    opening = []
    for route in plan.routes:
        durations = route.durations(speed, TURN_SPEED_M_S)
        rings = next((k for k, s in enumerate(route.segments) if s.kind == "swath"), len(durations))
        opening.append(float(sum(durations[:rings])))

    def yields(gx, gy):
        return yield_map.at(np.c_[gx.ravel(), gy.ravel()]).reshape(gx.shape)

    crop = CropGrid.from_polygon(field_.polygon, yields, 1.0, EDGE_MARGIN_M)
    if truck_points is None:
        points = edge_points(field_, trucks)
    else:
        try:
            points = [field_.edge_point(p) for p in truck_points]
        except FieldError as err:
            raise HarvestError(str(err)) from None
    truck_list = [Truck(float(p[0]), float(p[1])) for p in points]
    staging = []
    for j in range(carts):
        k = j % len(points)
        p, out = points[k], _outward(field_, points[k])
        along = np.array([-out[1], out[0]])
        xy = p + STAGING_OUT_M * out + STAGING_GAP_M * (j // len(points) + 1) * along
        staging.append((float(xy[0]), float(xy[1]), float(math.atan2(along[1], along[0]))))
    world = World(
        v,
        trajectories,
        cart_starts=staging,
        trucks=truck_list,
        crop=crop,
        initial_tank_fill=0.0,
        unload_start_s=math.inf,
        control_dt=control_dt,
    )
    world.reset(seed)
    return FleetSetup(world, plan, staging, lower_bound, opening)
