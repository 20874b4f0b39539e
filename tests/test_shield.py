"""The collision shield: its rectangle gaps against shapely, its rollout against the world's
physics, and the stops it makes (a cart driven at a cart, a combine at a standing cart)."""

import math

import numpy as np
import pytest
import shapely
from shapely import affinity

from graincart.envs.shield import CollisionShield, rectangle_gaps
from graincart.envs.world import World
from graincart.field.trajectory import Trajectory
from graincart.vehicles import preset


def straight(x0=0.0, y0=0.0, speed=2.0, duration=200.0) -> Trajectory:
    t = np.arange(0.0, duration + 1.0, 1.0)
    return Trajectory.from_samples(t, np.c_[x0 + speed * t, np.full_like(t, y0)])


def polygon(pose, box):
    cx, cy, hx, hy = box
    rect = shapely.box(cx - hx, cy - hy, cx + hx, cy + hy)
    rect = affinity.rotate(rect, pose[2], origin=(0.0, 0.0), use_radians=True)
    return affinity.translate(rect, pose[0], pose[1])


def test_rectangle_gaps_are_shapely_distances_when_apart_and_negative_when_overlapping():
    rng = np.random.default_rng(3)
    n = 400
    box_a = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(0.3, 3.0, (n, 2))]
    box_b = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(0.3, 3.0, (n, 2))]
    pose_a = np.c_[rng.uniform(-10, 10, (n, 2)), rng.uniform(-math.pi, math.pi, n)][:, None]
    pose_b = np.c_[rng.uniform(-10, 10, (n, 2)), rng.uniform(-math.pi, math.pi, n)][:, None]
    gaps = rectangle_gaps(pose_a, box_a, pose_b, box_b)[:, 0]
    apart = overlapping = 0
    for k in range(n):
        a, b = polygon(pose_a[k, 0], box_a[k]), polygon(pose_b[k, 0], box_b[k])
        if a.intersects(b):
            overlapping += 1
            assert gaps[k] <= 1e-9
        else:
            apart += 1
            assert gaps[k] == pytest.approx(a.distance(b), abs=1e-9)
    assert apart > 100 and overlapping > 20


@pytest.mark.parametrize("command", [(3.0, 0.0), (4.0, 0.3), (1.0, -0.4), (-1.0, 0.1)])
def test_the_rollout_predicts_the_physics_of_a_rig(command):
    world = World(
        preset("full-scale"),
        [straight(y0=-300.0)],
        cart_starts=((0.0, 0.0, 0.0), (0.0, 300.0, 0.0)),
        unload_start_s=math.inf,
    )
    world.reset(0)
    for _ in range(20):  # get going, the cart in line
        world.step_fleet([(2.0, 0.0)] * 2, [1.0])
    shield = CollisionShield(world)
    predicted = shield._rig_poses(0, command)
    steps = round(shield.times[-1] / world.control_dt)
    for _ in range(steps):
        world.step_fleet([command, (2.0, 0.0)], [1.0])
    tractor, cart = world.carts[0].tr[:3], world.carts[0].ka[:3]
    assert math.dist(predicted[0, -1, :2], tractor[:2]) < 0.5
    assert math.dist(predicted[1, -1, :2], cart[:2]) < 0.5
    assert abs(predicted[1, -1, 2] - cart[2]) < 0.05


def run(world, commands, scales, shield=None, steps=150):
    for _ in range(steps):
        cmd, sc = (commands, scales) if shield is None else shield(commands, scales)
        world.step_fleet(cmd, sc)
    return world.state().collisions


def head_on():
    world = World(
        preset("full-scale"),
        [straight(y0=-300.0)],
        cart_starts=((0.0, 0.0, 0.0), (40.0, 0.0, math.pi)),
        unload_start_s=math.inf,
    )
    world.reset(0)
    return world


def test_two_carts_driven_head_on_stop_short_of_each_other():
    assert run(head_on(), [(5.0, 0.0), (5.0, 0.0)], [1.0]) > 0  # unshielded: they meet
    world = head_on()
    shield = CollisionShield(world, margin_m=0.4)
    assert run(world, [(5.0, 0.0), (5.0, 0.0)], [1.0], shield) == 0
    tractors = [u.tr for u in world.carts]
    assert max(math.hypot(*t[3:5]) for t in tractors) < 0.05  # both stopped
    assert math.dist(tractors[0][:2], tractors[1][:2]) < 2 * 4.6 + 10.0  # a few metres apart
    assert shield.overrides > 0


def test_a_cart_driving_away_is_never_stopped():
    world = head_on()
    shield = CollisionShield(world)
    for _ in range(60):  # drive apart, though they start close
        cmd, sc = shield([(5.0, 0.0), (-1.0, 0.0)], [1.0])
        assert cmd == [(5.0, 0.0), (-1.0, 0.0)] or world.time_s < 0.2
        world.step_fleet(cmd, sc)
    assert shield.overrides == 0


def cart_on_combine_path(duration: float = 200.0) -> World:
    """A combine driving at 2.5 m/s along y = 0 for ``duration`` [s]; cart 0 standing across
    its path 40 m on, cart 1 far away."""
    world = World(
        preset("full-scale"),
        [straight(speed=2.5, duration=duration)],
        cart_starts=((40.0, 0.0, math.pi / 2), (0.0, 300.0, 0.0)),
        unload_start_s=math.inf,
    )
    world.reset(0)
    return world


def test_a_combine_is_held_short_of_a_cart_standing_on_its_path():
    assert run(cart_on_combine_path(), [(0.0, 0.0)] * 2, [1.0], steps=250) > 0
    world = cart_on_combine_path()
    shield = CollisionShield(world)
    assert run(world, [(0.0, 0.0)] * 2, [1.0], shield, steps=250) == 0
    assert world.combines[0].tau < 20.0  # held in front of the cart
    combine_x = world.combines[0].pose[0]
    assert 40.0 - combine_x < 20.0


def test_a_cart_that_holds_a_combine_too_long_is_driven_out_of_its_path():
    # The deadlock: a cart told to stand in a combine's path. Held past release_after_s,
    # the combine would go on into it; evicted first, the cart drives out and it passes.
    world = cart_on_combine_path(duration=400.0)
    steps = round(200.0 / world.control_dt)
    assert (
        run(world, [(0.0, 0.0)] * 2, [1.0], CollisionShield(world, evict_after_s=math.inf), steps)
        > 0
    )
    world = cart_on_combine_path(duration=400.0)
    shield = CollisionShield(world)
    assert run(world, [(0.0, 0.0)] * 2, [1.0], shield, steps) == 0
    assert shield.evictions > 0
    assert world.combines[0].pose[0] > 60.0  # it went on past where the cart stood
    assert abs(world.carts[0].ka[1]) > 5.0 and abs(world.carts[0].tr[1]) > 5.0  # out of its way


def test_a_formation_pair_is_kept_only_from_touching():
    world = World(
        preset("full-scale"),
        [straight()],
        cart_starts=((4.0, 6.6, 0.0), (30.0, 300.0, math.pi)),
        unload_start_s=math.inf,
    )
    world.reset(0)
    shield = CollisionShield(world, margin_m=0.4)
    now = shield._conflicts(
        [(0, 1)], {k: shield._poses(k, [(0.0, 0.0)] * 2, [0.0]) for k in (0, 1)}
    )
    assert now == []  # standing: no conflict
    beside = [(2.0, 0.0), (0.0, 0.0)]  # along with the combine, 0.7 m off its header's end
    assert shield(beside, [1.0], formation={(0, 0)}) == (beside, [1.0])
    inward = [(2.0, -0.4), (0.0, 0.0)]  # steering into it: braked even in formation
    commands, _ = shield(inward, [1.0], formation={(0, 0)})
    assert commands[0][0] == 0.0 and shield.braked == {0: 0}


def test_a_bent_rig_escaping_backwards_straightens_its_hitch():
    # A cart braked against a standing combine backs out of its way: steering the hitch
    # straight as it goes (backing with no yaw rate folds a bent rig further).
    world = World(
        preset("full-scale"),
        [straight(speed=2.0)],
        cart_starts=((16.0, 3.0, math.pi),),
        unload_start_s=math.inf,
    )
    world.reset(0)
    for _ in range(30):  # a left turn bends the hitch
        world.step_fleet([(2.0, 0.25)], [0.0])
    unit = world.carts[0]

    def hitch():
        return abs((unit.tr[2] - unit.ka[2] + math.pi) % (2 * math.pi) - math.pi)

    bent = hitch()
    assert bent > 0.2
    shield = CollisionShield(world)
    backing = []
    for _ in range(400):  # on at the combine standing ahead
        commands, scales = shield([(1.5, 0.0)], [0.0])
        world.step_fleet(commands, scales)
        if commands[0][0] < 0.0:
            backing.append(hitch())
    assert shield.escapes >= 1 and backing
    assert max(backing) <= bent + 0.02 and backing[-1] < bent
    assert world.state().collisions == 0
