"""Simulated seconds per wall second of the whole-field world with the model-based fleet
baseline, for fleets of 1x1, 2x2 and 4x3 (combines x carts), on one core.

Each fleet is built on the embedded default field (its harvest plan and crop grid are not
timed), then the world and the baseline controller run ``--sim-s`` simulated seconds from
the start of the harvest. ``--json`` prints one object a line per fleet with ``combines``,
``carts``, ``sim_s_per_wall_s`` and the share of the time in the world's physics and in the
controller; ``--repeat N`` keeps each fleet's fastest of N runs (other jobs on a shared
machine only ever slow a run down); ``--profile`` prints where the time goes (cProfile, own
time) for one fleet.

Usage::

    .venv/bin/python benchmarks/field_speed.py [--sim-s 600] [--repeat 1] [--json]
    .venv/bin/python benchmarks/field_speed.py --profile 2x2
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import time

from graincart.envs.fleet_control import FleetController
from graincart.envs.fleet_setup import build_fleet
from graincart.field.boundaries import default_field

FLEETS = ((1, 1), (2, 2), (4, 3))


def measure(combines: int, carts: int, sim_s: float) -> dict:
    """Run one fleet for ``sim_s`` simulated seconds; its speed and time shares."""
    setup = build_fleet(default_field(), combines=combines, carts=carts)
    world = setup.world
    controller = FleetController(world, "heuristic", staging=setup.staging)
    physics = control = 0.0
    steps = round(sim_s / world.control_dt)
    for _ in range(steps):
        t0 = time.process_time()
        commands, scales = controller.act()
        t1 = time.process_time()
        world.step_fleet(commands, scales)
        t2 = time.process_time()
        control += t1 - t0
        physics += t2 - t1
    wall = physics + control  # CPU seconds of this process (one core)
    return {
        "combines": combines,
        "carts": carts,
        "sim_s": world.time_s,
        "wall_s": wall,
        "sim_s_per_wall_s": world.time_s / wall,
        "world_share": physics / wall,
        "controller_share": control / wall,
    }


def profile(combines: int, carts: int, sim_s: float, top: int = 25) -> str:
    """cProfile of one fleet's run, sorted by own time."""
    profiler = cProfile.Profile()
    profiler.enable()
    measure(combines, carts, sim_s)
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-s", type=float, default=600.0, help="simulated seconds per fleet")
    parser.add_argument("--json", action="store_true", help="one JSON object a line per fleet")
    parser.add_argument(
        "--repeat", type=int, default=1, help="each fleet's fastest of this many runs"
    )
    parser.add_argument("--profile", metavar="NxM", help="print a cProfile of this fleet and exit")
    args = parser.parse_args(argv)
    if not args.sim_s > 0:
        parser.error(f"--sim-s must be positive, got {args.sim_s}")
    if args.repeat < 1:
        parser.error(f"--repeat must be >= 1, got {args.repeat}")
    if args.profile:
        try:
            n, m = (int(x) for x in args.profile.lower().split("x"))
        except ValueError:
            parser.error(f"--profile takes NxM (e.g. 2x2), got {args.profile!r}")
        print(profile(n, m, args.sim_s))
        return []
    rows = [
        max(
            (measure(n, m, args.sim_s) for _ in range(args.repeat)),
            key=lambda row: row["sim_s_per_wall_s"],
        )
        for n, m in FLEETS
    ]
    if args.json:
        for row in rows:
            print(json.dumps(row))
    else:
        print(f"{'fleet':>6s}{'sim s / wall s':>16s}{'world':>8s}{'controller':>12s}")
        for r in rows:
            print(
                f"{r['combines']}x{r['carts']:<4d}{r['sim_s_per_wall_s']:>16.0f}"
                f"{100 * r['world_share']:>7.0f}%{100 * r['controller_share']:>11.0f}%"
            )
    return rows


if __name__ == "__main__":
    main()
