"""Tests for graincart.field.synthetic: the deterministic synthetic harvest and its scenarios."""

import math

import numpy as np
import pytest

from graincart.field.synthetic import (
    SyntheticFieldError,
    default_field,
    default_trajectory,
    s_curve,
    speed_changes,
    synthetic_field,
)
from graincart.field.trajectory import Trajectory

# A second layout: narrower header, tighter turns, three headland laps, a 2 Hz logger.
SMALL = {
    "width": 90.0,
    "length": 160.0,
    "header_width": 6.1,
    "turn_radius": 6.0,
    "headland_laps": 3,
    "rate_hz": 2.0,
}


@pytest.fixture(scope="module")
def small_field():
    return synthetic_field(**SMALL, seed=4)


def _fields(small_field):
    """(field, header width, turn radius) for the default and the small layout."""
    return [(default_field(), 9.14, 8.0), (small_field, SMALL["header_width"], 6.0)]


def _dense_times(trajectory, step=0.25):
    return np.arange(trajectory.t_start, trajectory.t_end, step)


# --- determinism --------------------------------------------------------------------------------


def test_equal_seeds_reproduce_bit_for_bit(small_field):
    again = synthetic_field(**SMALL, seed=4)
    np.testing.assert_array_equal(again.t, small_field.t)
    np.testing.assert_array_equal(again.xy, small_field.xy)
    assert again.segments == small_field.segments
    np.testing.assert_array_equal(again.trajectory.path.c, small_field.trajectory.path.c)
    np.testing.assert_array_equal(again.trajectory.progress.c, small_field.trajectory.progress.c)


def test_different_seeds_differ_only_in_noise(small_field):
    other = synthetic_field(**SMALL, seed=5)
    np.testing.assert_array_equal(other.t, small_field.t)
    difference = other.xy - small_field.xy
    assert np.abs(difference).max() > 0.01
    # The difference of two independent N(0, 0.02^2) errors has a 0.02 * sqrt(2) spread.
    assert np.std(difference) == pytest.approx(0.02 * math.sqrt(2), rel=0.1)


def test_fixes_are_logged_at_the_rate(small_field):
    np.testing.assert_allclose(np.diff(small_field.t), 1.0 / SMALL["rate_hz"])
    assert small_field.trajectory.t_end == small_field.t[-1]


# --- layout -------------------------------------------------------------------------------------


def test_pass_spacing_equals_header_width(small_field):
    for field, header_width, _ in _fields(small_field):
        offsets = []
        for kind, t0, t1 in field.segments:
            if kind == "pass":
                inside = (field.t > t0 + 5.0) & (field.t < t1 - 5.0)
                offsets.append(np.mean(field.xy[inside], axis=0))
        centres = np.array(offsets)
        # Passes run along one direction: their centres line up across it.
        across = np.argmax(np.ptp(centres, axis=0))
        spacing = np.diff(np.sort(centres[:, across]))
        np.testing.assert_allclose(spacing, header_width, atol=0.01)


def test_headland_laps_are_header_widths_apart_from_the_boundary(small_field):
    field = small_field
    sides = [(t0, t1) for kind, t0, t1 in field.segments if kind == "headland"]
    assert len(sides) == 4 * SMALL["headland_laps"]
    first_side_per_lap = sides[::4]
    for lap, (t0, t1) in enumerate(first_side_per_lap):
        inside = (field.t > t0 + 5.0) & (field.t < t1 - 5.0)
        expected = (lap + 0.5) * SMALL["header_width"]
        assert np.mean(field.xy[inside, 0]) == pytest.approx(expected, abs=0.01)


def test_trajectory_stays_inside_the_boundary_with_the_header(small_field):
    for field, header_width, _ in _fields(small_field):
        position = field.trajectory.position(_dense_times(field.trajectory))
        low, high = field.boundary.min(axis=0), field.boundary.max(axis=0)
        margin = header_width / 2 - 0.05
        assert np.all(position >= low + margin)
        assert np.all(position <= high - margin)


def test_no_turn_is_tighter_than_the_turn_radius(small_field):
    for field, _, radius in _fields(small_field):
        curvature = field.trajectory.curvature(_dense_times(field.trajectory, 0.1))
        assert np.abs(curvature).max() <= 1.15 / radius
        # ...and the turns do reach the radius.
        assert np.abs(curvature).max() >= 0.95 / radius


def test_harvest_circles_clockwise(small_field):
    for field, _, _ in _fields(small_field):
        trajectory = field.trajectory
        times = _dense_times(trajectory, 0.1)
        assert np.percentile(trajectory.curvature(times), 99.5) < 0.02
        turns = [(t0, t1) for kind, t0, t1 in field.segments if kind == "turn"]
        change = np.diff(trajectory.heading([turns[0][0], turns[0][1]]))[0]
        assert change == pytest.approx(-math.pi / 2, abs=0.05)


def test_combine_slows_in_turns(small_field):
    field = small_field
    trajectory = field.trajectory
    for kind, t0, t1 in field.segments[1:-1]:
        middle = trajectory.speed(0.5 * (t0 + t1))[0]
        expected = 1.2 if kind == "turn" else 2.0
        assert middle == pytest.approx(expected, abs=0.06), (kind, t0, t1)


# --- scenarios ----------------------------------------------------------------------------------


def test_finishing_pass_is_a_long_straight_with_right_corners():
    field = default_field()
    trajectory = field.finishing_pass()
    assert 150.0 <= trajectory.duration <= 250.0
    times = _dense_times(trajectory, 0.1)
    curvature = trajectory.curvature(times)
    assert curvature.min() < -0.9 / 8.0  # at least one corner at the turn radius
    assert curvature.max() < 0.02  # never turning left
    heading = trajectory.heading(times)
    assert heading[-1] - heading[0] == pytest.approx(-math.pi, abs=0.05)
    # The first 40 s are straight.
    straight = times < trajectory.t_start + 40.0
    assert np.ptp(heading[straight]) < 0.02
    # It lies within the last headland lap.
    last_lap_start = [t0 for kind, t0, _ in field.segments if kind == "headland"][-4]
    first_pass_start = next(t0 for kind, t0, _ in field.segments if kind == "pass")
    assert last_lap_start <= trajectory.t_start < trajectory.t_end <= first_pass_start


def test_default_trajectory_is_the_cached_finishing_pass():
    trajectory = default_trajectory()
    assert default_trajectory() is trajectory
    assert isinstance(trajectory, Trajectory)
    assert trajectory.t_bounds == default_field().finishing_pass().t_bounds
    assert trajectory.name == "finishing pass"


def test_straight_pass_is_straight_at_harvest_speed(small_field):
    trajectory = small_field.straight_pass(1)
    assert trajectory.duration >= 40.0
    times = _dense_times(trajectory)
    inner = times[(times > trajectory.t_start + 10.0) & (times < trajectory.t_end - 10.0)]
    assert np.abs(trajectory.curvature(inner)).max() < 0.005
    np.testing.assert_allclose(trajectory.speed(inner), 2.0, atol=0.05)


def test_headland_turn_is_a_right_u_turn_with_approach_and_exit():
    trajectory = default_field().headland_turn(0)
    assert 60.0 <= trajectory.duration <= 200.0
    times = _dense_times(trajectory)
    heading = trajectory.heading(times)
    assert heading[-1] - heading[0] == pytest.approx(-math.pi, abs=0.05)
    assert trajectory.curvature(times).max() < 0.02  # never turning left
    for t in (trajectory.t_start + 10.0, trajectory.t_end - 10.0):
        assert abs(trajectory.curvature(t)[0]) < 0.005


def test_scenario_index_errors_name_the_index(small_field):
    n_passes = sum(kind == "pass" for kind, _, _ in small_field.segments)
    with pytest.raises(SyntheticFieldError, match=f"index={n_passes} is out of range"):
        small_field.straight_pass(n_passes)
    with pytest.raises(SyntheticFieldError, match="index=-1"):
        small_field.headland_turn(-1)
    with pytest.raises(SyntheticFieldError, match="the last pass has no turn"):
        small_field.headland_turn(n_passes - 1)


def test_s_curve_bends_left_then_right_gently():
    trajectory = s_curve()
    assert 60.0 <= trajectory.duration <= 200.0
    times = _dense_times(trajectory, 0.1)
    curvature = trajectory.curvature(times)
    assert np.abs(curvature).max() <= 1.0 / 40.0
    left, right = times[np.argmax(curvature)], times[np.argmin(curvature)]
    assert curvature.max() > 0.8 / 50.0 and curvature.min() < -0.8 / 50.0
    assert left < right
    heading = trajectory.heading(times)
    assert heading.max() == pytest.approx(0.5, abs=0.03)
    assert heading[-1] == pytest.approx(0.0, abs=0.03)


def test_speed_changes_stops_and_keeps_its_heading():
    trajectory = speed_changes()
    assert 60.0 <= trajectory.duration <= 200.0
    times = _dense_times(trajectory, 0.05)
    speed = trajectory.speed(times)
    assert speed.min() < 0.05
    stopped = times[speed < 0.05]
    assert np.ptp(stopped) == pytest.approx(10.0, abs=3.0)
    assert speed[0] == pytest.approx(2.0, abs=0.05) and speed[-1] == pytest.approx(2.0, abs=0.05)
    heading = trajectory.heading(times)
    assert np.abs(np.diff(heading)).max() < 1e-3
    assert np.abs(heading).max() < 0.02  # straight along x throughout


# --- bad parameters -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"width": -1.0}, "width"),
        ({"width": 60.0}, "width"),
        ({"width": 45.0}, "width"),
        ({"length": math.nan}, "length"),
        ({"length": 50.0}, "length"),
        ({"header_width": 0.0}, "header_width"),
        ({"turn_radius": 2.0}, "turn_radius"),
        ({"turn_radius": 15.0}, "turn_radius"),
        ({"headland_laps": 0}, "headland_laps"),
        ({"headland_laps": 1.5}, "headland_laps"),
        ({"speed": "fast"}, "speed"),
        ({"turn_speed": 3.0}, "turn_speed"),
        ({"gps_noise": -0.01}, "gps_noise"),
        ({"seed": -1}, "seed"),
        ({"rate_hz": 0.0}, "rate_hz"),
    ],
)
def test_bad_field_parameters_name_the_parameter(kwargs, name):
    with pytest.raises(SyntheticFieldError, match=rf"^{name}\b"):
        synthetic_field(**kwargs)


@pytest.mark.parametrize(
    ("factory", "kwargs", "name"),
    [
        (s_curve, {"radius": 0.0}, "radius"),
        (s_curve, {"bend": 2.0}, "bend"),
        (s_curve, {"seed": 1.5}, "seed"),
        (speed_changes, {"stop_duration": -1.0}, "stop_duration"),
        (speed_changes, {"distance": math.inf}, "distance"),
        (speed_changes, {"gps_noise": math.nan}, "gps_noise"),
    ],
)
def test_bad_scenario_parameters_name_the_parameter(factory, kwargs, name):
    with pytest.raises(SyntheticFieldError, match=rf"^{name}\b"):
        factory(**kwargs)
