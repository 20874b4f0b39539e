"""Samson tracking controller, references and the kinematic simulator (eqs 14-17, 26-33)."""

import math

import numpy as np
import pytest

from graincart.planners.tracking import (
    SamsonGains,
    TrackingError,
    VehicleReference,
    equivalent_steer,
    reference_in_robot_frame,
    samson_control,
    simulate,
    tracking_error_pct,
    tracking_error_table,
    wrap_angle,
)
from graincart.vehicles import full_scale, lab

DT = 0.05
COMBOS = [(model, mount) for model in ("car", "diff") for mount in ("kingpin", "off_axle")]


def _times(duration: float) -> np.ndarray:
    return DT * np.arange(round(duration / DT) + 1)


def circle(radius=30.0, speed=2.0, duration=90.0) -> VehicleReference:
    """Counter-clockwise circle from the origin heading +x, centre (0, radius)."""
    t = _times(duration)
    rate = speed / radius
    return VehicleReference(
        t=t,
        x=radius * np.sin(rate * t),
        y=radius * (1.0 - np.cos(rate * t)),
        theta=rate * t,
        v=np.full(t.size, speed),
        omega=np.full(t.size, rate),
    )


def line(speed=2.0, duration=60.0) -> VehicleReference:
    """Straight line along +x at signed speed ``speed``."""
    t = _times(duration)
    zeros = np.zeros(t.size)
    return VehicleReference(
        t=t, x=speed * t, y=zeros, theta=zeros, v=np.full(t.size, speed), omega=zeros
    )


def sine_path(t, forward=2.0, amplitude=5.0, rate=0.1):
    """x = a t, y = A sin(w t) with heading, speed and yaw rate in closed form (eqs 20, 32, 33)."""
    y_dot = amplitude * rate * np.cos(rate * t)
    y_ddot = -amplitude * rate**2 * np.sin(rate * t)
    speed = np.hypot(forward, y_dot)
    return {
        "x": forward * t,
        "y": amplitude * np.sin(rate * t),
        "theta": np.arctan2(y_dot, forward),
        "v": speed,
        "omega": forward * y_ddot / speed**2,
    }


def sine(duration=90.0) -> VehicleReference:
    t = _times(duration)
    return VehicleReference(t=t, **sine_path(t))


def position_error(result, reference) -> np.ndarray:
    return np.hypot(*(result.pose[:, :2] - reference.poses(result.t)[:, :2]).T)


def lyapunov(result, reference) -> np.ndarray:
    """V = k2 (x_r^2 + y_r^2) / 2 + theta_r^2 / 2 of Samson's law (default gains)."""
    x_r, y_r, theta_r = reference_in_robot_frame(result.pose, reference.poses(result.t))
    return 0.5 * SamsonGains().k2 * (x_r**2 + y_r**2) + 0.5 * theta_r**2


def offset_start(reference, lateral=1.0, heading=0.2):
    """Initial (x, y, theta, theta_cart) ``lateral`` m right of the start, turned ``heading``."""
    x, y, theta = reference.poses(reference.t[0])
    return (x + lateral * math.sin(theta), y - lateral * math.cos(theta), theta + heading, theta)


# --------------------------------------------------------------------------------------
# Controller
# --------------------------------------------------------------------------------------


def test_wrap_angle_range():
    angles = np.array([math.pi, -math.pi, 3 * math.pi, 0.5, -7.0])
    wrapped = wrap_angle(angles)
    assert np.all((wrapped > -math.pi) & (wrapped <= math.pi))
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    assert wrapped[1] == pytest.approx(math.pi)


def test_reference_in_robot_frame_rotates_into_body_axes():
    # Robot at (1, 1) heading +y: a reference 2 m further along +y is 2 m ahead.
    x_r, y_r, theta_r = reference_in_robot_frame((1.0, 1.0, math.pi / 2), (1.0, 3.0, 3.0))
    assert (x_r, y_r) == pytest.approx((2.0, 0.0), abs=1e-12)
    assert theta_r == pytest.approx(3.0 - math.pi / 2)


def test_on_reference_commands_are_the_reference_inputs():
    pose = (4.0, -2.0, 2.5)
    v, omega = samson_control(pose, pose, 1.7, -0.3)
    assert (float(v), float(omega)) == pytest.approx((1.7, -0.3), abs=1e-15)


def test_vectorised_matches_scalar():
    rng = np.random.default_rng(1)
    poses, refs = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    v_ref, omega_ref = rng.normal(size=5), rng.normal(size=5)
    v, omega = samson_control(poses, refs, v_ref, omega_ref)
    for k in range(5):
        assert samson_control(poses[k], refs[k], v_ref[k], omega_ref[k]) == pytest.approx(
            (v[k], omega[k])
        )


def test_sinc_term_finite_at_zero_heading_error():
    v, omega = samson_control((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 2.0, 0.0)
    assert float(omega) == pytest.approx(SamsonGains().k2 * 2.0 * 1.0)


def unicycle_step(pose, speed, rate, dt):
    """Euler step of eqs 26-28 (exact to first order, enough for a central difference)."""
    return pose + dt * np.array([speed * np.cos(pose[2]), speed * np.sin(pose[2]), rate])


@pytest.mark.parametrize("v_ref", [2.0, 0.3, -1.0])
def test_lyapunov_derivative_is_negative_semidefinite(v_ref):
    """dV/dt = -k1 k2 x_r^2 - k3 theta_r^2 for the closed loop (diff drive), by central
    differences of V along the robot and reference motions."""
    gains = SamsonGains(k1=0.7, k2=0.4, k3=0.9)
    omega_ref, h = 0.2, 1e-5
    rng = np.random.default_rng(2)
    for _ in range(20):
        robot, ref = rng.normal(size=3), rng.normal(size=3)
        v, omega = samson_control(robot, ref, v_ref, omega_ref, gains)
        lyap = []
        for dt in (h, -h):
            x_r, y_r, theta_r = reference_in_robot_frame(
                unicycle_step(robot, v, omega, dt), unicycle_step(ref, v_ref, omega_ref, dt)
            )
            lyap.append(0.5 * gains.k2 * (x_r**2 + y_r**2) + 0.5 * theta_r**2)
        x_r, _, theta_r = reference_in_robot_frame(robot, ref)
        expected = -gains.k1 * gains.k2 * x_r**2 - gains.k3 * theta_r**2
        assert (lyap[0] - lyap[1]) / (2 * h) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("name", ["k1", "k2", "k3"])
@pytest.mark.parametrize("value", [0.0, -0.5, math.nan])
def test_non_positive_gains_raise(name, value):
    with pytest.raises(TrackingError, match=f"SamsonGains.{name}"):
        SamsonGains(**{name: value})


def test_nan_pose_raises():
    with pytest.raises(TrackingError, match="ref_pose"):
        samson_control((0.0, 0.0, 0.0), (0.0, math.nan, 0.0), 1.0, 0.0)


def test_equivalent_steer_inverts_the_bicycle_yaw_rate():
    v, wheelbase = np.array([2.0, -1.5, 0.5]), 2.95
    steer = np.array([0.3, -0.2, 0.9])
    np.testing.assert_allclose(equivalent_steer(v, v * np.tan(steer) / wheelbase, wheelbase), steer)
    assert equivalent_steer(0.0, 0.0, wheelbase) == 0.0


# --------------------------------------------------------------------------------------
# References
# --------------------------------------------------------------------------------------


def test_reference_nan_raises_naming_the_field():
    t = np.linspace(0.0, 1.0, 5)
    y = np.zeros(5)
    y[3] = math.nan
    with pytest.raises(TrackingError, match=r"VehicleReference\.y"):
        VehicleReference(t=t, x=t, y=y, theta=y * 0, v=t, omega=t)
    with pytest.raises(TrackingError, match="y"):
        VehicleReference.from_arrays(t, t, y)


def test_reference_rejects_bad_shapes_and_times():
    t = np.linspace(0.0, 1.0, 5)
    with pytest.raises(TrackingError, match=r"VehicleReference\.omega"):
        VehicleReference(t=t, x=t, y=t, theta=t, v=t, omega=t[:4])
    with pytest.raises(TrackingError, match="strictly increasing"):
        VehicleReference(t=t[::-1], x=t, y=t, theta=t, v=t, omega=t)


def test_at_interpolates_linearly_and_theta_unwrapped():
    t = np.array([0.0, 2.0])
    ref = VehicleReference(
        t=t, x=np.array([0.0, 4.0]), y=np.zeros(2), theta=np.array([3.0, -3.0]),
        v=np.ones(2), omega=np.zeros(2),
    )  # fmt: skip
    x, _, theta, _, _ = ref.at(0.5)
    assert x == pytest.approx(1.0)
    # 3.0 -> -3.0 is a 0.28 rad turn through pi, not 6 rad back through zero.
    assert theta == pytest.approx(3.0 + 0.25 * (2 * math.pi - 6.0))
    with pytest.raises(ValueError):
        ref.x[0] = 1.0  # read-only


def test_from_arrays_derives_inputs_by_flatness():
    t = np.linspace(0.0, 60.0, 6001)
    exact = sine_path(t)
    ref = VehicleReference.from_arrays(t, exact["x"], exact["y"])
    inner = slice(2, -2)  # one-sided differences at the ends reach two samples in
    for name in ("theta", "v", "omega"):
        np.testing.assert_allclose(getattr(ref, name)[inner], exact[name][inner], atol=1e-5)


def test_from_arrays_signs_speed_by_the_given_heading():
    t = np.linspace(0.0, 5.0, 51)
    ref = VehicleReference.from_arrays(t, -1.5 * t, np.zeros(t.size), theta=np.zeros(t.size))
    np.testing.assert_allclose(ref.v, -1.5)


def test_from_arrays_rejects_a_stopped_path():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(TrackingError, match="eq. 25"):
        VehicleReference.from_arrays(t, np.ones(11), np.zeros(11))


# --------------------------------------------------------------------------------------
# Simulator
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("model, mount", COMBOS)
@pytest.mark.parametrize("make_reference", [circle, sine])
def test_zero_initial_error_stays_zero(model, mount, make_reference):
    reference = make_reference()
    result = simulate(full_scale(tractor_model=model, mount=mount), reference)
    # Exact on the circle (constant inputs); on the sine the held commands leave O(dt^2).
    assert position_error(result, reference).max() < 1e-3


@pytest.mark.parametrize("model, mount", COMBOS)
@pytest.mark.parametrize("make_reference", [circle, sine])
def test_converges_from_an_offset(model, mount, make_reference):
    reference = make_reference()
    result = simulate(
        full_scale(tractor_model=model, mount=mount),
        reference,
        initial=offset_start(reference, lateral=1.0, heading=0.2),
    )
    error = position_error(result, reference)
    assert error[0] == pytest.approx(1.0)
    assert error[-1] < 0.01
    lyap = lyapunov(result, reference)
    assert lyap[-1] < 1e-4 * lyap[0]
    if model == "diff":  # dV/dt <= 0 exactly, up to integration and the held commands
        assert np.all(np.diff(lyap) <= 1e-6 * lyap[0])
    else:  # the steering servo's rate limit lags the law: V decreases window by window
        window_max = lyap[: 4 * 200].reshape(4, 200).max(axis=1)  # 10 s windows
        assert np.all(np.diff(window_max) < 0)


def test_lab_robots_converge_from_a_lab_sized_offset():
    """The 10 % lab set (differential drive, kingpin trailer) at 0.2 m/s on a 3 m circle,
    starting 0.2 m and 0.16 rad off (the size of the paper's initial offsets)."""
    reference = circle(radius=3.0, speed=0.2, duration=120.0)
    result = simulate(lab(), reference, initial=offset_start(reference, 0.2, 0.16))
    assert position_error(result, reference)[-1] < 0.01
    assert np.hypot(*result.cart[-1, :2] - (0.0, 3.0)) == pytest.approx(
        math.sqrt(3.0**2 - lab().cart.hitch_length ** 2), abs=1e-3
    )


def test_car_steering_respects_angle_and_rate_limits():
    vehicles = full_scale(tractor_model="car")
    reference = circle()
    rate_limit = 0.8
    result = simulate(
        vehicles, reference, initial=offset_start(reference, 3.0, 0.5), steer_rate_limit=rate_limit
    )
    assert np.abs(result.steer).max() <= vehicles.tractor.max_steer + 1e-12
    assert np.abs(np.diff(result.steer)).max() <= rate_limit * DT + 1e-12
    assert np.abs(np.diff(result.steer)).max() == pytest.approx(rate_limit * DT)  # saturated
    # eq. 16 links the recorded steer, speed and yaw rate.
    np.testing.assert_allclose(
        result.omega, result.v * np.tan(result.steer) / vehicles.tractor.wheelbase
    )


def test_diff_drive_yaw_rate_limit_and_equivalent_steer():
    vehicles = full_scale(tractor_model="diff")
    reference = circle()
    result = simulate(vehicles, reference, initial=offset_start(reference, 3.0, 0.5))
    assert np.abs(result.omega).max() == pytest.approx(vehicles.tractor.max_yaw_rate)
    np.testing.assert_allclose(
        np.tan(result.steer), result.omega * vehicles.tractor.wheelbase / result.v
    )


@pytest.mark.parametrize("mount", ["kingpin", "off_axle"])
def test_steady_cart_radius_on_a_circle(mount):
    """A hitch point on a circle of radius R_h = sqrt(R^2 + b^2) drags the cart axle onto
    radius sqrt(R_h^2 - l^2), with the cart's heading tangent to it."""
    radius = 30.0
    vehicles = full_scale(tractor_model="diff", mount=mount)
    hitch_length, offset = vehicles.cart.hitch_length, vehicles.hitch_offset
    result = simulate(vehicles, circle(radius=radius, duration=60.0))
    centre = np.array([0.0, radius])
    cart_radius = np.hypot(*(result.cart[-1, :2] - centre))
    hitch_radius = math.hypot(radius, offset)
    assert cart_radius == pytest.approx(math.sqrt(hitch_radius**2 - hitch_length**2), abs=1e-4)
    # The cart axle moves along its heading: the radius from the centre is normal to it.
    radial = (result.cart[-1, :2] - centre) / cart_radius
    heading = np.array([math.cos(result.cart[-1, 2]), math.sin(result.cart[-1, 2])])
    assert radial @ heading == pytest.approx(0.0, abs=1e-4)
    # Both headings are tangents, so beta is the angle the drawbar (atan(b / R)) and the
    # tongue (asin(l / R_h)) subtend at the centre: asin(l / R) for the kingpin.
    beta = math.atan(offset / radius) + math.asin(hitch_length / hitch_radius)
    assert result.hitch[-1] == pytest.approx(beta, abs=1e-4)


def test_cart_hangs_hitch_length_behind_the_hitch_point():
    vehicles = full_scale(mount="off_axle")
    result = simulate(vehicles, sine(duration=20.0))
    theta = result.pose[:, 2]
    hitch_point = result.pose[:, :2] - vehicles.hitch_offset * np.column_stack(
        (np.cos(theta), np.sin(theta))
    )
    np.testing.assert_allclose(
        np.hypot(*(hitch_point - result.cart[:, :2]).T), vehicles.cart.hitch_length
    )


@pytest.mark.parametrize("model", ["car", "diff"])
def test_slip_leaves_the_proportional_lag(model):
    """With forward slip s the speed balance (1 - s)(V + k1 x_r) = V leaves the steady lag
    x_r = V s / ((1 - s) k1); the feedback removes the lateral and heading errors."""
    speed, slip, gains = 2.0, 0.1, SamsonGains()
    reference = line(speed=speed)
    result = simulate(
        full_scale(tractor_model=model),
        reference,
        initial=offset_start(reference, 1.0, 0.2),
        slip=slip,
    )
    x_r, y_r, theta_r = reference_in_robot_frame(result.pose[-1], reference.poses(result.t[-1]))
    assert x_r == pytest.approx(speed * slip / ((1 - slip) * gains.k1), rel=1e-3)
    assert abs(y_r) < 0.01 and abs(theta_r) < 1e-3
    assert result.v[-1] == pytest.approx(speed)


@pytest.mark.parametrize("model", ["car", "diff"])
def test_side_slip_steady_state(model):
    """Drifting sideways at ratio sigma, the tractor crabs at theta_r = atan(sigma); omega = 0
    then needs y_r = -k3 theta_r / (k2 V sinc theta_r), and the speed balance gives x_r = 0."""
    speed, side_slip, gains = 2.0, 0.05, SamsonGains()
    reference = line(speed=speed)
    result = simulate(full_scale(tractor_model=model), reference, side_slip=side_slip)
    x_r, y_r, theta_r = reference_in_robot_frame(result.pose[-1], reference.poses(result.t[-1]))
    crab = math.atan(side_slip)
    assert theta_r == pytest.approx(crab, rel=1e-3)
    assert y_r == pytest.approx(-gains.k3 * crab**2 / (gains.k2 * speed * math.sin(crab)), rel=1e-3)
    assert x_r == pytest.approx(0.0, abs=1e-4)


def test_noise_is_reproducible_by_seed():
    vehicles, reference = full_scale(), circle(duration=20.0)
    first = simulate(vehicles, reference, position_noise=0.05, seed=3)
    again = simulate(vehicles, reference, position_noise=0.05, seed=3)
    other = simulate(vehicles, reference, position_noise=0.05, seed=4)
    np.testing.assert_array_equal(first.pose, again.pose)
    assert not np.allclose(first.pose, other.pose)
    clean = simulate(vehicles, reference)
    assert 0.0 < np.abs(first.pose - clean.pose).max() < 0.5


@pytest.mark.parametrize("model", ["car", "diff"])
def test_combine_tracks_alone(model):
    reference = sine()
    result = simulate(
        full_scale(tractor_model=model),
        reference,
        unit="combine",
        initial=offset_start(reference, 0.5, 0.1)[:3],
    )
    assert result.cart is None and result.hitch is None
    assert position_error(result, reference)[-1] < 0.01


def test_reversing_combine_converges():
    reference = line(speed=-1.0, duration=60.0)
    result = simulate(
        full_scale(tractor_model="diff"),
        reference,
        unit="combine",
        initial=offset_start(reference, 0.5, 0.1)[:3],
    )
    assert np.all(result.v[1:] < 0)
    assert position_error(result, reference)[-1] < 0.01


def test_default_cart_heading_comes_from_the_cart_reference():
    reference = circle(duration=5.0)
    cart_ref = VehicleReference(
        t=reference.t, x=reference.x, y=reference.y, theta=reference.theta - 0.3,
        v=reference.v, omega=reference.omega,
    )  # fmt: skip
    result = simulate(full_scale(), reference, cart_ref=cart_ref)
    assert result.hitch[0] == pytest.approx(0.3)


@pytest.mark.parametrize(
    "options, parameter",
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": 1e3}, "dt"),
        ({"slip": 1.0}, "slip"),
        ({"position_noise": -0.1}, "position_noise"),
        ({"steer_rate_limit": 0.0}, "steer_rate_limit"),
        ({"side_slip": math.inf}, "side_slip"),
        ({"unit": "truck"}, "unit"),
        ({"initial": (0.0, 0.0, 0.0)}, "initial"),
        ({"initial": (0.0, math.nan, 0.0, 0.0)}, "initial"),
        ({"unit": "combine", "cart_ref": circle(duration=1.0)}, "cart_ref"),
    ],
)
def test_bad_simulation_inputs_raise(options, parameter):
    with pytest.raises(TrackingError, match=parameter):
        simulate(full_scale(), circle(duration=10.0), **options)


# --------------------------------------------------------------------------------------
# Table-1 metric
# --------------------------------------------------------------------------------------


def test_tracking_error_pct_is_mean_abs_error_over_extent():
    reference = sine(duration=30.0).poses(_times(30.0))
    shift = np.array([0.3, -0.1, 0.0])
    errors = tracking_error_pct(reference + shift, reference)
    assert errors["x"] == pytest.approx(100 * 0.3 / np.ptp(reference[:, 0]))
    assert errors["y"] == pytest.approx(100 * 0.1 / np.ptp(reference[:, 1]))
    # Invariant to translating both; scales with the error.
    moved = reference + np.array([50.0, -20.0, 0.0])
    assert tracking_error_pct(moved + 2 * shift, moved)["x"] == pytest.approx(2 * errors["x"])


def test_tracking_error_table_per_vehicle_and_bad_input():
    reference = sine(duration=30.0).poses(_times(30.0))
    table = tracking_error_table(
        {"combine": reference, "tractor": reference + 0.2},
        {"combine": reference, "tractor": reference},
    )
    assert table["combine"] == {"x": 0.0, "y": 0.0}
    assert table["tractor"]["y"] > 0.0
    with pytest.raises(TrackingError, match="different vehicles"):
        tracking_error_table({"combine": reference}, {"tractor": reference})
    straight = line(duration=10.0).poses(_times(10.0))
    with pytest.raises(TrackingError, match="reference y"):
        tracking_error_pct(straight, straight)
