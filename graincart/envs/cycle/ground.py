"""The ground of the single-pair unload-cycle tasks: standing crop ahead of and right of the
combine's header along its path, harvested ground (headlands, earlier passes) elsewhere.

The combine harvests with its auger on the left, facing harvested ground (the "casing"
pattern of :func:`graincart.field.coverage.plan_harvest`): the standing crop is the strip its
header will cut from its start to the end of its path, and ``RIGHT_CROP_M`` of the next
passes on its right. Everything else on the grid is harvested: the headland behind its start
and beyond its end, and the earlier passes on its left. Distances are for the full-scale
combine and scale with the header width.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from graincart.envs.crop import CropGrid
from graincart.envs.task import FormationTask, _time_after
from graincart.envs.world import FILL_DISTANCE_HEADER_WIDTHS, _to_world
from graincart.field.trajectory import Trajectory
from graincart.vehicles import VehicleSet, preset

RIGHT_CROP_M = 60.0
"""Standing crop on the combine's right beyond its own swath [m] (the next passes)."""
CELL_M = 1.0
"""Crop grid cell [m] (as the fleet world's)."""
FULL_SCALE_HEADER_M = preset("full-scale").combine.header_width


def length_scale(vehicles: VehicleSet) -> float:
    """Lengths of the tasks scale with the header width (1 full-scale)."""
    return vehicles.combine.header_width / FULL_SCALE_HEADER_M


def standing_crop(trajectory: Trajectory, vehicles: VehicleSet, right_m: float):
    """The standing crop at the start [shapely polygon, m]: the strip the header's cutting
    edge sweeps from the start to the end of ``trajectory``, and ``right_m`` to its right."""
    c = vehicles.combine
    n = max(2, math.ceil(float(trajectory.length) / CELL_M))
    t = np.linspace(trajectory.t_start, trajectory.t_end, n)
    xy, th = trajectory.position(t), trajectory.heading(t)
    edge = xy + c.header_front * np.c_[np.cos(th), np.sin(th)]
    line = shapely.LineString(edge)
    half = 0.5 * c.header_width
    swath = line.buffer(half, cap_style="flat")
    right = line.buffer(-(half + right_m), single_sided=True, cap_style="flat")
    return shapely.union(swath, right).buffer(0)


def body_outlines(vehicles: VehicleSet, tractor, cart) -> shapely.Polygon:
    """The tractor's body and the cart's bin at poses (x, y, theta) [m, rad], as one shape."""
    parts = []
    for pose, corners in (
        (tractor, vehicles.tractor.outline()["body"]),
        (cart, vehicles.cart.outline()["bin"]),
    ):
        parts.append(shapely.Polygon([_to_world(*pose, bx, by) for bx, by in corners]))
    return shapely.union_all(parts)


class CropTask(FormationTask):
    """A task on the crop grid of :func:`standing_crop`, reaching ``ground_m`` (times
    :func:`length_scale`) round the combine's path: the combine cuts it and fills from it,
    stops while its tank is full (``combine_idle_s``), and the wheels count crop run over.

    Attributes (after construction): ``standing`` (the crop at the start, shapely),
    ``ground`` (the grid's rectangle), ``scale`` (:func:`length_scale`).
    """

    ground_m = 60.0

    def world_options(self, trajectory: Trajectory) -> dict:
        v = self.vehicles
        self.scale = length_scale(v)
        self.standing = standing_crop(trajectory, v, RIGHT_CROP_M * self.scale)
        reach = self.ground_m * self.scale
        x0, y0, x1, y1 = shapely.LineString(
            trajectory.position(np.linspace(trajectory.t_start, trajectory.t_end, 50))
        ).bounds
        x0, y0, x1, y1 = x0 - reach, y0 - reach, x1 + reach, y1 + reach
        self.ground = shapely.box(x0, y0, x1, y1)
        nx, ny = math.ceil((x1 - x0) / CELL_M), math.ceil((y1 - y0) / CELL_M)
        gx, gy = np.meshgrid(
            x0 + CELL_M * (np.arange(nx) + 0.5), y0 + CELL_M * (np.arange(ny) + 0.5)
        )
        inside = shapely.contains_xy(self.standing, gx, gy)
        y_kg = self.scenario.grain_yield_kg_m2
        if y_kg is None:  # the world's default
            y_kg = v.combine.tank_capacity_kg / (
                FILL_DISTANCE_HEADER_WIDTHS * v.combine.header_width**2
            )
        self.yield_kg_m2 = float(y_kg)
        crop = CropGrid((x0, y0), CELL_M, inside, np.full(inside.shape, self.yield_kg_m2))
        return {"crop": crop}

    def full_tank_tau(self) -> float:
        """Track time [s] at which the combine's tank will be full if no grain leaves it
        (the path's end time if it stays below capacity)."""
        c, s = self.vehicles.combine, self.state
        metres = (c.tank_capacity_kg - s.tank_kg) / (self.yield_kg_m2 * c.header_width)
        return _time_after(self.trajectory, s.tau, metres)

    def allowed_ground(self):
        """Where a cart may drive now [shapely, m]: the grid off standing crop."""
        crop = self.world.crop
        return self.ground.difference(self.standing_now()) if crop is not None else self.ground

    def standing_now(self):
        """The standing crop now: :attr:`standing` less what the header has cut since the
        start (the swath up to its cutting edge)."""
        c, s = self.vehicles.combine, self.state
        t0 = self.trajectory.t_start
        if s.tau <= t0:
            return self.standing
        t = np.linspace(t0, s.tau, max(2, math.ceil((s.tau - t0) * 4)))
        xy, th = self.trajectory.position(t), self.trajectory.heading(t)
        edge = xy + c.header_front * np.c_[np.cos(th), np.sin(th)]
        cut = shapely.LineString(edge).buffer(0.5 * c.header_width, cap_style="flat")
        return self.standing.difference(cut)

    def cycle_metrics(self) -> dict:
        out = super().cycle_metrics()
        out["combine_idle_s"] = self.world.combines[0].idle_s
        out["crop_run_over_m2"] = self.world.crop.crop_run_over_m2
        return out
