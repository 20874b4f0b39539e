"""``task="approach"``: the cart starts staged at rest on harvested ground and must merge.

At every reset the tractor's start is drawn from the env's generator: distance
``APPROACH_RANGE_M`` from the cart's formation slot at the combine's start and a bearing,
both uniform, and a heading uniform in (-pi, pi]; a draw is kept when the tractor and the cart
(straight behind it) are ``START_MARGIN_M`` clear of standing crop, of the grid's edge and of
the combine (room to turn round within the turning radius), else drawn again (up to
``START_DRAWS`` times). The combine's auger runs in ``auto`` mode: grain flows only while the
spout is over the bin, so nothing is unloaded before the merge and nothing is spilled. The
combine keeps harvesting; with a full tank it stops until the cart takes grain (idle time).
The episode ends at the end of the combine's path (or on a collision or jackknife).

Readouts: ``merge_time_s`` (first time the spout is over the bin; None until then),
``combine_idle_s``, ``crop_run_over_m2``. A slow merge costs idle time and the grain the
auger did not move before the pass ended (``transferred_kg``).
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from graincart.envs.cycle.ground import CropTask, body_outlines

APPROACH_RANGE_M = (50.0, 150.0)
"""Distance of the tractor's start from the cart's formation slot [m] (full-scale)."""
START_MARGIN_M = 20.0
"""Gap kept from standing crop, the grid edge and the combine at the start [m]
(full-scale): two turning radii (7.1 m) and the cart's width."""
START_DRAWS = 1000
"""Draws of a start before giving up (the ground always has room: never reached)."""


class ApproachTask(CropTask):
    """The approach task (module docstring)."""

    ground_m = APPROACH_RANGE_M[1] + 2.0 * START_MARGIN_M

    def __init__(self, scenario):
        super().__init__(scenario)
        self._clear_of = shapely.union(self.standing, self.ground.exterior).buffer(
            START_MARGIN_M * self.scale
        )

    def world_options(self, trajectory) -> dict:
        # A staged start (its pose drawn at every reset); the auger "auto" from the reset on.
        return {
            **super().world_options(trajectory),
            "cart_starts": [(0.0, 0.0, 0.0)],
            "unload_start_s": math.inf,
        }

    def draw_start(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """A tractor start pose (x, y, theta) [m, rad] (module docstring)."""
        w, v = self.world, self.vehicles
        track = w.tracks[0]
        xc, yc, tc = track.pose(track.t_start)
        c, s = math.cos(tc), math.sin(tc)
        dx, dy = w.offset
        slot = (xc + c * dx - s * dy, yc + s * dx + c * dy)
        combine = shapely.Polygon(
            [
                (xc + c * bx - s * by, yc + s * bx + c * by)
                for bx, by in v.combine.outline()["header"]
            ]
            + [
                (xc + c * bx - s * by, yc + s * bx + c * by)
                for bx, by in v.combine.outline()["body"]
            ]
        ).convex_hull
        keep_out = shapely.union(self._clear_of, combine.buffer(START_MARGIN_M * self.scale))
        lo, hi = (r * self.scale for r in APPROACH_RANGE_M)
        for _ in range(START_DRAWS):
            d, bearing, heading = rng.uniform([lo, -math.pi, -math.pi], [hi, math.pi, math.pi])
            pose = (slot[0] + d * math.cos(bearing), slot[1] + d * math.sin(bearing), heading)
            back = v.hitch_offset + v.cart.hitch_length
            cart = (pose[0] - back * math.cos(heading), pose[1] - back * math.sin(heading), heading)
            if not keep_out.intersects(body_outlines(v, pose, cart)):
                return pose
        raise RuntimeError(f"approach: no start clear of crop in {START_DRAWS} draws")

    def reset(self, rng: np.random.Generator) -> None:
        self.world.stage(0, self.draw_start(rng))
        super().reset(rng)
        self.world.set_auger(0, "auto")
        self._merge_time_s = None

    def advance(self, action, speed_scale: float = 1.0) -> None:
        super().advance(action, speed_scale)
        if self._merge_time_s is None and self.state.spout_inside:
            self._merge_time_s = self.state.time_s

    def cycle_metrics(self) -> dict:
        out = super().cycle_metrics()
        out["merge_time_s"] = self._merge_time_s
        return out
