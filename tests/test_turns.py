"""The multi-point turn search: found turns re-simulated move by move stay on free ground
and end facing the target; where no turn exists it says so; the reverse law settles the
hitch angle where it should."""

import math

import numpy as np
import pytest

from graincart.planners.turns import (
    REVERSE,
    REVERSE_PHI,
    Rig,
    advance,
    footprint,
    plan_turn,
    rect_points,
)
from graincart.vehicles import preset


def rig(turn_radius=8.0) -> Rig:
    v = preset("full-scale")
    tractor, cart = v.tractor, v.cart
    return Rig(
        v.hitch_offset,
        cart.hitch_length,
        turn_radius,
        0.7 * v.max_hitch,
        rect_points(tractor.body_front, tractor.body_rear, 0.5 * tractor.body_width),
        rect_points(cart.bin_front, cart.bin_rear, 0.5 * cart.body_width),
    )


def region(*boxes):
    """free(points): inside any of the boxes (x0, y0, x1, y1)."""

    def free(pts):
        x, y = np.asarray(pts).T
        return np.any([(x > a) & (x < c) & (y > b) & (y < d) for a, b, c, d in boxes], axis=0)

    return free


def replay(r: Rig, start, turn, free):
    """Re-simulate the turn's moves at a finer step; every sample's footprint free."""
    state = np.asarray(start, float).reshape(1, 4)
    for direction, steer, metres in turn.moves:
        state, path = advance(r, state, direction, steer, metres)
        fine = path.reshape(-1, 4)
        assert free(footprint(r, fine).reshape(-1, 2)).all()
        phi = (fine[:, 2] - fine[:, 3] + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(phi).max() <= r.max_hitch + 1e-9
    return state[0]


def arrived(state, target, reach=8.0, tol=math.pi / 4):
    """Within reach of the target pose and heading its way."""
    turned = (state[2] - target[2] + math.pi) % (2 * math.pi) - math.pi
    return math.dist(state[:2], target[:2]) <= reach + 1e-9 and abs(turned) <= tol + 1e-9


def test_in_a_lane_too_narrow_to_turn_the_rig_drives_on_to_the_headland_and_back():
    r = rig()
    free = region((-40.0, -5.0, 30.0, 5.0), (30.0, -30.0, 60.0, 30.0))  # lane, headland
    start, target = (0.0, 0.0, 0.0, 0.0), (-10.0, 0.0, math.pi)
    turn = plan_turn(r, start, target, free, max_cost_m=300.0, max_nodes=100_000)
    assert turn is not None
    end = replay(r, start, turn, free)
    assert arrived(end, target)
    assert turn.poses[:, 0].max() > 30.0  # it went out into the headland to turn


def test_a_bay_too_small_for_a_u_turn_gets_a_turn_with_a_reverse():
    r = rig()
    free = region((-30.0, -9.0, 30.0, 9.0))  # 18 m wide: no forward U-turn at 8 m radius
    start, target = (0.0, -4.0, 0.0, 0.0), (-10.0, 0.0, math.pi)
    turn = plan_turn(r, start, target, free, max_cost_m=200.0)
    assert turn is not None
    assert any(direction == REVERSE for direction, _, _ in turn.moves)
    end = replay(r, start, turn, free)
    assert arrived(end, target)


def test_a_closed_lane_has_no_turn():
    r = rig()
    free = region((-20.0, -4.0, 20.0, 4.0))
    assert plan_turn(r, (0.0, 0.0, 0.0, 0.0), (-15.0, 0.0, math.pi), free) is None


def test_a_rig_at_its_target_already_needs_no_moves():
    turn = plan_turn(rig(), (0.0, 0.0, 0.0, 0.0), (5.0, 1.0, 0.2), region((-50, -50, 50, 50)))
    assert turn is not None and turn.moves == []


@pytest.mark.parametrize("steer", [0.0, 1.0, -1.0])
def test_reversing_settles_the_hitch_angle_at_the_moves_target(steer):
    r = rig()
    state = np.array([[0.0, 0.0, 0.0, -0.3]])  # hitch angle 0.3 to start
    end, _ = advance(r, state, REVERSE, steer, 40.0)
    phi = end[0, 2] - end[0, 3]
    assert phi == pytest.approx(steer * REVERSE_PHI, abs=0.02)


def crop_metres(r: Rig, start, moves, free) -> float:
    """Metres of tractor travel with some of the footprint off ``free`` ground."""
    state, metres = np.asarray(start, float).reshape(1, 4), 0.0
    for direction, steer, length in moves:
        state, path = advance(r, state, direction, steer, length)
        fine = path.reshape(-1, 4)
        hit = ~free(footprint(r, fine).reshape(-1, 2)).reshape(len(fine), -1).all(axis=1)
        metres += float(hit.sum()) * length / len(fine)
    return metres


def test_a_boxed_in_rig_gets_a_turn_over_crop_and_less_of_it_as_crop_costs_more():
    # A closed lane 8 m wide in standing crop: no turn stays off the crop. With the crop
    # allowed at a cost, the search ends back in the lane on the target's heading; a dearer
    # crop never buys a turn over more of it.
    r = rig()
    free = region((-20.0, -4.0, 20.0, 4.0))
    field = region((-20.0, -20.0, 20.0, 20.0))
    start, target = (0.0, 0.0, 0.0, 0.0), (-12.0, 0.0, math.pi)
    metres = []
    for cost in (2.0, 10.0):
        turn = plan_turn(
            r, start, target, free, 600.0, open_ground=field, crop_cost_m=cost, max_nodes=100_000
        )
        assert turn is not None
        end = replay(r, start, turn, field)
        assert arrived(end, target) and free(footprint(r, end[None])[0]).all()
        metres.append(crop_metres(r, start, turn.moves, free))
    assert 0.0 < metres[1] <= metres[0]


def test_a_rig_bent_past_its_hitch_limit_straightens_without_folding_further():
    # Jackknifed past the limit (shield escapes used to back it straight, folding it): each
    # move may not bend it further than where it started, and the turn ends straight.
    r = rig()
    bent = r.max_hitch + 0.5  # a metre of any move leaves it past the limit
    free = region((-40.0, -40.0, 40.0, 40.0))
    start, target = (0.0, 0.0, bent, 0.0), (20.0, 0.0, 0.0)
    turn = plan_turn(r, start, target, free, max_cost_m=200.0)
    assert turn is not None
    state, worst = np.asarray(start, float).reshape(1, 4), bent
    for direction, steer, metres in turn.moves:
        state, path = advance(r, state, direction, steer, metres)
        phi = np.abs((path[0, :, 2] - path[0, :, 3] + math.pi) % (2 * math.pi) - math.pi)
        assert phi.max() <= max(worst, r.max_hitch) + 1e-9
        worst = max(min(worst, phi[-1]), r.max_hitch)
    assert abs(state[0, 2] - state[0, 3]) <= 0.35 + 1e-9
