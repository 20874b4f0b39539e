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
  everything else stays algebraic. See :func:`off_axle_heading` (adaptive) and
  :func:`off_axle_headings` (on a sample grid, order 4: what the formation planner uses).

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

import math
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


def off_axle_rates(theta, hitch: J.PlanarJet, b: float) -> list:
    """Derivatives [w1, w2, w3] of the off-axle tractor heading along its ODE, from the
    heading and the hitch point's jet: a jet of order k gives k of them (numeric or symbolic).

    With e = (cos, sin)(theta_p) and hk = d^k h / d sigma^k: w1 = -(e x h1)/b,
    w2 = -(e x h2 - w1 e.h1)/b, w3 = -(e x h3 - w2 e.h1 - 2 w1 e.h2 - w1^2 e x h1)/b.
    """
    hx, hy = hitch
    c, s = J.cos(theta), J.sin(theta)
    along = [c * hx[k] + s * hy[k] for k in range(len(hx))]  # e . h^(k)
    across = [c * hy[k] - s * hx[k] for k in range(len(hx))]  # e x h^(k)
    w = [-across[1] / b]
    if len(hx) > 2:
        w.append(-(across[2] - w[0] * along[1]) / b)
    if len(hx) > 3:
        w.append(-(across[3] - w[1] * along[1] - 2.0 * w[0] * along[2] - w[0] ** 2 * across[1]) / b)
    return w


def off_axle_tractor(hitch: J.PlanarJet, theta, b: float) -> J.PlanarJet:
    """Tractor axle jet p = h + b e_p from the hitch jet (order 1 to 3) and a heading that
    solves the hitch ODE (numeric or symbolic); of the hitch jet's order."""
    hx, hy = hitch
    c, s = J.cos(theta), J.sin(theta)
    w = off_axle_rates(theta, hitch, b)
    # e_p^(k) = ge_k e + gn_k n with e = (c, s), n = (-s, c): e_p' = w1 n,
    # e_p'' = w2 n - w1^2 e, e_p''' = (w3 - w1^3) n - 3 w1 w2 e.
    ge, gn = [1.0, 0.0], [0.0, w[0]]
    if len(w) > 1:
        ge.append(-(w[0] ** 2))
        gn.append(w[1])
    if len(w) > 2:
        ge.append(-3.0 * w[0] * w[1])
        gn.append(w[2] - w[0] ** 3)
    return (
        [hx[k] + b * (ge[k] * c - gn[k] * s) for k in range(len(ge))],
        [hy[k] + b * (ge[k] * s + gn[k] * c) for k in range(len(ge))],
    )


# -- The off-axle heading on a sample grid (what the formation planner plans with) --------


def off_axle_terminal(theta, hitch: J.PlanarJet, b: float):
    """Residual sin(theta_p - phi_h) - b phi_h' / |h'| of the terminal heading, phi_h the
    hitch path's heading: zero on the bounded solution along a circle, and to first order in
    b elsewhere. Numeric or symbolic; hitch jet order >= 2."""
    hx, hy = hitch
    speed_sq = hx[1] ** 2 + hy[1] ** 2
    speed = J.sqrt(speed_sq)
    turn = (hx[1] * hy[2] - hy[1] * hx[2]) / speed_sq  # phi_h'
    return (J.sin(theta) * hx[1] - J.cos(theta) * hy[1]) / speed - b * turn / speed


def off_axle_collocation(theta, hitch: J.PlanarJet, b: float, step):
    """Residuals (N - 1) of the hitch ODE between samples ``step`` [m] apart:
    theta_{k+1} - theta_k - step/2 (w1_k + w1_{k+1}) + step^2/12 (w2_{k+1} - w2_k), the
    Hermite-Obreshkov rule of order 4 (A-stable, so steps of several b are fine). ``theta``
    (N,) and the hitch jet (order >= 2) at the samples; numeric or symbolic columns."""
    w1, w2 = off_axle_rates(theta, hitch, b)[:2]
    n = w1.shape[0]
    head, tail = slice(0, n - 1), slice(1, n)
    return (
        theta[tail]
        - theta[head]
        - 0.5 * step * (w1[head] + w1[tail])
        + step**2 / 12.0 * (w2[tail] - w2[head])
    )


def off_axle_headings(hitch: J.PlanarJet, step: float, b: float) -> np.ndarray:
    """Tractor headings (N,) [rad] at samples ``step`` [m] apart on the hitch jet (order >= 2,
    numpy): :func:`off_axle_terminal` at the last sample, then :func:`off_axle_collocation`
    solved backward sample by sample with Newton's method.

    Backward the ODE contracts, so the terminal guess matters only within a few b of the
    end; tests/test_flatness.py measures the distance to an adaptive solver.
    """
    hx = np.column_stack(hitch[0][:3])
    hy = np.column_stack(hitch[1][:3])
    theta = np.empty(len(hx))
    speed = math.hypot(hx[-1, 1], hy[-1, 1])
    turn = (hx[-1, 1] * hy[-1, 2] - hy[-1, 1] * hx[-1, 2]) / speed**2
    ratio = b * turn / speed
    if not abs(ratio) < 1.0:
        raise FlatnessSingularity(
            f"off-axle heading: the hitch path ends on a radius of {speed / abs(turn):.3g} m, "
            f"tighter than the hitch offset b = {b} m"
        )
    theta[-1] = math.atan2(hy[-1, 1], hx[-1, 1]) + math.asin(ratio)

    def rates(th, k):  # off_axle_rates in scalar math (speed), with the theta-derivatives
        c, s = math.cos(th), math.sin(th)
        al1, al2 = c * hx[k, 1] + s * hy[k, 1], c * hx[k, 2] + s * hy[k, 2]
        ac1, ac2 = c * hy[k, 1] - s * hx[k, 1], c * hy[k, 2] - s * hx[k, 2]
        w1, dw1 = -ac1 / b, al1 / b
        return w1, -(ac2 - w1 * al1) / b, dw1, (al2 + dw1 * al1 + w1 * ac1) / b

    h2 = step * step / 12.0
    for k in range(len(theta) - 2, -1, -1):
        w1n, w2n, _, _ = rates(theta[k + 1], k + 1)
        th = theta[k + 1] - step * w1n
        for _ in range(50):
            w1, w2, dw1, dw2 = rates(th, k)
            g = theta[k + 1] - th - 0.5 * step * (w1 + w1n) + h2 * (w2n - w2)
            delta = g / (-1.0 - 0.5 * step * dw1 - h2 * dw2)
            th -= delta
            if abs(delta) < 1e-14:
                break
        else:
            raise FlatnessSingularity(f"off-axle heading: Newton did not converge at sample {k}")
        theta[k] = th
    return theta


def hermite_heading(nodes: np.ndarray, theta: np.ndarray, w1, w2, sigma) -> np.ndarray:
    """Quintic Hermite interpolation at ``sigma`` of headings ``theta`` at ``nodes`` [m] with
    their first two derivatives ``w1, w2`` (the planner's heading between its samples)."""
    sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
    j = np.clip(np.searchsorted(nodes, sigma, side="right") - 1, 0, len(nodes) - 2)
    h = nodes[j + 1] - nodes[j]
    u = (sigma - nodes[j]) / h
    u3, u4, u5 = u**3, u**4, u**5
    basis = (
        (1 - 10 * u3 + 15 * u4 - 6 * u5, theta[j]),
        (u - 6 * u3 + 8 * u4 - 3 * u5, h * w1[j]),
        (0.5 * (u**2 - 3 * u3 + 3 * u4 - u5), h**2 * w2[j]),
        (10 * u3 - 15 * u4 + 6 * u5, theta[j + 1]),
        (-4 * u3 + 7 * u4 - 3 * u5, h * w1[j + 1]),
        (0.5 * (u3 - 2 * u4 + u5), h**2 * w2[j + 1]),
    )
    return sum(weight * value for weight, value in basis)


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
