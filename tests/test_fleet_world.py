"""The N x M world: independent pairs, cart-cart contacts, the crop grid (cutting, idle when
full, crop run over), trucks (dump rate, swaps), the unload cycle and the grain ledger."""

import math

import numpy as np
import pytest
import shapely

from graincart.envs.crop import CropGrid
from graincart.envs.world import (
    CART_TRANSITIONS,
    TYRE_WIDTH_M,
    Truck,
    World,
    WorldError,
    wrap_angle,
)
from graincart.field.trajectory import Trajectory
from graincart.vehicles import preset


def straight(x0=0.0, y0=0.0, speed=2.0, duration=200.0) -> Trajectory:
    """A straight combine path along +x from (x0, y0) at ``speed`` [m/s]."""
    t = np.arange(0.0, duration + 1.0, 1.0)
    return Trajectory.from_samples(t, np.c_[x0 + speed * t, np.full_like(t, y0)])


def grid(x0=-20.0, y0=-30.0, x1=450.0, y1=30.0, yield_kg_m2=0.8, cell_m=1.0) -> CropGrid:
    return CropGrid.from_polygon(shapely.box(x0, y0, x1, y1), yield_kg_m2, cell_m)


def assert_ledger(world: World) -> None:
    led = world.ledger()
    inflow = led["initial_kg"] + led["harvested_kg"]
    stock = led["in_tanks_kg"] + led["in_carts_kg"] + led["delivered_kg"] + led["spilled_kg"]
    assert stock == pytest.approx(inflow, rel=1e-12, abs=1e-9)


def test_a_distant_second_pair_leaves_the_first_pairs_physics_unchanged():
    vehicles = preset("full-scale")
    single = World(vehicles, straight(), start_perturbation=0.0, unload_start_s=2.0)
    fleet = World(
        vehicles,
        [straight(), straight(y0=300.0)],
        cart_starts=(0, 1),
        start_perturbation=0.0,
        unload_start_s=2.0,
    )
    single.reset(0)
    fleet.reset(0)
    for k in range(150):
        turn = 0.02 * math.sin(0.05 * k)
        single.step(2.0, turn)
        fleet.step_fleet([(2.0, turn), (2.0, turn)], [1.0, 1.0])
    a, b = single.state(), fleet.state(0, 0)
    for name in ("tractor_x", "tractor_y", "cart_theta", "cart_kg", "tank_kg", "spout_to_cart_m"):
        assert getattr(b, name) == pytest.approx(getattr(a, name), abs=1e-9)
    assert fleet.state(1, 1).cart_y == pytest.approx(300.0 + b.cart_y, abs=1e-6)
    assert fleet.state(1, 1).cart_kg == pytest.approx(b.cart_kg, abs=1e-6)
    assert b.collisions == 0
    assert [(round(t, 6), k, i, st) for t, k, i, st in fleet.log if t > 0] == [
        (2.0, "combine", 0, "unloading"),
        (2.0, "combine", 1, "unloading"),
    ]


def test_two_carts_driven_into_each_other_count_a_collision():
    vehicles = preset("full-scale")
    world = World(
        vehicles,
        [straight(y0=-200.0)],
        cart_starts=((0.0, 0.0, 0.0), (30.0, 0.0, math.pi)),
        unload_start_s=math.inf,
    )
    world.reset(0)
    for _ in range(100):
        world.step_fleet([(3.0, 0.0), (3.0, 0.0)], [1.0])
        if world.state().collisions:
            break
    assert world.state().collisions >= 1
    assert world.state(0, 0).tractor_x < 15.0  # it met the other head-on, about half way


def test_fleet_tractors_reverse_up_to_their_limit_and_the_pair_does_not():
    vehicles = preset("full-scale")
    back = vehicles.tractor.max_reverse_speed
    world = World(
        vehicles,
        [straight(y0=-200.0)],
        cart_starts=((0.0, 0.0, 0.0), (0.0, 40.0, 0.0)),
        unload_start_s=math.inf,
    )
    world.reset(0)
    for _ in range(200):  # 20 s: one reverses (asked for more than its limit), one stands
        world.step_fleet([(-5.0, 0.0), (0.0, 0.0)], [1.0])
    x0, y0, th0 = world.carts[0].tr[:3]
    assert x0 == pytest.approx(-back * 20.0, abs=0.1 * back * 20.0)  # backed, not faster
    assert abs(y0) < 0.05 and abs(th0) < 0.01  # straight back, the cart pushed in line
    assert abs(wrap_angle(world.carts[0].ka[2] - th0)) < 0.01
    assert world.carts[1].tr[0] == pytest.approx(0.0, abs=1e-6)
    pair = World(vehicles, straight(), start_perturbation=0.0, unload_start_s=math.inf)
    pair.reset(0)
    x_start = pair.carts[0].tr[0]
    for _ in range(50):
        pair.step(-2.0, 0.0)  # the single pair's (GrainCart-v0's) tractor only goes forward
    assert pair.carts[0].tr[0] >= x_start - 1e-9


def test_header_cuts_its_width_and_the_tank_fills_with_the_yield():
    crop = grid(yield_kg_m2=0.8)
    world = World(
        preset("full-scale"),
        [straight(y0=0.0)],
        cart_starts=((0.0, -25.0, 0.0),),
        initial_tank_fill=0.0,
        unload_start_s=math.inf,
        crop=crop,
    )
    world.reset(0)
    for _ in range(300):
        world.step_fleet([(0.0, 0.0)], [1.0])
    c = world.vehicles.combine
    distance = world.state().combine_x
    area = crop.harvested_area_m2
    assert c.header_width * distance < area < (c.header_width + 2.0) * (distance + 2.0)
    assert world.tank_kg == pytest.approx(0.8 * area, rel=1e-12)
    assert crop.harvested_kg == world.harvested_kg
    assert crop.crop_run_over_m2 == 0.0  # the cart stood still


def test_a_full_combine_with_no_cart_stops_and_waits():
    vehicles = preset("full-scale").with_(combine={"tank_capacity_kg": 800.0})
    world = World(
        vehicles,
        [straight()],
        cart_starts=((0.0, -25.0, 0.0),),
        initial_tank_fill=0.0,
        unload_start_s=math.inf,
        crop=grid(yield_kg_m2=0.8),
    )
    world.reset(0)
    states = []
    for _ in range(600):
        world.step_fleet([(0.0, 0.0)], [1.0])
        states.append(world.combines[0].state)
    s = world.state()
    # 800 kg at 0.8 kg/m^2 and a 9.14-10 m cut: 100-110 m of travel, then it waits
    assert 95.0 < s.combine_x < 115.0
    assert 800.0 <= s.tank_kg < 802.0  # one control step's cut past full at most
    assert "idle" in states and states[-1] == "idle"
    first = states.index("idle")
    assert world.combines[0].idle_s == pytest.approx((600 - first) * world.control_dt, abs=0.11)
    assert ("combine", 0, "idle") in [(k, i, st) for _, k, i, st in world.log]


@pytest.mark.parametrize("tank_kg, leaves", [(0.0, True), (500.0, False)])
def test_a_finished_combine_with_an_empty_tank_leaves_the_field(tank_kg, leaves):
    def collisions(tank_kg):
        world = World(
            preset("full-scale"),
            [straight(duration=20.0)],  # ends at x = 40 m
            cart_starts=((-30.0, 0.0, 0.0),),  # behind; then it drives through where it ends
            initial_tank_fill=0.0,
            unload_start_s=math.inf,
            crop=grid(yield_kg_m2=0.0),
        )
        world.reset(0)
        world.combines[0].tank_kg = tank_kg
        for _ in range(250):  # the combine reaches its end at 20 s
            world.step_fleet([(0.0, 0.0)], [1.0])
        for _ in range(300):
            world.step_fleet([(3.0, 0.0)], [1.0])
        assert world.carts[0].tr[0] > 50.0 or not leaves
        return world.combines[0].gone, world.state().collisions

    gone, hits = collisions(tank_kg)
    assert gone == leaves
    assert (hits == 0) == leaves


def test_unloading_on_the_go_keeps_the_combine_harvesting_and_conserves_grain():
    vehicles = preset("full-scale").with_(combine={"tank_capacity_kg": 2000.0})
    world = World(
        vehicles,
        [straight()],
        initial_tank_fill=0.5,
        unload_start_s=math.inf,
        start_perturbation=0.0,
        crop=grid(yield_kg_m2=0.8),
    )
    world.reset(0)
    world.set_auger(0, "auto")
    for _ in range(800):
        world.step_fleet([(2.0, 0.0)], [1.0])
    s = world.state()
    assert world.combines[0].idle_s == 0.0  # it harvested more than a tankful, never waiting
    assert s.harvested_kg + 1000.0 > 2000.0
    assert s.cart_kg > 0.99 * (s.harvested_kg + 1000.0) and s.spilled_kg == 0.0
    assert s.combine_x == pytest.approx(160.0, abs=0.1)
    assert_ledger(world)


def test_wheels_on_standing_crop_count_as_crop_run_over():
    crop = grid(yield_kg_m2=0.5)
    world = World(
        preset("full-scale"),
        [straight(y0=-25.0, duration=20.0)],
        cart_starts=((0.0, 10.0, 0.0),),
        unload_start_s=math.inf,
        crop=crop,
    )
    world.reset(0)
    for _ in range(200):
        world.step_fleet([(3.0, 0.0)], [0.0])  # the combine waits; the cart drives 60 m
    distance = world.carts[0].distance_m
    # six wheels in line pairs: each wheel's track on crop, times the tyre width
    assert crop.crop_run_over_m2 == pytest.approx(6 * distance * TYRE_WIDTH_M, rel=0.05)
    assert crop.trafficked_area_m2 > 0.0


def test_trucks_take_grain_at_their_rate_and_are_swapped_when_full():
    def run(trucks):
        """Fill the cart beside the combine for 40 s (auto auger), then stop it."""
        world = World(
            preset("full-scale"),
            [straight(speed=2.0)],
            initial_tank_fill=1.0,
            unload_start_s=math.inf,
            start_perturbation=0.0,
            trucks=trucks,
        )
        world.reset(0)
        world.set_auger(0, "auto")
        for k in range(420):
            world.step(2.0 if k < 400 else 0.0, 0.0)
        return world

    parked = run([]).state()
    truck = Truck(parked.bin_x + 3.0, parked.bin_y, 3000.0, dump_rate_kg_s=500.0, swap_s=20.0)
    world = run([truck])
    loaded = world.cart_kg
    assert 3600.0 < loaded < 3800.0  # 90 kg/s for 40 s, and while the cart slowed down
    for state in ("departing", "to_truck", "dumping"):
        world.set_cart_state(0, state)
    for _ in range(10):  # 1 s at 500 kg/s
        world.step(0.0, 0.0)
    assert loaded - world.cart_kg == pytest.approx(500.0, rel=1e-9)
    for _ in range(60):  # the truck fills after 6 s and leaves for 20 s
        world.step(0.0, 0.0)
    assert world.shipped_kg[0] == pytest.approx(3000.0, rel=1e-9)
    assert not world.truck_ready(0)
    assert world.cart_kg == pytest.approx(loaded - 3000.0, rel=1e-9)
    for _ in range(300):  # back at 26 s; the rest takes 1.5 s
        world.step(0.0, 0.0)
    assert world.truck_ready(0) and world.cart_kg == 0.0
    assert world.truck_kg[0] == pytest.approx(loaded - 3000.0, rel=1e-9)
    assert_ledger(world)
    assert world.ledger()["delivered_kg"] == pytest.approx(world.carts[0].dumped_kg)


def test_the_cycle_allows_only_its_moves_and_is_recorded_over_time():
    world = World(preset("full-scale"), [straight(y0=-100.0)], cart_starts=((0.0, 0.0, 0.0),))
    world.reset(0)
    assert world.carts[0].state == "staged"
    with pytest.raises(ValueError, match="'staged' -> 'unloading' is not a cycle move"):
        world.set_cart_state(0, "unloading")
    for state in ("called", "rendezvous", "unloading", "departing", "to_truck", "dumping"):
        world.step(0.0, 0.0)
        world.set_cart_state(0, state)
    times = [(t, st) for t, kind, _, st in world.log if kind == "cart"]
    assert [st for _, st in times] == [
        "staged",
        "called",
        "rendezvous",
        "unloading",
        "departing",
        "to_truck",
        "dumping",
    ]
    assert all(b[0] > a[0] for a, b in zip(times, times[1:], strict=False))
    assert set(CART_TRANSITIONS) == {st for moves in CART_TRANSITIONS.values() for st in moves}


def test_each_combine_pauses_its_auger_by_its_own_track_time():
    """``auger_off`` is in track time: a combine whose track starts after the interval
    unloads from the start, the other only once its track time leaves the interval."""
    t = np.arange(0.0, 201.0)
    late = Trajectory.from_samples(30.0 + t, np.c_[2.0 * t, np.full_like(t, 300.0)])
    world = World(
        preset("full-scale"),
        [straight(), late],
        cart_starts=(0, 1),
        start_perturbation=0.0,
        unload_start_s=math.inf,
        auger_off=[(0.0, 20.0)],
    )
    world.reset(0)
    for i in (0, 1):
        world.set_auger(i, "auto")
    for _ in range(100):  # 10 s
        world.step_fleet([(2.0, 0.0), (2.0, 0.0)], [1.0, 1.0])
    assert world.combines[0].transferred_kg == 0.0 and not world.state(0, 0).unloading
    assert world.combines[1].transferred_kg > 0.0 and world.state(1, 1).unloading
    for _ in range(150):  # to 25 s
        world.step_fleet([(2.0, 0.0), (2.0, 0.0)], [1.0, 1.0])
    assert world.combines[0].transferred_kg > 0.0 and world.state(0, 0).unloading
    first = [
        min(t for t, k, j, st in world.log if (k, j, st) == ("combine", i, "unloading"))
        for i in (0, 1)
    ]
    assert first[0] == pytest.approx(20.0, abs=0.11) and first[1] <= 0.11
    assert_ledger(world)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cart_starts": (0, 0), "start": (0.0, 5.0, 0.0, 0.0)}, "start: only for a single"),
        ({"cart_starts": (2,)}, "no combine 2"),
        ({"cart_starts": ((0.0, 1.0),)}, r"cart_starts\[0\]"),
        ({"cart_starts": ()}, "at least one"),
        ({"trucks": [Truck(0.0, 0.0, capacity_kg=0.0)]}, r"trucks\[0\].capacity_kg"),
        ({"trajectory": []}, "at least one combine"),
    ],
)
def test_bad_fleet_parameters_name_themselves(kwargs, match):
    kwargs.setdefault("trajectory", [straight()])
    with pytest.raises(WorldError, match=match):
        World(preset("full-scale"), kwargs.pop("trajectory"), **kwargs)


def test_free_points_follow_the_cuts_and_the_holes():
    """free_points (kept up to date as the headers cut) and open_points against the grid
    looked up directly,
    and each cut's grain against the cells it turned from standing to cut."""
    field = shapely.box(0.0, 0.0, 60.0, 40.0).difference(shapely.Point(30.0, 20.0).buffer(5.0))
    crop = CropGrid.from_polygon(field, 0.8, 1.0, margin_m=3.0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        x, y, th = rng.uniform(0.0, 60.0), rng.uniform(0.0, 40.0), rng.uniform(-3.0, 3.0)
        step = rng.uniform(0.0, 2.0)
        before = crop.standing().copy()
        end = (x + step * math.cos(th), y + step * math.sin(th), th + 0.02)
        kg = crop.cut((x, y, th), end, 2.0, 3.0)
        assert kg == pytest.approx(0.8 * (before & ~crop.standing()).sum(), rel=1e-12)
    pts = rng.uniform((-10.0, -10.0), (75.0, 55.0), (5000, 2))
    ix = np.floor((pts[:, 0] - crop.x0) / crop.cell_m).astype(int)
    iy = np.floor((pts[:, 1] - crop.y0) / crop.cell_m).astype(int)
    ny, nx = crop.shape
    on = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    expected = np.zeros(len(pts), bool)
    expected[on] = ~crop.standing()[iy[on], ix[on]] & ~crop.blocked[iy[on], ix[on]]
    assert np.array_equal(crop.free_points(pts), expected)
    assert expected.any() and not expected.all() and crop.cut_cells > 0
    pond = shapely.contains_xy(shapely.Point(30.0, 20.0).buffer(4.0), pts[:, 0], pts[:, 1])
    assert pond.any() and not crop.free_points(pts[pond]).any()
    opened = np.zeros(len(pts), bool)  # open_points: on the grid and off holes, crop or not
    opened[on] = ~crop.blocked[iy[on], ix[on]]
    assert np.array_equal(crop.open_points(pts), opened)
    assert (opened & ~expected).any() and not crop.open_points(pts[pond]).any()


@pytest.mark.parametrize("chunk", [20000, 37])
def test_first_cuts_predict_what_the_header_then_cuts(chunk):
    """The grain ahead of a header along a curved path that crosses itself, predicted pose
    by pose without cutting (each cell at the first pose that covers it, in chunks or
    not), against the cuts of driving that path."""
    field = shapely.box(0.0, 0.0, 60.0, 40.0).difference(shapely.Point(30.0, 20.0).buffer(5.0))
    crop = CropGrid.from_polygon(field, 0.8, 1.0, margin_m=3.0)
    t = np.linspace(0.0, 2.0 * math.pi, 801)  # 0.2-0.3 m apart: under half a cell
    poses = np.c_[30.0 + 20.0 * np.sin(t), 20.0 + 12.0 * np.sin(2.0 * t), np.zeros_like(t)]
    poses[:, 2] = np.arctan2(np.gradient(poses[:, 1]), np.gradient(poses[:, 0]))
    before = crop.standing().copy()
    cells, first = crop.first_cuts(poses[1:], 2.0, 3.0, chunk=chunk)
    assert np.all(np.diff(first) >= 0) and np.unique(cells).size == cells.size
    predicted = np.bincount(first, crop.standing_kg(cells), minlength=len(poses) - 1)
    assert np.array_equal(crop.standing(), before)  # it cut nothing
    cut = [crop.cut(a, b, 2.0, 3.0) for a, b in zip(poses[:-1], poses[1:], strict=True)]
    assert predicted.sum() > 200.0
    np.testing.assert_allclose(np.cumsum(predicted), np.cumsum(cut), atol=0.8 * 2)
    assert crop.standing_kg(cells).sum() == 0.0  # all cut now
