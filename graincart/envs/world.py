"""The GrainCart world: combines, tractors and grain carts as rigid bodies in a pymunk Space.

One world holds N combines and M tractor-carts (and trucks at the field edge); GrainCart-v0's
single pair is N = M = 1 and runs the same substep loop. Everything below holds per unit.

Top-down, no gravity in the plane. The combine is a kinematic body driven along its
:class:`~graincart.field.trajectory.Trajectory`; the tractor is a dynamic body with tyre
forces applied as impulses; the cart hangs on the tractor's hitch by a pymunk
``PivotJoint``. The world knows nothing of Gymnasium: the envs in this package wrap it.

Model (every substep of ``h = control_dt / physics_substeps`` seconds):

* **Combine.** Its track time ``tau`` advances by ``speed_scale * h``; its body is put at
  the trajectory's pose at ``tau`` with the velocity and yaw rate that carry it exactly to
  the pose at ``tau + speed_scale * h``, so contacts with it behave.
* **Drive.** The tractor tracks its commanded forward speed (and, differential drive, its
  yaw rate) deadbeat within ``tractor.max_accel`` and the traction limit: each driven wheel
  pushes at most ``MU_TRACTION * (1 - wheel_slip)`` times its normal load.
* **Tyres.** Each axle (tractor rear, car-like front with the steered wheel direction, cart)
  gets the lateral impulse that cancels its sideways velocity, bounded by
  ``MU_LATERAL * (1 - wheel_slip) * normal load * h``: the wheels do not slide sideways
  unless that bound is reached. Normal loads: the tractor's centre of gravity is
  ``TRACTOR_CG_FRACTION`` of its wheelbase ahead of the rear axle; the cart's (empty or
  loaded) is over the bin centre, so part of its weight rests on the hitch and adds to the
  tractor's rear axle.
* **Grain.** The tank fills at ``grain_yield_kg_m2 * header_width * distance`` (or a given
  ``harvest_rate_kg_s``), no further than its capacity; from ``unload_start_s`` the auger
  discharges ``unload_rate_kg_s`` at the spout until the tank is empty or the cart is full,
  then stops (pausing while its track time is in an ``auger_off`` interval). Grain landing
  inside the cart's bin rectangle is transferred, anywhere else spilled. Every mass moves
  by one number subtracted from one account and added to another, so ``tank + cart +
  spilled == initial tank + harvested`` to rounding. The cart's mass and moment of inertia
  grow with its load (updated every control step).
* **Contacts.** Every pair of vehicle shapes (combine body, header, tractor body, cart
  bin) collides; a begin callback counts contact begins, and the smallest distance
  between a tractor/cart shape and a combine shape is measured after each control step.
* **Fleet.** Each combine's auger discharges into whichever cart's bin is under its spout.
  A controller moves each cart through its unload cycle (:data:`CART_STATES`, recorded in
  :attr:`World.log` with the combines' derived states); a cart ``dumping`` within reach of
  a :class:`Truck` unloads into it; a full truck is swapped after ``swap_s``. With a
  :class:`~graincart.envs.crop.CropGrid` the headers cut its cells (the tanks fill with
  their yield), a full combine stops and waits (idle time), a combine at its route end
  with an empty tank leaves the field (its shapes leave the Space, ``gone``), and wheels
  on standing crop count crop run over.
  ``tanks + carts + trucks + spilled == initial tanks + harvested``.
* **Disturbances** (off by default): GNSS noise on the *observed* combine and tractor
  positions (:attr:`WorldState.gnss`), an actuation delay of whole control periods, and a
  wheel-slip factor that scales traction and side friction down. Randomness comes only
  from the Generator given to :meth:`World.reset`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import ffi as _ffi
from pymunk._chipmunk_cffi import lib as _lib  # the body setters without pymunk's wrappers

from graincart.vehicles import VehicleSet, check_offset

# chipmunk's functions looked up once (an attribute of the cffi lib is a dict lookup a call)
_space_step = _lib.cpSpaceStep
_set_position, _set_angle = _lib.cpBodySetPosition, _lib.cpBodySetAngle

_BODY_DOUBLES = 23
"""The leading doubles of chipmunk's ``cpBody`` that :func:`_body_view` covers: [10], [11]
velocity (of the centre of gravity), [14] angle, [15] angular velocity, [21], [22] the
transform's translation (the body origin, what ``cpBodyGetPosition`` returns)."""


def _body_view(body: pymunk.Body) -> memoryview:
    """A body's chipmunk struct as doubles (:data:`_BODY_DOUBLES`), read and written in place.

    It does what ``cpBodyGet*`` and ``cpBodySetVelocity`` / ``cpBodySetAngularVelocity``
    do without their calls (each of those released and took back the GIL: 32k of the 407k
    machine instructions of a random GrainCart-v0 step). The setters also wake a sleeping
    body, and no Space here sleeps. The view is valid while the body lives: it is kept
    beside it and replaced with it."""
    return memoryview(_ffi.buffer(_ffi.cast("char *", body._body), 8 * _BODY_DOUBLES)).cast("d")


def _check_body_view() -> None:
    """RuntimeError unless :func:`_body_view`'s offsets hold what chipmunk's getters read
    (a pymunk whose ``cpBody`` is laid out otherwise)."""
    space, body = pymunk.Space(), pymunk.Body(3.0, 5.0)
    body.center_of_gravity = (0.7, 0.3)
    space.add(body)
    body.angle, body.position = 0.37, (11.5, -2.25)
    body.velocity, body.angular_velocity = (1.125, -3.5), 0.0625
    space.step(0.05)
    view, b = _body_view(body), body._body
    p, v = _lib.cpBodyGetPosition(b), _lib.cpBodyGetVelocity(b)
    expected = (p.x, p.y, _lib.cpBodyGetAngle(b), v.x, v.y, _lib.cpBodyGetAngularVelocity(b))
    read = _read(view)
    view[10], view[11], view[15] = 0.25, -0.5, 0.125
    v = _lib.cpBodyGetVelocity(b)
    written = (v.x, v.y, _lib.cpBodyGetAngularVelocity(b))
    if read != expected or written != (0.25, -0.5, 0.125):
        raise RuntimeError(
            f"pymunk {pymunk.version}: chipmunk's cpBody layout is not the one graincart reads "
            "(graincart.envs.world._BODY_DOUBLES); use pymunk 7.x"
        )


GRAVITY = 9.81
"""Gravitational acceleration [m/s^2] (normal loads only: the plane is horizontal)."""
MU_LATERAL = 0.8
"""Tyre side-force coefficient on field soil."""
MU_TRACTION = 0.6
"""Traction (drawbar pull) coefficient of a driven tyre on field soil."""
TRACTOR_CG_FRACTION = 0.4
"""Tractor centre of gravity ahead of the rear axle, in wheelbases (a 60/40 axle split)."""
MAX_SPEED_FACTOR = 1.5
"""A track faster than this times ``combine.max_speed`` is rejected."""
MIN_TURN_RADIUS_WHEELBASES = 0.8
"""A track turning tighter than this many combine wheelbases (2.9 m full-scale) is rejected."""
FILL_DISTANCE_HEADER_WIDTHS = 280.0
"""Default yield: a full tank every this many header widths of travel (3.5 t/ha full-scale)."""
START_DRAWS = 100
"""Draws of the start perturbation before falling back to the exact formation, when each
puts the tractor or cart closer to the combine than :data:`START_CLEARANCE_RADII`."""
START_CLEARANCE_RADII = 0.25
"""A perturbed start is kept when every gap is at least this many ``deviation_radius`` (0.5 m
full-scale, 5 cm lab): closer starts with the tractor heading in cannot be saved (the lab
planner collided 0.3 s into 3 of 20 such starts)."""
FRICTION_PASSES = 2
"""Gauss-Seidel passes over the tractor's two axle constraints (car-like model)."""
_SPEED_EPS = 0.01
"""Fraction of ``tractor.max_speed`` below which eq. 29's steering angle uses that speed."""

COMBINE_BODY, COMBINE_HEADER, TRACTOR_BODY, CART_BIN = 1, 2, 3, 4
"""pymunk collision types of the vehicle shapes."""
_CONTACT_PAIRS = (
    (COMBINE_BODY, TRACTOR_BODY),
    (COMBINE_BODY, CART_BIN),
    (COMBINE_HEADER, TRACTOR_BODY),
    (COMBINE_HEADER, CART_BIN),
    (TRACTOR_BODY, CART_BIN),
)
_FLEET_CONTACT_PAIRS = (*_CONTACT_PAIRS, (TRACTOR_BODY, TRACTOR_BODY), (CART_BIN, CART_BIN))
"""With several tractor-carts, they also collide with each other."""
FAR_PAIR_M = 40.0
"""In a fleet, a combine and a tractor further apart than this [m] are not measured: their
gap is taken as the distance minus half of it, a lower bound (no vehicle reaches 20 m from
its reference point)."""
TYRE_WIDTH_M = 0.6
"""Tyre width of tractor and cart wheels, for crop run over and trafficked area [m] (estimate:
a 710/70R42 rear tyre)."""


class WorldError(ValueError):
    """The world cannot be built as asked; the message names the parameter or track time."""


@dataclass(slots=True)
class WorldState:
    """True state after a step (``gnss`` excepted). Poses are world-frame [m, rad].

    Attributes:
        time_s: time since reset [s]; tau: combine track time [s]; speed_scale: tau rate.
        combine_x, combine_y, combine_theta: combine reference point and heading.
        combine_speed [m/s], combine_yaw_rate [rad/s]: including ``speed_scale``.
        tractor_x, tractor_y, tractor_theta: tractor rear (drive) axle midpoint, heading.
        tractor_v: forward speed of that point [m/s]; tractor_omega: yaw rate [rad/s].
        steer_rad: steering angle (car: applied; diff: eq. 29's equivalent) [rad].
        cart_x, cart_y, cart_theta: cart axle midpoint and heading.
        hitch_rad: tractor heading minus cart heading, in (-pi, pi] [rad].
        spout_x, spout_y: auger spout; bin_x, bin_y: cart bin centre [m].
        spout_to_cart_m: spout to bin centre [m]; spout_inside: spout over the bin.
        unloading: auger running; harvested_kg, tank_kg, cart_kg, transferred_kg,
            spilled_kg: grain accounts [kg].
        collisions: contact begins since reset; min_clearance_m: smallest gap between a
            tractor/cart shape and a combine shape now, <= 0 in contact [m].
        track_done: the combine reached the end of its trajectory.
        gnss: observed (combine_x, combine_y, tractor_x, tractor_y) with GNSS noise [m].
    """

    time_s: float
    tau: float
    speed_scale: float
    combine_x: float
    combine_y: float
    combine_theta: float
    combine_speed: float
    combine_yaw_rate: float
    tractor_x: float
    tractor_y: float
    tractor_theta: float
    tractor_v: float
    tractor_omega: float
    steer_rad: float
    cart_x: float
    cart_y: float
    cart_theta: float
    hitch_rad: float
    spout_x: float
    spout_y: float
    bin_x: float
    bin_y: float
    spout_to_cart_m: float
    spout_inside: bool
    unloading: bool
    harvested_kg: float
    tank_kg: float
    cart_kg: float
    transferred_kg: float
    spilled_kg: float
    collisions: int
    min_clearance_m: float
    track_done: bool
    gnss: tuple[float, float, float, float]


def _number(
    name: str, value, low: float = -math.inf, high: float = math.inf, allow_inf: bool = False
) -> float:
    """``value`` as a float in [low, high], finite unless ``allow_inf``; else WorldError."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise WorldError(f"{name} must be a number, got {value!r}") from None
    if not (low <= x <= high and (allow_inf or math.isfinite(x))):
        raise WorldError(f"{name} must be a finite number in [{low}, {high}], got {value!r}")
    return x


def wrap_angle(a: float) -> float:
    """``a`` wrapped to (-pi, pi] [rad]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


class TrackTable:
    """The combine trajectory sampled every ``h`` seconds of track time.

    Poses between samples are interpolated linearly (exact on the grid); past the last
    sample the combine goes on at its final velocity and heading. Headings are unwrapped.
    """

    def __init__(self, trajectory, h: float):
        self.t_start = float(trajectory.t_start)
        self.t_end = float(trajectory.t_end)
        self.h = h
        n = int(math.ceil((self.t_end - self.t_start) / h - 1e-9)) + 2
        t = self.t_start + h * np.arange(n)
        inside = np.minimum(t, self.t_end)
        vel_end = np.asarray(trajectory.velocity(self.t_end), float).reshape(2)
        pos = np.asarray(trajectory.position(inside), float) + (t - inside)[:, None] * vel_end
        self.x = pos[:, 0].tolist()
        self.y = pos[:, 1].tolist()
        self.theta = np.unwrap(np.asarray(trajectory.heading(inside), float)).tolist()
        self._last = n - 1
        self._vx, self._vy = (float(v) for v in vel_end)
        # each sample's pose and the next one's, in one tuple (one lookup a pose)
        x, y, th = self.x, self.y, self.theta
        self._rows = list(zip(x, x[1:], y, y[1:], th, th[1:], strict=False))

    def pose(self, tau: float) -> tuple[float, float, float]:
        """(x, y, heading) at track time ``tau`` [m, m, rad]."""
        u = (tau - self.t_start) / self.h
        i = int(u)
        if i >= self._last:
            dt = tau - self.t_start - self._last * self.h
            j = self._last
            return self.x[j] + self._vx * dt, self.y[j] + self._vy * dt, self.theta[j]
        if i < 0:
            i = 0
        f = u - i
        x0, x1, y0, y1, t0, t1 = self._rows[i]
        return x0 + f * (x1 - x0), y0 + f * (y1 - y0), t0 + f * (t1 - t0)

    def ahead(self, tau: float, dts, rate: float, origin, c: float, s: float, scale: float, out):
        """Append to ``out`` each position at track time ``tau + dt * rate`` (``dt`` in
        ``dts``) minus ``origin`` (x, y), in a frame at the heading of cosine ``c`` and sine
        ``s``, times ``scale``: x, y each. The positions are :meth:`pose`'s, inlined (an
        observation's preview: five a step)."""
        t0, h, last, rows = self.t_start, self.h, self._last, self._rows
        xc, yc = origin
        for dt in dts:
            t = tau + dt * rate
            u = (t - t0) / h
            i = int(u)
            if i >= last:
                x, y, _ = self.pose(t)
            else:
                if i < 0:
                    i = 0
                f = u - i
                x0, x1, y0, y1, _, _ = rows[i]
                x, y = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
            x, y = x - xc, y - yc
            out += ((c * x + s * y) * scale, (c * y - s * x) * scale)


def check_trajectory(vehicles: VehicleSet, trajectory, spacing_s: float = 0.1) -> None:
    """Raise :class:`WorldError` where the track (sampled every ``spacing_s`` or finer) is
    faster than ``MAX_SPEED_FACTOR * combine.max_speed`` or turns tighter than
    ``MIN_TURN_RADIUS_WHEELBASES`` wheelbases."""
    c = vehicles.combine
    n = max(2, math.ceil(trajectory.duration / spacing_s) + 1)
    t = np.asarray(trajectory.sample_times(n), float)
    speed = np.asarray(trajectory.speed(t), float)
    v_max = MAX_SPEED_FACTOR * c.max_speed
    bad = np.flatnonzero(~(speed <= v_max))
    if bad.size:
        i = bad[0]
        raise WorldError(
            f"combine trajectory speed {speed[i]:.3g} m/s at t={t[i]:.2f} s exceeds "
            f"{MAX_SPEED_FACTOR} x combine.max_speed = {v_max:.3g} m/s"
        )
    r_min = MIN_TURN_RADIUS_WHEELBASES * c.wheelbase
    kappa = np.abs(np.asarray(trajectory.curvature(t), float))
    bad = np.flatnonzero((speed > _SPEED_EPS * c.max_speed) & (kappa > 1.0 / r_min))
    if bad.size:
        i = bad[0]
        raise WorldError(
            f"combine trajectory turns with radius {1.0 / kappa[i]:.3g} m at t={t[i]:.2f} s, "
            f"tighter than a combine can ({r_min:.3g} m = {MIN_TURN_RADIUS_WHEELBASES} "
            "wheelbases)"
        )


def _cancel(vx, vy, w, rx, ry, nx, ny, inv_m, inv_i, j_max):
    """Velocities after the impulse along unit ``n`` at ``r`` from the centre of gravity
    that stops that point's motion along ``n``, the impulse bounded by ``j_max`` [N s]."""
    rn = rx * ny - ry * nx
    j = -((vx - w * ry) * nx + (vy + w * rx) * ny) / (inv_m + rn * rn * inv_i)
    j = j_max if j > j_max else -j_max if j < -j_max else j
    return vx + j * nx * inv_m, vy + j * ny * inv_m, w + rn * j * inv_i


def _clip(x: float, limit: float) -> float:
    return limit if x > limit else -limit if x < -limit else x


class _Contacts:
    """Collision callbacks of one Space: contact begins, contacts open now, and those open
    per tractor-cart (``unit`` maps its shapes to its index)."""

    def __init__(self, n_carts: int = 1):
        self.begins = 0
        self.open = 0
        self.open_by_unit = [0] * n_carts
        self.unit: dict[pymunk.Shape, int] = {}

    def begin(self, arbiter, space, data) -> None:
        self.begins += 1
        self.open += 1
        for shape in arbiter.shapes:
            j = self.unit.get(shape)
            if j is not None:
                self.open_by_unit[j] += 1

    def separate(self, arbiter, space, data) -> None:
        self.open -= 1
        for shape in arbiter.shapes:
            j = self.unit.get(shape)
            if j is not None:
                self.open_by_unit[j] -= 1


def axis_box(corners: np.ndarray) -> tuple[float, float, float, float]:
    """(centre x, centre y, half length, half width) of an axis-aligned rectangle."""
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return (*((lo + hi) / 2.0).tolist(), *((hi - lo) / 2.0).tolist())


def _rect_gap(x0, x1, w, c, s, tx, ty, cx, hx, hy, best: float) -> float:
    """Smallest of ``best`` and the signed distances from the corners (x0 or x1, +-w) of a
    rectangle, rotated by (c, s) and shifted by (tx, ty), to the box of centre (cx, 0) and
    half extents (hx, hy) [m]. The products of the corner coordinates are shared between
    corners (``c * -w == -(c * w)`` exactly); ``hypot(ex, ey) >= max(ex, ey)``, so it is
    only taken when it can beat ``best``."""
    cw, sw = c * w, s * w
    a0, a1, b0, b1 = c * x0, c * x1, s * x0, s * x1
    for u, v in ((a0 - sw, b0 + cw), (a1 - sw, b1 + cw), (a1 + sw, b1 - cw), (a0 + sw, b0 - cw)):
        ex = u + tx - cx
        ex = (ex if ex > 0.0 else -ex) - hx  # abs, without the builtin's call
        ey = v + ty
        ey = (ey if ey > 0.0 else -ey) - hy
        if ex > 0.0:
            if ey > 0.0:
                if ex < best and ey < best:
                    d = math.hypot(ex, ey)
                    if d < best:
                        best = d
            elif ex < best:
                best = ex
        elif ey > 0.0:
            if ey < best:
                best = ey
        elif ex > ey:
            if ex < best:
                best = ex
        elif ey < best:
            best = ey
    return best


def _extent(corners: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """(x0, x1, w, centre x, half length, half width) of a rectangle given by its corners,
    axis-aligned and symmetric about its body x axis: corners (x0 or x1, +-w) [m]."""
    cx, cy, hx, hy = axis_box(corners)
    x0, x1, w = float(corners[:, 0].max()), float(corners[:, 0].min()), float(corners[:, 1].max())
    expected = {(x0, w), (x1, w), (x1, -w), (x0, -w)}
    if cy != 0.0 or {tuple(p) for p in corners.tolist()} != expected:
        raise WorldError(f"vehicle outline {corners.tolist()} is not a rectangle (x0 | x1, +-w)")
    return x0, x1, w, cx, hx, hy


class _Clearance:
    """Signed gap between the tractor/cart rectangles and the combine's body and header.

    Each rectangle is axis-aligned in its own body frame, and the gap between two convex
    polygons is attained at a vertex of one of them: each pair's corners are tested
    against the other's rectangle in that one's frame. Pairs are taken nearest first by a
    lower bound (centre to rectangle minus the half diagonal) and skipped once it exceeds
    the best gap. Overlaps give minus the deepest corner's penetration.
    """

    def __init__(self, vehicles: VehicleSet):
        co = vehicles.combine.outline()
        self._fixed = tuple(_extent(co[k]) for k in ("body", "header"))
        moving = (vehicles.tractor.outline()["body"], vehicles.cart.outline()["bin"])
        self._moving = tuple((*_extent(r), math.hypot(*axis_box(r)[2:])) for r in moving)

    def gap(self, combine, tractor, cart) -> float:
        """Smallest gap [m] given (x, y, theta) of each vehicle (the first three entries)."""
        xc, yc, tc = combine[0], combine[1], combine[2]
        cc, sc = math.cos(tc), math.sin(tc)
        pairs, k = [], 0
        for pose, m in zip((tractor, cart), self._moving, strict=True):
            x, y, t = pose[0], pose[1], pose[2]
            c, s = math.cos(t), math.sin(t)
            dx, dy = x - xc, y - yc
            cr, sr = c * cc + s * sc, s * cc - c * sc  # cos, sin of t - tc
            tx, ty = cc * dx + sc * dy, cc * dy - sc * dx  # its origin in the combine frame
            mx, my = cr * m[3] + tx, sr * m[3] + ty  # its centre (its centre y is 0)
            my = my if my > 0.0 else -my
            for f in self._fixed:
                ex, ey = mx - f[3], my - f[5]
                ex = (ex if ex > 0.0 else -ex) - f[4]
                # hypot(max(ex, 0), max(ey, 0)) (hypot(e, 0) == e) minus the half diagonal
                if ex > 0.0:
                    bound = (math.hypot(ex, ey) if ey > 0.0 else ex) - m[6]
                else:
                    bound = (ey if ey > 0.0 else 0.0) - m[6]
                pairs.append((bound, k, m, f, cr, sr, tx, ty, c, s, dx, dy))
                k += 1
        # Nearest first; the minimum does not depend on the order among equal bounds.
        pairs.sort()
        best = math.inf
        for bound, _, m, f, cr, sr, tx, ty, c, s, dx, dy in pairs:
            if bound >= best:
                break
            best = _rect_gap(m[0], m[1], m[2], cr, sr, tx, ty, f[3], f[4], f[5], best)
            # the combine's corners in the moving body's frame
            tx, ty = -(c * dx + s * dy), s * dx - c * dy
            best = _rect_gap(f[0], f[1], f[2], cr, -sr, tx, ty, m[3], m[4], m[5], best)
        return best


CART_STATES = (
    "staged",
    "called",
    "rendezvous",
    "unloading",
    "departing",
    "to_truck",
    "dumping",
    "returning",
)
"""The unload cycle of a tractor-cart, in order (set by its controller, recorded by the world)."""
CART_TRANSITIONS = {
    "staged": ("called", "to_truck"),
    "called": ("rendezvous", "staged"),
    "rendezvous": ("unloading", "departing", "staged"),
    "unloading": ("departing",),
    "departing": ("to_truck", "called", "staged", "returning"),
    "to_truck": ("dumping", "staged"),
    "dumping": ("returning", "to_truck", "staged"),
    "returning": ("staged", "called"),
}
"""The cycle's allowed moves: state -> the states it may go to next."""
COMBINE_STATES = ("harvesting", "unloading", "idle", "stopped", "done")
"""A combine's state, derived each control step: ``done`` at its route end (field rules),
``idle`` held with a full tank, ``unloading`` auger running, ``stopped`` commanded to speed
scale 0, else ``harvesting``."""


@dataclass(frozen=True)
class Truck:
    """A grain truck parked at (x, y) [m] on the field edge.

    A cart in state ``dumping`` whose bin centre is within ``reach_m`` unloads into it at
    ``dump_rate_kg_s`` until the cart is empty or the truck holds ``capacity_kg``; a full
    truck leaves and an empty one stands there ``swap_s`` seconds later.
    """

    x: float
    y: float
    capacity_kg: float = 27000.0
    dump_rate_kg_s: float = 250.0
    swap_s: float = 600.0
    reach_m: float = 10.0

    def checked(self, name: str) -> Truck:
        """This truck with every field a float in range; WorldError naming ``name`` else."""
        return Truck(
            _number(f"{name}.x", self.x),
            _number(f"{name}.y", self.y),
            _number(f"{name}.capacity_kg", self.capacity_kg, 1e-9),
            _number(f"{name}.dump_rate_kg_s", self.dump_rate_kg_s, 1e-9),
            _number(f"{name}.swap_s", self.swap_s, 0.0),
            _number(f"{name}.reach_m", self.reach_m, 1e-9),
        )


class _Combine:
    """One combine: its track, kinematic body, tank and auger."""

    def __init__(self, track: TrackTable):
        self.track = track
        self.tau = track.t_start
        self.speed_scale = 1.0
        self.tank_kg = self.harvested_kg = self.transferred_kg = self.spilled_kg = 0.0
        self.idle_s = 0.0
        self.auger = "waiting"
        self.state = "harvesting"
        self.body: pymunk.Body | None = None
        self.pose = track.pose(self.tau)
        self.vel = (0.0, 0.0, 0.0)
        self.held = False
        self.flowing = False
        self.gone = False
        """Left the field: at its route end with an empty tank (a crop grid's world)."""

    def __getstate__(self):
        # cffi pointers and views do not pickle
        return {k: v for k, v in self.__dict__.items() if k not in ("cp", "view")}

    def __setstate__(self, state):
        self.__dict__.update(state)
        if self.body is not None:
            self.cp, self.view = self.body._body, _body_view(self.body)


class _Cart:
    """One tractor-cart pair: bodies, command (and its delay queue), load and cycle state.

    ``start`` is the index of the combine it starts in formation beside, or the
    tractor's start pose (x, y, theta) [m, rad], at rest with the cart straight behind.
    """

    def __init__(self, start):
        self.start = start
        self.cart_kg = self.dumped_kg = 0.0
        self.state = "unloading" if isinstance(start, int) else "staged"
        self.distance_m = 0.0

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k not in ("tractor_view", "cart_view")}

    def __setstate__(self, state):
        self.__dict__.update(state)
        if "tractor" in state:
            self.tractor_view = _body_view(self.tractor)
            self.cart_view = _body_view(self.cart_body)


class World:
    """Combines and tractor-carts (and trucks) in one pymunk Space, rebuilt by every
    :meth:`reset`. The default is the single pair of GrainCart-v0: one combine on
    ``trajectory`` and one cart in formation beside it; a fleet gives one trajectory per
    combine and ``cart_starts``.

    Args:
        vehicles: the vehicle set of every unit (its ``tractor_model`` and ``mount`` decide
            the physics).
        trajectory: the combine's path (a Trajectory; checked by :func:`check_trajectory`),
            or a sequence of them, one per combine.
        offset: (dx, dy) of the cart axle in the combine frame, eqs 6-7 [m]; default
            ``vehicles.nominal_offset()``.
        control_dt: control period [s]; physics_substeps: pymunk steps per period.
        initial_tank_fill: tank fill at reset, fraction of ``tank_capacity_kg``.
        unload_start_s: time after reset when the augers start [s] (``inf``: never; a
            controller starts them with :meth:`set_auger`).
        grain_yield_kg_m2: crop yield [kg/m^2]; default a full tank every
            ``FILL_DISTANCE_HEADER_WIDTHS`` header widths.
        harvest_rate_kg_s: instead of the yield, a constant or a callable of track time
            giving the grain flow into the tank at nominal speed [kg/s].
        gnss_noise: std of the GNSS position noise per axis [m] (RTK ~0.025).
        actuation_delay: command delay [s], a whole number of control periods.
        wheel_slip: fraction in [0, 1) by which traction and side friction are reduced.
        start_perturbation: a cart starting in formation starts up to this far [m] from
            its formation position (uniform per axis, combine frame) and cart and tractor
            headings up to this divided by ``cart.hitch_length`` [rad] off; default 0.1
            ``cart.hitch_length``.
        start_deviation: a cart starting in formation has its formation position at reset
            at ``offset`` plus this (the planned deviation there) [m].
        auger_off: track-time intervals (t0, t1) [s] in which the augers pause (spans the
            formation cannot follow, as operators stop unloading in tight turns); each
            combine pauses by its own track time, as ``harvest_rate_kg_s`` is read.
        start: (tractor x, y, theta, cart theta) [m, rad]: every reset puts the tractor
            there and the cart on its hitch (moving at the formation start's speed),
            instead of the (perturbed) formation start; only for a single tractor-cart
            starting in formation.
        cart_starts: one entry per tractor-cart: a combine index (in formation beside it,
            as the single pair) or the tractor's pose (x, y, theta) [m, rad] (at rest, the
            cart straight behind). Default ``(0,)``.
        trucks: :class:`Truck` s at the field edge.
        crop: a :class:`~graincart.envs.crop.CropGrid` of the standing crop. With it the
            field rules hold: the header cuts the grid's cells and the tank fills with
            their yield (``grain_yield_kg_m2`` and ``harvest_rate_kg_s`` are not used), a
            combine with a full tank stops (idle time) and one at its route end stops;
            tractor and cart wheels on standing crop count as crop run over.
    """

    def __init__(
        self,
        vehicles: VehicleSet,
        trajectory,
        *,
        offset: tuple[float, float] | None = None,
        control_dt: float = 0.1,
        physics_substeps: int = 2,
        initial_tank_fill: float = 0.8,
        unload_start_s: float = 5.0,
        grain_yield_kg_m2: float | None = None,
        harvest_rate_kg_s: float | Callable[[float], float] | None = None,
        gnss_noise: float = 0.0,
        actuation_delay: float = 0.0,
        wheel_slip: float = 0.0,
        start_perturbation: float | None = None,
        start_deviation: tuple[float, float] = (0.0, 0.0),
        auger_off: tuple = (),
        start: tuple[float, float, float, float] | None = None,
        cart_starts=(0,),
        trucks=(),
        crop=None,
    ):
        self.vehicles = vehicles
        self.start_deviation = tuple(_number("start_deviation", d) for d in start_deviation)
        self.auger_off = tuple((float(a), float(b)) for a, b in auger_off)
        trajectories = tuple(trajectory) if isinstance(trajectory, list | tuple) else (trajectory,)
        if not trajectories:
            raise WorldError("trajectory: give at least one combine trajectory")
        self.trajectories = trajectories
        self.trajectory = trajectories[0]
        if offset is None:
            offset = vehicles.nominal_offset()
        try:
            dx, dy = offset
        except (TypeError, ValueError):
            raise WorldError(f"offset must be a pair (dx, dy) [m], got {offset!r}") from None
        self.offset = (_number("offset dx", dx), _number("offset dy", dy))
        check_offset(vehicles, *self.offset)
        # Between two commands the combine moves at most the permitted deviation R (the
        # planner policy collides at 1 s full-scale, 1.5 R per period; it holds at 0.65 s).
        self.control_dt = _number("control_dt", control_dt, 1e-4)
        max_dt = vehicles.deviation_radius / vehicles.combine.max_speed
        if self.control_dt > max_dt:
            raise WorldError(
                f"control_dt={control_dt!r} s exceeds deviation_radius / combine.max_speed = "
                f"{max_dt:.3g} s (the combine would move more than the permitted deviation "
                "between two commands)"
            )
        if isinstance(start_perturbation, int | float) and (
            start_perturbation > vehicles.deviation_radius
        ):
            raise WorldError(
                f"start_perturbation={start_perturbation!r} m exceeds the permitted deviation "
                f"deviation_radius={vehicles.deviation_radius:g} m (a start that far off collides)"
            )
        if isinstance(physics_substeps, bool) or not isinstance(physics_substeps, int | np.integer):
            raise WorldError(f"physics_substeps must be an int >= 1, got {physics_substeps!r}")
        if physics_substeps < 1:
            raise WorldError(f"physics_substeps must be >= 1, got {physics_substeps}")
        self.physics_substeps = int(physics_substeps)
        self.initial_tank_fill = _number("initial_tank_fill", initial_tank_fill, 0.0, 1.0)
        self.unload_start_s = _number("unload_start_s", unload_start_s, 0.0, allow_inf=True)
        c = vehicles.combine
        if grain_yield_kg_m2 is None:
            grain_yield_kg_m2 = c.tank_capacity_kg / (
                FILL_DISTANCE_HEADER_WIDTHS * c.header_width**2
            )
        self.grain_yield_kg_m2 = _number("grain_yield_kg_m2", grain_yield_kg_m2, 0.0)
        self._yield_per_m = self.grain_yield_kg_m2 * c.header_width  # [kg/m] of travel
        if harvest_rate_kg_s is not None and not callable(harvest_rate_kg_s):
            harvest_rate_kg_s = _number("harvest_rate_kg_s", harvest_rate_kg_s, 0.0)
        self.harvest_rate_kg_s = harvest_rate_kg_s
        self.gnss_noise = _number("gnss_noise", gnss_noise, 0.0)
        delay = _number("actuation_delay", actuation_delay, 0.0)
        self.delay_steps = round(delay / self.control_dt)
        if abs(self.delay_steps * self.control_dt - delay) > 1e-9 * max(1.0, delay):
            raise WorldError(
                f"actuation_delay={actuation_delay} s must be a whole number of control "
                f"periods (control_dt={self.control_dt} s)"
            )
        self.actuation_delay = delay
        self.wheel_slip = _number("wheel_slip", wheel_slip, 0.0, 1.0)
        if self.wheel_slip == 1.0:
            raise WorldError("wheel_slip must be below 1 (1 would leave no traction)")
        if start_perturbation is None:
            start_perturbation = 0.1 * vehicles.cart.hitch_length
        self.start_perturbation = _number("start_perturbation", start_perturbation, 0.0)
        self.cart_starts = _check_starts(cart_starts, len(trajectories))
        self.start = None
        if start is not None:
            if len(self.cart_starts) != 1 or not isinstance(self.cart_starts[0], int):
                raise WorldError(
                    "start: only for a single tractor-cart starting in formation "
                    f"(cart_starts=(i,)), got cart_starts={cart_starts!r}"
                )
            self.start = tuple(_number("start", a) for a in start)
        self.trucks = tuple(t.checked(f"trucks[{k}]") for k, t in enumerate(trucks))
        self.crop = crop

        for trajectory_ in trajectories:
            check_trajectory(vehicles, trajectory_)
        self.h = self.control_dt / self.physics_substeps
        self.tracks = tuple(TrackTable(t, self.h) for t in trajectories)
        self.track = self.tracks[0]
        self._clearance = _Clearance(vehicles)
        self._car = vehicles.tractor_model == "car"
        tr, cart = vehicles.tractor, vehicles.cart
        self._cg = TRACTOR_CG_FRACTION * tr.wheelbase
        self._front_arm = tr.wheelbase - self._cg
        self._turn_limit = tr.max_steer if self._car else tr.max_yaw_rate
        self._dv_max = tr.max_accel * self.h
        self._bcx = cart.bin_center_x
        self._half_bin_l, self._half_bin_w = 0.5 * cart.bin_length, 0.5 * cart.bin_width
        self._space: pymunk.Space | None = None
        self.tau = self.track.t_start
        for i in sorted({s for s in self.cart_starts if isinstance(s, int)}):
            track = self.tracks[i]
            cart_pose, tractor_pose, _ = self._start(track, 0.0, 0.0, 0.0, 0.0)
            if self.start is not None:
                cart_pose, tractor_pose = self._placed(*self.start)
            gap = self._clearance.gap(track.pose(track.t_start), tractor_pose, cart_pose)
            if gap <= 0.0:
                raise WorldError(
                    f"offset={self.offset} puts the tractor or cart {-gap:.2f} m into the "
                    f"combine at the start of the track (t={track.t_start:.2f} s)"
                )

    # ------------------------------------------------------------------ the first pair
    @property
    def tank_kg(self) -> float:
        """Grain in combine 0's tank [kg]."""
        return self.combines[0].tank_kg

    @property
    def harvested_kg(self) -> float:
        """Grain harvested by every combine [kg]."""
        return sum(c.harvested_kg for c in self.combines)

    @property
    def transferred_kg(self) -> float:
        """Grain augered into carts by every combine [kg]."""
        return sum(c.transferred_kg for c in self.combines)

    @property
    def spilled_kg(self) -> float:
        """Grain that missed a cart bin, every combine [kg]."""
        return sum(c.spilled_kg for c in self.combines)

    @property
    def cart_kg(self) -> float:
        """Grain in cart 0 [kg]."""
        return self.carts[0].cart_kg

    @property
    def _cart(self) -> pymunk.Body:
        """Cart 0's pymunk body."""
        return self.carts[0].cart_body

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        """A fresh Space with every vehicle (placed by :meth:`reset`)."""
        v = self.vehicles
        tr, cart = v.tractor, v.cart
        space = pymunk.Space()
        self._contacts = _Contacts(len(self.cart_starts))
        pairs = _CONTACT_PAIRS if len(self.cart_starts) == 1 else _FLEET_CONTACT_PAIRS
        for a, b in pairs:
            space.on_collision(a, b, begin=self._contacts.begin, separate=self._contacts.separate)

        outline = v.combine.outline()
        bodies = []
        self.combines = [_Combine(track) for track in self.tracks]
        for unit in self.combines:
            unit.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            unit.cp, unit.view = unit.body._body, _body_view(unit.body)
            shapes = [pymunk.Poly(unit.body, outline[k].tolist()) for k in ("body", "header")]
            shapes[0].collision_type, shapes[1].collision_type = COMBINE_BODY, COMBINE_HEADER
            unit.shapes = shapes
            bodies.append((unit.body, shapes))

        box_x = (tr.body_front - tr.body_rear) / 2.0
        moment = pymunk.moment_for_box(tr.mass_kg, (tr.body_front + tr.body_rear, tr.body_width))
        self.carts = [_Cart(start) for start in self.cart_starts]
        for j, unit in enumerate(self.carts):
            tractor = pymunk.Body(tr.mass_kg, moment + tr.mass_kg * (box_x - self._cg) ** 2)
            tractor.center_of_gravity = (self._cg, 0.0)
            cart_body = pymunk.Body(cart.mass_empty_kg, 1.0)
            cart_body.center_of_gravity = (self._bcx, 0.0)
            shapes = [
                pymunk.Poly(tractor, tr.outline()["body"].tolist()),
                pymunk.Poly(cart_body, cart.outline()["bin"].tolist()),
            ]
            shapes[0].collision_type, shapes[1].collision_type = TRACTOR_BODY, CART_BIN
            for shape in shapes:
                self._contacts.unit[shape] = j
            hitch = pymunk.PivotJoint(
                tractor, cart_body, (-v.hitch_offset, 0.0), (cart.hitch_length, 0.0)
            )
            unit.tractor, unit.cart_body, unit.hitch = tractor, cart_body, hitch
            unit.tractor_view, unit.cart_view = _body_view(tractor), _body_view(cart_body)
            bodies.append((tractor, cart_body, shapes))
        self._i_axle_t = tractor.moment + tractor.mass * self._cg**2
        self._drive_constants = (  # what _drive reads of the world, in one tuple
            self._cg,
            self._front_arm,
            1.0 / tractor.mass,
            1.0 / tractor.moment,
            self._dv_max,
            self._bcx,
        )

        items = [u.body for u in self.combines]
        items += [b for u in self.carts for b in (u.tractor, u.cart_body)]
        items += [u.hitch for u in self.carts]
        shapes = [s for entry in bodies for s in entry[-1]]
        for shape in shapes:
            shape.friction, shape.elasticity = 0.5, 0.0
        space.add(*items, *shapes)
        self._space = space
        self._far = len(self.combines) * len(self.carts) > 1  # the single pair: always measured

    def _set_cart_mass(self, unit: _Cart) -> None:
        """Cart mass and moment (uniform over the bin) and the tyre impulse bounds for its
        load (updated once per control step)."""
        v = self.vehicles
        cart, tr = v.cart, v.tractor
        unit.mass_kg = unit.cart_kg
        m = cart.mass_empty_kg + unit.cart_kg
        moment = pymunk.moment_for_box(m, (cart.bin_length, cart.bin_width))
        unit.cart_body.mass, unit.cart_body.moment = m, moment
        grip = (1.0 - self.wheel_slip) * self.h
        hitch_load = m * GRAVITY * self._bcx / cart.hitch_length
        front = tr.mass_kg * GRAVITY * TRACTOR_CG_FRACTION
        rear = tr.mass_kg * GRAVITY - front + hitch_load
        unit.tyres = (  # what _drive reads of the load, in one tuple (one lookup a substep)
            MU_LATERAL * grip * rear,  # j_rear
            MU_LATERAL * grip * front,  # j_front
            MU_TRACTION * grip * rear / (1.0 if self._car else 2.0),  # j_wheel
            tr.mass_kg + m,  # m_drive
            1.0 / m,  # the cart's inverse mass
            1.0 / moment,  # and inverse moment
            MU_LATERAL * grip * (m * GRAVITY - hitch_load),  # j_cart
        )

    # ------------------------------------------------------------------ episode
    def reset(self, rng: np.random.Generator | int | None = None) -> None:
        """Rebuild the Space and put every vehicle at its start.

        A cart starting in formation starts with its axle at the offset beside its
        combine's track start (perturbed by ``start_perturbation``, redrawn while a gap is
        below :data:`START_CLEARANCE_RADII` ``deviation_radius``), heading along its
        nominal path, the tractor ahead of it on the hitch, both moving at the cart's
        nominal speed (with ``start``, the tractor at that pose and the cart on its hitch, at
        the same speed); a cart with a start pose starts there at rest. ``rng`` (a Generator
        or a seed) drives every random draw.
        """
        self.rng = np.random.default_rng(rng)
        self._build()
        v = self.vehicles
        self.time_s = 0.0
        self.tau = self.track.t_start
        self.speed_scale = 1.0
        for unit in self.combines:
            unit.tank_kg = self.initial_tank_fill * v.combine.tank_capacity_kg
        self.initial_grain_kg = sum(u.tank_kg for u in self.combines)
        for unit in self.carts:
            self._set_cart_mass(unit)
        self.truck_kg = [0.0] * len(self.trucks)
        self.shipped_kg = [0.0] * len(self.trucks)
        self.truck_back_s = [0.0] * len(self.trucks)
        if self.crop is not None:
            self.crop.reset()
        self.log: list[tuple[float, str, int, str]] = []

        for unit in self.carts:
            if isinstance(unit.start, int) and self.start is not None:
                _, _, speed = self._start(self.tracks[unit.start], 0.0, 0.0, 0.0, 0.0)
                cart, tractor = self._placed(*self.start)
            elif isinstance(unit.start, int):
                cart, tractor, speed = self._perturbed_start(self.tracks[unit.start])
            else:
                tractor, speed = unit.start, 0.0
                cart = self._cart_behind(tractor)
            for body, (x, y, th) in ((unit.cart_body, cart), (unit.tractor, tractor)):
                body.angle, body.position = th, (x, y)  # the angle turns about the cog: first
                body.velocity = (speed * math.cos(th), speed * math.sin(th))
            unit.tr, unit.ka = _read(unit.tractor_view), _read(unit.cart_view)
            unit.command = (speed, 0.0)
            unit.queue = deque([unit.command] * self.delay_steps)
        for unit in self.combines:
            self._place_combine(unit, self.h)
        for i, unit in enumerate(self.combines):
            self._record("combine", i, unit.state)
        for j, unit in enumerate(self.carts):
            self._record("cart", j, unit.state)
        self._measure()

    def stage(self, cart: int, pose) -> None:
        """From the next :meth:`reset` on, start tractor-cart ``cart`` at the tractor pose
        (x, y, theta) [m, rad], at rest with the cart straight behind (a seeded staging)."""
        starts = list(self.cart_starts)
        starts[cart] = tuple(pose)
        self.cart_starts = _check_starts(starts, len(self.trajectories))

    def _perturbed_start(self, track: TrackTable):
        """A cart start in formation at ``track``'s start (see :meth:`reset`)."""
        v = self.vehicles
        pose_c = track.pose(track.t_start)
        for _ in range(START_DRAWS):
            u = self.rng.uniform(-1.0, 1.0, 4) * self.start_perturbation
            cart, tractor, speed = self._start(track, *u.tolist())
            gap = START_CLEARANCE_RADII * v.deviation_radius
            if self._clearance.gap(pose_c, tractor, cart) >= gap:
                return cart, tractor, speed
        return self._start(track, 0.0, 0.0, 0.0, 0.0)

    def _start(self, track: TrackTable, ux: float, uy: float, ut: float, uk: float):
        """Start poses (x, y, theta) of the cart and the tractor, and their speed, in
        formation at the start of ``track``, for a perturbation of the cart's position
        (ux, uy) [m] and of the tractor's and the cart's headings (times
        ``cart.hitch_length``) [m]."""
        v, h = self.vehicles, self.h
        (xc, yc, tc), (x1, y1, t1) = track.pose(track.t_start), track.pose(track.t_start + h)
        ex = self.offset[0] + self.start_deviation[0] + ux
        ey = self.offset[1] + self.start_deviation[1] + uy
        kx, ky = _to_world(xc, yc, tc, ex, ey)
        kx1, ky1 = _to_world(x1, y1, t1, ex, ey)
        speed = math.hypot(kx1 - kx, ky1 - ky) / h
        moving = speed > _SPEED_EPS * v.combine.max_speed
        l = v.cart.hitch_length
        tk = (math.atan2(ky1 - ky, kx1 - kx) if moving else tc) + uk / l
        tt = tk + ut / l
        tx, ty = _to_world(*_to_world(kx, ky, tk, l, 0.0), tt, v.hitch_offset, 0.0)
        return (kx, ky, tk), (tx, ty, tt), min(speed, v.tractor.max_speed)

    def _placed(self, x: float, y: float, theta: float, cart_theta: float):
        """Cart and tractor poses (x, y, theta) for the tractor at (x, y, theta) and the cart
        on its hitch at heading ``cart_theta``."""
        v = self.vehicles
        hx, hy = _to_world(x, y, theta, -v.hitch_offset, 0.0)
        kx, ky = _to_world(hx, hy, cart_theta, -v.cart.hitch_length, 0.0)
        return (kx, ky, cart_theta), (x, y, theta)

    def _cart_behind(self, tractor: tuple[float, float, float]) -> tuple[float, float, float]:
        """Cart axle pose straight behind a tractor pose (x, y, theta) on the hitch."""
        v = self.vehicles
        x, y, th = tractor
        back = v.hitch_offset + v.cart.hitch_length
        return x - back * math.cos(th), y - back * math.sin(th), th

    # ------------------------------------------------------------------ control
    def step(self, speed: float, turn: float, speed_scale: float = 1.0) -> None:
        """Advance one control period with one command for every tractor and one speed
        scale for every combine (the single pair: its tractor and combine).

        Args:
            speed: commanded tractor forward speed [m/s], clipped to [0, max_speed].
            turn: yaw rate [rad/s] (diff, clipped to +-max_yaw_rate) or steering angle
                [rad] (car, clipped to +-max_steer).
            speed_scale: combine track-time rate, >= 0 (1: as recorded).
        """
        if self._space is None:
            raise RuntimeError("World.step() called before World.reset()")
        command = (0.0 if speed < 0.0 else speed, turn)  # forward only (max(speed, 0.0))
        self.step_fleet([command] * len(self.carts), [speed_scale] * len(self.combines))

    def step_fleet(self, commands, speed_scales) -> None:
        """Advance one control period: ``commands[j]`` = (speed, turn) of tractor j (as
        :meth:`step`, but a tractor may reverse: speed clipped to [-max_reverse_speed,
        max_speed]), ``speed_scales[i]`` the track-time rate of combine i (>= 0)."""
        if self._space is None:
            raise RuntimeError("World.step() called before World.reset()")
        if len(commands) != len(self.carts) or len(speed_scales) != len(self.combines):
            raise ValueError(
                f"World.step_fleet: {len(self.carts)} commands and {len(self.combines)} speed "
                f"scales needed, got {len(commands)} and {len(speed_scales)}"
            )
        v_max, limit = self.vehicles.tractor.max_speed, self._turn_limit
        v_back = self.vehicles.tractor.max_reverse_speed
        for unit, (speed, turn) in zip(self.carts, commands, strict=True):
            if not math.isfinite(speed + turn):
                raise ValueError(
                    f"World.step: speed and turn must be finite, got speed={speed}, turn={turn}"
                )
            speed = -v_back if speed < -v_back else speed  # min(max(speed, -v_back), v_max)
            command = (v_max if speed > v_max else speed, _clip(turn, limit))
            if self.delay_steps:
                unit.queue.append(command)
                command = unit.queue.popleft()
            unit.command = command
        for unit, scale in zip(self.combines, speed_scales, strict=True):
            if not (math.isfinite(scale) and scale >= 0.0):
                raise ValueError(f"World.step: speed_scale must be finite and >= 0, got {scale}")
            unit.speed_scale = scale
        self.speed_scale = self.combines[0].speed_scale
        self._substeps()
        for unit in self.carts:
            if unit.cart_kg != unit.mass_kg:
                self._set_cart_mass(unit)
        self.tau = self.combines[0].tau
        self._measure()
        self._update_states()

    def _substeps(self) -> None:
        """The control period's physics substeps, for every combine and tractor-cart."""
        h, field = self.h, self.crop is not None
        # Space.step without its wrapper: the world adds and removes nothing during a step
        # and registers no post-step callbacks (what the wrapper handles around this call).
        step, space = _space_step, self._space._space
        combines, carts, grain = self.combines, self.carts, self._grain
        place, drive, trucks = self._place_combine, self._drive, self.trucks
        cap = self.vehicles.combine.tank_capacity_kg
        if field:
            before = [u.pose for u in combines]
            # the wheels where the last step left them (the same poses), else measured
            kept = [getattr(u, "wheels_at", (None, None, None)) for u in carts]
            wheels = [
                w if tr is u.tr and ka is u.ka else self._wheels(u)
                for u, (tr, ka, w) in zip(carts, kept, strict=True)
            ]
        start = [u.tr for u in carts]
        for _ in range(self.physics_substeps):
            for unit in combines:
                dtau = unit.speed_scale * h
                if field:
                    ended = unit.tau >= unit.track.t_end - 1e-9
                    unit.held = not ended and unit.tank_kg >= cap
                    if unit.held:
                        unit.idle_s += h
                    if unit.held or ended:
                        dtau = 0.0
                unit.dtau = dtau
                unit.distance, unit.next_pose = place(unit, dtau)
            for unit in carts:
                drive(unit)
            step(space, h)
            for unit in carts:  # _read, inlined
                m = unit.tractor_view
                unit.tr = m[21], m[22], m[14], m[10], m[11], m[15]
                m = unit.cart_view
                unit.ka = m[21], m[22], m[14], m[10], m[11], m[15]
            self.time_s += h
            for unit in combines:
                unit.pose = unit.next_pose
                unit.tau += unit.dtau
                grain(unit, 0.0 if field else unit.distance, unit.dtau)
            if trucks:
                self._dump()
        for unit, tr in zip(carts, start, strict=True):
            unit.distance_m += math.hypot(unit.tr[0] - tr[0], unit.tr[1] - tr[1])
        if field:
            self._field(before, wheels)

    def set_auger(self, combine: int, mode: str) -> None:
        """Combine ``combine``'s auger from now: ``"on"`` (runs until the tank is empty or
        the cart under it full, spilling where no bin is under the spout), ``"off"``, or
        ``"auto"`` (runs only while a bin that is not full is under the spout)."""
        modes = {"on": "running", "off": "done", "auto": "auto"}
        if mode not in modes:
            raise ValueError(f"set_auger: mode must be one of {list(modes)}, got {mode!r}")
        self.combines[combine].auger = modes[mode]

    def set_cart_state(self, cart: int, state: str) -> None:
        """Move cart ``cart`` to ``state`` of its cycle (:data:`CART_TRANSITIONS`); records
        the change at the current time. ValueError on a move the cycle does not allow."""
        unit = self.carts[cart]
        if state == unit.state:
            return
        if state not in CART_TRANSITIONS.get(unit.state, ()):
            raise ValueError(
                f"cart {cart}: {unit.state!r} -> {state!r} is not a cycle move; from "
                f"{unit.state!r} it may go to {list(CART_TRANSITIONS[unit.state])}"
            )
        unit.state = state
        self._record("cart", cart, state)

    def _record(self, kind: str, index: int, state: str) -> None:
        self.log.append((self.time_s, kind, index, state))

    def _update_states(self) -> None:
        """Each combine's state after a control step (see :data:`COMBINE_STATES`)."""
        field = self.crop is not None
        for i, unit in enumerate(self.combines):
            if field and unit.tau >= unit.track.t_end - 1e-9:
                state = "done"
            elif unit.held:
                state = "idle"
            elif self._discharging(unit):
                state = "unloading"
            elif unit.speed_scale == 0.0:
                state = "stopped"
            else:
                state = "harvesting"
            if state != unit.state:
                unit.state = state
                self._record("combine", i, state)
            if state == "done" and unit.tank_kg < 1.0 and not unit.gone:
                self._space.remove(*unit.shapes)  # finished and emptied: it leaves the field
                unit.gone = True

    # ------------------------------------------------------------------ physics
    def _place_combine(
        self, unit: _Combine, dtau: float
    ) -> tuple[float, tuple[float, float, float]]:
        """Put a combine at its pose at ``tau``, moving to its pose at ``tau + dtau`` in
        one substep; returns the distance covered [m] and that pose."""
        x0, y0, t0 = unit.pose
        x1, y1, t1 = pose = unit.track.pose(unit.tau + dtau)
        b, h = unit.cp, self.h
        _set_angle(b, t0)
        _set_position(b, (x0, y0))
        dx, dy = x1 - x0, y1 - y0
        vx, vy, w = unit.vel = (dx / h, dy / h, (t1 - t0) / h)
        m = unit.view  # its velocity and angular velocity (_body_view)
        m[10] = vx
        m[11] = vy
        m[15] = w
        return math.hypot(dx, dy), pose

    def _drive(self, unit: _Cart) -> None:
        """Drive and tyre impulses on a tractor and its cart for its command (see the
        module docstring).

        Car-like: the rear wheels push for the speed, then the rear and the steered front
        axle stop sliding sideways (Gauss-Seidel passes). Differential drive: the axle stops
        sliding, the wheels push for the speed and the yaw rate about the axle, and the
        axle stops sliding again, so that it is the pivot of that yaw.
        """
        cg, front_arm, inv_m, inv_i, dv_max, bcx = self._drive_constants
        j_rear, j_front, j_wheel, m_drive, inv_m_k, inv_i_k, j_cart = unit.tyres
        v_cmd, turn = unit.command
        _, _, th, vx, vy, w = unit.tr
        c, s = math.cos(th), math.sin(th)
        rx, ry, ns = -cg * c, -cg * s, -s
        car = self._car
        if not car:
            vx, vy, w = _cancel(vx, vy, w, rx, ry, ns, c, inv_m, inv_i, j_rear)
        jx = v_cmd - (vx * c + vy * s)
        jx = m_drive * (dv_max if jx > dv_max else -dv_max if jx < -dv_max else jx)
        if car:
            jx = j_wheel if jx > j_wheel else -j_wheel if jx < -j_wheel else jx
        else:
            track = self.vehicles.tractor.track
            jw = self._i_axle_t * (turn - w) / track
            left = _clip(0.5 * jx - jw, j_wheel)
            right = _clip(0.5 * jx + jw, j_wheel)
            jx = left + right
            w += (right - left) * 0.5 * track * inv_i
        vx += jx * c * inv_m
        vy += jx * s * inv_m
        if car:
            fx, fy = front_arm * c, front_arm * s
            nx, ny = -math.sin(th + turn), math.cos(th + turn)
            # _cancel on the rear and the front axle, its lever arms and denominators (the
            # same every pass) computed once: the hottest loop of a step
            rn_r, rn_f = rx * c - ry * ns, fx * ny - fy * nx
            k_r, k_f = inv_m + rn_r * rn_r * inv_i, inv_m + rn_f * rn_f * inv_i
            for _ in range(FRICTION_PASSES):
                j = -((vx - w * ry) * ns + (vy + w * rx) * c) / k_r
                j = j_rear if j > j_rear else -j_rear if j < -j_rear else j
                vx, vy, w = vx + j * ns * inv_m, vy + j * c * inv_m, w + rn_r * j * inv_i
                j = -((vx - w * fy) * nx + (vy + w * fx) * ny) / k_f
                j = j_front if j > j_front else -j_front if j < -j_front else j
                vx, vy, w = vx + j * nx * inv_m, vy + j * ny * inv_m, w + rn_f * j * inv_i
        else:
            vx, vy, w = _cancel(vx, vy, w, rx, ry, ns, c, inv_m, inv_i, j_rear)
        m = unit.tractor_view  # its velocity and angular velocity (_body_view)
        m[10] = vx
        m[11] = vy
        m[15] = w

        # the cart axle: _cancel inlined (the lever arm (rx, ry), the normal (-s, c))
        _, _, th, vx, vy, w = unit.ka
        c, s = math.cos(th), math.sin(th)
        rx, ry, ns = -bcx * c, -bcx * s, -s
        rn = rx * c - ry * ns
        j = -((vx - w * ry) * ns + (vy + w * rx) * c) / (inv_m_k + rn * rn * inv_i_k)
        j = j_cart if j > j_cart else -j_cart if j < -j_cart else j
        m = unit.cart_view
        m[10] = vx + j * ns * inv_m_k
        m[11] = vy + j * c * inv_m_k
        m[15] = w + rn * j * inv_i_k

    def _grain(self, unit: _Combine, distance: float, dtau: float) -> None:
        """Harvest into a combine's tank (by distance, without a crop grid), then run its
        auger for one substep into the cart whose bin is under the spout, if any."""
        combine, cart = self.vehicles.combine, self.vehicles.cart
        if self.crop is None:
            rate = self.harvest_rate_kg_s
            if rate is None:
                harvest = self._yield_per_m * distance
            else:
                harvest = (rate(unit.tau) if callable(rate) else rate) * dtau
            room = combine.tank_capacity_kg - unit.tank_kg
            intake = room if room < harvest else harvest  # min(harvest, room)
            if intake > 0.0:
                unit.tank_kg += intake
                unit.harvested_kg += intake
        if unit.auger == "waiting" and self.time_s >= self.unload_start_s - 1e-9:
            unit.auger = "running"
        if self.auger_off and self._auger_paused(unit):
            unit.flowing = False
            return
        if unit.auger == "auto":
            target = self._cart_under_spout(unit)
            unit.flowing = (
                target is not None and unit.tank_kg > 0.0 and target.cart_kg < cart.capacity_kg
            )
            if unit.flowing:
                q = min(combine.unload_rate_kg_s * self.h, unit.tank_kg)
                q = min(q, cart.capacity_kg - target.cart_kg)
                target.cart_kg += q
                unit.transferred_kg += q
                unit.tank_kg -= q
            return
        if unit.auger != "running":
            return
        q, tank = combine.unload_rate_kg_s * self.h, unit.tank_kg
        if tank < q:
            q = tank
        target = self._cart_under_spout(unit)
        if target is not None:
            room = cart.capacity_kg - target.cart_kg
            if room < q:
                q = room
            target.cart_kg += q
            unit.transferred_kg += q
        else:
            unit.spilled_kg += q
        unit.tank_kg -= q
        full = target is not None and target.cart_kg >= cart.capacity_kg * (1.0 - 1e-12)
        if unit.tank_kg <= 0.0 or full:
            unit.auger = "done"

    def _auger_paused(self, unit: _Combine) -> bool:
        """Whether a combine's track time lies in an ``auger_off`` interval."""
        return bool(self.auger_off) and any(t0 <= unit.tau <= t1 for t0, t1 in self.auger_off)

    def _discharging(self, unit: _Combine) -> bool:
        """Whether a combine's auger runs now (``on`` and not paused, or ``auto`` flowing)."""
        if unit.auger == "running":
            return not (self.auger_off and self._auger_paused(unit))
        return unit.auger == "auto" and unit.flowing

    def _dump(self) -> None:
        """One substep of every ``dumping`` cart's unload into a truck within reach."""
        h, bcx = self.h, self._bcx
        for k, truck in enumerate(self.trucks):
            if self.truck_back_s[k] > self.time_s:
                continue
            for unit in self.carts:
                if unit.state != "dumping" or unit.cart_kg <= 0.0:
                    continue
                xk, yk, tk = unit.ka[:3]
                bx, by = xk + bcx * math.cos(tk), yk + bcx * math.sin(tk)
                if math.hypot(bx - truck.x, by - truck.y) > truck.reach_m:
                    continue
                room = truck.capacity_kg - self.truck_kg[k]
                q = min(truck.dump_rate_kg_s * h, unit.cart_kg, room)
                unit.cart_kg -= q
                unit.dumped_kg += q
                self.truck_kg[k] += q
                if self.truck_kg[k] >= truck.capacity_kg * (1.0 - 1e-12):
                    self.shipped_kg[k] += self.truck_kg[k]
                    self.truck_kg[k] = 0.0
                    self.truck_back_s[k] = self.time_s + truck.swap_s
                    break

    def in_contact(self, j: int) -> bool:
        """Whether tractor-cart j touches another body now (a contact is open)."""
        return self._contacts.open_by_unit[j] > 0

    def truck_ready(self, k: int) -> bool:
        """Whether truck ``k`` stands at its point (not away being swapped)."""
        return self.truck_back_s[k] <= self.time_s

    def _wheels(self, unit: _Cart) -> list[tuple[float, float]]:
        """World positions (x, y) of a tractor's and its cart's wheels (4 + 2 points) [m]."""
        v = self.vehicles
        half_t, half_k = 0.5 * v.tractor.track, 0.5 * (v.cart.body_width - TYRE_WIDTH_M)
        xt, yt, tt = unit.tr[:3]
        xk, yk, tk = unit.ka[:3]
        ct, st, ck, sk = math.cos(tt), math.sin(tt), math.cos(tk), math.sin(tk)
        wb = v.tractor.wheelbase
        return [
            (xt - st * half_t, yt + ct * half_t),
            (xt + st * half_t, yt - ct * half_t),
            (xt + wb * ct - st * half_t, yt + wb * st + ct * half_t),
            (xt + wb * ct + st * half_t, yt + wb * st - ct * half_t),
            (xk - sk * half_k, yk + ck * half_k),
            (xk + sk * half_k, yk - ck * half_k),
        ]

    def _field(self, before, wheels) -> None:
        """After a control period on a crop grid: the headers cut their cells into the
        tanks; the wheels' tracks count crop run over and trafficked cells."""
        crop, half = self.crop, 0.5 * self.vehicles.combine.header_width
        front = self.vehicles.combine.header_front
        for unit, pose0 in zip(self.combines, before, strict=True):
            if unit.pose != pose0:
                kg = crop.cut(pose0, unit.pose, front, half)
                unit.tank_kg += kg
                unit.harvested_kg += kg
        for unit, w0 in zip(self.carts, wheels, strict=True):
            w1 = self._wheels(unit)
            unit.wheels_at = (unit.tr, unit.ka, w1)
            crop.traffic(w0, w1, TYRE_WIDTH_M)

    # ------------------------------------------------------------------ readouts
    def _cart_under_spout(self, unit: _Combine) -> _Cart | None:
        """The cart whose bin rectangle is under a combine's spout, if any."""
        c = self.vehicles.combine
        sx, sy = _to_world(*unit.pose, c.spout_x, c.spout_y)
        bcx, half_l, half_w = self._bcx, self._half_bin_l, self._half_bin_w
        for target in self.carts:
            xk, yk, th = target.ka[:3]
            ck, sk = math.cos(th), math.sin(th)
            dx, dy = sx - (xk + bcx * ck), sy - (yk + bcx * sk)
            if abs(ck * dx + sk * dy) <= half_l and abs(ck * dy - sk * dx) <= half_w:
                return target
        return None

    def _measure(self) -> None:
        """Clearances and GNSS fixes after a control step."""
        gaps, fix = [], []
        open_by_unit = self._contacts.open_by_unit
        far = self._far
        clearance, least = self._clearance.gap, None
        for unit in self.combines:
            pose, row = unit.pose, []
            for j, target in enumerate(self.carts):
                tr = target.tr
                if unit.gone:
                    gap = math.inf
                elif far and (d := math.hypot(pose[0] - tr[0], pose[1] - tr[1])) > FAR_PAIR_M:
                    gap = d - FAR_PAIR_M / 2.0  # a lower bound on the gap
                else:
                    gap = clearance(pose, tr, target.ka)
                    if open_by_unit[j] > 0 and gap > 0.0:
                        gap = 0.0
                row.append(gap)
                if least is None or gap < least:  # min over the rows, without the builtin
                    least = gap
            gaps.append(row)
            fix += pose[:2]
        self.gaps = gaps
        self.min_clearance_m = least
        if self._contacts.open > 0 and least > 0.0:
            self.min_clearance_m = 0.0
        for unit in self.carts:
            fix += unit.tr[:2]
        if self.gnss_noise > 0.0:
            fix = (np.asarray(fix) + self.rng.normal(0.0, self.gnss_noise, len(fix))).tolist()
        self._gnss = tuple(fix)

    def ledger(self) -> dict[str, float]:
        """Every grain account [kg]: ``initial_kg + harvested_kg == in_tanks_kg +
        in_carts_kg + delivered_kg + spilled_kg`` to rounding."""
        return {
            "initial_kg": self.initial_grain_kg,
            "harvested_kg": self.harvested_kg,
            "in_tanks_kg": sum(u.tank_kg for u in self.combines),
            "in_carts_kg": sum(u.cart_kg for u in self.carts),
            "delivered_kg": sum(self.truck_kg) + sum(self.shipped_kg),
            "spilled_kg": self.spilled_kg,
        }

    def state(self, combine: int = 0, cart: int = 0) -> WorldState:
        """The true state of the pair (combine ``combine``, cart ``cart``) after the last
        step (see :class:`WorldState`; ``collisions`` counts the whole world's, the grain
        accounts are that combine's and that cart's)."""
        if self._space is None:
            raise RuntimeError("World.state() called before World.reset()")
        tr = self.vehicles.tractor
        unit, target = self.combines[combine], self.carts[cart]
        xc, yc, tc = unit.pose
        vcx, vcy, wc = unit.vel
        xt, yt, tt, vx, vy, wt = target.tr
        v_fwd = vx * math.cos(tt) + vy * math.sin(tt)
        if self._car:
            steer = target.command[1]
        else:  # eq. 29
            v_ref = max(abs(v_fwd), _SPEED_EPS * tr.max_speed)
            steer = math.atan(wt * tr.wheelbase / v_ref)
        xk, yk, tk, _, _, _ = target.ka
        c = self.vehicles.combine
        sx, sy = _to_world(xc, yc, tc, c.spout_x, c.spout_y)
        ck, sk = math.cos(tk), math.sin(tk)
        bx, by = xk + self._bcx * ck, yk + self._bcx * sk
        dx, dy = sx - bx, sy - by
        inside = (  # the spout over the bin rectangle
            abs(ck * dx + sk * dy) <= self._half_bin_l
            and abs(ck * dy - sk * dx) <= self._half_bin_w
        )
        gnss, i, k = self._gnss, 2 * combine, 2 * (len(self.combines) + cart)
        return WorldState(  # positional (keywords cost 3 us)
            self.time_s,  # time_s
            unit.tau,  # tau
            unit.speed_scale,  # speed_scale
            xc,  # combine_x
            yc,  # combine_y
            tc,  # combine_theta
            math.hypot(vcx, vcy),  # combine_speed
            wc,  # combine_yaw_rate
            xt,  # tractor_x
            yt,  # tractor_y
            tt,  # tractor_theta
            v_fwd,  # tractor_v
            wt,  # tractor_omega
            steer,  # steer_rad
            xk,  # cart_x
            yk,  # cart_y
            tk,  # cart_theta
            wrap_angle(tt - tk),  # hitch_rad
            sx,  # spout_x
            sy,  # spout_y
            bx,  # bin_x
            by,  # bin_y
            math.hypot(dx, dy),  # spout_to_cart_m
            inside,  # spout_inside
            self._discharging(unit),  # unloading
            unit.harvested_kg,  # harvested_kg
            unit.tank_kg,  # tank_kg
            target.cart_kg,  # cart_kg
            unit.transferred_kg,  # transferred_kg
            unit.spilled_kg,  # spilled_kg
            self._contacts.begins,  # collisions
            self.gaps[combine][cart],  # min_clearance_m
            unit.tau >= unit.track.t_end - 1e-9,  # track_done
            (gnss[i], gnss[i + 1], gnss[k], gnss[k + 1]),  # gnss
        )


def _check_starts(cart_starts, n_combines: int) -> tuple:
    """``cart_starts`` checked: combine indices below ``n_combines`` or finite poses."""
    try:
        starts = tuple(cart_starts)
    except TypeError:
        raise WorldError(f"cart_starts must be a sequence, got {cart_starts!r}") from None
    if not starts:
        raise WorldError("cart_starts: give at least one tractor-cart")
    out = []
    for j, start in enumerate(starts):
        if isinstance(start, int | np.integer) and not isinstance(start, bool):
            if not 0 <= start < n_combines:
                raise WorldError(
                    f"cart_starts[{j}]={start}: no combine {start} (there are {n_combines})"
                )
            out.append(int(start))
            continue
        try:
            x, y, th = start
        except (TypeError, ValueError):
            raise WorldError(
                f"cart_starts[{j}] must be a combine index or a pose (x, y, theta), got {start!r}"
            ) from None
        out.append(tuple(_number(f"cart_starts[{j}]", a) for a in (x, y, th)))
    return tuple(out)


def _read(view: memoryview) -> tuple[float, float, float, float, float, float]:
    """(x, y, theta, vx, vy, omega) of a body (its :func:`_body_view`): origin, angle,
    centre-of-gravity velocity."""
    return view[21], view[22], view[14], view[10], view[11], view[15]


_check_body_view()


def _to_world(x: float, y: float, theta: float, bx: float, by: float) -> tuple[float, float]:
    """The body-frame point (bx, by) of a pose (x, y, theta) in the world [m]."""
    c, s = math.cos(theta), math.sin(theta)
    return x + c * bx - s * by, y + s * bx + c * by
