"""Tests for graincart.field.trajectory: fitting GPS fixes and evaluating the trajectory."""

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.interpolate import make_interp_spline

from graincart.field.trajectory import MAX_ORDER, Trajectory, TrajectoryError

RATE_HZ = 1.0


def _circle_samples(radius, speed, duration, noise=0.0, seed=0, clockwise=False):
    """Times, noisy fixes and exact positions of a circle driven at constant speed."""
    t = np.arange(0.0, duration, 1.0 / RATE_HZ)
    angle = (-1.0 if clockwise else 1.0) * speed * t / radius
    exact = radius * np.c_[np.cos(angle), np.sin(angle)]
    rng = np.random.default_rng(seed)
    return t, exact + rng.normal(0.0, noise, exact.shape), exact


def _stop_samples(noise, seed=0):
    """An arc of radius 30 m driven at 2 m/s with a 10 s stop from 34 s to 44 s.

    Returns times, fixes (held constant while stopped, as a receiver does), arc-length
    function s(t) [m] and the radius.
    """
    radius = 30.0
    knots_t = [0.0, 30.0, 34.0, 44.0, 48.0, 90.0]
    knots_v = [2.0, 2.0, 0.0, 0.0, 2.0, 2.0]
    fine = np.linspace(0.0, 90.0, 90_001)
    fine_v = np.interp(fine, knots_t, knots_v)
    fine_s = np.r_[0.0, np.cumsum(0.5 * (fine_v[1:] + fine_v[:-1]) * np.diff(fine))]

    def arc_length(t):
        return np.interp(t, fine, fine_s)

    t = np.arange(0.0, 90.0)
    s = arc_length(t)
    exact = radius * np.c_[np.sin(s / radius), 1.0 - np.cos(s / radius)]
    fixes = exact + np.random.default_rng(seed).normal(0.0, noise, exact.shape)
    moved = np.r_[True, np.diff(s) > 0]
    fixes = fixes[np.maximum.accumulate(np.where(moved, np.arange(len(t)), 0))]
    return t, fixes, arc_length, radius


@pytest.fixture(scope="module")
def noisy_circle():
    t, xy, exact = _circle_samples(20.0, 2.0, 120.0, noise=0.02, seed=1)
    return Trajectory.from_samples(t, xy, name="circle"), t, exact


# --- geometry and timing ------------------------------------------------------------------------


@pytest.mark.parametrize("radius", [8.0, 25.0, 60.0])
@pytest.mark.parametrize("clockwise", [False, True])
def test_curvature_of_sampled_circle_is_one_over_radius(radius, clockwise):
    t, xy, _ = _circle_samples(radius, 2.0, 0.9 * 2 * math.pi * radius / 2.0, clockwise=clockwise)
    trajectory = Trajectory.from_samples(t, xy)
    curvature = trajectory.curvature(trajectory.sample_times(500))
    sign = -1.0 if clockwise else 1.0
    np.testing.assert_allclose(curvature, sign / radius, rtol=0.01)


def test_exact_circle_speed_and_acceleration():
    radius, speed = 25.0, 2.0
    t, xy, _ = _circle_samples(radius, speed, 100.0)
    trajectory = Trajectory.from_samples(t, xy)
    times = trajectory.sample_times(300)
    derivatives = trajectory.derivatives(times, 2)
    np.testing.assert_allclose(trajectory.speed(times), speed, rtol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(derivatives[2], axis=1), speed**2 / radius, rtol=0.01)
    # Centripetal: acceleration points from the position towards the centre (the origin).
    cosine = np.sum(derivatives[2] * -derivatives[0], axis=1) / (
        np.linalg.norm(derivatives[2], axis=1) * np.linalg.norm(derivatives[0], axis=1)
    )
    assert cosine.min() > 0.999


def test_noisy_fixes_recover_the_curve_within_a_few_cm(noisy_circle):
    trajectory, t, exact = noisy_circle
    error = np.linalg.norm(trajectory.position(t) - exact, axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.02
    assert error.max() < 0.08
    np.testing.assert_allclose(trajectory.speed(t), 2.0, atol=0.1)


def test_path_parameter_is_about_arc_length(noisy_circle):
    trajectory, _, _ = noisy_circle
    sigma = np.linspace(*trajectory.sigma([trajectory.t_start, trajectory.t_end]), 2000)
    tangent = trajectory.path_derivatives(sigma, 1)[1]
    np.testing.assert_allclose(np.linalg.norm(tangent, axis=1), 1.0, atol=0.01)
    assert trajectory.length == pytest.approx(2.0 * trajectory.duration, rel=0.01)


def test_time_derivatives_match_finite_differences(noisy_circle):
    trajectory, _, _ = noisy_circle
    times = np.linspace(trajectory.t_start + 1.0, trajectory.t_end - 1.0, 400)
    step = 1e-3
    derivatives = trajectory.derivatives(times, MAX_ORDER)
    ahead = trajectory.derivatives(times + step, MAX_ORDER - 1)
    behind = trajectory.derivatives(times - step, MAX_ORDER - 1)
    for n in range(1, MAX_ORDER + 1):
        central = (ahead[n - 1] - behind[n - 1]) / (2 * step)
        scale = np.abs(derivatives[n]).max()
        np.testing.assert_allclose(central, derivatives[n], atol=1e-4 * scale, err_msg=f"n={n}")
    np.testing.assert_allclose(derivatives[0], trajectory.position(times))
    np.testing.assert_allclose(derivatives[1], trajectory.velocity(times))


def test_chain_rule_matches_composed_polynomials():
    # p(sigma) = (sigma, sigma^3 / 300 - sigma / 10) and sigma(t) = t + t^2 / 40 + t^3 / 600
    # are splines that represent the polynomials exactly, so p(sigma(t)) is a polynomial.
    x_of_sigma = Polynomial([0.0, 1.0])
    y_of_sigma = Polynomial([0.0, -0.1, 0.0, 1.0 / 300.0])
    sigma_of_t = Polynomial([0.0, 1.0, 1.0 / 40.0, 1.0 / 600.0])
    sigma_grid = np.linspace(0.0, sigma_of_t(10.0), 12)
    t_grid = np.linspace(0.0, 10.0, 12)
    path = make_interp_spline(sigma_grid, np.c_[x_of_sigma(sigma_grid), y_of_sigma(sigma_grid)], 7)
    progress = make_interp_spline(t_grid, sigma_of_t(t_grid), 6)
    trajectory = Trajectory(path, progress)
    times = np.linspace(0.5, 9.5, 7)
    derivatives = trajectory.derivatives(times, MAX_ORDER)
    for n in range(MAX_ORDER + 1):
        expected = np.c_[
            x_of_sigma(sigma_of_t).deriv(n)(times), y_of_sigma(sigma_of_t).deriv(n)(times)
        ]
        np.testing.assert_allclose(derivatives[n], expected, atol=1e-8, err_msg=f"n={n}")


def test_sigma_derivatives_are_the_progress_derivatives(noisy_circle):
    trajectory, _, _ = noisy_circle
    times = trajectory.sample_times(50)
    sigma = trajectory.sigma_derivatives(times, 2)
    assert sigma.shape == (3, 50)
    np.testing.assert_allclose(sigma[0], trajectory.sigma(times))
    tangent_norm = np.linalg.norm(trajectory.path_derivatives(sigma[0], 1)[1], axis=1)
    np.testing.assert_allclose(sigma[1] * tangent_norm, trajectory.speed(times))


def test_shapes_follow_atleast_1d(noisy_circle):
    trajectory, _, _ = noisy_circle
    t = trajectory.t_start + 3.0
    assert trajectory.position(t).shape == (1, 2)
    assert trajectory.speed(t).shape == (1,)
    assert trajectory.heading([t, t + 1.0]).shape == (2,)
    assert trajectory.derivatives(t, 4).shape == (5, 1, 2)
    assert trajectory.path_derivatives(5.0, 0).shape == (1, 1, 2)


# --- standstill ---------------------------------------------------------------------------------


@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_speed_is_never_negative_and_reaches_zero_at_a_stop(noise):
    t, xy, _, _ = _stop_samples(noise)
    trajectory = Trajectory.from_samples(t, xy)
    times = np.linspace(trajectory.t_start, trajectory.t_end, 9001)
    speed = trajectory.speed(times)
    assert speed.min() >= 0.0
    assert trajectory.sigma_derivatives(times, 1)[1].min() >= 0.0
    assert np.diff(trajectory.sigma(times)).min() > -1e-12  # monotone up to rounding
    stopped = (times > 36.0) & (times < 42.0)
    assert speed[stopped].max() < 0.05
    cruising = (times > 5.0) & (times < 25.0)
    np.testing.assert_allclose(speed[cruising], 2.0, atol=0.05)


@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_heading_is_continuous_through_a_full_stop(noise):
    t, xy, arc_length, radius = _stop_samples(noise)
    trajectory = Trajectory.from_samples(t, xy)
    times = np.linspace(30.0, 50.0, 2001)
    heading = trajectory.heading(times)
    # Arc tangent angle is s / radius; heading changes by at most speed * dt / radius per step.
    assert np.abs(np.diff(heading)).max() < 2.0 * 2.0 * (times[1] - times[0]) / radius
    np.testing.assert_allclose(heading, arc_length(times) / radius, atol=0.02)
    assert np.all(np.isfinite(trajectory.curvature(times)))


# --- heading ------------------------------------------------------------------------------------


def test_heading_is_unwrapped_over_several_laps():
    radius, speed = 15.0, 2.0
    laps = 2.5
    t, xy, _ = _circle_samples(radius, speed, laps * 2 * math.pi * radius / speed)
    trajectory = Trajectory.from_samples(t, xy)
    times = trajectory.sample_times(2000)
    heading = trajectory.heading(times)
    expected = math.pi / 2 + speed * times / radius
    np.testing.assert_allclose(heading, expected, atol=1e-3)
    # Asked for in any order, a time gets the same branch.
    np.testing.assert_allclose(trajectory.heading(times[::-7]), heading[::-7])


# --- windows ------------------------------------------------------------------------------------


def test_window_shares_time_base_and_values(noisy_circle):
    trajectory, _, _ = noisy_circle
    window = trajectory.window(20.0, 70.0)
    assert (window.t_start, window.t_end, window.duration) == (20.0, 70.0, 50.0)
    times = window.sample_times(101)
    np.testing.assert_array_equal(times, np.linspace(20.0, 70.0, 101))
    np.testing.assert_array_equal(window.position(times), trajectory.position(times))
    np.testing.assert_array_equal(window.heading(times), trajectory.heading(times))
    expected_length = np.diff(trajectory.sigma([20.0, 70.0]))[0]
    assert window.length == pytest.approx(expected_length)
    assert window.name == trajectory.name
    nested = window.window(30.0, 40.0)
    assert (nested.t_start, nested.t_end) == (30.0, 40.0)


def test_window_rejects_times_outside_and_empty_ranges(noisy_circle):
    trajectory, _, _ = noisy_circle
    window = trajectory.window(20.0, 70.0)
    with pytest.raises(TrajectoryError, match=r"t0=10.0 s is outside .*\[20.0, 70.0\]"):
        window.window(10.0, 30.0)
    with pytest.raises(TrajectoryError, match="t0 < t1"):
        trajectory.window(30.0, 30.0)
    with pytest.raises(TrajectoryError, match=r"t1=75.0 s is outside"):
        window.window(30.0, 75.0)
    with pytest.raises(TrajectoryError, match=r"^t=71.0 s is outside"):
        window.position(71.0)


# --- few samples --------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3])
def test_two_or_three_fixes_are_interpolated(n):
    t = np.array([0.0, 1.0, 2.5])[:n]
    xy = np.array([[0.0, 0.0], [2.0, 0.3], [5.0, 1.0]])[:n]
    trajectory = Trajectory.from_samples(t, xy)
    np.testing.assert_allclose(trajectory.position(t), xy, atol=1e-9)
    assert trajectory.speed(trajectory.sample_times(20)).min() > 0.0


@pytest.mark.parametrize("n", [4, 5, 8, 12])
def test_few_noisy_fixes_still_give_a_close_smooth_fit(n):
    t, xy, exact = _circle_samples(40.0, 2.0, float(n), noise=0.02, seed=n)
    trajectory = Trajectory.from_samples(t, xy)
    assert np.linalg.norm(trajectory.position(t) - exact, axis=1).max() < 0.1
    times = trajectory.sample_times(50)
    assert np.all(np.isfinite(trajectory.derivatives(times, MAX_ORDER)))
    np.testing.assert_allclose(trajectory.speed(times), 2.0, atol=0.15)


def test_gap_in_fixes_is_bridged():
    t, xy, exact = _circle_samples(40.0, 2.0, 120.0, noise=0.01)
    keep = (t < 40.0) | (t > 70.0)
    trajectory = Trajectory.from_samples(t[keep], xy[keep])
    assert np.linalg.norm(trajectory.position(t[keep]) - exact[keep], axis=1).max() < 0.06
    assert np.all(np.isfinite(trajectory.curvature(trajectory.sample_times(500))))


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("t", "xy", "message"),
    [
        ([0.0], [[0.0, 0.0]], "at least 2 samples"),
        ([0.0, 1.0, 1.0], [[0, 0], [1, 0], [2, 0]], r"strictly increasing: t\[2\]=1.0"),
        ([0.0, 2.0, 1.0], [[0, 0], [1, 0], [2, 0]], r"t\[2\]=1.0 s follows t\[1\]=2.0"),
        ([0.0, np.nan, 2.0], [[0, 0], [1, 0], [2, 0]], r"t\[1\] is not finite"),
        ([0.0, 1.0, 2.0], [[0, 0], [1, np.inf], [2, 0]], r"xy\[1\] is not finite"),
        ([0.0, 1.0, 2.0], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], r"xy must have shape \(N, 2\)"),
        ([[0.0, 1.0]], [[0, 0], [1, 0]], r"t must have shape \(N,\)"),
        ([0.0, 1.0, 2.0], [[0, 0], [1, 0]], "3 samples but xy has 2 rows"),
        ([0.0, 1.0, 2.0], [[1, 1], [1, 1], [1, 1]], "zero path length"),
        (["a", "b"], [[0, 0], [1, 0]], "t must be numeric"),
    ],
)
def test_from_samples_rejects_bad_input(t, xy, message):
    with pytest.raises(TrajectoryError, match=message):
        Trajectory.from_samples(t, xy)


@pytest.mark.parametrize("name", ["path_knot_spacing", "speed_knot_spacing"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, "5"])
def test_from_samples_rejects_bad_knot_spacing(name, value):
    t, xy, _ = _circle_samples(20.0, 2.0, 20.0)
    with pytest.raises(TrajectoryError, match=name):
        Trajectory.from_samples(t, xy, **{name: value})


def test_evaluation_rejects_bad_times_and_orders(noisy_circle):
    trajectory, _, _ = noisy_circle
    with pytest.raises(TrajectoryError, match=r"t\[1\]=-5.0 s is outside the valid range"):
        trajectory.position([1.0, -5.0])
    with pytest.raises(TrajectoryError, match=r"t\[2\]=nan s is not finite"):
        trajectory.speed([1.0, 2.0, np.nan])
    with pytest.raises(TrajectoryError, match="scalar or 1-D"):
        trajectory.heading(np.ones((2, 2)))
    with pytest.raises(TrajectoryError, match=r"order must be in \[0, 5\], got 6"):
        trajectory.derivatives(1.0, 6)
    with pytest.raises(TrajectoryError, match="order must be an integer"):
        trajectory.sigma_derivatives(1.0, 1.5)
    with pytest.raises(TrajectoryError, match=r"sigma=-1.0 m is outside"):
        trajectory.path_derivatives(-1.0)
    with pytest.raises(TrajectoryError, match="n must be a positive integer"):
        trajectory.sample_times(0)
    # The end points themselves, and times within 1e-9 s of them, are valid.
    ends = trajectory.position([trajectory.t_start - 1e-10, trajectory.t_end + 1e-10])
    np.testing.assert_array_equal(ends, trajectory.position([trajectory.t_start, trajectory.t_end]))


def test_constructor_rejects_inconsistent_splines(noisy_circle):
    trajectory, _, _ = noisy_circle
    with pytest.raises(TrajectoryError, match="path must be a BSpline"):
        Trajectory(trajectory.progress, trajectory.progress)
    with pytest.raises(TrajectoryError, match="progress must be a scalar-valued"):
        Trajectory(trajectory.path, trajectory.path)
    with pytest.raises(TrajectoryError, match="t_bounds"):
        Trajectory(trajectory.path, trajectory.progress, t_bounds=(0.0, 1e4))
