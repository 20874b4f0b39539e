"""Flatness round trips: integrate each model from the inputs the maps give, recover the outputs.

For all four tractor-model / hitch-mount combinations the cart axle follows an analytic
curve in time; the maps give the tractor's inputs; the ODEs (eqs 14-17 or 26-28 plus the
trailer) are integrated from the map's initial state, and the cart axle recovered from the
integrated states must match the planned flat output to 1e-6 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from graincart.planners import flatness as F
from graincart.planners import jets as J

WHEELBASE = 2.95
HITCH_LENGTH = 5.5
HITCH_OFFSET = 0.7
T_END = 40.0


def cart_jet(t) -> J.PlanarJet:
    """An S-shaped cart path at ~2 m/s: x = 2t + 3 sin(0.1t), y = 12 sin(0.06t) + 0.002 t^3."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    a, w = 3.0, 0.1
    b, u = 12.0, 0.06
    x = [2.0 * t + a * np.sin(w * t), 2.0 + a * w * np.cos(w * t)]
    y = [b * np.sin(u * t) + 0.002 * t**3, b * u * np.cos(u * t) + 0.006 * t**2]
    for k in range(2, 6):
        x.append(a * w**k * np.sin(w * t + k * math.pi / 2))
        poly = [0.012 * t, 0.012, 0.0, 0.0][k - 2]
        y.append(b * u**k * np.sin(u * t + k * math.pi / 2) + poly)
    return (x, y)


def hitch_jet(t) -> J.PlanarJet:
    return F.kingpin_tractor(cart_jet(t), HITCH_LENGTH)[0]


_THETA_END = float(F.vehicle_states(hitch_jet(T_END + 5.0), WHEELBASE).theta[0])
OFF_AXLE_HEADING = F.off_axle_heading(hitch_jet, (0.0, T_END + 5.0), _THETA_END, HITCH_OFFSET)


def tractor_jet(t, mount):
    """Tractor axle jet (order 3) for the mount, from the cart's flat output."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if mount == "kingpin":
        p, _ = F.kingpin_tractor(cart_jet(t), HITCH_LENGTH)
        return J.truncate(p[0], 3), J.truncate(p[1], 3)
    return F.off_axle_tractor(hitch_jet(t), OFF_AXLE_HEADING(t), HITCH_OFFSET)


def cart_heading(t):
    return np.asarray(J.heading(cart_jet(t)))


@pytest.mark.parametrize("model", ["car", "diff"])
@pytest.mark.parametrize("mount", ["kingpin", "off_axle"])
def test_round_trip_recovers_cart_output(model, mount):
    b = HITCH_OFFSET if mount == "off_axle" else 0.0
    grid = np.linspace(0.0, T_END, 801)
    states = F.vehicle_states(tractor_jet(grid, mount), WHEELBASE)

    def inputs(t):
        s = F.vehicle_states(tractor_jet(t, mount), WHEELBASE)
        return float(s.speed[0]), float(s.yaw_rate[0]), float(s.steer_rate[0])

    def rhs(t, z):
        x, y, th, thc, psi = z
        v, omega, steer_rate = inputs(t)
        if model == "car":
            omega = v / WHEELBASE * math.tan(psi)  # eq. 16
        rel = th - thc
        return [
            v * math.cos(th),
            v * math.sin(th),
            omega,
            (v * math.sin(rel) - b * omega * math.cos(rel)) / HITCH_LENGTH,
            steer_rate,
        ]

    z0 = [states.x[0], states.y[0], states.theta[0], cart_heading(0.0)[0], states.steer[0]]
    sol = solve_ivp(rhs, (0.0, T_END), z0, t_eval=grid, rtol=1e-11, atol=1e-10)
    assert sol.success
    x, y, th, thc, psi = sol.y
    hitch = np.stack([x - b * np.cos(th), y - b * np.sin(th)])
    cart_sim = hitch - HITCH_LENGTH * np.stack([np.cos(thc), np.sin(thc)])
    cart_ref = np.stack([cart_jet(grid)[0][0], cart_jet(grid)[1][0]])
    extent = np.ptp(cart_ref, axis=1).max()
    rel_err = np.abs(cart_sim - cart_ref).max() / extent
    assert rel_err < 1e-6, rel_err
    # The tractor's own output and, for the car, the steering state are recovered too.
    assert np.abs(np.stack([x, y]) - np.stack([states.x, states.y])).max() / extent < 1e-6
    if model == "car":
        assert np.abs(psi - states.steer).max() < 1e-6


def test_maps_are_paper_equations_for_time_parameter():
    """With sigma = t the maps reduce to eqs 20-23 (correct derivative of eq. 21)."""
    t = np.linspace(0.0, 30.0, 50)
    p = cart_jet(t)
    (x1, x2, x3), (y1, y2, y3) = p[0][1:4], p[1][1:4]
    s = F.vehicle_states(p, WHEELBASE)
    q = x1**2 + y1**2
    c = x1 * y2 - x2 * y1
    np.testing.assert_allclose(s.theta, np.arctan2(y1, x1))  # eq. 20
    np.testing.assert_allclose(s.steer, np.arctan(WHEELBASE * c / q**1.5))  # eqs 21, 29
    np.testing.assert_allclose(s.speed, np.sqrt(q))  # eq. 22
    dc = x1 * y3 - x3 * y1
    dq = 2 * (x1 * x2 + y1 * y2)
    dkappa = dc / q**1.5 - 1.5 * c * dq / q**2.5
    expected = WHEELBASE * dkappa / (1 + (WHEELBASE * c / q**1.5) ** 2)
    np.testing.assert_allclose(s.steer_rate, expected, rtol=1e-10)  # eq. 23, corrected
    np.testing.assert_allclose(s.yaw_rate, c / q)  # eq. 28 / 33


def test_sigma_parameterisation_scales_inputs_and_survives_standstill():
    """Geometry from sigma-derivatives is independent of the rate; inputs vanish at rest."""
    sigma = np.linspace(0.0, 30.0, 20)
    p = cart_jet(sigma)
    rate = np.where(sigma < 10, 0.0, 1.7)  # standing still for the first third
    a = F.vehicle_states(p, WHEELBASE, sigma_rate=rate)
    b = F.vehicle_states(p, WHEELBASE)
    np.testing.assert_allclose(a.steer, b.steer)
    np.testing.assert_allclose(a.theta, b.theta)
    assert np.all(np.isfinite(a.steer_rate))
    assert np.all(a.speed[sigma < 10] == 0.0)
    np.testing.assert_allclose(a.yaw_rate[sigma >= 10], 1.7 * b.yaw_rate[sigma >= 10])


def test_singular_output_is_reported():
    t = np.linspace(0, 1, 5)
    still = ([np.ones_like(t), np.zeros_like(t)], [np.zeros_like(t), np.zeros_like(t)])
    with pytest.raises(F.FlatnessSingularity, match="sample 0"):
        F.check_regular(still, "cart")


def test_jets_match_casadi_and_numpy():
    casadi = pytest.importorskip("casadi")
    t = np.linspace(0.0, 20.0, 7)
    p = cart_jet(t)
    num = F.vehicle_states(F.kingpin_tractor(p, HITCH_LENGTH)[0], WHEELBASE)
    sym = [[casadi.DM(a) for a in comp] for comp in p]
    cas = F.vehicle_states(F.kingpin_tractor((sym[0], sym[1]), HITCH_LENGTH)[0], WHEELBASE)
    np.testing.assert_allclose(np.asarray(cas.steer).ravel(), num.steer, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(cas.steer_rate).ravel(), num.steer_rate, rtol=1e-10)
