"""A whole field harvested by N combines and M tractor-carts with the model-based fleet
baseline (:mod:`graincart.envs.fleet_control`): the run, its metrics, a map and a Gantt
chart. ``graincart harvest`` is the command line of :func:`run_harvest`.

The fleet world comes from :func:`graincart.envs.fleet_setup.build_fleet`.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graincart.atomic import atomic_path
from graincart.envs.fleet_control import FleetController
from graincart.envs.fleet_setup import TIME_LIMIT_EXTRA_S, TIME_LIMIT_FACTOR, build_fleet
from graincart.envs.world import CART_STATES, COMBINE_STATES, World
from graincart.field.boundaries import Field
from graincart.field.coverage import HarvestPlan
from graincart.field.yieldmap import YieldMap
from graincart.vehicles import VehicleSet

RECORD_DT_S = 1.0
"""Path samples for the map, every this many simulated seconds."""
VIDEO_DT_S = 6.0
"""One video frame every this many simulated seconds (a 900 s stretch: 150 frames)."""
VIDEO_LEAD_S = 30.0
VIDEO_TAIL_S = 60.0
VIDEO_CAP_S = 900.0
"""The stretch: from this long before cart 0's first rendezvous to this long after it first
leaves "unloading", at most this long [s]."""
VIDEO_VIEW_M = (160.0, 100.0)
"""The video's window (width, height) [m], centred on cart 0 (4.6 px/m in 960 x 600 px)."""
VIDEO_SIZE_PX = (960, 600)
VIDEO_FRAME_MS = 100
"""Each frame shows this long in the GIF [ms] (6 simulated s: 60 times real time)."""


@dataclass
class HarvestResult:
    """A finished run: the summary metrics, the plan, the world and the recorded paths."""

    summary: dict
    plan: HarvestPlan
    world: World
    paths: dict = field(repr=False)
    waits: list = field(repr=False)
    video: Stretch | None = field(default=None, repr=False)


class Stretch:
    """Frames of cart 0's first unload cycle, drawn by :class:`FleetRenderer` in a window
    that follows the cart: from ``VIDEO_LEAD_S`` before it first enters "rendezvous" to
    ``VIDEO_TAIL_S`` after it first leaves "unloading", at most ``VIDEO_CAP_S``, one frame
    every ``VIDEO_DT_S`` [s]. Call :meth:`step` after every world step; it only reads the
    world. ``times`` [s] and ``frames`` ((height, width, 3) uint8) are the frames kept."""

    def __init__(self, world: World, polygon):
        from collections import deque

        from graincart.envs.rendering import FleetRenderer

        self.world = world
        self.renderer = FleetRenderer(world, polygon, VIDEO_SIZE_PX, view=VIDEO_VIEW_M)
        self.times, self.frames = [], []
        self._lead = deque(maxlen=math.ceil(VIDEO_LEAD_S / VIDEO_DT_S) + 1)  # (time, frame)
        self._next, self._end, self.finished = 0.0, math.inf, False
        self.started_s = self._state = None  # started_s: cart 0's first rendezvous [s]

    def step(self) -> None:
        w = self.world
        now, state = w.time_s, w.carts[0].state
        if self.started_s is None and state == "rendezvous":
            self.started_s = now
            self._end = now - VIDEO_LEAD_S + VIDEO_CAP_S
            kept = [(t, f) for t, f in self._lead if t >= now - VIDEO_LEAD_S - 1e-9]
            self.times, self.frames = [t for t, _ in kept], [f for _, f in kept]
        elif self.started_s is not None and self._state == "unloading" and state != "unloading":
            self._end = min(self._end, now + VIDEO_TAIL_S)
        self._state = state
        if now > self._end:
            self.finished = True
        elif now >= self._next:
            self._next += VIDEO_DT_S
            self.renderer.draw(centre=w.carts[0].ka[:2])
            frame = self.renderer.rgb_array()
            if self.started_s is None:
                self._lead.append((now, frame))
            else:
                self.times.append(now)
                self.frames.append(frame)


def run_harvest(
    field_: Field,
    yield_map: YieldMap | None = None,
    *,
    combines: int = 2,
    carts: int = 2,
    trucks: int = 1,
    truck_points=None,
    dispatcher: str = "heuristic",
    seed: int = 0,
    vehicles: VehicleSet | None = None,
    progress: bool = False,
    video: bool = False,
) -> HarvestResult:
    """Harvest ``field_`` (see the module docstring) and return the result.

    Args:
        field_: the field; yield_map: its yield (default: procedural, seeded by ``seed``).
        combines, carts, trucks: fleet sizes; ``truck_points`` (x, y) [m] on the field edge
            replace the evenly spread ones.
        dispatcher: ``"heuristic"`` or ``"optimising"``.
        seed: the world's random seed (and the procedural yield's).
        vehicles: the vehicle set (default full-scale).
        progress: show a tqdm progress bar of simulated time.
        video: record a :class:`Stretch` (``result.video``; write it with :func:`save_video`).
    """
    setup = build_fleet(
        field_,
        yield_map,
        combines=combines,
        carts=carts,
        trucks=trucks,
        truck_points=truck_points,
        seed=seed,
        vehicles=vehicles,
    )
    world, lower_bound, staging = setup.world, setup.lower_bound_s, setup.staging
    crop = world.crop
    trajectories, plan = world.trajectories, setup.plan
    v = world.vehicles
    controller = FleetController(world, dispatcher, staging=staging, opening_s=setup.opening_s)
    limit = TIME_LIMIT_FACTOR * lower_bound + TIME_LIMIT_EXTRA_S
    paths = {("combine", i): [] for i in range(combines)}
    paths.update({("cart", j): [] for j in range(carts)})
    waits, departures = [], []
    min_clearance = math.inf
    next_record = 0.0
    start = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(lower_bound), unit="sim s", desc="harvest", leave=False)
    states = [u.state for u in world.carts]
    stretch = Stretch(world, field_.polygon) if video else None
    try:
        while world.time_s < limit and not controller.done():
            commands, scales = controller.act()
            world.step_fleet(commands, scales)
            min_clearance = min(min_clearance, world.min_clearance_m)
            if stretch is not None and not stretch.finished:
                stretch.step()
            for j, unit in enumerate(world.carts):
                if unit.state != states[j] and unit.state == "departing":
                    departures.append(unit.cart_kg / v.cart.capacity_kg)
                states[j] = unit.state
            if world.time_s >= next_record:
                next_record += RECORD_DT_S
                for i, c in enumerate(world.combines):
                    paths[("combine", i)].append((*c.pose[:2], c.state))
                    if c.held:
                        waits.append(c.pose[:2])
                for j, unit in enumerate(world.carts):
                    paths[("cart", j)].append((*unit.tr[:2], unit.state))
                if bar is not None:
                    bar.update(min(round(world.time_s), bar.total) - bar.n)  # throttled
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    done_times = [t for t, kind, _, st in world.log if kind == "combine" and st == "done"]
    finished = all(c.state == "done" for c in world.combines)
    field_time = max(done_times) if finished and done_times else None
    led = world.ledger()
    routes = [t.t_end - t.t_start for t in trajectories]
    idle = [c.idle_s + s for c, s in zip(world.combines, controller.stop_s, strict=True)]
    summary = {
        "field": field_.source,
        "combines": combines,
        "carts": carts,
        "trucks": trucks,
        "dispatcher": dispatcher,
        "seed": seed,
        "finished": finished,
        "field_time_s": field_time,
        "lower_bound_field_time_s": lower_bound,
        "sim_time_s": world.time_s,
        "combine_idle_s": idle,
        "combine_efficiency": sum(routes) / (sum(routes) + sum(idle)),
        "harvested_kg": led["harvested_kg"],
        "delivered_kg": led["delivered_kg"],
        "spilled_kg": led["spilled_kg"],
        "in_carts_kg": led["in_carts_kg"],
        "in_tanks_kg": led["in_tanks_kg"],
        "mass_balance_error_kg": led["initial_kg"]
        + led["harvested_kg"]
        - led["in_tanks_kg"]
        - led["in_carts_kg"]
        - led["delivered_kg"]
        - led["spilled_kg"],
        "spilled_frac": led["spilled_kg"] / led["harvested_kg"] if led["harvested_kg"] else 0.0,
        "collisions": world.state().collisions,
        "min_clearance_m": min_clearance if math.isfinite(min_clearance) else None,
        "crop_run_over_m2": crop.crop_run_over_m2,
        "trafficked_area_frac": crop.trafficked_area_m2 / crop.field_area_m2,
        "cart_distance_m": [u.distance_m for u in world.carts],
        "unloads": sum(1 for _, k, _, st in world.log if k == "cart" and st == "unloading"),
        "mean_fill_at_departure": float(np.mean(departures)) if departures else None,
        "field_area_ha": field_.area_ha,
        "harvested_area_ha": crop.harvested_area_m2 / 1e4,
        "plan_coverage_frac": plan.coverage_fraction,
        "route_failures": controller.route_failures,
        "wall_s": wall,
        "sim_s_per_wall_s": world.time_s / wall if wall > 0 else None,
    }
    if stretch is not None and stretch.started_s is None:
        stretch = None  # cart 0 never went to a combine: no stretch to show
    return HarvestResult(summary, plan, world, paths, waits, stretch)


# ---------------------------------------------------------------------- outputs
STATE_COLOURS = {
    "staged": "#7f7f7f",
    "called": "#bcbd22",
    "rendezvous": "#1f77b4",
    "unloading": "#2ca02c",
    "departing": "#9467bd",
    "to_truck": "#ff7f0e",
    "dumping": "#393b79",
    "returning": "#17becf",
    "harvesting": "#8c564b",
    "idle": "#e41a1c",
    "stopped": "#bbbbbb",
    "done": "#000000",
}
"""Colour of every cart and combine state in the map and the Gantt chart."""
assert set(STATE_COLOURS) >= set(CART_STATES) | set(COMBINE_STATES)


def _save(fig, path: Path) -> Path:
    """Write a matplotlib figure atomically (temp file + rename) and close it."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def save_map(result: HarvestResult, path: str | Path) -> Path:
    """The field, its swaths, every vehicle's path coloured by its state and where the
    combines waited (red crosses), trucks (black squares)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    plan, world = result.plan, result.world
    fig, ax = plt.subplots(figsize=(10, 7))
    poly = plan.field.polygon
    for part in getattr(poly, "geoms", [poly]):
        ax.fill(*part.exterior.xy, color="#f3e6b3", zorder=0)
        for hole in part.interiors:
            ax.fill(*hole.xy, color="#9ecae1", zorder=1)
    for line in plan.swaths:
        ax.plot(*line.xy, color="#d9c27a", lw=0.5, zorder=1)
    for (kind, _), samples in result.paths.items():
        if len(samples) < 2:
            continue
        xy = np.array([s[:2] for s in samples], float)
        colours = [STATE_COLOURS[s[2]] for s in samples[1:]]
        width = 0.6 if kind == "combine" else 1.4
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        ax.add_collection(LineCollection(segments, colors=colours, linewidths=width, zorder=2))
    if result.waits:
        w = np.array(result.waits)
        ax.scatter(
            w[:, 0], w[:, 1], marker="x", color="red", s=25, zorder=4, label="combine waited"
        )
    for k, truck in enumerate(world.trucks):
        ax.scatter(truck.x, truck.y, marker="s", color="black", s=40, zorder=5)
        ax.annotate(
            f"truck {k}", (truck.x, truck.y), fontsize=7, xytext=(4, 4), textcoords="offset points"
        )
    handles = [
        plt.Line2D([], [], color=STATE_COLOURS[s], lw=2, label=s)
        for s in (*CART_STATES, "harvesting", "idle", "done")
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    s = result.summary
    bound = _fmt_time(s["lower_bound_field_time_s"])
    ax.set_title(
        f"{s['combines']} combines, {s['carts']} carts, {s['dispatcher']}: field time "
        f"{_fmt_time(s['field_time_s'])} (no-wait bound {bound}), idle "
        f"{sum(s['combine_idle_s']):.0f} s (red x: a combine waited)",
        fontsize=9,
    )
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return _save(fig, Path(path))


def _fmt_time(seconds) -> str:
    return "unfinished" if seconds is None else f"{seconds / 60:.1f} min"


def save_gantt(result: HarvestResult, path: str | Path) -> Path:
    """Every machine's states over time (one row per combine and cart)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    world = result.world
    rows = [("combine", i) for i in range(len(world.combines))]
    rows += [("cart", j) for j in range(len(world.carts))]
    fig, ax = plt.subplots(figsize=(11, 0.5 * len(rows) + 1.5))
    end = world.time_s
    for r, (kind, index) in enumerate(rows):
        changes = [(t, st) for t, k, i, st in world.log if k == kind and i == index]
        for (t0, st), (t1, _) in zip(changes, [*changes[1:], (end, None)], strict=True):
            if t1 > t0:
                ax.broken_barh([(t0 / 60, (t1 - t0) / 60)], (r - 0.4, 0.8), color=STATE_COLOURS[st])
    ax.set_yticks(range(len(rows)), [f"{k} {i}" for k, i in rows])
    ax.invert_yaxis()
    ax.set_xlabel("time [min]")
    used = {st for _, _, _, st in world.log}
    handles = [
        plt.Rectangle((0, 0), 1, 1, color=STATE_COLOURS[s], label=s)
        for s in STATE_COLOURS
        if s in used
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("machine states", fontsize=9)
    return _save(fig, Path(path))


def save_video(result: HarvestResult, path: str | Path) -> dict | None:
    """Write the run's :class:`Stretch` as a GIF, atomically; its summary entry (path, first
    and last frame's time [s], frames), or None where the run recorded none."""
    stretch = result.video
    if stretch is None:
        return None
    import imageio.v2 as imageio

    path = Path(path)
    with atomic_path(path) as tmp:
        imageio.mimsave(tmp, stretch.frames, format="GIF", duration=VIDEO_FRAME_MS, loop=0)
    return {
        "path": str(path),
        "t0_s": stretch.times[0],
        "t1_s": stretch.times[-1],
        "frames": len(stretch.frames),
    }


def write_summary(summary: dict, path: str | Path) -> Path:
    """summary.json, atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return path
