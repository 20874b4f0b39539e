"""Trajectory tracking: Samson's controller (eqs 30-33), vehicle references and a simulator.

Hao et al. (2004) keep each vehicle on its planned trajectory with the tracking law of
Samson and Ait-Abderrahim (1991), eqs 30-31, fed by the reference inputs of eqs 32-33.
This module provides

* :func:`samson_control`, the law itself (vectorised);
* :class:`VehicleReference`, a time-sampled reference (pose and inputs) that the formation
  planner produces from the flatness maps;
* :func:`simulate`, a fixed-step RK4 kinematic simulation of the tractor (car-like,
  eqs 14-17, or differential drive, eqs 26-28) towing its cart, or of the combine alone,
  each tracking its reference with the controller, with optional GNSS noise and wheel slip;
* :func:`tracking_error_pct` and :func:`tracking_error_table`, the mean-error metric of the
  paper's table 1.

Headings inside references and results are continuous (unwrapped) [rad]; only angle
*differences* are wrapped, to (-pi, pi].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from graincart.vehicles import VehicleSet

Unit = Literal["tractor", "combine"]
UNITS: tuple[str, ...] = ("tractor", "combine")


class TrackingError(ValueError):
    """A tracking input is invalid; the message names the parameter."""


def _finite_array(name: str, value) -> np.ndarray:
    """``value`` as a float array; raise :class:`TrackingError` naming ``name`` if not finite."""
    array = np.asarray(value, dtype=float)
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise TrackingError(
            f"{name} must be finite: {array.ravel()[bad[0]]} at flat index {bad[0]}"
        )
    return array


def _positive(name: str, value: float) -> float:
    """``value`` as a float; raise :class:`TrackingError` naming ``name`` unless > 0, finite."""
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise TrackingError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def wrap_angle(angle):
    """``angle`` [rad] wrapped to (-pi, pi]."""
    return angle - 2.0 * np.pi * np.ceil((angle - np.pi) / (2.0 * np.pi))


def equivalent_steer(v, omega, wheelbase: float):
    """Front-wheel angle psi = atan(omega l / v) of eq. 29 [rad] for speed v [m/s] and yaw rate
    omega [rad/s]; at v = 0 the limit sign(omega) pi/2 (0 when omega = 0 too)."""
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        steer = np.arctan(omega * wheelbase / v)
    return np.where(v == 0.0, np.sign(omega) * (np.pi / 2.0), steer)


# --------------------------------------------------------------------------------------
# Controller, eqs 30-31
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SamsonGains:
    """Feedback gains of eqs 30-31; the paper's experimental values are all 0.5.

    Attributes:
        k1: along-track gain [1/s].
        k2: cross-track gain [1/m^2] (multiplied by the reference speed, see
            :func:`samson_control`).
        k3: heading gain [1/s].
    """

    k1: float = 0.5
    k2: float = 0.5
    k3: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            _positive(f"SamsonGains.{f.name}", getattr(self, f.name))


def reference_in_robot_frame(pose, ref_pose):
    """The reference pose (x, y, theta) seen from the robot pose (x, y, theta): the errors
    (x_r [m] forward, y_r [m] left, theta_r [rad] wrapped to (-pi, pi]) of eqs 30-31.

    Both arguments are (..., 3) arrays (or 3-sequences) that broadcast together.
    """
    pose = np.asarray(pose, dtype=float)
    ref_pose = np.asarray(ref_pose, dtype=float)
    dx = ref_pose[..., 0] - pose[..., 0]
    dy = ref_pose[..., 1] - pose[..., 1]
    cos_t, sin_t = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    x_r = cos_t * dx + sin_t * dy
    y_r = -sin_t * dx + cos_t * dy
    return x_r, y_r, wrap_angle(ref_pose[..., 2] - pose[..., 2])


def _samson(pose, ref_pose, v_ref, omega_ref, gains: SamsonGains):
    """Eqs 30-31 (with Samson's v_ref factor) on validated inputs."""
    x_r, y_r, theta_r = reference_in_robot_frame(pose, ref_pose)
    v = v_ref * np.cos(theta_r) + gains.k1 * x_r
    omega = omega_ref + gains.k2 * v_ref * np.sinc(theta_r / np.pi) * y_r + gains.k3 * theta_r
    return v, omega


def samson_control(pose, ref_pose, v_ref, omega_ref, gains: SamsonGains | None = None):
    """Tracking law of Samson and Ait-Abderrahim (1991), eqs 30-31: the commands (v [m/s],
    omega [rad/s]) that bring the robot at ``pose`` onto the reference at ``ref_pose``.

    With the reference seen from the robot as (x_r, y_r, theta_r) (see
    :func:`reference_in_robot_frame`) and reference inputs v_ref = u1^0 [m/s] (eq. 32, signed)
    and omega_ref = u2^0 [rad/s] (eq. 33)::

        v     = v_ref cos(theta_r) + k1 x_r
        omega = omega_ref + k2 v_ref sin(theta_r)/theta_r y_r + k3 theta_r

    Eq. 31 as printed in Hao et al. omits the factor v_ref in the y_r term; it is kept here
    as in Samson and Ait-Abderrahim's law because with it V = k2 (x_r^2 + y_r^2)/2 +
    theta_r^2/2 has dV/dt = -k1 k2 x_r^2 - k3 theta_r^2 <= 0 for any reference speed (the
    cross term k2 v_ref y_r sin(theta_r) cancels); without it the cancellation holds only at
    v_ref = 1 m/s. The printed law equals this one with k2 replaced by k2 / v_ref, so k2 here
    is in 1/m^2. sin(x)/x is evaluated as ``np.sinc(x / pi)``, exact at 0.

    Args:
        pose, ref_pose: (..., 3) robot and reference poses (x [m], y [m], theta [rad]).
        v_ref, omega_ref: reference inputs, broadcastable with the poses' leading shape.
        gains: :class:`SamsonGains` (default: the paper's k1 = k2 = k3 = 0.5).

    Returns:
        (v, omega), arrays of the broadcast shape (0-d for single poses).
    """
    gains = SamsonGains() if gains is None else gains
    inputs = {"pose": pose, "ref_pose": ref_pose, "v_ref": v_ref, "omega_ref": omega_ref}
    checked = {name: _finite_array(name, value) for name, value in inputs.items()}
    for name in ("pose", "ref_pose"):
        if checked[name].shape[-1:] != (3,):
            raise TrackingError(f"{name} must have a last axis (x, y, theta) of length 3")
    return _samson(gains=gains, **checked)


# --------------------------------------------------------------------------------------
# References
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class VehicleReference:
    """A vehicle's reference trajectory sampled in time.

    Attributes (1-D arrays of equal length >= 2, validated and made read-only on
    construction):
        t: sample times [s], strictly increasing.
        x, y: reference-point position [m].
        theta: heading [rad], stored unwrapped.
        v: signed speed u1^0 of eq. 32 [m/s] (negative when reversing).
        omega: yaw rate u2^0 of eq. 33, d theta / dt [rad/s].
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray

    def __post_init__(self) -> None:
        length = None
        for f in fields(self):
            array = _finite_array(f"VehicleReference.{f.name}", getattr(self, f.name))
            if array.ndim != 1:
                raise TrackingError(f"VehicleReference.{f.name} must be 1-D, got {array.shape}")
            if length is None:
                length = array.size
            if array.size != length or length < 2:
                raise TrackingError(
                    f"VehicleReference.{f.name} has {array.size} samples; all fields need "
                    f"the same number (t has {length}), at least 2"
                )
            if f.name == "theta":
                array = np.unwrap(array)
            array.flags.writeable = False
            object.__setattr__(self, f.name, array)
        steps = np.diff(self.t)
        if np.any(steps <= 0):
            k = int(np.argmax(steps <= 0))
            raise TrackingError(
                f"VehicleReference.t must be strictly increasing: t[{k + 1}]={self.t[k + 1]} "
                f"<= t[{k}]={self.t[k]}"
            )

    @classmethod
    def from_arrays(cls, t, x, y, theta=None, v=None, omega=None) -> VehicleReference:
        """A reference from sampled arrays; the inputs not given are derived from the path
        by flatness with second-order finite differences:

        * theta = atan2(dy/dt, dx/dt) (eq. 20, forward motion);
        * v = dx/dt cos(theta) + dy/dt sin(theta) (eq. 32, signed by theta);
        * omega = d theta / dt (eq. 33).

        Raises :class:`TrackingError` for bad shapes, non-finite values, non-increasing t,
        or, when theta must be derived, a path that stops (eq. 25).
        """
        t = _finite_array("t", t)
        x = _finite_array("x", x)
        y = _finite_array("y", y)
        if t.ndim != 1 or t.size < 2 or x.shape != t.shape or y.shape != t.shape:
            raise TrackingError(
                f"t, x, y must be 1-D of one length >= 2, got {t.shape}, {x.shape}, {y.shape}"
            )
        if np.any(np.diff(t) <= 0):
            raise TrackingError("t must be strictly increasing")
        x_dot, y_dot = np.gradient(x, t), np.gradient(y, t)
        if theta is None:
            speed = np.hypot(x_dot, y_dot)
            if np.any(speed == 0.0):
                k = int(np.argmax(speed == 0.0))
                raise TrackingError(
                    f"the path stops at t={t[k]} (eq. 25): its heading is undefined; pass theta"
                )
            theta = np.arctan2(y_dot, x_dot)
        theta = np.unwrap(_finite_array("theta", theta))
        if v is None:
            v = x_dot * np.cos(theta) + y_dot * np.sin(theta)
        if omega is None:
            omega = np.gradient(theta, t)
        return cls(t=t, x=x, y=y, theta=theta, v=v, omega=omega)

    def at(self, t):
        """(x, y, theta, v, omega) at time(s) ``t`` [s] by linear interpolation (theta
        unwrapped); held at the end values outside [t[0], t[-1]]."""
        t = _finite_array("t", t)
        return tuple(
            np.interp(t, self.t, values)
            for values in (self.x, self.y, self.theta, self.v, self.omega)
        )

    def poses(self, t) -> np.ndarray:
        """(..., 3) reference poses (x, y, theta) at time(s) ``t`` [s]."""
        return np.stack(self.at(t)[:3], axis=-1)


# --------------------------------------------------------------------------------------
# Simulator
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SimResult:
    """A simulated run, sampled every ``dt`` (commands are held over each step).

    Attributes:
        unit: ``"tractor"`` (with its cart) or ``"combine"``.
        t: (N,) times [s].
        pose: (N, 3) the simulated unit's reference point and heading (x [m], y [m],
            theta [rad], continuous).
        steer: (N,) front-wheel angle [rad]: the steering state for the car-like model, the
            equivalent angle of eq. 29, atan(omega l / v), for differential drive.
        v: (N,) actual forward (body-axis) speed, (1 - slip) times the command [m/s].
        omega: (N,) actual yaw rate [rad/s].
        cart: (N, 3) cart axle midpoint and heading, ``None`` for the combine.
        hitch: (N,) hitch angle theta - theta_cart wrapped to (-pi, pi] [rad], ``None`` for the
            combine.
    """

    unit: str
    t: np.ndarray
    pose: np.ndarray
    steer: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    cart: np.ndarray | None
    hitch: np.ndarray | None


@dataclass(frozen=True)
class _Drive:
    """Kinematic parameters of the simulated unit (lengths [m], angles [rad], speeds [m/s])."""

    model: str
    wheelbase: float
    max_steer: float
    max_speed: float
    max_yaw_rate: float
    hitch_offset: float | None  # hitch behind the axle; None: no trailer
    hitch_length: float | None


def _drive(vehicles: VehicleSet, unit: str) -> _Drive:
    """The tractor with its cart, or the combine alone. The presets give steering and
    yaw-rate limits for the tractor only; the combine shares them (the lab's two robots are
    identical; at full scale the combine's rear steer is taken to reach the same pi/3)."""
    tractor = vehicles.tractor
    if unit == "tractor":
        return _Drive(
            model=vehicles.tractor_model,
            wheelbase=tractor.wheelbase,
            max_steer=tractor.max_steer,
            max_speed=tractor.max_speed,
            max_yaw_rate=tractor.max_yaw_rate,
            hitch_offset=vehicles.hitch_offset,
            hitch_length=vehicles.cart.hitch_length,
        )
    return _Drive(
        model=vehicles.tractor_model,
        wheelbase=vehicles.combine.wheelbase,
        max_steer=tractor.max_steer,
        max_speed=vehicles.combine.max_speed,
        max_yaw_rate=tractor.max_yaw_rate,
        hitch_offset=None,
        hitch_length=None,
    )


def _steer_command(v, omega, drive: _Drive) -> float:
    """Front-wheel angle [rad] that yields yaw rate omega at speed v, within +-max_steer."""
    steer = equivalent_steer(v, omega, drive.wheelbase)
    return float(np.clip(steer, -drive.max_steer, drive.max_steer))


def _rates(state, v_cmd, omega_cmd, steer_rate, drive: _Drive, slip, side_slip):
    """d/dt of the state (x, y, theta, psi, theta_cart) under held commands."""
    _, _, theta, psi, theta_cart = state
    v = (1.0 - slip) * v_cmd
    if drive.model == "car":
        yaw_rate = v * math.tan(psi) / drive.wheelbase  # eq. 16
    else:
        yaw_rate = (1.0 - slip) * omega_cmd  # eq. 28, both wheels slipping alike
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    x_dot = v * (cos_t - side_slip * sin_t)  # eqs 14-15 / 26-27 plus lateral drift
    y_dot = v * (sin_t + side_slip * cos_t)
    cart_rate = 0.0
    if drive.hitch_length is not None:
        # The cart turns with the hitch point's velocity normal to the cart axis; for the
        # kingpin (b = 0) this is (v/l) sin(theta - theta_c), off-axle
        # (v sin(theta - theta_c) - b omega cos(theta - theta_c)) / l.
        hitch_x_dot = x_dot + yaw_rate * drive.hitch_offset * sin_t
        hitch_y_dot = y_dot - yaw_rate * drive.hitch_offset * cos_t
        cart_rate = (
            hitch_y_dot * math.cos(theta_cart) - hitch_x_dot * math.sin(theta_cart)
        ) / drive.hitch_length
    return np.array([x_dot, y_dot, yaw_rate, steer_rate, cart_rate])


def _rk4(state, dt, *args):
    k1 = _rates(state, *args)
    k2 = _rates(state + 0.5 * dt * k1, *args)
    k3 = _rates(state + 0.5 * dt * k2, *args)
    k4 = _rates(state + dt * k3, *args)
    return state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _initial_state(drive, reference, cart_ref, initial) -> np.ndarray:
    """(x, y, theta, psi, theta_cart) at the reference's first time."""
    t0 = reference.t[0]
    x_ref, y_ref, theta_ref, v_ref, omega_ref = reference.at(t0)
    has_cart = drive.hitch_length is not None
    if initial is None:
        theta_cart = cart_ref.at(t0)[2] if cart_ref is not None else theta_ref
        pose = (x_ref, y_ref, theta_ref, theta_cart)
    else:
        pose = _finite_array("initial", initial)
        expected = 4 if has_cart else 3
        if pose.shape != (expected,):
            names = "(x, y, theta, theta_cart)" if has_cart else "(x, y, theta)"
            raise TrackingError(f"initial must be {names}, got shape {pose.shape}")
        pose = (*pose, pose[2]) if not has_cart else tuple(pose)
    # A car-like unit's steering starts at the reference's feed-forward angle.
    psi = _steer_command(v_ref, omega_ref, drive) if drive.model == "car" else 0.0
    x, y, theta, theta_cart = (float(value) for value in pose)
    return np.array([x, y, theta, psi, theta_cart])


def simulate(
    vehicles: VehicleSet,
    reference: VehicleReference,
    *,
    unit: Unit = "tractor",
    cart_ref: VehicleReference | None = None,
    initial=None,
    dt: float = 0.05,
    gains: SamsonGains | None = None,
    position_noise: float = 0.0,
    slip: float = 0.0,
    side_slip: float = 0.0,
    seed: int = 0,
    steer_rate_limit: float = 1.0,
) -> SimResult:
    """Simulate ``unit`` tracking ``reference`` with :func:`samson_control` over the
    reference's time span.

    The tractor follows ``vehicles.tractor_model``: car-like (eqs 14-17; the steering angle
    psi is a state driven towards psi_cmd = atan(omega l / v), clipped to +-max_steer, at
    most ``steer_rate_limit`` per second: eq. 17's u2 held over the step) or differential
    drive (eqs 26-28; omega clipped to +-max_yaw_rate); v is clipped to +-max_speed. It tows
    the cart on ``vehicles.mount``: kingpin, theta_c' = (v/l) sin(theta - theta_c), or
    off-axle with the hitch b behind the axle, theta_c' = (v sin(theta - theta_c) -
    b omega cos(theta - theta_c)) / l; the cart axle lies l behind the hitch point along
    theta_c. ``unit="combine"`` simulates the combine alone (no trailer) with the same
    controller and drive model on its own wheelbase and speed limit, as the lab's combine
    robot tracked its trajectory (table 1). Integration is fixed-step RK4 with the
    commands held over each step.

    Args:
        vehicles: the vehicle set.
        reference: the unit's reference (tractor axle midpoint, or combine reference point).
        unit: ``"tractor"`` or ``"combine"``.
        cart_ref: the cart's reference, used only for the default initial cart heading.
        initial: (x, y, theta, theta_cart) for the tractor, (x, y, theta) for the combine
            [m, rad]; default: the reference's first pose, the cart on ``cart_ref``'s first
            heading (or straight behind the tractor without ``cart_ref``).
        dt: step [s].
        gains: controller gains (default: the paper's 0.5, 0.5, 0.5).
        position_noise: standard deviation [m] of Gaussian GNSS noise added to x and y of
            the pose the controller sees (not to the true motion), drawn from
            ``np.random.default_rng(seed)``.
        slip: longitudinal wheel slip s in [0, 1): the ground speed is (1 - s) times the
            commanded one (for differential drive both wheels slip alike, so the yaw rate
            is scaled likewise).
        side_slip: lateral drift as a ratio of the forward ground speed (tan of the
            side-slip angle; positive to the left), e.g. on a side slope.
        seed: seed of the noise generator.
        steer_rate_limit: car-like steering servo rate limit [rad/s]; the default (about
            57 deg/s) is a brisk hydraulic servo. The limit adds phase lag to the lightly
            damped loop of the paper's gains at field speed: at 0.5 rad/s the full-scale
            tractor at 2 m/s does not recover from a 1 m, 0.2 rad offset.

    Returns:
        :class:`SimResult` sampled at t0, t0 + dt, ... up to the reference's last time.
    """
    if unit not in UNITS:
        raise TrackingError(f"unit={unit!r}: expected one of {UNITS}")
    if not isinstance(reference, VehicleReference):
        raise TrackingError(f"reference must be a VehicleReference, got {type(reference)}")
    if cart_ref is not None and unit != "tractor":
        raise TrackingError("cart_ref is only meaningful for unit='tractor'")
    dt = _positive("dt", dt)
    duration = reference.t[-1] - reference.t[0]
    if dt > duration:
        raise TrackingError(f"dt={dt} exceeds the reference's duration {duration}")
    gains = SamsonGains() if gains is None else gains
    steer_rate_limit = _positive("steer_rate_limit", steer_rate_limit)
    if not (math.isfinite(position_noise) and position_noise >= 0):
        raise TrackingError(f"position_noise must be >= 0 and finite, got {position_noise}")
    if not (math.isfinite(slip) and 0.0 <= slip < 1.0):
        raise TrackingError(f"slip must be in [0, 1), got {slip}")
    if not math.isfinite(side_slip):
        raise TrackingError(f"side_slip must be finite, got {side_slip}")

    drive = _drive(vehicles, unit)
    state = _initial_state(drive, reference, cart_ref, initial)
    n_steps = int(math.floor(duration / dt + 1e-9))
    t = reference.t[0] + dt * np.arange(n_steps + 1)
    ref_poses = reference.poses(t)
    _, _, _, v_refs, omega_refs = reference.at(t)
    noise = np.random.default_rng(seed).normal(0.0, position_noise, size=(t.size, 2))

    states = np.empty((t.size, 5))
    speeds = np.empty(t.size)
    yaw_rates = np.empty(t.size)
    for k in range(t.size):
        seen = (state[0] + noise[k, 0], state[1] + noise[k, 1], state[2])
        v_cmd, omega_cmd = _samson(seen, ref_poses[k], v_refs[k], omega_refs[k], gains)
        v_cmd = float(np.clip(v_cmd, -drive.max_speed, drive.max_speed))
        steer_rate = 0.0
        if drive.model == "car":
            psi_cmd = _steer_command(v_cmd, omega_cmd, drive)
            steer_rate = float(
                np.clip((psi_cmd - state[3]) / dt, -steer_rate_limit, steer_rate_limit)
            )
        else:
            omega_cmd = float(np.clip(omega_cmd, -drive.max_yaw_rate, drive.max_yaw_rate))
        args = (v_cmd, omega_cmd, steer_rate, drive, slip, side_slip)
        rates = _rates(state, *args)
        states[k] = state
        speeds[k] = (1.0 - slip) * v_cmd
        yaw_rates[k] = rates[2]
        state = _rk4(state, dt, *args)

    pose = states[:, :3]
    steer = (
        states[:, 3]
        if drive.model == "car"
        else equivalent_steer(speeds, yaw_rates, drive.wheelbase)
    )
    cart = hitch = None
    if drive.hitch_length is not None:
        theta, theta_cart = states[:, 2], states[:, 4]
        hitch_point = pose[:, :2] - drive.hitch_offset * np.column_stack(
            (np.cos(theta), np.sin(theta))
        )
        cart_xy = hitch_point - drive.hitch_length * np.column_stack(
            (np.cos(theta_cart), np.sin(theta_cart))
        )
        cart = np.column_stack((cart_xy, theta_cart))
        hitch = wrap_angle(theta - theta_cart)
    return SimResult(
        unit=unit, t=t, pose=pose, steer=steer, v=speeds, omega=yaw_rates, cart=cart, hitch=hitch
    )


# --------------------------------------------------------------------------------------
# Table-1 metric
# --------------------------------------------------------------------------------------


def tracking_error_pct(actual_xy, reference_xy) -> dict[str, float]:
    """Mean absolute error in x and in y [%] between positions sampled at the same times.

    The paper's table 1 gives the "mean error in x and y coordinates" in per cent without
    stating the normalisation; here each coordinate's mean absolute error is divided by the
    extent (max - min) of that reference coordinate over the run. Raises
    :class:`TrackingError` if a reference coordinate does not vary (the percentage is then
    undefined).

    Args:
        actual_xy, reference_xy: (N, 2) or (N, >= 2) arrays whose first two columns are x, y [m].

    Returns:
        {"x": percent, "y": percent}.
    """
    actual = _finite_array("actual_xy", actual_xy)
    reference = _finite_array("reference_xy", reference_xy)
    if actual.ndim != 2 or actual.shape[1] < 2 or reference.shape[:1] != actual.shape[:1]:
        raise TrackingError(
            f"actual_xy and reference_xy must be (N, >=2) with one N, got {actual.shape} "
            f"and {reference.shape}"
        )
    errors = {}
    for column, name in enumerate(("x", "y")):
        extent = np.ptp(reference[:, column])
        if extent == 0.0:
            raise TrackingError(f"the reference {name} coordinate is constant: no % error")
        mean_error = np.mean(np.abs(actual[:, column] - reference[:, column]))
        errors[name] = float(100.0 * mean_error / extent)
    return errors


def tracking_error_table(
    actual: Mapping[str, np.ndarray], reference: Mapping[str, np.ndarray]
) -> dict[str, dict[str, float]]:
    """Table 1: :func:`tracking_error_pct` per vehicle, e.g. keys "combine", "trailer",
    "tractor"; ``actual`` and ``reference`` map the same names to (N, >= 2) positions."""
    if set(actual) != set(reference):
        raise TrackingError(
            f"actual and reference name different vehicles: {sorted(actual)} vs {sorted(reference)}"
        )
    return {name: tracking_error_pct(actual[name], reference[name]) for name in actual}
