"""The pymunk world: tyre and drive physics, hitch kinematics, grain bookkeeping, contacts."""

import math
import random

import numpy as np
import pytest

from graincart.envs.world import (
    GRAVITY,
    MU_TRACTION,
    TRACTOR_CG_FRACTION,
    World,
    WorldError,
    _Clearance,
    _to_world,
)
from graincart.field.trajectory import Trajectory
from graincart.vehicles import VehicleError, preset

COMBOS = [(model, mount) for model in ("car", "diff") for mount in ("kingpin", "off_axle")]


def straight(speed=2.0, duration=200.0, heading=0.0) -> Trajectory:
    """A straight combine path from the origin at constant ``speed`` [m/s]."""
    t = np.arange(0.0, duration + 1.0, 1.0)
    d = speed * t
    return Trajectory.from_samples(t, np.c_[d * math.cos(heading), d * math.sin(heading)])


def make(trajectory=None, preset_name="full-scale", model="car", mount="kingpin", **kw):
    kw.setdefault("start_perturbation", 0.0)
    vehicles = preset(preset_name, tractor_model=model, mount=mount)
    world = World(vehicles, trajectory or straight(), **kw)
    world.reset(0)
    return world


def total_grain(world: World) -> float:
    return world.tank_kg + world.cart_kg + world.spilled_kg


def test_formation_holds_on_a_straight_at_combine_speed():
    world = make(straight(speed=2.5), unload_start_s=math.inf)
    s0 = world.state()
    for _ in range(300):
        world.step(2.5, 0.0)
    s = world.state()
    assert s.tractor_v == pytest.approx(2.5, abs=1e-6)
    assert s.cart_x - s.combine_x == pytest.approx(s0.cart_x - s0.combine_x, abs=1e-6)
    assert s.cart_y == pytest.approx(s0.cart_y, abs=1e-9)
    assert s.hitch_rad == pytest.approx(0.0, abs=1e-9)
    assert s.min_clearance_m == pytest.approx(s0.min_clearance_m, abs=1e-6)
    assert s.collisions == 0


@pytest.mark.parametrize(("model", "mount"), COMBOS)
@pytest.mark.parametrize("preset_name", ["full-scale", "lab"])
def test_steady_turn_matches_the_no_slip_kinematics(preset_name, model, mount):
    """Rear axle on radius R: kingpin hitch angle asin(l/R); off-axle (hitch b behind)
    atan(b/R) + asin(l/sqrt(R^2 + b^2)); and the turning radius itself."""
    vehicles = preset(preset_name, tractor_model=model, mount=mount)
    v = vehicles.combine.max_speed
    world = make(straight(speed=v), preset_name, model, mount, unload_start_s=math.inf)
    l, b, wb = vehicles.cart.hitch_length, vehicles.hitch_offset, vehicles.tractor.wheelbase
    radius = 3.0 * l
    turn = math.atan(wb / radius) if model == "car" else v / radius
    for _ in range(600):
        world.step(v, turn)
    s = world.state()
    expected = math.atan(b / radius) + math.asin(l / math.hypot(radius, b))
    assert s.hitch_rad == pytest.approx(expected, rel=0.01)
    assert s.tractor_v / s.tractor_omega == pytest.approx(radius, rel=0.02)
    assert s.tractor_v == pytest.approx(v, rel=1e-3)


def test_side_friction_is_bounded_so_a_fast_turn_slides_when_grip_is_low():
    """Side-slip angle of the cart axle (its displacement against its mid-step heading)."""
    slip = {}
    for wheel_slip in (0.0, 0.9):
        world = make(straight(speed=3.0), wheel_slip=wheel_slip)
        angles = []
        for _ in range(60):
            (x0, y0), t0 = world._cart.position, world._cart.angle
            world.step(5.0, 0.3)
            (x1, y1), t1 = world._cart.position, world._cart.angle
            mid = 0.5 * (t0 + t1)
            lateral = -math.sin(mid) * (x1 - x0) + math.cos(mid) * (y1 - y0)
            angles.append(abs(lateral) / math.hypot(x1 - x0, y1 - y0))
        slip[wheel_slip] = max(angles)
    assert slip[0.0] < 0.03
    assert slip[0.9] > 0.2


def test_drive_is_traction_limited():
    """Full throttle: max_accel with good grip; mu * rear load / total mass with bad."""
    for wheel_slip in (0.0, 0.9):
        world = make(straight(speed=0.5), wheel_slip=wheel_slip, unload_start_s=math.inf)
        v = world.vehicles
        v0 = world.state().tractor_v
        steps = 10
        for _ in range(steps):
            world.step(v.tractor.max_speed, 0.0)
        accel = (world.state().tractor_v - v0) / (steps * world.control_dt)
        m_cart = v.cart.mass_empty_kg
        rear = v.tractor.mass_kg * (1 - TRACTOR_CG_FRACTION) + m_cart * (
            v.cart.bin_center_x / v.cart.hitch_length
        )
        limit = MU_TRACTION * (1 - wheel_slip) * rear * GRAVITY / (v.tractor.mass_kg + m_cart)
        assert accel == pytest.approx(min(v.tractor.max_accel, limit), rel=0.05)


def test_diff_drive_tracks_its_yaw_rate():
    world = make(straight(speed=2.0), model="diff", unload_start_s=math.inf)
    for _ in range(100):
        world.step(2.0, 0.1)
    assert world.state().tractor_omega == pytest.approx(0.1, rel=0.02)


def test_actuation_delay_holds_commands_whole_control_periods():
    worlds = {d: make(straight(speed=2.0), actuation_delay=d) for d in (0.0, 0.3)}
    speeds = {d: [] for d in worlds}
    for d, world in worlds.items():
        for _ in range(6):
            world.step(6.0, 0.0)
            speeds[d].append(world.state().tractor_v)
    assert speeds[0.0][0] > 2.05
    assert speeds[0.3][:3] == pytest.approx([2.0] * 3, abs=1e-6)
    assert speeds[0.3][3:] == pytest.approx(speeds[0.0][:3], abs=1e-6)


@pytest.mark.parametrize("turn", [0.0, 0.3])
def test_grain_mass_is_conserved_exactly(turn):
    """Transfer while in formation, then spill once the tractor turns away; the tank
    starts full so the harvest is capped by its capacity."""
    world = make(straight(speed=2.0), initial_tank_fill=1.0, unload_start_s=1.0)
    initial = world.tank_kg
    for k in range(800):
        world.step(2.0, turn if k > 20 else 0.0)
        s = world.state()
        balance = initial + s.harvested_kg
        assert total_grain(world) == pytest.approx(balance, rel=1e-9, abs=0)
    assert s.transferred_kg > 0
    assert (s.spilled_kg > 0) == (turn > 0)
    assert s.transferred_kg == pytest.approx(s.cart_kg, rel=1e-12)


def test_harvest_is_yield_times_header_width_times_distance():
    trajectory = straight(speed=2.0)
    world = make(trajectory, initial_tank_fill=0.0, unload_start_s=math.inf)
    for _ in range(500):
        world.step(2.0, 0.0)
    distance = float(np.hypot(*(trajectory.position(world.tau) - trajectory.position(0.0))[0]))
    c = world.vehicles.combine
    expected = world.grain_yield_kg_m2 * c.header_width * distance
    assert world.harvested_kg == pytest.approx(expected, rel=1e-6)
    assert world.tank_kg == world.harvested_kg


def test_auger_waits_for_its_start_and_stops_when_the_tank_is_empty():
    world = make(straight(speed=2.0), initial_tank_fill=0.2, unload_start_s=3.0)
    initial = world.tank_kg
    for _ in range(round(3.0 / world.control_dt) - 1):
        world.step(2.0, 0.0)
    assert world.transferred_kg == 0.0 and not world.state().unloading
    for _ in range(300):
        world.step(2.0, 0.0)
    s = world.state()
    assert not s.unloading
    assert s.transferred_kg > initial  # with what was harvested while unloading
    for _ in range(10):
        world.step(2.0, 0.0)
    assert world.transferred_kg == s.transferred_kg
    assert world.tank_kg > s.tank_kg > 0.0  # refilling, not unloading again


def test_auger_stops_when_the_cart_is_full_and_the_cart_gets_heavier():
    vehicles = preset("full-scale").with_(cart={"capacity_kg": 1000.0})
    world = World(vehicles, straight(), start_perturbation=0.0, unload_start_s=0.0)
    world.reset(0)
    for _ in range(150):
        world.step(2.0, 0.0)
    s = world.state()
    assert s.cart_kg == pytest.approx(1000.0, rel=1e-9)
    assert not s.unloading
    assert world._cart.mass == pytest.approx(vehicles.cart.mass_empty_kg + 1000.0)


def test_tractor_driven_into_the_combine_counts_a_collision():
    world = make(straight(speed=2.0), offset=(-2.0, 6.0))
    clearance = world.state().min_clearance_m
    for _ in range(60):
        world.step(3.0, -world.vehicles.tractor.max_steer)
        if world.state().collisions:
            break
    s = world.state()
    assert clearance > 0
    assert s.collisions >= 1
    assert s.min_clearance_m <= 0.0


def _polygon_distance(a: np.ndarray, b: np.ndarray, n: int = 100) -> float:
    """Brute force: densely sampled edges of each polygon against the other's edges."""

    def sample(p):
        t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        return np.concatenate([p[i] + t * (p[(i + 1) % len(p)] - p[i]) for i in range(len(p))])

    pa, pb = sample(a), sample(b)
    return float(np.min(np.hypot(*(pa[:, None, :] - pb[None, :, :]).transpose(2, 0, 1))))


def test_clearance_is_the_polygon_distance():
    vehicles = preset("full-scale")
    clearance = _Clearance(vehicles)
    outline = {**vehicles.combine.outline(), "tractor": vehicles.tractor.outline()["body"]}
    outline["cart"] = vehicles.cart.outline()["bin"]
    rng = random.Random(1)

    def placed(corners, pose):
        return np.array([_to_world(*pose, *p) for p in corners])

    checked = 0
    while checked < 20:
        poses = [(rng.uniform(-15, 15), rng.uniform(-15, 15), rng.uniform(-3, 3)) for _ in "ctk"]
        combine = [placed(outline[k], poses[0]) for k in ("body", "header")]
        moving = [
            placed(outline[k], p) for k, p in zip(("tractor", "cart"), poses[1:], strict=True)
        ]
        gap = clearance.gap(*poses)
        if gap <= 0.05:  # overlaps are only bounded (deepest corner), not measured here
            continue
        brute = min(_polygon_distance(m, c) for m in moving for c in combine)
        assert brute - 0.1 < gap <= brute + 1e-9  # samples 9 cm apart at most
        checked += 1


def test_the_poses_read_in_place_are_pymunks():
    world = World(preset("full-scale"), straight())
    world.reset(0)
    for k in range(30):
        world.step(2.5, 0.2 * (-1) ** (k // 10))
    unit = world.carts[0]
    for pose, body in ((unit.tr, unit.tractor), (unit.ka, unit.cart_body)):
        expected = (*body.position, body.angle, *body.velocity, body.angular_velocity)
        assert pose == expected and body.angular_velocity != 0.0
    combine = world.combines[0]
    assert (*combine.body.velocity, combine.body.angular_velocity) == combine.vel


def test_same_seed_same_run_and_gnss_noise_only_on_the_fixes():
    runs = []
    for seed in (7, 7, 8):
        world = World(preset("full-scale"), straight(), gnss_noise=0.1)
        world.reset(seed)
        for _ in range(50):
            world.step(2.2, 0.05)
        runs.append(world.state())
    assert runs[0] == runs[1]
    assert runs[0].gnss != runs[2].gnss
    s = runs[0]
    error = np.subtract(s.gnss, (s.combine_x, s.combine_y, s.tractor_x, s.tractor_y))
    assert 0 < np.abs(error).max() < 0.6


def test_start_perturbation_keeps_the_vehicles_apart():
    for seed in range(20):
        world = World(preset("full-scale"), straight(), start_perturbation=1.0)
        world.reset(seed)
        assert world.state().min_clearance_m > 0.0


def test_too_fast_or_too_tight_tracks_are_rejected_with_the_time():
    with pytest.raises(WorldError, match=r"speed .* at t=.* exceeds"):
        World(preset("full-scale"), straight(speed=6.0))
    t = np.arange(0.0, 40.0, 0.1)
    circle = Trajectory.from_samples(t, np.c_[2.0 * np.cos(0.5 * t), 2.0 * np.sin(0.5 * t)])
    circle = circle.window(5.0, 35.0)  # without the fit's end effects
    with pytest.raises(WorldError, match=r"radius 2.* at t=.*tighter than a combine"):
        World(preset("full-scale"), circle)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"control_dt": 0.0}, "control_dt"),
        ({"physics_substeps": 0}, "physics_substeps"),
        ({"physics_substeps": 1.5}, "physics_substeps"),
        ({"initial_tank_fill": 1.2}, "initial_tank_fill"),
        ({"unload_start_s": -1.0}, "unload_start_s"),
        ({"gnss_noise": float("nan")}, "gnss_noise"),
        ({"actuation_delay": 0.15}, "actuation_delay"),
        ({"wheel_slip": 1.0}, "wheel_slip"),
        ({"start_perturbation": -0.1}, "start_perturbation"),
        ({"offset": (1.0,)}, "offset"),
        ({"offset": (-2.0, 5.2)}, "tractor or cart"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, match):
    with pytest.raises(WorldError, match=match):
        World(preset("full-scale"), straight(), **kwargs)


def test_offset_inside_the_combine_is_rejected():
    with pytest.raises(VehicleError, match="inside the combine"):
        World(preset("full-scale"), straight(), offset=(0.0, 1.0))


def test_step_checks_its_commands():
    world = World(preset("full-scale"), straight())
    with pytest.raises(RuntimeError, match="reset"):
        world.step(1.0, 0.0)
    world.reset(0)
    with pytest.raises(ValueError, match="finite"):
        world.step(float("nan"), 0.0)
    with pytest.raises(ValueError, match="speed_scale"):
        world.step(1.0, 0.0, -1.0)


@pytest.mark.parametrize("name", ["full-scale", "lab"])
def test_perturbed_starts_keep_a_quarter_radius_clear(name):
    """Every perturbed start leaves >= R/4 to the combine (closer ones are redrawn)."""
    import gymnasium as gym

    import graincart  # noqa: F401
    from graincart.envs.world import START_CLEARANCE_RADII

    vehicles = preset(name)
    env = gym.make("GrainCart-v0", preset=name)
    clearances = [env.reset(seed=seed)[1]["min_clearance_m"] for seed in range(40)]
    assert min(clearances) >= START_CLEARANCE_RADII * vehicles.deviation_radius - 1e-9
    assert len(set(clearances)) > 30  # still perturbed
