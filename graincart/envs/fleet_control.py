"""The model-based fleet baseline (no learning): dispatch, cart routes over harvested
ground, formation tracking while unloading, trucks.

Each control step :meth:`FleetController.act` returns every tractor's (speed, turn) and
every combine's speed scale for :meth:`graincart.envs.world.World.step_fleet`, and moves the
carts through their unload cycle (``world.set_cart_state``):

* **Calls and dispatch.** ``heuristic``: a combine calls at ``call_fill`` of its tank; the
  oldest call gets the nearest free cart (first called, first served, as the Farming
  Simulator unloaders). ``optimising``: a rolling horizon predicts each combine's
  tank-full time from its recent intake and pairs the free carts with the calling combines
  by scipy's ``linear_sum_assignment``: with a cart for every call, the pairing of least
  total travel; with fewer, the combines a cart must leave for now come first, each the
  nearest free cart. A paired cart leaves when its predicted travel plus a margin reaches
  the combine's full time.
* **Routes.** Shortest 8-connected paths (scipy's Dijkstra) on a grid of the world's
  :class:`~graincart.envs.crop.CropGrid` where no standing crop, hole or combine lies within
  the cart's half width plus ``clearance_m``; followed by pure pursuit.
* **Rendezvous, unloading, departure.** The cart drives to a point ``approach_m`` behind its
  formation slot (on the combine's left, the harvested side), then Samson's law (eqs 30-31)
  tracks the slot: the nominal offset, moved from the front of the bin to the back as the
  cart fills (front-to-back fill); the combine's auger runs in ``auto`` mode (only over a
  bin). Full, or the tank empty, the cart drops back and out before heading to a truck.
* **Trucks.** The cart drives to the nearest truck that is there, dumps, and stages.
* **Between machines.** Combines open the field in echelon: one holds while a combine of
  lower index runs less than ``echelon_m`` ahead of it. Carts give way to moving carts in
  front, stop for standing ones in their lane, turn round only where the circle is clear,
  and a cart held ``jam_s`` by a standing cart in front reverses ``backoff_m`` straight
  back where there is room (the fleet world's tractors may reverse), then plans again. A
  cart with no room to turn round drives a multi-point turn over harvested ground
  (:func:`~graincart.planners.turns.plan_turn`), or, with none, drives on (up to
  ``creep_m``) to where it can.
* **Collision shield** (:class:`~graincart.envs.shield.CollisionShield`), last: every
  vehicle rolled 3 s ahead under its command; a pair closing below ``shield_margin_m``
  stops the vehicle whose stop resolves it (a cart before a combine); the unloading pair is
  kept only from touching.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import dijkstra

from graincart.envs.shield import CollisionShield, straightening_reverse
from graincart.envs.world import World, wrap_angle
from graincart.planners.routes import grid_graph
from graincart.planners.tracking import SamsonGains, samson_control
from graincart.planners.turns import Rig, curvature, plan_turn, rect_points

DISPATCHERS = ("heuristic", "optimising")
MOVING_M_S = 0.3
"""A cart slower than this [m/s] stands: others route round it instead of waiting."""
TURN_HITCH = 0.7
"""Share of the hitch limit a forward turn may reach (turning further would jackknife)."""
TURN_CELL_M = 0.5
"""Cell of the vehicles' raster in a turn search [m]."""


@dataclass(frozen=True)
class FleetConfig:
    """Settings of the fleet baseline (units in the names)."""

    call_fill: float = 0.6
    hold_fill: float = 0.8
    wait_fill: float = 0.3
    full_fill: float = 0.97
    cruise_speed_m_s: float = 6.0
    grid_cell_m: float = 1.0
    clearance_m: float = 1.5
    combine_keepout_m: float = 9.0
    approach_m: float = 20.0
    lookahead_m: float = 5.0
    depart_fill: float = 0.98
    depart_s: float = 10.0
    replan_s: float = 8.0
    retry_s: float = 3.0
    turn_retry_max_s: float = 48.0
    stuck_s: float = 20.0
    stall_s: float = 40.0
    replan_m: float = 10.0
    horizon_s: float = 600.0
    lateral_accel_m_s2: float = 1.0
    cart_keepout_m: float = 7.0
    window_pad_m: float = 80.0
    rendezvous_timeout_s: float = 300.0
    no_flow_timeout_s: float = 120.0
    min_gap_m: float = 0.4
    stop_margin_m: float = 5.0
    wait_out_m: float = 4.0
    lead_in_m: float = 15.0
    turn_radius_m: float = 8.0
    standing_out_m: float = 0.8
    yield_m: float = 14.0
    turn_rad: float = 0.35
    straight_s: float = 25.0
    peel_s: float = 12.0
    echelon_m: float = 35.0
    jam_m: float = 12.0
    jam_s: float = 6.0
    backoff_m: float = 8.0
    reverse_speed_m_s: float = 1.0
    reverse_hitch_rad: float = 1.2
    shield_margin_m: float = 0.4
    creep_m: float = 80.0
    creep_speed_m_s: float = 3.0
    flee_crop_after_s: float = 60.0
    merge_s: float = 20.0
    merge_rate_m_s: float = 0.4


def c_cap(world: World) -> float:
    """A combine's tank capacity [kg]."""
    return world.vehicles.combine.tank_capacity_kg


def _running(pick, a: np.ndarray, width: int) -> np.ndarray:
    """(len(a) - width + 1,) ``pick`` (np.maximum or np.minimum) over each window
    ``a[q : q + width]``: runs of doubling length, then two that cover the window."""
    run, k = a, 1
    while 2 * k <= width:
        run, k = pick(run[:-k], run[k:]), 2 * k
    return pick(run[: len(a) - width + 1], run[width - k : len(a) - k + 1])


def _placed(pose, corners: np.ndarray) -> shapely.Polygon:
    """The polygon of body-frame ``corners`` (k, 2) [m] at ``pose`` (x, y, theta)."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return shapely.Polygon(
        np.c_[x + c * corners[:, 0] - s * corners[:, 1], y + s * corners[:, 0] + c * corners[:, 1]]
    )


def _raster(polygon: shapely.Geometry, cell_m: float):
    """(x0, y0, blocked): the cells of ``cell_m`` over ``polygon``'s bounds from (x0, y0),
    blocked where their centre lies inside it."""
    x0, y0, x1, y1 = polygon.bounds
    xs = x0 + cell_m * (np.arange(math.ceil((x1 - x0) / cell_m)) + 0.5)
    ys = y0 + cell_m * (np.arange(math.ceil((y1 - y0) / cell_m)) + 0.5)
    gx, gy = np.meshgrid(xs, ys)
    return x0, y0, shapely.contains_xy(polygon, gx, gy)


class RouteError(RuntimeError):
    """No path over harvested ground between two points (the message names them)."""


class CartRoutes:
    """Shortest paths for a cart on the crop grid: free cells are off standing crop,
    holes and combines by the cart's half width plus a clearance."""

    def __init__(self, world: World, config: FleetConfig):
        crop = world.crop
        if crop is None:
            raise ValueError("CartRoutes needs a world with a crop grid")
        self.crop, self.config = crop, config
        self.factor = max(1, round(config.grid_cell_m / crop.cell_m))
        self.cell = self.factor * crop.cell_m
        ny, nx = crop.shape
        self.ny, self.nx = -(-ny // self.factor), -(-nx // self.factor)
        half = 0.5 * max(world.vehicles.cart.body_width, world.vehicles.tractor.body_width)
        r = math.ceil((half + config.clearance_m) / self.cell)
        yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
        self._disk = xx * xx + yy * yy <= r * r
        self._blocked = ndimage.binary_dilation(self._coarse(crop.blocked), self._disk)

    def _coarse(self, fine: np.ndarray, window=None) -> np.ndarray:
        """Any-of-block reduction of a fine (ny, nx) bool grid; only the coarse cells
        ``window`` = (i0, i1, j0, j1) if given."""
        f = self.factor
        i0, i1, j0, j1 = window or (0, self.ny, 0, self.nx)
        block = fine[i0 * f : i1 * f, j0 * f : j1 * f]
        pad = np.zeros(((i1 - i0) * f, (j1 - j0) * f), bool)
        pad[: block.shape[0], : block.shape[1]] = block
        return pad.reshape(i1 - i0, f, j1 - j0, f).any(axis=(1, 3))

    def free(self, combines, carts=(), window=None) -> np.ndarray:
        """Bool grid of where the cart's centre may go now, keeping ``combine_keepout_m``
        from the points ``combines`` and ``cart_keepout_m`` from the points ``carts``
        (x, y) [m]; only the cells ``window`` = (i0, i1, j0, j1) if given."""
        i0, i1, j0, j1 = window or (0, self.ny, 0, self.nx)
        r = self._disk.shape[0] // 2
        a0, a1, b0, b1 = max(0, i0 - r), min(self.ny, i1 + r), max(0, j0 - r), min(self.nx, j1 + r)
        busy = self._coarse(self.crop.standing(), (a0, a1, b0, b1))
        keep = [(xy, self.config.combine_keepout_m) for xy in combines]
        keep += [(xy, self.config.cart_keepout_m) for xy in carts]
        for xy, radius in keep:
            i, j = self._index(xy)
            k = math.ceil(radius / self.cell)
            busy[
                max(0, i - k - a0) : max(0, i + k + 1 - a0),
                max(0, j - k - b0) : max(0, j + k + 1 - b0),
            ] = True
        busy = ndimage.binary_dilation(busy, self._disk) | self._blocked[a0:a1, b0:b1]
        return ~busy[i0 - a0 : i1 - a0, j0 - b0 : j1 - b0]

    def free_at(self, xy, combines) -> bool:
        """Whether a cart's centre may stand at ``xy`` now (see :meth:`free`)."""
        i, j = self._index(xy)
        return bool(self.free(combines, window=(i, i + 1, j, j + 1))[0, 0])

    def _index(self, xy) -> tuple[int, int]:
        j = int((xy[0] - self.crop.x0) // self.cell)
        i = int((xy[1] - self.crop.y0) // self.cell)
        return min(max(i, 0), self.ny - 1), min(max(j, 0), self.nx - 1)

    def _centre(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return np.c_[self.crop.x0 + (j + 0.5) * self.cell, self.crop.y0 + (i + 0.5) * self.cell]

    def path(self, start, goal, combines, carts=()) -> np.ndarray:
        """(k, 2) polyline [m] from ``start`` to ``goal`` over free cells (see
        :meth:`free`; both snapped to the nearest free cell); RouteError if none connects
        them."""
        si, sj = self._index(start)
        gi, gj = self._index(goal)
        pad = math.ceil(self.config.window_pad_m / self.cell)
        window = (
            max(0, min(si, gi) - pad),
            min(self.ny, max(si, gi) + pad + 1),
            max(0, min(sj, gj) - pad),
            min(self.nx, max(sj, gj) + pad + 1),
        )
        for box_ in (window, (0, self.ny, 0, self.nx)):
            cells = self._search(box_, (si, sj), (gi, gj), combines, carts)
            if cells is not None:
                pts = self._centre(*cells)
                return np.vstack(
                    [np.asarray(start, float)[:2], pts[1:-1], np.asarray(goal, float)[:2]]
                )
        raise RouteError(
            f"no path over harvested ground from ({start[0]:.0f}, {start[1]:.0f}) to "
            f"({goal[0]:.0f}, {goal[1]:.0f}) m"
        )

    def _search(self, window, start, goal, combines, carts):
        """(i, j) cell arrays of the shortest path inside ``window`` (start and goal
        snapped to its nearest free cells), or None."""
        i0, i1, j0, j1 = window
        free = self.free(combines, carts, window)
        if not free.any():
            return None
        ny, nx = free.shape
        si, sj = start[0] - i0, start[1] - j0
        gi, gj = goal[0] - i0, goal[1] - j0
        if not (free[si, sj] and free[gi, gj]):  # (a free cell is its own nearest)
            _, (ni, nj) = ndimage.distance_transform_edt(~free, return_indices=True)
            si, sj = ni[si, sj], nj[si, sj]
            gi, gj = ni[gi, gj], nj[gi, gj]
        labels, _ = ndimage.label(free, structure=np.ones((3, 3), bool))  # 8-connected
        if labels[si, sj] != labels[gi, gj]:
            return None  # apart: no path (found without building the graph)
        graph = grid_graph(free, self.cell)
        src, dst = si * nx + sj, gi * nx + gj
        dist, pred = dijkstra(graph, directed=False, indices=src, return_predecessors=True)
        if not math.isfinite(dist[dst]):
            return None
        cells = [dst]
        while cells[-1] != src:
            cells.append(pred[cells[-1]])
        cells = np.array(cells[::-1])
        return cells // nx + i0, cells % nx + j0


class _CartPlan:
    """What the controller knows of one cart: its job and path."""

    def __init__(self):
        self.combine: int | None = None
        self.truck: int | None = None
        self.path: np.ndarray | None = None
        self.goal = None
        self.progress = 0
        self.rest: tuple | None = None
        """(path, k, length of the path after its point k [m]) when last measured."""
        self.since = 0.0
        self.planned_at = -math.inf
        self.failed_at = -math.inf
        self.stuck_since: float | None = None
        self.creep_from: tuple[float, float] = (math.nan, math.nan)
        self.best_m, self.best_t = math.inf, -math.inf
        self.hold = False
        self.gave_up = False
        """Whether the last unload ended with no grain flowing (see ``no_flow_timeout_s``)."""
        self.hold_since = -math.inf
        self.flow_kg = 0.0
        self.flow_t = -math.inf
        self.turning_at = -math.inf
        self.jam_since: float | None = None
        self.back_from: tuple[float, float] | None = None
        self.flee_stand_since: float | None = None
        self.turn = None
        """The multi-point turn being driven (a :class:`~graincart.planners.turns.Turn`)."""
        self.turn_move, self.turn_done_m, self.turn_at = 0, 0.0, (math.nan, math.nan)
        self.turn_since = -math.inf
        self.turn_failed_at = {False: -math.inf, True: -math.inf}
        """When a turn search failed last, without and with crop allowed (``boxed_in``)."""
        self.turn_fails = {False: (0, (math.nan, math.nan)), True: (0, (math.nan, math.nan))}
        """Failed turn searches in a row from one place (within 1 m), and where."""
        self.turn_path, self.turn_k = None, 0
        self.wait_tau: float | None = None
        """Track time of the combine's slot where the cart waits for it to come by [s]."""
        self.wait_checked = -math.inf
        self.merge_out = 0.0
        """How far out of the slot the merging cart's reference still is [m] (0: in it)."""
        self.depart_out = 0.0
        """How far out of the slot the departing cart drops back [m] (a given-up merge's)."""


class FleetController:
    """The model-based fleet baseline for a :class:`World` with a crop grid (see the module
    docstring). ``staging`` gives each cart's parking pose (x, y, theta) [m, rad];
    ``opening_s`` each combine's track time at the end of its headland rings [s] (the
    echelon rule holds until then; default: never)."""

    def __init__(
        self,
        world: World,
        dispatcher: str = "heuristic",
        config: FleetConfig | None = None,
        staging=None,
        opening_s=None,
    ):
        if dispatcher not in (*DISPATCHERS, "external"):
            raise ValueError(f"dispatcher must be one of {DISPATCHERS}, got {dispatcher!r}")
        self.world, self.dispatcher = world, dispatcher
        self.config = config or FleetConfig()
        self.routes = CartRoutes(world, self.config)
        self.shield = CollisionShield(world, self.config.shield_margin_m)
        v = world.vehicles
        self.speed = min(self.config.cruise_speed_m_s, v.tractor.max_speed)
        self.gains = SamsonGains()
        self.staging = list(staging) if staging is not None else [u.tr[:3] for u in world.carts]
        self.opening_s = list(opening_s) if opening_s is not None else [0.0] * len(world.combines)
        """Track time each combine harvests its headland rings until (the echelon rule)."""
        self.plans = [_CartPlan() for _ in world.carts]
        self.calls: dict[int, float] = {}
        self._intake = [(0.0, 0.0)] * len(world.combines)
        self.route_failures = 0
        self.turns = 0
        """Multi-point turns started so far (a rig with no room to turn round)."""
        self._wait_check = [(-math.inf, False)] * len(world.combines)
        self._local = self._slot_local()
        dx, dy = world.offset
        self._fill_shift_max = math.inf
        if abs(dy) - 0.5 * v.cart.body_width < 0.5 * v.combine.header_width:
            front = dx + v.cart.bin_front  # the bin's front at the nominal offset
            self._fill_shift_max = v.combine.header_rear - self.config.min_gap_m - front
        """How far forward of the nominal offset the filling cart's axle may go [m]."""
        tractor, cart = v.tractor, v.cart
        wheels = cart.outline()["bin"] * [1.0, cart.body_width / cart.bin_width]
        self._rig_corners = (tractor.outline()["body"], wheels)
        """Tractor body and cart (bin length, wheel width) corners in their frames [m]."""
        self._rig = Rig(
            v.hitch_offset,
            cart.hitch_length,
            self.config.turn_radius_m,
            TURN_HITCH * v.max_hitch,
            rect_points(tractor.body_front, tractor.body_rear, 0.5 * tractor.body_width),
            rect_points(cart.bin_front, cart.bin_rear, 0.5 * cart.body_width),
        )
        self._standing_cells: dict[tuple, np.ndarray] = {}
        """Pose -> crop cells under :meth:`_standing_clear`'s points (the last few poses)."""
        outline = world.vehicles.combine.outline()
        self._outline = np.vstack([outline["body"], outline["header"]]).tolist()
        self._tracks = [
            (
                c.track.t_start + c.track.h * np.arange(len(c.track.x)),
                *map(np.asarray, (c.track.x, c.track.y, c.track.theta)),
            )
            for c in world.combines
        ]
        self._track_speed = [
            1.01 * float(np.hypot(np.diff(x), np.diff(y)).max()) / c.track.h
            for c, (_, x, y, _) in zip(world.combines, self._tracks, strict=True)
        ]
        """Each combine's top speed along its track table [m per track s] (1 % over)."""
        self._route_cuts = [self._first_cuts(i) for i in range(len(world.combines))]
        """Each combine's (cells its header covers along its route, each once, in order;
        the track time [s] it first covers each)."""
        self._orders: list[int | None] = [None] * len(world.carts)
        """The combine each cart was last sent to, until it gets there."""
        self._failed: dict[tuple[int, int], float] = {}
        """(cart, combine): when that cart last came back without reaching it [s]."""
        self.waiting = [False] * len(world.combines)
        """Combines stopped to wait for a cart where one can reach them."""
        self.stop_s = [0.0] * len(world.combines)
        """Time each combine stood, held by the controller for an unload before a turn [s]."""

    # ------------------------------------------------------------------ top level
    def act(self):
        """(commands, speed_scales) for this control step; moves the cycle on."""
        w = self.world
        self._update_calls()
        self._dispatch()
        commands = [self._drive(j) for j in range(len(w.carts))]
        for j, (v, turn) in enumerate(commands):
            if w.carts[j].state in ("unloading", "departing"):
                continue
            flee = self._flee(j)
            if flee is not None:
                commands[j] = flee
            else:
                commands[j] = self._give_way(j, v, turn)
        for j in range(len(w.carts)):
            back = self._back_off(j, commands[j])
            if back is not None:
                commands[j] = back
        scales = [1.0] * len(w.combines)
        served = set()
        for j, (plan, unit) in enumerate(zip(self.plans, w.carts, strict=True)):
            if unit.state == "unloading":
                served.add(plan.combine)
                if plan.hold and self._dropped_back(j):
                    scales[plan.combine] = 0.0
        for i, c in enumerate(w.combines):
            self.waiting[i] = i not in served and c.state != "done" and self._must_wait(i)
            if self.waiting[i]:
                scales[i] = 0.0  # wait for a cart where one can reach the auger
        for i in range(len(w.combines)):
            if self._in_echelon(i):
                scales[i] = 0.0  # keep its distance behind a combine on the ring outside
        limit = TURN_HITCH * w.vehicles.max_hitch
        for j, (v, turn) in enumerate(commands):
            hitch = self._hitch(j)
            if v > 0.0 and abs(hitch) > limit and turn * hitch > 0.0:
                commands[j] = (v, 0.0)  # turning further would jackknife the cart
        formation = {  # (a merging cart keeps the shield's margin)
            (j, plan.combine)
            for j, (plan, unit) in enumerate(zip(self.plans, w.carts, strict=True))
            if unit.state == "unloading" and plan.merge_out == 0.0
        }
        commands, scales = self.shield(commands, scales, formation)
        for i, c in enumerate(w.combines):
            if scales[i] == 0.0 and c.state != "done" and not c.held:
                self.stop_s[i] += w.control_dt
        return commands, scales

    def _dropped_back(self, j: int) -> bool:
        """Whether cart j, unloading, may have its combine stopped (``hold``): its tractor
        ``stop_margin_m`` - 1.5 m behind the slot (it drops back first: a combine stops at
        once, a cart brakes at ``max_accel``), the combine standing already, or 6 s gone."""
        w, plan = self.world, self.plans[j]
        c = w.combines[plan.combine]
        if math.hypot(*c.vel[:2]) < 0.2 or w.time_s - plan.hold_since > 6.0:
            return True
        x, y, th = self._slot_at(c.pose, w.carts[j].cart_kg / w.vehicles.cart.capacity_kg)
        tr = w.carts[j].tr
        behind = math.cos(th) * (x - tr[0]) + math.sin(th) * (y - tr[1])
        return behind > self.config.stop_margin_m - 1.5

    def _hitch(self, j: int) -> float:
        """Cart j's hitch angle, tractor heading minus cart heading [rad]."""
        unit = self.world.carts[j]
        return wrap_angle(unit.tr[2] - unit.ka[2])

    def _clear_of_rigs(self, pts: np.ndarray, gap_m: float, skip: int | None, combines=False):
        """Whether every point (n, 2) [m] lies more than ``gap_m`` from the tractor and cart
        of every rig but ``skip`` (and from every combine's corners, with ``combines``)."""
        w = self.world
        others = [xy for k, u in enumerate(w.carts) if k != skip for xy in (u.tr[:2], u.ka[:2])]
        if combines:  # the corners of its body and header
            for c in (c for c in w.combines if not c.gone):
                x, y, th = c.pose
                cs, sn = math.cos(th), math.sin(th)
                others += [(x + cs * a - sn * b, y + sn * a + cs * b) for a, b in self._outline]
        if not others:
            return True
        gaps = np.hypot(*(pts[:, None, :] - np.asarray(others)[None, :, :]).transpose(2, 0, 1))
        return bool(gaps.min() > gap_m)

    def _blocker(self, j: int) -> int | None:
        """The other cart whose tractor or cart stands within ``jam_m`` in front of tractor
        j, if it is not dumping or unloading (waiting for those is right); None if none."""
        carts = self.world.carts
        for k, other in enumerate(carts):
            if k == j or other.state in ("dumping", "unloading"):
                continue
            if math.hypot(*other.tr[3:5]) < MOVING_M_S and self._ahead(j, k, self.config.jam_m):
                return k
        return None

    def _strip_clear(self, j: int, pose, along: np.ndarray) -> bool:
        """Whether a strip of cart j's body width, at distances ``along`` [m] on the x axis of
        ``pose`` (x, y, theta), is off standing crop and holes and ``clearance_m`` + 2 m from
        the other rigs and the combines."""
        w, cfg = self.world, self.config
        x, y, th = pose
        half = 0.5 * w.vehicles.cart.body_width
        a, b = np.meshgrid(along, np.linspace(-half, half, 3))
        pts = np.c_[
            (x + a * math.cos(th) - b * math.sin(th)).ravel(),
            (y + a * math.sin(th) + b * math.cos(th)).ravel(),
        ]
        gap = half + cfg.clearance_m + 2.0
        return bool(w.crop.free_points(pts).all()) and self._clear_of_rigs(pts, gap, j, True)

    def _room_behind(self, j: int) -> bool:
        """Whether cart j has room to reverse: the 4 m behind its bin are clear (see
        :meth:`_strip_clear`)."""
        w = self.world
        rear = w._bcx - 0.5 * w.vehicles.cart.bin_length
        return self._strip_clear(j, w.carts[j].ka[:3], rear - np.arange(0.0, 4.0 + 1e-9, 1.0))

    def _reverse(self, j: int) -> tuple[float, float]:
        """World (speed, turn) reversing cart j at ``reverse_speed_m_s``, its hitch steered
        straight (:func:`~graincart.envs.shield.straightening_reverse`)."""
        return straightening_reverse(self.world, j, self.config.reverse_speed_m_s)

    def _can_reverse(self, j: int) -> bool:
        """Whether cart j may reverse now: its hitch within ``reverse_hitch_rad`` of
        straight (:meth:`_reverse` steers it back) and room behind (:meth:`_room_behind`)."""
        return abs(self._hitch(j)) < self.config.reverse_hitch_rad and self._room_behind(j)

    def _back_off(self, j: int, command: tuple[float, float]) -> tuple[float, float] | None:
        """Cart j's reversing command, or None. A cart held for ``jam_s`` by a standing cart
        in front (:meth:`_blocker`), or pushing against something it touches, reverses
        ``backoff_m`` where it can (:meth:`_can_reverse`), then plans again; of two carts that
        block each other, the higher index backs (the lower if only it can). A cart the
        collision shield braked last step counts as held by the vehicle it braked for."""
        w, plan, unit, cfg = self.world, self.plans[j], self.world.carts[j], self.config
        now = w.time_s
        if unit.state in ("unloading", "departing", "dumping", "staged"):
            plan.jam_since, plan.back_from = None, None
            return None
        if plan.back_from is not None:
            moved = math.dist(unit.tr[:2], plan.back_from)
            if moved < cfg.backoff_m and self._can_reverse(j):
                return self._reverse(j)
            plan.back_from, plan.jam_since, plan.path, plan.goal = None, None, None, None
            return None
        held = command[0] <= 0.0 or math.hypot(*unit.tr[3:5]) < 0.1
        k = self._blocker(j) if held else None
        shielded = self.shield.braked.get(j)  # held by the shield last step, for that vehicle
        n_c = len(w.combines)
        pressed = held and command[0] > 0.0 and (w.in_contact(j) or shielded is not None)
        if k is None and shielded is not None and shielded >= n_c:
            k = shielded - n_c
        if k is None and not pressed:
            plan.jam_since = None
            return None
        if plan.jam_since is None:
            plan.jam_since = now
        if now - plan.jam_since < cfg.jam_s or not self._can_reverse(j):
            return None
        mutual = k is not None and (self._blocker(k) == j or self.shield.braked.get(k) == n_c + j)
        if mutual and j < k and self._can_reverse(k):
            return None  # k backs
        plan.back_from = tuple(unit.tr[:2])
        return self._reverse(j)

    def _in_echelon(self, i: int) -> bool:
        """Whether combine i, on its headland rings, must hold back: a combine of lower
        index runs the same way one swath out on its auger side (one ring further out: they
        open the field), less than ``echelon_m`` ahead of it."""
        w = self.world
        if w.combines[i].tau >= self.opening_s[i]:
            return False
        x, y, th = w.combines[i].pose
        cs, sn = math.cos(th), math.sin(th)
        width = w.vehicles.combine.header_width
        for other in w.combines[:i]:
            if other.state == "done" or abs(wrap_angle(other.pose[2] - th)) > 0.5:
                continue
            dx, dy = other.pose[0] - x, other.pose[1] - y
            along, across = cs * dx + sn * dy, -sn * dx + cs * dy
            side = across * math.copysign(1.0, w.offset[1])  # > 0: on the auger side
            if -0.75 * width < along < self.config.echelon_m and 0.5 * width < side < 1.5 * width:
                return True
        return False

    def _flee(self, j: int) -> tuple[float, float] | None:
        """Drive away, square to its heading, from a moving combine whose next 12 s pass
        within ``combine_keepout_m`` of cart j's tractor or cart (backing off if the way out
        is behind or over standing crop, else standing, and over the crop after
        ``flee_crop_after_s``: the shield holds the combine meanwhile, and would let it go
        on after ``release_after_s``); None if none does."""
        w, unit = self.world, self.world.carts[j]
        for c, speed in zip(w.combines, self._track_speed, strict=True):
            if c.state == "done":
                continue  # at its route end: an obstacle for the routes, not a threat
            cx, cy, _ = c.track.pose(c.tau)
            reach = self.config.combine_keepout_m + 12.0 * c.speed_scale * speed + 0.01
            tr, ka = unit.tr, unit.ka
            if (
                math.hypot(cx - tr[0], cy - tr[1]) > reach
                and math.hypot(cx - ka[0], cy - ka[1]) > reach
            ):
                continue  # its next 12 s stay out of reach of both
            for dt in (0.0, 3.0, 6.0, 9.0, 12.0):
                cx, cy, tc = c.track.pose(c.tau + dt * c.speed_scale)
                for px, py in (unit.tr[:2], unit.ka[:2]):
                    if math.hypot(cx - px, cy - py) >= self.config.combine_keepout_m:
                        continue
                    side = math.cos(tc) * (py - cy) - math.sin(tc) * (px - cx)
                    nx, ny = -math.sin(tc), math.cos(tc)
                    if side < 0.0:
                        nx, ny = -nx, -ny
                    x, y, th = unit.tr[:3]
                    alpha = wrap_angle(math.atan2(ny, nx) - th)
                    plan, now = self.plans[j], w.time_s
                    v = self.speed if abs(alpha) < math.pi / 2 else 2.0
                    out = self._command(v, v * 2.0 * math.sin(alpha) / 10.0)
                    ahead = abs(alpha) <= 0.6 * math.pi
                    if ahead and self._off_crop(j, out):
                        return out
                    if self._can_reverse(j):
                        plan.back_from = tuple(unit.tr[:2])  # the way out is behind
                        return self._reverse(j)
                    if plan.flee_stand_since is None:
                        plan.flee_stand_since = now
                    if ahead and now - plan.flee_stand_since >= self.config.flee_crop_after_s:
                        return out  # the combine held that long: over the crop, not into it
                    return 0.0, 0.0  # no way out off the crop: stand (the shield holds it)
        self.plans[j].flee_stand_since = None
        return None

    def _off_crop(self, j: int, command) -> bool:
        """Whether rig j's next 3 s under ``command`` keep its tractor (rear axle and
        front) and cart axle off standing crop and holes (the shield's rollout)."""
        poses = self.shield._rig_poses(j, command)
        front = self.world.vehicles.tractor.body_front
        x, y, th = poses[0].T
        pts = np.vstack(
            [poses[:, :, :2].reshape(-1, 2), np.c_[x + front * np.cos(th), y + front * np.sin(th)]]
        )
        return bool(self.world.crop.free_points(pts).all())

    def _ahead(self, j: int, k: int, reach: float) -> bool:
        """Whether cart k's tractor or cart is within ``reach`` [m] in front of tractor j."""
        w = self.world
        x, y, th = w.carts[j].tr[:3]
        for px, py in (w.carts[k].tr[:2], w.carts[k].ka[:2]):
            d = math.hypot(px - x, py - y)
            if d < reach and abs(wrap_angle(math.atan2(py - y, px - x) - th)) < 1.2:
                return True
        return False

    def _must_yield(self, j: int) -> bool:
        """Cart j stops for a moving cart in front of it (of two that face each other, the
        higher index stops); routes go round standing ones."""
        reach, carts = self.config.yield_m, self.world.carts
        return any(
            k != j
            and math.hypot(*carts[k].tr[3:5]) > MOVING_M_S
            and self._ahead(j, k, reach)
            and not (j < k and self._ahead(k, j, reach))
            for k in range(len(carts))
        )

    def _standing_in_way(self, j: int) -> tuple[int, float] | None:
        """(k, lateral offset [m]) of a standing cart k whose tractor or cart is within
        ``wait_out_m`` + 3 m ahead of tractor j's front, in its lane; None if none."""
        w = self.world
        x, y, th = w.carts[j].tr[:3]
        cs, sn = math.cos(th), math.sin(th)
        reach = self.config.wait_out_m + 3.0 + w.vehicles.tractor.body_front
        for k, other in enumerate(w.carts):
            if k == j or math.hypot(*other.tr[3:5]) > MOVING_M_S:
                continue
            for px, py in (other.tr[:2], other.ka[:2]):
                a, b = cs * (px - x) + sn * (py - y), -sn * (px - x) + cs * (py - y)
                if 0.0 < a < reach and abs(b) < 4.5:
                    return k, b
        return None

    def _give_way(self, j: int, v: float, turn: float) -> tuple[float, float]:
        """Cart j's command with the rules between carts: it stops for a moving cart in
        front (:meth:`_must_yield`) and for a standing one in its lane; of two standing
        carts in each other's lane, the lower index turns away from the other."""
        if v <= 0.0 or self._must_yield(j):
            return (0.0, turn) if v > 0.0 else (v, turn)
        if self.plans[j].turning_at == self.world.time_s:
            return v, turn  # turning round where its circle is clear (see _room_to_turn)
        blocked = self._standing_in_way(j)
        if blocked is None:
            return v, turn
        k, b = blocked
        mutual = self._standing_in_way(k)
        if mutual is not None and mutual[0] == j and j < k:
            speed = 1.5
            return self._command(speed, -math.copysign(speed / self.config.turn_radius_m, b))
        return 0.0, turn

    def done(self) -> bool:
        """Every combine at its route end with an empty tank."""
        return all(c.state == "done" and c.tank_kg < 1.0 for c in self.world.combines)

    # ------------------------------------------------------------------ dispatch
    def _rate(self, i: int) -> float:
        """Combine i's recent tank intake [kg/s] (over the last ~30 s)."""
        w, c = self.world, self.world.combines[i]
        t0, kg0 = self._intake[i]
        if w.time_s - t0 > 30.0:
            self._intake[i] = (w.time_s, c.harvested_kg)
        dt = w.time_s - t0
        return (c.harvested_kg - kg0) / dt if dt > 1.0 else 0.0

    def _hold_in(self, i: int, rate: float) -> float:
        """Seconds [s] until combine i's tank reaches ``hold_fill``, where it stops for a cart
        (see :meth:`_must_wait`), at intake ``rate`` [kg/s]; inf if nothing flows in."""
        room = self.config.hold_fill * c_cap(self.world) - self.world.combines[i].tank_kg
        if room <= 0.0:
            return 0.0
        return room / rate if rate > 0 else math.inf

    def _update_calls(self) -> None:
        w, cap = self.world, self.world.vehicles.combine.tank_capacity_kg
        served = {p.combine for p in self.plans if p.combine is not None}
        for i, c in enumerate(w.combines):
            rate = self._rate(i)
            if i in served or c.tank_kg < 1.0:
                self.calls.pop(i, None)
                continue
            if self.dispatcher != "optimising":
                calling = c.tank_kg >= self.config.call_fill * cap or c.state == "done"
                calling = calling or self.waiting[i]
            else:
                calling = self._hold_in(i, rate) <= self.config.horizon_s or c.state == "done"
                calling = calling or c.held or self.waiting[i]
            if calling:
                self.calls.setdefault(i, w.time_s)
            else:
                self.calls.pop(i, None)

    def _free(self, j: int) -> bool:
        unit = self.world.carts[j]
        room = unit.cart_kg < 0.5 * self.world.vehicles.cart.capacity_kg
        return self.plans[j].combine is None and unit.state in ("staged", "returning") and room

    def _travel_s(self, j: int, i: int) -> float:
        (x, y), (xc, yc) = self.world.carts[j].tr[:2], self.world.combines[i].pose[:2]
        return 1.4 * math.hypot(xc - x, yc - y) / self.speed + 15.0

    def order(self, j: int, job: str, combine: int | None = None) -> bool:
        """An outside dispatcher's order to cart j: ``"serve"`` ``combine``, ``"truck"``
        (dump at the nearest truck) or ``"stage"``. Only a staged or returning cart takes
        one (returns whether it did); a combine already served is not served twice."""
        unit, plan = self.world.carts[j], self.plans[j]
        if unit.state not in ("staged", "returning"):
            return False
        if job == "serve":
            if any(p.combine == combine for p in self.plans):
                return False
            self._assign(j, combine)
            return True
        if job == "truck":
            if unit.cart_kg <= 0.0:
                return False
            if unit.state == "returning":
                self._set(j, "staged")
            plan.truck, plan.path, plan.goal = self._nearest_truck(j), None, None
            self._set(j, "to_truck")
            return True
        return job == "stage"

    def _dispatch(self) -> None:
        w = self.world
        if self.dispatcher == "external":
            return
        free = [j for j in range(len(w.carts)) if self._free(j)]
        self._note_failed_rendezvous()
        if not free or not self.calls:
            return
        cfg = self.config

        def failed(j: int, i: int) -> bool:
            return w.time_s - self._failed.get((j, i), -math.inf) < cfg.rendezvous_timeout_s

        if self.dispatcher == "heuristic":
            for i in sorted(self.calls, key=self.calls.get):
                able = [j for j in free if not failed(j, i)]
                if not able:
                    continue
                j = min(able, key=lambda j: self._travel_s(j, i))
                free.remove(j)
                self._assign(j, i)
            return
        calls = list(self.calls)
        cost = np.zeros((len(free), len(calls)))
        leave = np.zeros_like(cost)
        for a, j in enumerate(free):
            for b, i in enumerate(calls):
                c, rate = w.combines[i], self._rate(i)
                travel = self._travel_s(j, i)
                due = c.state == "done" or c.held or self.waiting[i]  # stopped: rate 0
                full_in = 0.0 if due else self._hold_in(i, rate)
                cost[a, b] = travel + 1e5 * failed(j, i)  # another cart or combine first
                leave[a, b] = full_in - travel - 60.0  # seconds to spare before it must go
        if len(free) < len(calls):
            # Fewer free carts than calls: the combines a cart must leave for now come first,
            # each served by the nearest free cart (a combine calling later would win a cart
            # at zero cost, nobody would leave for the one filling up).
            urgent = (leave <= 0.0).any(axis=0)
            cost = np.where(urgent, 1e-3 * cost - 1e3, 0.0)
        # else a cart for every call: the pairing of least total travel, the due ones leave
        rows, cols = linear_sum_assignment(cost)
        for a, b in zip(rows, cols, strict=True):
            if leave[a, b] <= 0.0:
                self._assign(free[a], calls[b])

    def _note_failed_rendezvous(self) -> None:
        """Note each cart free again without having reached the combine it was sent to (its
        rendezvous timed out; a cart that gave up for no grain flowing is noted when it
        leaves): for ``rendezvous_timeout_s`` the dispatchers send another cart there, or
        this one to another combine, first."""
        for j, unit in enumerate(self.world.carts):
            order = self._orders[j]
            if order is None:
                continue
            if unit.state == "unloading":
                self._orders[j] = None
            elif self._free(j):
                self._failed[(j, order)] = self.world.time_s
                self._orders[j] = None

    def _assign(self, j: int, i: int) -> None:
        plan = self.plans[j]
        plan.combine, plan.path, plan.goal = i, None, None
        self.calls.pop(i, None)
        self._orders[j] = i
        self._set(j, "called")

    # ------------------------------------------------------------------ driving
    def _set(self, j: int, state: str) -> None:
        self.world.set_cart_state(j, state)
        self.plans[j].since = self.world.time_s

    def _combine_xy(self, skip: int | None = None) -> list[tuple[float, float]]:
        """Where the combines in the field but ``skip`` are [m]."""
        return [c.pose[:2] for i, c in enumerate(self.world.combines) if i != skip and not c.gone]

    def _plan(self, j: int, goal) -> bool:
        """A path for cart j to ``goal`` (x, y, ...); False (and the cart waits) if none."""
        plan, unit = self.plans[j], self.world.carts[j]
        if self.world.time_s - plan.failed_at < self.config.retry_s:
            return False
        combines = self._combine_xy(skip=plan.combine)
        if plan.combine is not None:
            combines.append(self.world.combines[plan.combine].pose[:2])
        near = 2.0 * self.config.cart_keepout_m  # closer carts: the yield rules, not routes
        others = [
            xy
            for k, u in enumerate(self.world.carts)
            if k != j
            for xy in (u.tr[:2], u.ka[:2])
            if math.dist(xy, unit.tr[:2]) > near
        ]
        try:
            plan.path = self.routes.path(unit.tr[:2], goal[:2], combines, others)
        except RouteError as err:
            self.route_failures += 1
            self.last_route_error = str(err)
            plan.path, plan.failed_at = None, self.world.time_s
            return False
        plan.goal, plan.progress, plan.planned_at = goal, 0, self.world.time_s
        return True

    def _slot(self, i: int, fill: float, back_m: float = 0.0, out_m: float = 0.0):
        """Tractor reference pose and inputs (speed, yaw rate) of the formation slot beside
        combine i now (see :meth:`_slot_at`)."""
        c = self.world.combines[i]
        return self._slot_at(c.pose, fill, back_m, out_m), math.hypot(*c.vel[:2]), c.vel[2]

    def _slot_at(self, pose, fill: float, back_m: float = 0.0, out_m: float = 0.0):
        """Tractor pose (x, y, theta) of the formation slot beside a combine pose: the cart
        axle at the offset, moved from the front of the bin to the back as it fills (the
        bin's front kept ``min_gap_m`` behind the header where it reaches in under the
        header's width), ``back_m`` behind and ``out_m`` further out [m]."""
        w, v = self.world, self.world.vehicles
        xc, yc, tc = pose
        dx, dy = w.offset
        dx += min((2.0 * fill - 1.0) * 0.3 * v.cart.bin_length, self._fill_shift_max) - back_m
        dy += math.copysign(out_m, dy)
        cs, sn = math.cos(tc), math.sin(tc)
        ahead = dx + v.cart.hitch_length + v.hitch_offset
        return (xc + cs * ahead - sn * dy, yc + sn * ahead + cs * dy, tc)

    def _slot_local(self) -> np.ndarray:
        """(k, 2) wheel points [m] in the combine frame of a tractor-cart in the slot, at
        the bin's front and back fill positions, outer wheels 0.5 m wider: those ahead of
        the header or out of the combine's own strip only (the rest is cut before the
        cart gets there)."""
        v, (dx, dy) = self.world.vehicles, self.world.offset
        half_k = 0.5 * v.cart.body_width
        half_t = 0.5 * v.tractor.track + 0.5
        pts = []
        for shift in (-0.3 * v.cart.bin_length, 0.3 * v.cart.bin_length):
            xk = dx + shift
            xt = xk + v.cart.hitch_length + v.hitch_offset
            for x, half in ((xk, half_k), (xt, half_t), (xt + v.tractor.wheelbase, half_t)):
                pts += [(x, dy - half), (x, dy + half)]
        local = np.array(pts)
        cut = (np.abs(local[:, 1]) < 0.5 * v.combine.header_width) & (
            local[:, 0] < v.combine.header_front
        )
        return local[~cut]

    def _slot_xy(self, x: np.ndarray, y: np.ndarray, th: np.ndarray):
        """(n, k) x and (n, k) y [m] of the slot's k wheel points (:meth:`_slot_local`)
        beside each combine pose of ``x``, ``y``, ``th`` (n,) [m, rad]."""
        lx, ly = self._local.T
        cs, sn = np.cos(th)[:, None], np.sin(th)[:, None]
        px, py = cs * lx, sn * lx  # x + cs lx - sn ly, y + sn lx + cs ly, in place
        px += x[:, None]
        px -= sn * ly
        py += y[:, None]
        py += cs * ly
        return px, py

    def _slot_clear(self, poses: np.ndarray) -> np.ndarray:
        """(n,) bool: whether the slot's wheels beside each combine pose (n, 3) are on the
        grid, off standing crop and off holes (as the crop stands now)."""
        return self.world.crop.free_xy(*self._slot_xy(*poses.T)).all(1)

    def _track_poses(self, i: int, times: np.ndarray) -> np.ndarray:
        """(n, 3) poses of combine i at track times ``times`` (within its route) [m, rad]."""
        t, x, y, th = self._tracks[i]
        return np.c_[np.interp(times, t, x), np.interp(times, t, y), np.interp(times, t, th)]

    def _windows(self, i: int, tau0: float, tau1: float, seconds: float, lead_m: float):
        """Start times on a 2 s grid in [tau0, tau1] from which a cart can ride the slot of
        combine i from ``lead_m`` before to ``seconds`` after: the combine runs straight
        (within ``turn_rad``) and the slot stays clear (see :meth:`_slot_clear`)."""
        c = self.world.combines[i]
        back = lead_m / max(math.hypot(*c.vel[:2]), 1.0)
        nb, ns = math.ceil(back / 2.0), max(1, math.ceil(seconds / 2.0))
        # The grid holds tau0 (a check at one track time has its start there); samples
        # before the route's start see the combine at its first pose.
        times = np.arange(tau0 - 2.0 * nb, min(tau1 + seconds, c.track.t_end) + 1e-9, 2.0)
        if len(times) < nb + ns:
            return np.zeros(0)
        # Only starts up to tau1 count: no sample after the last one's window is needed.
        count = int(np.searchsorted(times[nb : len(times) - ns + 1], tau1 + 1e-6, side="right"))
        return self._window_starts(i, times[: nb + ns + count - 1], nb, ns)

    def _window_starts(self, i: int, times: np.ndarray, nb: int, ns: int) -> np.ndarray:
        """:meth:`_windows` on the samples ``times`` [s]: the times ``times[k]`` whose window
        ``times[k - nb : k + ns]`` keeps the combine straight and the slot clear."""
        n, width = len(times), nb + ns
        if n < width:
            return np.zeros(0)
        t, x, y, th = self._tracks[i]
        if n >= 4 * width:
            # A probe every width-th sample: window q holds the probe at q rounded up to a
            # multiple of width, so only windows with a clear probe need every sample.
            probes = self._slot_free(i, times[::width], np.interp(times[::width], t, th))
            if not probes.any():
                return np.zeros(0)  # every window holds a blocked sample
        heading = np.interp(times, t, th)
        if n - width < 4:  # a few windows (a check at one track time): each on its own
            clear = self._slot_free(i, times, heading)
            starts = []
            for q in range(n - width + 1):
                run, h = heading[q : q + width], heading[q + nb]
                swing = max(run.max() - h, h - run.min())  # max |h_i - h_k| in the window
                if clear[q : q + width].all() and swing < self.config.turn_rad:
                    starts.append(times[q + nb])
            return np.array(starts, float)
        h = heading[nb : n - ns + 1]
        top, low = _running(np.maximum, heading, width), _running(np.minimum, heading, width)
        # windows k - nb .. k + ns - 1 that need the slot checked: the straight ones (the
        # largest |h_i - h_k| within turn_rad) with a clear probe
        wanted = np.maximum(top - h, h - low) < self.config.turn_rad
        if n >= 4 * width:
            wanted &= np.repeat(probes, width)[width - 1 : width + n - width]
        if not wanted.any():
            return np.zeros(0)
        look = np.convolve(wanted, np.ones(width, bool)) > 0  # the samples of those windows
        clear = np.zeros(n, bool)  # samples not looked at stand in no wanted window
        clear[look] = self._slot_free(i, times[look], heading[look])
        blocked = np.cumsum(~clear)
        ok = np.empty(n - width + 1, bool)  # no sample in window k - nb .. k + ns - 1 blocked
        ok[0] = blocked[width - 1] == 0
        ok[1:] = blocked[width:] == blocked[:-width]
        return times[nb : n - ns + 1][ok & wanted]

    def _slot_free(self, i: int, times: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """:meth:`_slot_clear` of combine i at track times ``times`` of heading ``heading``."""
        t, x, y, _ = self._tracks[i]
        slot_xy = self._slot_xy(np.interp(times, t, x), np.interp(times, t, y), heading)
        return self.world.crop.free_xy(*slot_xy).all(1)

    def _window_clear(self, i: int, tau: float, seconds: float, lead_m=None) -> bool:
        """Whether a cart can ride in the slot of combine i from ``lead_m`` (default
        ``lead_in_m``) before track time ``tau`` to ``seconds`` after it (see
        :meth:`_windows`)."""
        lead = self.config.lead_in_m if lead_m is None else lead_m
        return self._windows(i, tau, tau, seconds, lead).size > 0

    def _lane_clear(self, i: int, out_m: float, behind_m: float, seconds: float) -> bool:
        """Whether the slot's wheels ``out_m`` further out than the slot of combine i (a
        merging cart's own lane) are off standing crop and holes from ``behind_m`` behind
        the combine's place now to ``seconds`` of track after it (the slot check covers
        the slot only) [m, s]."""
        c = self.world.combines[i]
        back = behind_m / max(math.hypot(*c.vel[:2]), 1.0)
        lo, hi = c.track.t_start, c.track.t_end
        times = np.arange(max(c.tau - back, lo), min(c.tau + seconds, hi) + 1e-9, 1.0)
        poses = self._track_poses(i, times)
        side = math.copysign(out_m, self.world.offset[1])
        poses[:, 0] -= side * np.sin(poses[:, 2])
        poses[:, 1] += side * np.cos(poses[:, 2])
        return bool(self._slot_clear(poses).all())

    def _approach_poses(self, poses: np.ndarray) -> np.ndarray:
        """(n * 5, 3) each combine pose (n, 3) and four more up to ``approach_m`` behind it."""
        backs = np.linspace(0.0, self.config.approach_m, 5)
        x, y, th = (poses[:, k : k + 1] for k in range(3))
        heading = np.repeat(th, len(backs), axis=1)
        shifted = np.stack([x - backs * np.cos(th), y - backs * np.sin(th), heading], axis=-1)
        return shifted.reshape(-1, 3)

    def _standing_clear_all(self, poses: np.ndarray) -> np.ndarray:
        """(n,) bool: whether a cart can come up straight from ``approach_m`` behind to the
        slot of a combine standing at each pose (n, 3), its wheels off standing crop and
        holes."""
        return self._slot_clear(self._approach_poses(poses)).reshape(len(poses), -1).all(1)

    def _standing_clear(self, pose) -> bool:
        """:meth:`_standing_clear_all` of one pose (x, y, theta); the cells under its points
        are kept for the next call at the same pose (a combine standing)."""
        crop, key = self.world.crop, tuple(pose)
        cells = self._standing_cells.get(key)
        if cells is None:
            if len(self._standing_cells) >= 4 * len(self.world.combines):
                self._standing_cells.clear()
            points = self._slot_xy(*self._approach_poses(np.asarray([pose], float)).T)
            cells = self._standing_cells[key] = crop.cells(*points)
        return bool(crop.free_cells(cells).all())

    def _first_cuts(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """:attr:`_route_cuts` of combine i: its route sampled half a cell apart."""
        c, header = self.world.combines[i], self.world.vehicles.combine
        step = 0.5 * self.world.crop.cell_m / max(self._track_speed[i], 0.1)
        times = np.arange(c.track.t_start, c.track.t_end, step)
        cells, pose = self.world.crop.first_cuts(
            self._track_poses(i, times), header.header_front, 0.5 * header.header_width
        )
        return cells, times[pose]

    def _fill_in(self, i: int, kg: float) -> float:
        """Track seconds [s] until combine i cuts ``kg`` more grain, from the standing crop
        its header first covers along its route ahead (:attr:`_route_cuts`; a cell it
        covered before is cut); inf if not within ``horizon_s``."""
        if kg <= 0.0:
            return 0.0
        c, (cells, first_t) = self.world.combines[i], self._route_cuts[i]
        a, b = np.searchsorted(first_t, (c.tau, c.tau + self.config.horizon_s))
        kg_ahead = np.cumsum(self.world.crop.standing_kg(cells[a:b]))
        k = int(np.searchsorted(kg_ahead, kg))
        return float(first_t[a + k] - c.tau) if k < b - a else math.inf

    def _must_wait(self, i: int) -> bool:
        """Whether combine i should stop here for a cart: a cart can reach its slot here,
        and its tank is past ``hold_fill``, or past ``wait_fill`` and would be full (from the
        standing crop ahead, :meth:`_fill_in`) before the next place ahead where one can;
        not while a cart waits ahead for it that it reaches in 0.8 of that time (checked
        every 5 s)."""
        w, c, cfg = self.world, self.world.combines[i], self.config
        checked, verdict = self._wait_check[i]
        if w.time_s - checked < 5.0:
            return verdict
        verdict = False
        cap = c_cap(w)
        if c.tank_kg >= cfg.wait_fill * cap and self._standing_clear(c.pose):
            room_s = self._fill_in(i, cfg.full_fill * cap - c.tank_kg)
            verdict = c.tank_kg >= cfg.hold_fill * cap
            if not verdict and room_s < cfg.horizon_s:
                end = min(c.tau + room_s, c.track.t_end)
                times = np.arange(c.tau + 10.0, end, 5.0)
                reachable = (
                    times.size and self._standing_clear_all(self._track_poses(i, times)).any()
                )
                verdict = not reachable and end < c.track.t_end
            waits = [  # a cart waiting ahead for it that it reaches with room to spare
                p.wait_tau
                for p, u in zip(self.plans, w.carts, strict=True)
                if p.combine == i and u.state == "rendezvous" and p.wait_tau is not None
            ]
            if verdict and waits and min(waits) - c.tau < 0.8 * room_s:
                verdict = False
        self._wait_check[i] = (w.time_s, verdict)
        return verdict

    def _clear_tau(self, i: int, tau: float) -> float | None:
        """The first track time from ``tau`` (within ``horizon_s``) where a cart can merge
        and ride ``straight_s`` in the slot of combine i (see :meth:`_windows`); None if
        none."""
        cfg = self.config
        starts = self._windows(i, tau, tau + cfg.horizon_s, cfg.straight_s, cfg.lead_in_m)
        return float(starts[0]) if starts.size else None

    def _wait_pose(self, j: int, fill: float):
        """Where cart j waits for its moving combine to come by (x, y, theta), or None: its
        slot, ``wait_out_m`` further out, at the first track time after the cart's travel
        from which a cart can merge (:meth:`_clear_tau`). The time is kept (harvesting
        only clears more ground) until the combine has passed it; none found, it is looked
        for again every ``retry_s``."""
        plan, cfg, now = self.plans[j], self.config, self.world.time_s
        i = plan.combine
        c = self.world.combines[i]
        if plan.wait_tau is not None and c.tau > plan.wait_tau + 2.0:
            plan.wait_tau = None  # it came by (or passed before the cart got there)
        if plan.wait_tau is None and now - plan.wait_checked >= cfg.retry_s:
            plan.wait_checked = now
            lead_s = cfg.lead_in_m / max(math.hypot(*c.vel[:2]), 1.0)  # its straight run in
            plan.wait_tau = self._clear_tau(i, c.tau + self._travel_s(j, i) + lead_s)
        if plan.wait_tau is None:
            return None
        return self._slot_at(c.track.pose(plan.wait_tau), fill, 0.0, cfg.wait_out_m)

    def _merge(self, j: int, fill: float) -> tuple[float, float] | None:
        """Cart j's command while it merges beside its moving combine, or None (abort: it
        drops back) once the slot ahead is no longer clear for ``peel_s`` (it stands while
        the combine does). It tracks the slot ``merge_out`` further out (its own lane,
        where it started), closing the gap along no faster than it can brake (half its
        acceleration); the reference steps in at ``merge_rate_m_s`` while the cart rides
        level with it (within 1 m and 0.3 m/s), no other rig within ``cart_keepout_m`` in
        front, and its clearance from the combine is over ``min_gap_m`` + 0.1 m; it
        steps back out while the clearance is under ``min_gap_m``."""
        w, plan, cfg = self.world, self.plans[j], self.config
        i, unit = plan.combine, w.carts[j]
        c = w.combines[i]
        if not self._window_clear(i, c.tau, cfg.peel_s, 0.0):
            return None
        ref, v_ref, w_ref = self._slot(i, fill, out_m=plan.merge_out)
        if v_ref < 0.2:
            return 0.0, 0.0  # it stands (held): so does the cart, out of its way
        x, y, th = unit.tr[:3]
        ahead = math.cos(ref[2]) * (ref[0] - x) + math.sin(ref[2]) * (ref[1] - y)
        speed = unit.tr[3] * math.cos(th) + unit.tr[4] * math.sin(th)
        step, gap = cfg.merge_rate_m_s * w.control_dt, w.gaps[i][j]
        if gap < cfg.min_gap_m:  # clearance shrinking: back out
            plan.merge_out = min(plan.merge_out + step, cfg.wait_out_m + 1.5)
        elif gap > cfg.min_gap_m + 0.1 and abs(ahead) < 1.0 and abs(speed - v_ref) < 0.3:
            others = (k for k in range(len(w.carts)) if k != j)
            if not any(self._ahead(j, k, cfg.cart_keepout_m) for k in others):
                plan.merge_out = max(plan.merge_out - step, 0.0)
        v, omega = samson_control(unit.tr[:3], ref, v_ref, w_ref, self.gains)
        brake = 0.5 * w.vehicles.tractor.max_accel
        v = min(float(v), v_ref + math.sqrt(2.0 * brake * max(ahead, 0.0)))
        return self._command(v, float(omega))

    def _plan_aligned(self, j: int, goal) -> bool:
        """A path to ``goal`` (x, y, theta) whose last ``lead_in_m`` run straight along
        theta, so the cart arrives aligned."""
        x, y, th = goal
        d = self.config.lead_in_m
        if not self._plan(j, (x - d * math.cos(th), y - d * math.sin(th))):
            return False
        plan = self.plans[j]
        if not self.routes.free_at((x, y), self._combine_xy()):
            return True  # the slot is off free ground: the path ends short of it
        tail = np.linspace(0.0, 1.0, max(2, round(d / 2.0)))[1:, None]
        start = plan.path[-1]
        plan.path = np.vstack([plan.path, start + tail * (np.array([x, y]) - start)])
        plan.goal = goal
        return True

    def _track(self, pose, ref, v_ref, w_ref) -> tuple[float, float]:
        v, omega = samson_control(pose, ref, v_ref, w_ref, self.gains)
        return self._command(float(v), float(omega))

    def _command(self, v: float, omega: float) -> tuple[float, float]:
        """World (speed, turn) of a speed and yaw rate."""
        tr = self.world.vehicles.tractor
        v = min(max(v, 0.0), tr.max_speed)
        if self.world.vehicles.tractor_model == "car":
            return v, math.atan2(omega * tr.wheelbase, max(v, 0.5))
        return v, omega

    def _pursue(self, j: int, stop_at_end: bool = True) -> tuple[float, float] | None:
        """Pure pursuit of cart j's path; None once at its end (or near it, if it has got
        no nearer for ``stall_s``: the end lies inside the rig's turning circle)."""
        plan, unit, cfg = self.plans[j], self.world.carts[j], self.config
        if plan.turn is not None:
            out = self._turning(j)
            if out is not None:
                return out
        path = plan.path
        x, y, th = unit.tr[:3]
        k, remaining, ahead = self._path_progress(plan, x, y)
        if remaining < 3.0:
            return None
        tx, ty = path[ahead]
        alpha = wrap_angle(math.atan2(ty - y, tx - x) - th)
        dist = max(math.hypot(tx - x, ty - y), 1.0)
        now = self.world.time_s
        if remaining < plan.best_m - 2.0 or plan.planned_at > plan.best_t:
            plan.best_m, plan.best_t = remaining, now
        if remaining < 3.0 * self.config.turn_radius_m and now - plan.best_t > cfg.stall_s:
            return None  # circling its end, which lies inside its turning circle
        kappa = 2.0 * math.sin(alpha) / dist
        v = self.speed
        v = min(v, math.sqrt(self.config.lateral_accel_m_s2 / max(abs(kappa), 1e-6)))
        if stop_at_end:
            v = min(v, math.sqrt(2.0 * 0.5 * max(remaining - 2.0, 0.0)) + 0.5)
        off = math.hypot(path[k, 0] - x, path[k, 1] - y) > 2.0 * cfg.lookahead_m
        if off and not self._line_free(unit.tr[:2], (tx, ty)):
            plan.path = plan.goal = None  # off its path, across standing crop: plan again
            return 0.0, 0.0
        if abs(alpha) > math.pi / 2:  # behind: turn round where there is room
            side = math.copysign(1.0, alpha)
            if not self._room_to_turn(unit.tr[:3], side):
                side = -side
            if not self._room_to_turn(unit.tr[:3], side):
                out = self._turn_round(j, k)
                if out is not None:
                    return out
                if plan.stuck_since is None:
                    plan.stuck_since, plan.creep_from = now, (x, y)
                if math.dist(plan.creep_from, (x, y)) < cfg.creep_m and self._room_ahead(j):
                    return self._command(cfg.creep_speed_m_s, 0.0)  # on to where it can turn
                if now - plan.stuck_since < self.config.stuck_s:
                    return 0.0, 0.0
                out = self._turn_round(j, k, boxed_in=True)  # over the least crop
                if out is not None:
                    return out
                side = math.copysign(1.0, alpha)  # turn anyway (counted crop)
            v = 1.5
            plan.turning_at = now
            return self._command(v, side * v / self.config.turn_radius_m)
        plan.stuck_since = None
        return self._command(max(v, 1.0), v * kappa)

    def _turn_round(
        self, j: int, k: int, boxed_in: bool = False, onto=None
    ) -> tuple[float, float] | None:
        """Start a multi-point turn (:func:`~graincart.planners.turns.plan_turn`) that
        brings rig j onto its path 2 turning radii on from path point ``k`` (or within 3 m
        and 0.3 rad of the pose ``onto``, (x, y, theta) [m, rad]), over free
        ground (off standing crop and holes, ``clearance_m`` from the other vehicles as they
        stand), or, ``boxed_in``, the turn round where it stands towards that point that
        runs over the least crop; its first command (braking, if it is still moving), or
        None if there is none (tried again
        after ``retry_s``, doubled for each search in a row that failed from where it stands,
        up to ``turn_retry_max_s``)."""
        w, plan, cfg = self.world, self.plans[j], self.config
        now, unit = w.time_s, w.carts[j]
        if math.hypot(*unit.tr[3:5]) > MOVING_M_S:
            return 0.0, 0.0  # a turn starts standing (it is planned from a standing start)
        fails, where = plan.turn_fails[boxed_in]
        if math.dist(where, unit.tr[:2]) > 1.0:
            fails = 0
        wait = min(cfg.retry_s * 2.0**fails, cfg.turn_retry_max_s) if fails else 0.0
        if now - plan.turn_failed_at[boxed_in] < max(wait, cfg.retry_s):
            return None
        path, target, reach = plan.path, k, {}
        if onto is not None:
            goal, reach = tuple(onto), {"reach_m": 3.0, "facing_rad": 0.3}
        else:
            along = np.r_[0.0, np.cumsum(np.hypot(*np.diff(path[k:], axis=0).T))]
            target = min(k + int(np.searchsorted(along, 2.0 * cfg.turn_radius_m)), len(path) - 1)
            a, b = path[max(target - 2, 0)], path[min(target + 2, len(path) - 1)]
            goal = (*path[target], math.atan2(b[1] - a[1], b[0] - a[0]))
        if boxed_in:  # turn round where it stands, to face its path
            x, y = unit.tr[:2]
            goal = (x, y, math.atan2(path[target][1] - y, path[target][0] - x))
        start = (*unit.tr[:3], unit.ka[2])
        free, open_ground = self._turn_ground(j)
        if boxed_in:  # over crop, within 3 turning radii of where it stands

            def near(pts: np.ndarray) -> np.ndarray:
                reach = 3.0 * cfg.turn_radius_m
                return open_ground(pts) & (np.hypot(*(pts - unit.tr[:2]).T) <= reach)

            turn = plan_turn(self._rig, start, goal, free, 400.0, open_ground=near)
        else:
            turn = plan_turn(self._rig, start, goal, free, **reach)
        if turn is None or not turn.moves:
            plan.turn_failed_at[boxed_in] = now
            plan.turn_fails[boxed_in] = (fails + 1, tuple(unit.tr[:2]))
            return None
        plan.turn, plan.turn_move, plan.turn_done_m = turn, 0, 0.0
        plan.turn_at, plan.turn_since = tuple(unit.tr[:2]), now
        plan.turn_path, plan.turn_k = (None, k) if onto is not None else (path, target)
        self.turns += 1
        return self._turning(j)

    def _line_free(self, a, b) -> bool:
        """Whether the straight line from ``a`` to ``b`` (x, y) [m] is off standing crop and
        holes (sampled every metre)."""
        n = max(2, math.ceil(math.dist(a, b)) + 1)
        f = np.linspace(0.0, 1.0, n)[:, None]
        return bool(self.world.crop.free_points(np.asarray(a) + f * (np.subtract(b, a))).all())

    def _turn_ground(self, j: int):
        """Rig j's turn-search tests, (n, 2) points [m] -> (n,) bool: ``free`` (off standing
        crop and holes, more than ``clearance_m`` from every other vehicle's footprint as
        it stands now, or than rig j's distance less 0.7 m if it stands closer, but no
        less than the shield's margin plus 0.1 m, so that the shield lets its moves by) and
        ``open_ground`` (the same, standing crop allowed). The vehicles are rasterised once
        on cells of ``TURN_CELL_M``, each cell blocked whose centre lies within the gap plus
        half its diagonal (a point in a clear cell keeps the gap)."""
        w, crop = self.world, self.world.crop
        bodies = [self._rig_polygon(u) for k, u in enumerate(w.carts) if k != j]
        bodies += [self._combine_polygon(c) for c in w.combines if not c.gone]
        gap = self.config.clearance_m
        if bodies:  # a rig standing closer than that may keep its distance
            mine = self._rig_polygon(w.carts[j])
            near = min(mine.distance(b) for b in bodies) - 0.7
            gap = min(gap, max(near, self.shield.margin_m + 0.1))  # one the shield lets by
        pad = gap + TURN_CELL_M / math.sqrt(2.0)
        rasters = [_raster(body.buffer(pad), TURN_CELL_M) for body in bodies]

        def clear(pts: np.ndarray) -> np.ndarray:
            ok = crop.open_points(pts)
            for x0, y0, blocked in rasters:
                bx = np.floor((pts[:, 0] - x0) / TURN_CELL_M).astype(np.int64)
                by = np.floor((pts[:, 1] - y0) / TURN_CELL_M).astype(np.int64)
                inside = (bx >= 0) & (bx < blocked.shape[1]) & (by >= 0) & (by < blocked.shape[0])
                ok[inside] &= ~blocked[by[inside], bx[inside]]
            return ok

        def free(pts: np.ndarray) -> np.ndarray:
            return crop.free_points(pts) & clear(pts)

        return free, clear

    def _rig_polygon(self, unit) -> shapely.Geometry:
        """The tractor's body and the cart's (bin length, wheel width) as one shape."""
        tractor, cart = self._rig_corners
        return shapely.union(_placed(unit.tr[:3], tractor), _placed(unit.ka[:3], cart))

    def _combine_polygon(self, combine) -> shapely.Geometry:
        """A combine's body and header as one shape."""
        outline = self.world.vehicles.combine.outline()
        return shapely.union(*(_placed(combine.pose, outline[k]) for k in ("body", "header")))

    def _turning(self, j: int) -> tuple[float, float] | None:
        """Rig j's command on its multi-point turn: each move's feedback law (as planned)
        at 1.5 m/s forward or ``reverse_speed_m_s`` back, slowing to its end; None once the
        turn is done or has overrun its time (then pursuit resumes at the turn's target)."""
        w, plan, cfg = self.world, self.plans[j], self.config
        unit, turn = w.carts[j], plan.turn
        plan.turn_done_m += math.dist(unit.tr[:2], plan.turn_at)
        plan.turn_at = tuple(unit.tr[:2])
        moves = turn.moves
        if plan.turn_move < len(moves) and plan.turn_done_m >= moves[plan.turn_move][2]:
            plan.turn_move, plan.turn_done_m = plan.turn_move + 1, 0.0
        overrun = w.time_s - plan.turn_since > 30.0 + 2.0 * sum(m[2] for m in moves)
        if plan.turn_move >= len(moves) or overrun:
            if plan.turn_path is plan.path:
                plan.progress = plan.turn_k
            plan.turn = None
            return None
        direction, steer, metres = moves[plan.turn_move]
        kappa = float(curvature(self._rig, direction, steer, self._hitch(j)))
        top = 1.5 if direction > 0 else cfg.reverse_speed_m_s
        v = direction * min(top, 0.3 + math.sqrt(max(metres - plan.turn_done_m, 0.0)))
        if w.vehicles.tractor_model == "car":
            return v, math.atan(kappa * w.vehicles.tractor.wheelbase)
        return v, v * kappa

    def _path_progress(self, plan: _CartPlan, x: float, y: float):
        """(k, remaining [m], ahead) on ``plan.path`` of a tractor at (x, y): the nearest of
        the 20 points from ``plan.progress`` on (which it moves to), the distance to the
        path's end through the points after it, and the first point from k on
        ``lookahead_m`` or more away (or the last). Distances only of the points looked at
        (most often the 40 from the progress on); the length of the path after k is kept
        while k stays."""
        path, k0, last = plan.path, plan.progress, len(plan.path) - 1

        def dist(a: int, b: int) -> np.ndarray:
            return np.hypot(path[a:b, 0] - x, path[a:b, 1] - y)

        span = 40
        near = dist(k0, k0 + span)
        k = plan.progress = k0 + int(np.argmin(near[:20]))
        if k >= last - 1:
            remaining = near[last - k0]  # (last < k0 + 20 here)
        else:
            if plan.rest is None or plan.rest[0] is not path or plan.rest[1] != k:
                plan.rest = (path, k, np.hypot(*np.diff(path[k:], axis=0).T).sum())
            remaining = float(near[k - k0] + plan.rest[2])
        ahead, d = k, near[k - k0 :]
        while True:
            far = np.flatnonzero(d >= self.config.lookahead_m)
            if far.size:
                return k, remaining, min(ahead + int(far[0]), last)
            ahead += len(d)
            if ahead >= last:
                return k, remaining, last
            d = dist(ahead, ahead + span)

    def _room_ahead(self, j: int) -> bool:
        """Whether the ``lookahead_m`` + 4 m in front of tractor j are clear (see
        :meth:`_strip_clear`)."""
        w = self.world
        front = w.vehicles.tractor.body_front
        along = front + np.arange(0.0, self.config.lookahead_m + 4.0 + 1e-9, 1.0)
        return self._strip_clear(j, w.carts[j].tr[:3], along)

    def _room_to_turn(self, pose, side: float) -> bool:
        """Whether a rig at ``pose`` can turn round (half a circle of ``turn_radius_m`` to
        the left, ``side`` = 1, or right) with its tractor and the cart's off-tracking off
        standing crop and holes, and clear of the other rigs' tractors and carts."""
        r = self.config.turn_radius_m
        half = 0.5 * self.world.vehicles.cart.body_width + self.config.clearance_m
        x, y, th = pose
        cx, cy = x - side * r * math.sin(th), y + side * r * math.cos(th)
        a = th - side * math.pi / 2 + side * np.linspace(0.0, math.pi, 13)[:, None]
        radii = np.array([r - half - 2.0, r, r + half])
        pts = np.stack([cx + radii * np.cos(a), cy + radii * np.sin(a)], axis=-1).reshape(-1, 2)
        if not self.world.crop.free_points(pts).all():
            return False
        own = [k for k, u in enumerate(self.world.carts) if math.dist(u.tr[:2], (x, y)) <= 1.0]
        return self._clear_of_rigs(pts, half + 2.0, own[0] if own else None, combines=True)

    def _approach(self, j: int, ref) -> tuple[float, float]:
        """Slow pursuit of a standing reference pose (the combine has stopped), aiming at a
        point on its line halfway back, so the cart comes in straight from behind."""
        x, y, th = self.world.carts[j].tr[:3]
        cs, sn = math.cos(ref[2]), math.sin(ref[2])
        behind = cs * (ref[0] - x) + sn * (ref[1] - y)
        if behind < 0.3:
            return 0.0, 0.0
        ax, ay = ref[0] - 0.5 * behind * cs, ref[1] - 0.5 * behind * sn
        dist = math.hypot(ax - x, ay - y)
        alpha = wrap_angle(math.atan2(ay - y, ax - x) - th)
        v = min(2.0, 0.5 * behind)
        return self._command(v, v * 2.0 * math.sin(alpha) / max(dist, 1.0))

    def _follow_slot(self, j: int, ref, v_ref: float, w_ref: float) -> tuple[float, float]:
        unit = self.world.carts[j]
        if v_ref < 0.2:
            return self._approach(j, ref)
        return self._track(unit.tr[:3], ref, v_ref, w_ref)

    def _drive(self, j: int) -> tuple[float, float]:
        w, plan, unit = self.world, self.plans[j], self.world.carts[j]
        state, now, cfg = unit.state, w.time_s, self.config
        cap = w.vehicles.cart.capacity_kg
        fill = unit.cart_kg / cap
        if state == "called":
            self._set(j, "rendezvous")
            state = "rendezvous"
        if state == "rendezvous" and now - plan.since > cfg.rendezvous_timeout_s:
            plan.combine, plan.path, plan.goal = None, None, None  # give the call back
            self._set(j, "staged")
            return 0.0, 0.0
        if state == "rendezvous":
            i = plan.combine
            c = w.combines[i]
            slot, v_ref, w_ref = self._slot(i, fill)
            x, y, th = unit.tr[:3]
            tc = c.pose[2]
            along = math.cos(tc) * (x - slot[0]) + math.sin(tc) * (y - slot[1])
            across = -math.sin(tc) * (x - slot[0]) + math.cos(tc) * (y - slot[1])
            aligned = abs(wrap_angle(th - tc)) < 0.4
            close = -2.0 * cfg.approach_m < along < 1.0 and abs(across) < cfg.wait_out_m + 1.5
            standing = v_ref < 0.2
            outward = across * math.copysign(1.0, w.offset[1])  # (>= 1 m: clear of the header)
            merge_out = min(max(outward, 1.0), cfg.wait_out_m + 1.5)
            if standing:
                ready = self._standing_clear(c.pose)
            else:  # (and the time to catch up from behind, at about 3 m/s more than it)
                catch_up = max(-along, 0.0) / 3.0
                ready = close and aligned and self._window_clear(i, c.tau, cfg.merge_s + catch_up)
                ready = ready and self._lane_clear(i, merge_out, max(-along, 0.0), cfg.merge_s)
            if close and aligned and ready:
                plan.turn = None
                self._set(j, "unloading")
                w.set_auger(i, "auto")
                plan.wait_tau = None
                if standing:
                    return self._follow_slot(j, slot, v_ref, w_ref)
                plan.merge_out = merge_out
                return self._merge(j, fill) or (0.0, 0.0)
            behind = self._slot_at(c.pose, fill, cfg.approach_m)
            if plan.path is None or now - plan.planned_at > cfg.replan_s:
                wait = None
                if standing:  # come up behind it, if its slot is clear
                    if self._standing_clear(c.pose):
                        wait = behind
                else:  # wait beside its path ahead, out of its way, and let it come by
                    wait = self._wait_pose(j, fill)
                if wait is None:
                    plan.path = plan.goal = None
                elif (
                    plan.path is None
                    or plan.goal is None
                    or math.dist(plan.goal[:2], wait[:2]) > cfg.replan_m
                ):
                    self._plan_aligned(j, wait)
            if plan.path is None:
                return (0.0, 0.0)
            out = self._pursue(j)
            if out is None:
                if standing:
                    if not (close and aligned):  # held off behind it: turn to come in straight
                        out = self._turn_round(j, plan.progress, onto=behind)
                    return self._approach(j, slot) if out is None else out
                return 0.0, 0.0
            return out
        if state == "unloading":
            i = plan.combine
            c = w.combines[i]
            empty = c.tank_kg <= 0.0 and c.state != "idle"
            if unit.cart_kg > plan.flow_kg or plan.flow_t < plan.since:
                plan.flow_kg, plan.flow_t = unit.cart_kg, now
            stuck = now - plan.flow_t > cfg.no_flow_timeout_s  # no grain: give up, try again
            merging = plan.merge_out > 0.0
            command = self._merge(j, fill) if merging else None
            if not merging and not plan.hold and not self._window_clear(i, c.tau, cfg.peel_s, 0.0):
                plan.hold = True  # unload it standing before its turn or standing crop
                plan.hold_since = now
            if fill >= cfg.depart_fill or empty or stuck or (merging and command is None):
                plan.hold, plan.gave_up = False, stuck and not empty
                if plan.gave_up:  # its auger cannot reach this cart here: another first
                    self._failed[(j, i)] = now
                w.set_auger(i, "off")
                self._set(j, "departing")
                xc, yc, tc = c.pose
                plan.frame = (xc, yc, tc, math.hypot(*c.vel[:2]))
                plan.depart_out, plan.merge_out = plan.merge_out, 0.0  # (an aborted merge)
                state = "departing"
            elif merging:
                return command
            else:
                w.set_auger(i, "auto")
                stopping = (c.tank_kg >= 0.97 * c_cap(w) and not c.flowing) or (
                    c.tau + cfg.peel_s > c.track.t_end or plan.hold
                )
                moving = math.hypot(*c.vel[:2]) > 0.2
                back = cfg.stop_margin_m if stopping and moving else 0.0
                out = 0.0 if moving else cfg.standing_out_m
                ref, v_ref, w_ref = self._slot(i, fill, back_m=back, out_m=out)
                v, turn = self._follow_slot(j, ref, v_ref, w_ref)
                if w.gaps[i][j] < cfg.min_gap_m and v > v_ref:
                    v = v_ref  # closing in on the combine: no faster than it
                th = unit.tr[2]
                for k, other in enumerate(w.carts):
                    if k != j and self._ahead(j, k, cfg.cart_keepout_m):
                        along = other.tr[3] * math.cos(th) + other.tr[4] * math.sin(th)
                        v = min(v, max(along, 0.0))  # a rig in front: no faster than it
                return v, turn
        if state == "departing":
            i = plan.combine
            t = now - plan.since
            xc, yc = plan.frame[:2]
            apart = math.hypot(unit.tr[0] - xc, unit.tr[1] - yc) > 2.0 * cfg.approach_m
            if t >= cfg.depart_s or apart:  # apart: held off it, nothing to drop back from
                c = w.combines[i]
                again = fill < 0.8 * cfg.depart_fill and c.tank_kg > 0.2 * c_cap(w)
                plan.path = plan.goal = None
                if again and not plan.gave_up:
                    self._set(j, "called")
                    return 0.0, 0.0
                plan.combine = None
                if plan.gave_up and fill < 0.5:  # room left: free for the dispatcher
                    self._set(j, "returning")
                    return 0.0, 0.0
                plan.truck = self._nearest_truck(j)
                self._set(j, "to_truck")
                state = "to_truck"
            else:
                xc, yc, tc, v0 = plan.frame
                dx, dy = w.offset
                v = w.vehicles
                cs, sn = math.cos(tc), math.sin(tc)
                if v0 > 0.2:  # drop back (at 0.7 of its speed) in its slot's lane, and
                    # never past where the combine's slot is less that drop (it may stop)
                    c = w.combines[i]
                    moved = cs * (c.pose[0] - xc) + sn * (c.pose[1] - yc)
                    speed, out = 0.7 * v0, plan.depart_out
                    run = min(speed * t, moved - 0.3 * v0 * t)
                elif plan.depart_out > 0.0:  # a merge given up by a standing combine: back
                    return self._reverse(j) if self._can_reverse(j) else (0.0, 0.0)
                else:  # beside a standing combine: straight on past its header
                    speed, out = 1.5, max(cfg.standing_out_m, plan.depart_out)
                    run = speed * t
                ahead = dx + v.cart.hitch_length + v.hitch_offset + run
                dy += math.copysign(out, dy)
                ref = (xc + cs * ahead - sn * dy, yc + sn * ahead + cs * dy, tc)
                x, y = unit.tr[:2]
                if cs * (ref[0] - x) + sn * (ref[1] - y) < -1.0 and self._can_reverse(j):
                    return self._reverse(j)  # the combine stopped: back to behind its slot
                return self._track(unit.tr[:3], ref, speed, 0.0)
        if state == "to_truck":
            truck = w.trucks[plan.truck]
            if plan.path is None or now - plan.planned_at > 4 * cfg.replan_s:
                self._plan(j, (truck.x, truck.y))
            if plan.path is None:
                return 0.0, 0.0
            xk, yk, tk = unit.ka[:3]
            bx, by = xk + w._bcx * math.cos(tk), yk + w._bcx * math.sin(tk)
            near = math.hypot(bx - truck.x, by - truck.y) < 0.8 * truck.reach_m
            taken = any(
                p.truck == plan.truck and u.state == "dumping"
                for p, u in zip(self.plans, w.carts, strict=True)
            )
            if taken and math.hypot(bx - truck.x, by - truck.y) < 3.0 * truck.reach_m:
                return 0.0, 0.0  # wait for the truck
            out = None if near else self._pursue(j)
            if out is None:
                if near:
                    self._set(j, "dumping")
                    return 0.0, 0.0
                self._plan(j, (truck.x, truck.y))
                return 1.0, 0.0
            return out
        if state == "dumping":
            if unit.cart_kg <= 0.0:
                plan.truck, plan.path = None, None
                self._set(j, "returning")
            return 0.0, 0.0
        if state == "returning":
            goal = self.staging[j]
            if plan.path is None:
                self._plan(j, goal)
            if plan.path is None:
                return 0.0, 0.0
            out = self._pursue(j)
            if out is None:
                self._set(j, "staged")
                return 0.0, 0.0
            return out
        return 0.0, 0.0  # staged

    def _nearest_truck(self, j: int) -> int:
        w = self.world
        x, y = w.carts[j].tr[:2]
        ready = [k for k in range(len(w.trucks)) if w.truck_ready(k)] or range(len(w.trucks))
        return min(ready, key=lambda k: math.hypot(w.trucks[k].x - x, w.trucks[k].y - y))
