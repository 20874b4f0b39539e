"""A whole (small) field through the fleet baseline, and the harvest command's errors."""

import json
import math
from itertools import pairwise

import imageio.v3 as imageio
import numpy as np
import pytest
import shapely

from graincart.bench.harvest import (
    VIDEO_CAP_S,
    VIDEO_DT_S,
    VIDEO_LEAD_S,
    VIDEO_SIZE_PX,
    VIDEO_TAIL_S,
    run_harvest,
)
from graincart.cli import main
from graincart.envs.crop import CropGrid
from graincart.envs.fleet_control import FleetController
from graincart.envs.fleet_setup import HarvestError, build_fleet
from graincart.envs.world import Truck, World, wrap_angle
from graincart.field.boundaries import Field, load_field
from graincart.field.coverage import CoverageError
from graincart.field.trajectory import Trajectory
from graincart.vehicles import preset


@pytest.fixture(scope="module")
def small():
    field = Field(shapely.box(0.0, 0.0, 220.0, 110.0), "", (0.0, 0.0), "box 220 x 110 m", ())
    return run_harvest(field, combines=2, carts=1, dispatcher="heuristic")


def test_the_field_is_harvested_with_grain_conserved(small):
    s = small.summary
    assert s["finished"]
    assert s["harvested_area_ha"] >= 0.98 * s["field_area_ha"]
    inflow = s["harvested_kg"]  # the tanks start empty
    stock = s["in_tanks_kg"] + s["in_carts_kg"] + s["delivered_kg"] + s["spilled_kg"]
    assert stock == pytest.approx(inflow, rel=1e-12)
    assert s["in_tanks_kg"] < 1.0  # every tank emptied into a cart at the end
    assert s["spilled_frac"] <= 0.005
    # the crop grid's grain is what the yield map put in the cut cells
    assert s["harvested_kg"] == pytest.approx(small.world.crop.harvested_kg, rel=1e-12)


def test_times_and_cart_work_are_consistent(small):
    s = small.summary
    assert s["field_time_s"] >= s["lower_bound_field_time_s"] - 1.0
    assert s["field_time_s"] <= s["lower_bound_field_time_s"] + max(s["combine_idle_s"]) + 1.0
    assert 0.0 < s["combine_efficiency"] <= 1.0
    assert s["unloads"] >= 1 and s["delivered_kg"] > 0.0
    assert all(d > 0.0 for d in s["cart_distance_m"])
    log = small.world.log
    cart_states = [st for _, kind, _, st in log if kind == "cart"]
    assert cart_states[0] == "staged" and "unloading" in cart_states and "dumping" in cart_states


def test_combines_open_the_field_in_echelon_and_keep_their_distance():
    # Both start at one place, a ring apart; the inner one waits until the outer one is
    # echelon_m ahead, and never closes in on it (it would unload onto standing crop).
    field = Field(shapely.box(0.0, 0.0, 300.0, 160.0), "", (0.0, 0.0), "box 300 x 160 m", ())
    setup = build_fleet(field, combines=2, carts=1, seed=0)
    world = setup.world
    controller = FleetController(world, staging=setup.staging, opening_s=setup.opening_s)
    echelon = controller.config.echelon_m
    gaps = []
    while world.time_s < 300.0:
        world.step_fleet(*controller.act())
        gaps.append(math.dist(world.combines[0].pose[:2], world.combines[1].pose[:2]))
    assert gaps[0] < 0.5 * echelon  # side by side at the start
    # (at the ring's corners the inner one turns inside: the straight-line gap shrinks)
    assert min(gaps[round(60.0 / world.control_dt) :]) > 0.5 * echelon
    assert world.combines[1].tau > world.combines[1].track.t_start + 60.0  # it does go


def test_harvest_command_writes_summary_map_gantt_and_video(tmp_path, capsys):
    out = tmp_path / "run"
    field = tmp_path / "field.geojson"
    lon0, lat0 = -93.0, 45.0  # a 220 x 110 m rectangle in lon/lat (GeoJSON's WGS 84)
    dlon, dlat = 220.0 / (111320.0 * math.cos(math.radians(lat0))), 110.0 / 110574.0
    ring = [[lon0, lat0], [lon0 + dlon, lat0], [lon0 + dlon, lat0 + dlat], [lon0, lat0 + dlat]]
    geometry = {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}
    field.write_text(json.dumps({"type": "Feature", "geometry": geometry, "properties": {}}))
    args = ["harvest", "--field", str(field), "--combines", "1", "--carts", "1", "--quiet"]
    assert main([*args, "--out", str(out)]) == 0
    assert "ha, field time" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "field_time_s",
        "lower_bound_field_time_s",
        "combine_idle_s",
        "harvested_kg",
        "delivered_kg",
        "crop_run_over_m2",
        "trafficked_area_frac",
        "cart_distance_m",
        "mean_fill_at_departure",
        "field_area_ha",
        "harvested_area_ha",
        "collisions",
    ):
        assert key in summary
    assert (out / "map.png").stat().st_size > 10_000
    assert (out / "gantt.png").stat().st_size > 5_000

    # the video: cart 0's first unload cycle, in frames of the renderer's size
    frames = imageio.imread(out / "video.gif", index=None)
    video = summary["video"]
    width, height = VIDEO_SIZE_PX
    assert video["frames"] == len(frames) > 10 and frames.shape[1:] == (height, width, 3)
    assert not np.array_equal(frames[0], frames[-1])
    # drawing it changed nothing: the same run without a video has the same summary
    plain = run_harvest(load_field(field), combines=1, carts=1)
    wall = {"wall_s", "sim_s_per_wall_s"}
    assert {k: v for k, v in plain.summary.items() if k not in wall} == {
        k: v for k, v in summary.items() if k not in wall | {"video", "command"}
    }
    cart0 = [(t, st) for t, kind, j, st in plain.world.log if kind == "cart" and j == 0]
    rendezvous = next(t for t, st in cart0 if st == "rendezvous")
    left = next((t for (_, st), (t, _) in pairwise(cart0) if st == "unloading"), math.inf)
    t0 = max(0.0, rendezvous - VIDEO_LEAD_S)
    assert t0 <= video["t0_s"] < t0 + VIDEO_DT_S + 0.2  # the first frame on or after t0
    t1 = min(left + VIDEO_TAIL_S, rendezvous - VIDEO_LEAD_S + VIDEO_CAP_S)
    assert t1 - VIDEO_DT_S - 0.2 < video["t1_s"] <= t1 + 0.2


def test_bad_inputs_fail_in_one_line(tmp_path, capsys):
    field = Field(shapely.box(0.0, 0.0, 200.0, 100.0), "", (0.0, 0.0), "box", ())
    with pytest.raises(HarvestError, match="off the field edge"):
        run_harvest(field, combines=1, carts=1, truck_points=[(500.0, 500.0)])
    with pytest.raises(CoverageError, match="more than the"):
        run_harvest(field, combines=40, carts=1)
    with pytest.raises(HarvestError, match="carts must be an integer"):
        run_harvest(field, combines=1, carts=0)
    code = main(["harvest", "--field", str(tmp_path / "missing.zip"), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1 and err.startswith("graincart: error: ") and err.count("\n") == 1


def test_a_reversing_rig_steers_its_hitch_back_to_straight():
    # A rig standing with its cart 0.4 rad off line, reversed by the baseline's law (yaw rate
    # from the cart's own heading rate minus k phi): the hitch angle decays, it does not
    # jackknife, and the rig moves backwards at the reversing speed.
    field = Field(shapely.box(0.0, 0.0, 300.0, 160.0), "", (0.0, 0.0), "box 300 x 160 m", ())
    setup = build_fleet(field, combines=1, carts=1, seed=0)
    world = setup.world
    controller = FleetController(world, staging=setup.staging)
    for _ in range(40):  # turn on the spot a little: the cart stays behind, the hitch bends
        world.step_fleet([(0.5, 0.6)], [0.0])
    unit = world.carts[0]
    phi0 = wrap_angle(unit.tr[2] - unit.ka[2])
    assert 0.2 < abs(phi0) < 0.6
    start = np.array(unit.tr[:2])
    for _ in range(150):  # 15 s back
        world.step_fleet([controller._reverse(0)], [0.0])
    phi = wrap_angle(unit.tr[2] - unit.ka[2])
    assert abs(phi) < 0.3 * abs(phi0)
    backed = float(np.hypot(*(np.array(unit.tr[:2]) - start)))
    speed = controller.config.reverse_speed_m_s
    assert 0.7 * speed * 15.0 < backed < 1.05 * speed * 15.0


def test_a_rig_in_a_bay_too_small_for_a_u_turn_turns_round_in_physics_off_the_crop():
    # Standing crop everywhere but a harvested bay 20 m wide round the cart, its path
    # leading back the way it faces: no forward U-turn fits (8 m radius), so the baseline
    # plans a multi-point turn and drives it, each move's law in the physics, and ends on
    # its path's heading with no crop run over and no contact.
    field = Field(shapely.box(0.0, 0.0, 300.0, 160.0), "", (0.0, 0.0), "box 300 x 160 m", ())
    world = build_fleet(field, combines=1, carts=1, seed=0).world
    world.cart_starts = ((150.0, 80.0, 0.0),)  # mid-field
    world.reset(0)
    controller = FleetController(world)
    unit = world.carts[0]
    x, y, th = unit.tr[:3]
    c, s = math.cos(th), math.sin(th)
    crop = world.crop
    assert crop.crop_run_over_m2 == 0.0
    crop.cut((x - 30 * c, y - 30 * s, th), (x + 20 * c, y + 20 * s, th), 0.0, 10.0)
    back = np.arange(0.0, 25.0, 1.0)
    plan = controller.plans[0]
    plan.path = np.c_[x - back * c, y - back * s]
    plan.progress, plan.planned_at = 0, world.time_s
    assert not controller._room_to_turn(unit.tr[:3], 1.0)
    assert not controller._room_to_turn(unit.tr[:3], -1.0)
    turn = None
    for _ in range(1200):
        command = controller._pursue(0, stop_at_end=False)
        turn = turn or plan.turn
        if plan.turn is None and controller.turns:
            break
        world.step_fleet([command], [0.0])
    assert controller.turns == 1
    assert any(direction < 0 for direction, _, _ in turn.moves)
    assert abs(wrap_angle(unit.tr[2] - (th + math.pi))) < math.pi / 4
    assert crop.crop_run_over_m2 == 0.0
    assert world.state().collisions == 0


def box_fleet(dispatcher: str, combines: int):
    """(world, controller): ``combines`` combines and one cart on a 220 x 110 m box, 45 s
    in (the intake rates are measured over 30 s)."""
    field = Field(shapely.box(0.0, 0.0, 220.0, 110.0), "", (0.0, 0.0), "box 220 x 110 m", ())
    setup = build_fleet(field, combines=combines, carts=1, seed=0)
    world = setup.world
    controller = FleetController(
        world, dispatcher, staging=setup.staging, opening_s=setup.opening_s
    )
    while world.time_s < 45.0:
        world.step_fleet(*controller.act())
    return world, controller


def test_with_one_cart_the_optimiser_sends_it_to_the_combine_that_fills_first():
    # Two combines, one cart: the farther combine's tank is nearly full, the nearer one's
    # far from it. The cart must set off for the farther one (the nearer one is not due).
    world, controller = box_fleet("optimising", combines=2)
    cart = world.carts[0].tr[:2]
    near, far = sorted((0, 1), key=lambda i: math.dist(cart, world.combines[i].pose[:2]))
    cap = world.vehicles.combine.tank_capacity_kg
    world.combines[far].tank_kg, world.combines[near].tank_kg = 0.97 * cap, 0.1 * cap
    controller._update_calls()
    controller._dispatch()
    assert controller.plans[0].combine == far


def test_the_optimiser_sends_the_cart_to_arrive_before_the_combine_stops_for_it():
    # A combine stops for a cart at hold_fill, not at a full tank: the optimiser must send
    # the cart so that it arrives by then (it once timed the full tank, and combines stood).
    world, controller = box_fleet("optimising", combines=1)
    rate, cap = controller._rate(0), world.vehicles.combine.tank_capacity_kg
    travel = controller._travel_s(0, 0)
    hold = controller.config.hold_fill * cap
    lead = 60.0  # the optimiser's spare seconds on arrival
    assert (cap - hold) / rate > lead  # timed to the full tank, it would not go yet
    for seconds_to_hold, sent in ((travel + 20.0, True), (travel + 200.0, False)):
        world.combines[0].tank_kg = hold - rate * seconds_to_hold
        controller.plans[0].combine = None
        controller._update_calls()
        controller._dispatch()
        assert (controller.plans[0].combine == 0) is sent


@pytest.mark.parametrize("dispatcher", ["heuristic", "optimising"])
def test_a_cart_that_gets_no_grain_serves_another_combine_first(dispatcher):
    # A combine whose auger delivers nothing to the cart (on the Dutch parcel a finished
    # combine stood in the other's slot, out of its auger's reach): after
    # no_flow_timeout_s without grain the cart leaves, and the dispatcher sends it to the
    # other calling combine, not straight back.
    world, controller = box_fleet(dispatcher, combines=2)
    cap = world.vehicles.combine.tank_capacity_kg
    for c in world.combines:
        c.tank_kg = 0.9 * cap
    plan = controller.plans[0]
    while plan.combine is None:
        world.step_fleet(*controller.act())
    blocked, set_auger = plan.combine, world.set_auger
    world.set_auger = lambda i, mode: set_auger(i, "off" if i == blocked else mode)
    served, gave_up_at = [blocked], None
    while world.time_s < 600.0 and len(served) < 2:
        world.step_fleet(*controller.act())
        if gave_up_at is None and world.carts[0].state == "departing":
            gave_up_at = world.time_s
            assert world.carts[0].cart_kg == 0.0  # it left with nothing
        if plan.combine is not None and plan.combine != served[-1]:
            served.append(plan.combine)
    assert gave_up_at is not None and served == [blocked, 1 - blocked]


def lane_world(route_xy, harvested_to_x=940.0, cart_start=(20.0, 25.0, 0.0)):
    """A combine driving ``route_xy`` (one point a second) [m] with the ground on its auger
    side (y 4 to 41 m) harvested up to ``harvested_to_x``, one cart staged at ``cart_start``,
    a truck at the far end; tank half full. (world, controller)."""
    t = np.arange(float(len(route_xy)))
    route = Trajectory.from_samples(t, np.asarray(route_xy, float))
    crop = CropGrid.from_polygon(shapely.box(-20.0, -30.0, 900.0, 40.0), 0.8, 1.0, 20.0)
    world = World(
        preset("full-scale"),
        [route],
        cart_starts=[cart_start],
        trucks=[Truck(900.0, 30.0)],
        crop=crop,
        unload_start_s=math.inf,
    )
    world.reset(0)
    crop.cut((-40.0, 22.5, 0.0), (harvested_to_x, 22.5, 0.0), 0.0, 18.5)
    world.combines[0].tank_kg = 0.5 * world.vehicles.combine.tank_capacity_kg
    return world, FleetController(world, dispatcher="external")


def straight_route(seconds=400.0, speed=2.0):
    t = np.arange(0.0, seconds + 1.0)
    return np.c_[speed * t, np.zeros_like(t)]


def test_the_merge_window_is_open_beside_a_moving_combine_only_on_a_clear_straight():
    # The rendezvous check at the combine's own track time: open on a straight with the
    # auger side harvested; shut where the slot runs onto standing crop within the
    # window, and before a turn.
    world, controller = lane_world(straight_route(), harvested_to_x=300.0)
    for _ in range(50):  # moving at 2 m/s: 15 m lead-in is 7.5 s, off the 2 s grid
        world.step_fleet([(0.0, 0.0)], [1.0])
    c, seconds = world.combines[0], controller.config.merge_s
    assert math.hypot(*c.vel[:2]) > 1.5
    assert controller._window_clear(0, c.tau, seconds)
    assert controller._window_clear(0, 100.0, seconds)  # slot x 200-240 m: harvested
    assert not controller._window_clear(0, 140.0, seconds)  # runs onto crop at x 300 m
    s = 2.0 * np.arange(0.0, 201.0)  # 200 m straight, a left quarter turn of 12 m, on
    a = np.clip((s - 200.0) / 12.0, 0.0, math.pi / 2)
    up = np.maximum(s - 200.0 - 6.0 * math.pi, 0.0)
    turn = np.c_[np.minimum(s, 200.0) + 12.0 * np.sin(a), 12.0 * (1.0 - np.cos(a)) + up]
    world, controller = lane_world(turn)
    for _ in range(50):
        world.step_fleet([(0.0, 0.0)], [1.0])
    assert controller._window_clear(0, world.combines[0].tau, seconds)
    assert not controller._window_clear(0, 90.0, seconds)


def test_a_cart_merges_beside_a_moving_combine_and_fills_on_the_go_without_contact():
    # Called to a combine harvesting a straight, the cart waits beside its path ahead, lets
    # it come by, merges into the slot from its own lane and empties the tank on the go:
    # the combine never stops, nothing touches, no crop is run over.
    world, controller = lane_world(straight_route())
    controller._assign(0, 0)
    unit, combine = world.carts[0], world.combines[0]
    stopped, gaps, merged_at = 0.0, [], None
    while world.time_s < 150.0 and unit.state in ("called", "rendezvous", "unloading"):
        commands, scales = controller.act()
        stopped += world.control_dt * (scales[0] == 0.0)
        world.step_fleet(commands, scales)
        gaps.append(world.gaps[0][0])
        if merged_at is None and unit.state == "unloading":
            merged_at, out = world.time_s, controller.plans[0].merge_out
    assert merged_at is not None and out >= 0.5 * controller.config.wait_out_m  # from out
    assert unit.state == "departing"  # the tank emptied
    assert stopped == 0.0 and combine.idle_s == 0.0
    assert unit.cart_kg > 0.5 * world.vehicles.combine.tank_capacity_kg
    assert min(gaps) > controller.config.min_gap_m
    assert world.state().collisions == 0 and world.crop.crop_run_over_m2 == 0.0
