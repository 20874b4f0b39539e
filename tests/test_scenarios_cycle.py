"""The unload-cycle tasks of GrainCart-v0 (approach, depart, even-fill) and their planner
baseline: starts, determinism, grain accounts, the readouts, and bad keywords."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import shapely

import graincart  # noqa: F401  (registers GrainCart-v0)
from graincart.agents.planner_policy import FlatnessPlannerPolicy
from graincart.bench.scenarios import get_scenario
from graincart.envs.cycle.approach import APPROACH_RANGE_M, START_MARGIN_M
from graincart.envs.cycle.depart import DEPART_CLEARANCE_M
from graincart.envs.cycle.ground import body_outlines
from graincart.envs.task import CYCLE_METRICS


def _start(env, seed):
    env.reset(seed=seed)
    s = env.unwrapped.world.state()
    return (s.tractor_x, s.tractor_y, s.tractor_theta), (s.cart_x, s.cart_y, s.cart_theta)


def _run(env, policy, seed):
    obs, info = env.reset(seed=seed)
    done = False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return info


@pytest.fixture(scope="module")
def approach():
    env = get_scenario("approach").make_env()
    yield env
    env.close()


def test_approach_start_is_seeded_off_crop_clear_of_the_combine(approach):
    task = approach.unwrapped.task
    world = approach.unwrapped.world
    starts = [_start(approach, seed) for seed in range(1000, 1012)]
    assert _start(approach, 1003) == starts[3]  # the same seed, the same start
    assert len({round(t[0], 6) for t, _ in starts}) == len(starts)  # seeds differ
    track = world.tracks[0]
    xc, yc, tc = track.pose(track.t_start)
    dx, dy = world.offset
    slot = (xc + math.cos(tc) * dx - math.sin(tc) * dy, yc + math.sin(tc) * dx + math.cos(tc) * dy)
    combine = shapely.Point(xc, yc).buffer(world.vehicles.combine.body_rear)
    for tractor, cart in starts:
        distance = math.dist(tractor[:2], slot)
        assert APPROACH_RANGE_M[0] <= distance <= APPROACH_RANGE_M[1]
        bodies = body_outlines(world.vehicles, tractor, cart)
        assert bodies.distance(task.standing) >= START_MARGIN_M - 1e-9
        assert bodies.distance(combine) >= START_MARGIN_M - 1e-9
        assert task.ground.contains(bodies)


def test_approach_nothing_unloads_before_the_merge_and_a_full_tank_stops_the_combine(approach):
    approach.reset(seed=1000)
    world = approach.unwrapped.world
    stop = np.array([-1.0, 0.0], np.float32)  # the tractor stays where it is staged
    info = None
    for _ in range(900):
        _, _, terminated, truncated, info = approach.step(stop)
        assert not (terminated or truncated)
    cap = world.vehicles.combine.tank_capacity_kg
    assert info["transferred_kg"] == info["spilled_kg"] == 0.0
    assert cap <= info["tank_kg"] <= 1.001 * cap  # the cells cut in the step it filled in
    assert info["merge_time_s"] is None
    assert info["combine_idle_s"] > 0.0
    tau = world.state().tau
    approach.step(stop)
    assert world.state().tau == tau  # it waits for a cart
    ledger = world.ledger()
    total = ledger["in_tanks_kg"] + ledger["in_carts_kg"] + ledger["spilled_kg"]
    assert total == pytest.approx(ledger["initial_kg"] + ledger["harvested_kg"], rel=1e-12)


@pytest.mark.parametrize("seed", [1000, 1002, 1005])
def test_planner_completes_the_approach_without_collision(approach, seed):
    policy = FlatnessPlannerPolicy(approach)
    info = _run(approach, policy, seed)
    assert info["collisions"] == 0
    assert info["end_reason"] == "track_end"
    assert info["merge_time_s"] is not None and info["merge_time_s"] > 0.0
    assert info["crop_run_over_m2"] == 0.0
    assert info["transferred_kg"] > 0.5 * approach.unwrapped.vehicles.combine.tank_capacity_kg
    assert info["spilled_kg"] == 0.0  # the auger runs only over the bin


def test_depart_planner_peels_away_clear_and_off_crop():
    env = get_scenario("depart").make_env()
    info = _run(env, FlatnessPlannerPolicy(env), 1000)
    task = env.unwrapped.task
    assert info["end_reason"] == "departed"
    assert info["collisions"] == 0 and info["crop_run_over_m2"] == 0.0
    assert info["min_clearance_m"] >= DEPART_CLEARANCE_M
    assert 0.0 < info["depart_time_s"] < 60.0
    assert task.release_time_s is not None
    assert info["tank_kg"] < 0.1 * env.unwrapped.vehicles.combine.tank_capacity_kg


def test_depart_not_leaving_gets_no_departure_time():
    env = get_scenario("depart").make_env(max_episode_steps=1000)
    policy = FlatnessPlannerPolicy(env)
    policy.task_name = "follow"  # only ever track the formation slot: never peel away
    info = _run(env, policy, 1001)
    assert env.unwrapped.task.released()
    assert info["depart_time_s"] is None
    assert info["end_reason"] != "departed"


def test_even_fill_aim_moves_front_to_back_and_the_planner_spreads_the_grain():
    env = get_scenario("even-fill").make_env()
    task = env.unwrapped.task
    policy = FlatnessPlannerPolicy(env)
    env.reset(seed=1000)
    cart = env.unwrapped.vehicles.cart
    aims, done, info = [task.aim_x()], False, None
    while not done:
        _, _, terminated, truncated, info = env.step(policy.action())
        aims.append(task.aim_x())
        done = terminated or truncated
    assert aims[0] > cart.bin_center_x > aims[-1]  # from the front to the back
    assert np.all(np.diff(aims) <= 1e-12)
    profile = task.fill_profile()
    assert profile.sum() == pytest.approx(info["transferred_kg"])
    assert 0.7 < info["fill_evenness"] <= 1.0
    # The same grain under a spout held still is one heap: 2 of the 10 slices.
    task._profile[:] = 0.0
    task._profile[40:60] = 1.0
    assert task.cycle_metrics()["fill_evenness"] == pytest.approx(0.2)


def test_follow_task_defines_no_cycle_metric():
    from graincart.bench.metrics import METRICS

    env = gym.make("GrainCart-v0", trajectory="straight")
    _, info = env.reset(seed=1000)
    assert all(info[key] is None for key in CYCLE_METRICS)
    assert all(info["episode_metrics"][key] is None for key in CYCLE_METRICS)
    assert set(CYCLE_METRICS) <= set(METRICS)  # each has a unit and a direction to rank by


def test_a_wrong_task_or_keyword_is_a_clear_error():
    with pytest.raises(ValueError, match=r"task='aproach': expected one of \('follow'"):
        gym.make("GrainCart-v0", task="aproach")
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['approach_m'\]"):
        gym.make("GrainCart-v0", task="approach", approach_m=80)
    with pytest.raises(ValueError, match="two-agent env runs task='follow' only"):
        from graincart.envs.parallel import GrainCartParallelEnv

        GrainCartParallelEnv(task="depart")


def test_planner_episode_is_deterministic_per_seed(approach):
    policy = FlatnessPlannerPolicy(approach)
    first, again = _run(approach, policy, 1009), _run(approach, policy, 1009)
    keys = ("transferred_kg", "merge_time_s", "combine_idle_s", "time_s", "cart_kg")
    assert {k: first[k] for k in keys} == {k: again[k] for k in keys}


def test_timed_route_keeps_its_speed_limits():
    from graincart.agents import manoeuvres
    from graincart.field.dubins import dubins_path
    from graincart.planners.routes import CartRoute
    from graincart.vehicles import preset

    radius = 7.5
    path = dubins_path((0.0, 0.0, 0.0), (-20.0, 30.0, math.pi), radius)  # turns and a straight
    route = CartRoute(path.sample(0.5), radius)
    ref = manoeuvres.timed_route(route, 3.0, 0.0, 1.0, 6.0)
    assert ref.t[0] == 3.0 and np.all(np.diff(ref.t) > 0)
    assert ref.v[0] == 0.0 and ref.v[-1] == pytest.approx(1.0)
    assert ref.v.max() <= 6.0 + 1e-9
    accel = np.diff(ref.v**2) / (2.0 * np.diff(route.arc))  # v dv/ds
    assert np.abs(accel).max() <= manoeuvres.ACCEL_M_S2 * (1 + 1e-9)
    kappa = np.abs(route.curvature())
    lateral = np.maximum(ref.v[1:], ref.v[:-1]) ** 2 * kappa  # at both ends of each piece
    assert lateral.max() <= manoeuvres.LATERAL_ACCEL_M_S2 * (1 + 1e-9)
    assert preset("full-scale").tractor.max_speed >= manoeuvres.CRUISE_M_S


def test_without_loops_cuts_a_full_circle_and_keeps_the_ends():
    from graincart.agents.manoeuvres import without_loops
    from graincart.planners.routes import CartRoute

    r = 8.0
    straight = np.c_[np.arange(0.0, 10.5, 0.5), np.zeros(21), np.zeros(21)]
    a = np.linspace(0.0, 2 * math.pi, 101)[1:]  # a full left circle from (10, 0)
    circle = np.c_[10.0 + r * np.sin(a), r * (1 - np.cos(a)), a]
    after = np.c_[np.arange(10.5, 20.0, 0.5), np.zeros(19), np.full(19, 2 * math.pi)]
    route = CartRoute(np.vstack([straight, circle, after]), r)
    cut = without_loops(route)
    assert cut.length == pytest.approx(19.5)  # the straight line only
    assert np.allclose(cut.poses[0], route.poses[0]) and np.allclose(cut.poses[-1], route.poses[-1])
    assert np.abs(np.diff(np.unwrap(cut.poses[:, 2]))).max() < 0.1
