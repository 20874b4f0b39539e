"""Flat-output maps of Hao et al. (2004): every state and input from the flat outputs.

Two tractor models, two trailer mounts:

* car-like, eqs 14-17: the rear-axle midpoint (x, y) is flat; heading (20), steering (21),
  speed (22) and steering rate (23) follow from its first three derivatives;
* differential drive, eqs 26-28: the axle midpoint is flat; heading, speed and yaw rate
  follow from two derivatives, and eq. 29 gives the equivalent steering angle;
* kingpin trailer (hitch on the tractor axle, fig. 1a/b): the cart axle (x_t, y_t) is flat
  for the whole chain and the tractor sits at x_t + l cos(theta_t) (eqs 10-12);
* off-axle hitch (fig. 1c/d, hitch b behind the tractor axle): the cart axle is *not* a flat
  output (Rouchon et al. 1993: the flat output of the one-trailer off-axle system is another
  point, given by an elliptic integral). The paper states otherwise. GrainCart keeps the cart
  axle as the planned output and recovers the tractor heading from the scalar hitch ODE
  d theta_p / d sigma = -(e_p x h') / b. Its zero dynamics are unstable in forward motion,
  so it is integrated *backward* from the end of the horizon, where it contracts: the
  bounded solution is unique and a terminal guess's error decays like exp(-dsigma / b);
  everything else stays algebraic. See :func:`off_axle_heading`.

**Parameterisation and standstill (eq. 25).** The maps take jets with respect to a path
parameter sigma (the combine's arc length in the planner, or time) together with the rate
sigma_dot = d sigma / dt. Geometry (heading, steering, hitch angle) depends only on the
sigma-derivatives, which stay regular when the combine stops; the inputs scale with
sigma_dot and vanish at standstill instead of dividing by zero. Division happens only by
|p'(sigma)|, which for the combine's arc length is 1 and for the cart and tractor is bounded
away from zero by a constraint of the planner (their paths must not have cusps). With
sigma = t (sigma_dot = 1) the maps are exactly eqs 18-29.

Notes on the printed equations: eq. 23 as printed has (x'x'' + y'y'') typeset as
(x'y'' + x''y') and drops the third derivatives; this module implements the correct
derivative of eq. 21, psi' = l kappa' / (1 + l^2 kappa^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from graincart.planners import jets as J


class FlatnessSingularity(ValueError):
    """The path speed |p'| vanishes (eq. 25) where a map needs it."""


@dataclass(frozen=True)
class UnicycleStates:
    """States and inputs of one vehicle along its flat output.

    Attributes:
        x, y: reference point [m]; theta: heading [rad] (eq. 20).
        curvature: path curvature [1/m]; steer: steering angle psi (eq. 21 / eq. 29) [rad].
        speed: u1 (eq. 22) [m/s]; yaw_rate: theta_dot (eq. 28 input) [rad/s];
        steer_rate: psi_dot (eq. 23 input) [rad/s], None when the jet is too short.
    """

    x: object
    y: object
    theta: object
    curvature: object
    steer: object
    speed: object
    yaw_rate: object
    steer_rate: object | None


def path_speed(p: J.PlanarJet):
    """|p'| (numeric or symbolic)."""
    return J.sqrt(p[0][1] ** 2 + p[1][1] ** 2)


def check_regular(p: J.PlanarJet, what: str, min_speed: float = 1e-9) -> None:
    """Raise :class:`FlatnessSingularity` if |p'| < min_speed anywhere (numpy jets only)."""
    s = np.asarray(path_speed(p))
    bad = np.flatnonzero(~(s >= min_speed))
    if bad.size:
        raise FlatnessSingularity(
            f"{what}: |d p / d sigma| = {s[bad[0]]:.3g} < {min_speed} at sample {bad[0]} "
            f"({bad.size} samples): the flat output is singular there (eq. 25)"
        )


def vehicle_states(p: J.PlanarJet, wheelbase: float, sigma_rate=1.0) -> UnicycleStates:
    """Heading, curvature, steering and inputs of a car-like or diff-drive vehicle.

    ``p`` is the jet of its reference point in sigma (at least order 2; order 3 adds the
    steering rate of eq. 23). ``sigma_rate`` is d sigma / dt [1/s * m]; 1 when sigma = t.
    The steering angle psi = atan(l kappa) is eq. 21 for the car and eq. 29 for the
    differential drive (with l its wheelbase-equivalent).
    """
    v = J.pderivative(p)
    speed_sq = J.dot(v, v)
    turn = J.div(J.cross(v, J.pderivative(v)), speed_sq)  # theta'
    curv = J.div(turn, J.jsqrt(speed_sq))  # kappa = theta' / |p'|
    steer = J.jatan(J.scale(curv, wheelbase))
    speed = J.sqrt(speed_sq[0])
    return UnicycleStates(
        x=p[0][0],
        y=p[1][0],
        theta=J.heading(p),
        curvature=curv[0],
        steer=steer[0],
        speed=speed * sigma_rate,
        yaw_rate=turn[0] * sigma_rate,
        steer_rate=steer[1] * sigma_rate if len(steer) > 1 else None,
    )


def cart_from_leader(leader: J.PlanarJet, qx: J.Jet, qy: J.Jet) -> tuple[J.PlanarJet, J.PlanarJet]:
    """Cart axle jet at body-frame offset (qx, qy) of the leader (eqs 6-9).

    ``qx, qy`` are jets of dx + Delta_x and dy + Delta_y. Returns (cart jet, leader unit
    tangent jet), each one order shorter than ``leader``.
    """
    e_lead = J.unit_tangent(leader)
    return J.offset_point(leader, e_lead, qx, qy), e_lead


def kingpin_tractor(cart: J.PlanarJet, hitch_length: float) -> tuple[J.PlanarJet, J.PlanarJet]:
    """Tractor axle jet for a kingpin hitch: p = t + l e_t (eqs 10-12).

    Returns (tractor jet, cart unit tangent jet), one order shorter than ``cart``.
    """
    e_cart = J.unit_tangent(cart)
    k = J.order(*e_cart)
    tractor = (
        J.add(J.truncate(cart[0], k), J.scale(e_cart[0], hitch_length)),
        J.add(J.truncate(cart[1], k), J.scale(e_cart[1], hitch_length)),
    )
    return tractor, e_cart


def hitch_angle(e_tractor: J.PlanarJet, e_cart: J.PlanarJet):
    """beta = theta_tractor - theta_cart in (-pi, pi] [rad]."""
    c = e_tractor[0][0] * e_cart[0][0] + e_tractor[1][0] * e_cart[1][0]
    s = e_cart[0][0] * e_tractor[1][0] - e_cart[1][0] * e_tractor[0][0]
    return J.atan2(s, c)


def off_axle_heading_rate(theta_p, hitch_velocity_xy, hitch_offset: float):
    """d theta_p / d sigma = -(e_p x h') / b for a hitch b behind the tractor axle: the
    axle p = h + b e_p must move along e_p, so e_p x p' = e_p x h' + b theta_p' = 0."""
    hx, hy = hitch_velocity_xy
    return (J.sin(theta_p) * hx - J.cos(theta_p) * hy) / hitch_offset


def off_axle_heading(hitch_point, sigma_span: tuple[float, float], theta_end: float, b: float):
    """Tractor heading theta_p(sigma) for an off-axle hitch b behind the tractor axle.

    Solves d theta_p / d sigma = -(e_p x h')/b backward from ``theta_end`` at
    ``sigma_span[1]`` (rtol 1e-11), where ``hitch_point(sigma)`` returns the hitch point's
    jet (order >= 1): h = t + l e_t, i.e. :func:`kingpin_tractor` with the cart's hitch
    length. Backward, the ODE contracts, so ``theta_end`` (e.g. the hitch path's heading)
    only matters within a few b of the end. Returns a callable sigma -> theta_p.
    """

    def rhs(s, th):
        h = hitch_point(np.atleast_1d(s))
        return off_axle_heading_rate(th, (h[0][1], h[1][1]), b)

    span = (sigma_span[1], sigma_span[0])
    sol = solve_ivp(rhs, span, [theta_end], rtol=1e-11, atol=1e-12, dense_output=True)
    if not sol.success:
        raise FlatnessSingularity(f"off-axle heading ODE failed: {sol.message}")
    return lambda sigma: sol.sol(np.atleast_1d(np.asarray(sigma, dtype=float)))[0]


def off_axle_tractor(hitch: J.PlanarJet, theta, b: float) -> J.PlanarJet:
    """Tractor axle jet (order 3) p = h + b e_p from the hitch jet (order >= 3) and heading.

    With w_k = d^k theta_p / d sigma^k and hk = d^k h / d sigma^k:
    w1 = -(e x h1)/b, w2 = -(e x h2 - w1 e.h1)/b,
    w3 = -(e x h3 - w2 e.h1 - 2 w1 e.h2 - w1^2 e x h1)/b.
    """
    hx, hy = hitch
    c, s = np.cos(theta), np.sin(theta)

    def along(k):  # e . h^(k)
        return c * hx[k] + s * hy[k]

    def across(k):  # e x h^(k)
        return c * hy[k] - s * hx[k]

    w1 = -across(1) / b
    w2 = -(across(2) - w1 * along(1)) / b
    w3 = -(across(3) - w2 * along(1) - 2.0 * w1 * along(2) - w1**2 * across(1)) / b
    # p^(k) = h^(k) + b e_p^(k) with e_p' = w1 n, e_p'' = w2 n - w1^2 e,
    # e_p''' = (w3 - w1^3) n - 3 w1 w2 e, where e = (c, s) and n = (-s, c).
    ge = [1.0, 0.0, -(w1**2), -3.0 * w1 * w2]
    gn = [0.0, w1, w2, w3 - w1**3]
    return (
        [hx[k] + b * (ge[k] * c - gn[k] * s) for k in range(4)],
        [hy[k] + b * (ge[k] * s + gn[k] * c) for k in range(4)],
    )


@dataclass(frozen=True)
class FormationStates:
    """Every state of the combine-cart-tractor formation along the path (numpy).

    Attributes:
        combine, cart, tractor: :class:`UnicycleStates` of each vehicle.
        hitch: beta = theta_tractor - theta_cart [rad].
        spout: (N, 2) spout point [m]; bin_center: (N, 2) cart bin centre [m].
    """

    combine: UnicycleStates
    cart: UnicycleStates
    tractor: UnicycleStates
    hitch: np.ndarray
    spout: np.ndarray
    bin_center: np.ndarray
