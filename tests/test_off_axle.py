"""Formation planning with an off-axle hitch (fig. 1c/d): the tractor heading solves the
hitch ODE on the window's samples and the plan drives the kinematic model it claims (the
constraint checks and CasADi = SLSQP run for both mounts in test_formation.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from graincart.field.synthetic import default_trajectory
from graincart.planners import flatness as F
from graincart.planners import formation as FM
from graincart.vehicles import full_scale

VEHICLES = full_scale(mount="off_axle")
OFFSET = tuple(float(v) for v in VEHICLES.nominal_offset())


def _samples(traj, n=100, start_m=0.0, length_m=100.0):
    s0 = float(traj.sigma(traj.t_start)[0]) + start_m
    return FM.WindowSamples.from_trajectory(traj, s0, s0 + length_m, n)


def _hitch(samples, coeffs=None):
    """Hitch-point jet (order 2) at the samples; it does not depend on the mount."""
    coeffs = np.zeros(10) if coeffs is None else coeffs
    return FM._hitch_jets(coeffs, samples, VEHICLES, OFFSET)["hitch"]


def test_sample_headings_match_an_adaptive_ode_solver():
    """At 2 b, 1 b and 8 b per step, on the 100 m around the default path's second corner,
    against solve_ivp (rtol 1e-11) from the same terminal heading; the error is largest near
    the end, where the terminal guess acts."""
    traj, b = default_trajectory(), VEHICLES.hitch_offset

    def hitch_at(sigma):
        jet = FM.J.from_stack(traj.path_derivatives(sigma, order=4))
        return _hitch(FM.WindowSamples(sigma, sigma, 1.0, jet))

    exact = None
    for n, far, near in ((100, 5e-5, 1e-5), (200, 2e-6, 1e-6), (26, 1e-3, 1e-3)):
        samples = _samples(traj, n, start_m=200.0)
        step = samples.length / (n - 1)
        theta = F.off_axle_headings(_hitch(samples), step, b)
        if exact is None:  # the terminal heading is the same: the last sample is the same
            span = (samples.sigma[0], samples.sigma[-1])
            exact = F.off_axle_heading(hitch_at, span, theta[-1], b)
        err = np.abs(theta - exact(samples.sigma))
        assert err.max() <= far, (n, err.max())
        assert err[: int(0.6 * n)].max() <= near, (n, err[: int(0.6 * n)].max())
        residual = F.off_axle_collocation(theta, _hitch(samples), b, step)
        assert np.abs(residual).max() <= 1e-12


def test_steady_circle_heading_is_exact():
    """On a circle of radius r the bounded heading leads the hitch path by asin(b / r)."""
    r, b, n = 9.0, VEHICLES.hitch_offset, 60
    s = np.linspace(0.0, 20.0, n)
    a = s / r
    jet = (
        [r * np.sin(a), np.cos(a), -np.sin(a) / r],
        [r - r * np.cos(a), np.sin(a), np.cos(a) / r],
    )
    theta = F.off_axle_headings(jet, s[1] - s[0], b)
    np.testing.assert_allclose(theta - a, math.asin(b / r), atol=1e-12)


def test_heading_gradient_matches_finite_differences():
    traj = default_trajectory()
    samples = _samples(traj)
    cfg = FM.PlannerConfig()
    solver = FM.CasadiSolver(VEHICLES, OFFSET, cfg)
    x = np.array([0.3, 0.1, -1.5, 2.4, -1.1, 0.5, 0.0, 0.8, -1.4, 0.7])
    step, b = samples.length / 99, VEHICLES.hitch_offset

    def headings(xx):
        return F.off_axle_headings(_hitch(samples, xx), step, b)

    gradient = solver.heading_gradient(samples, np.zeros((2, 0)), x, headings(x))
    h = 1e-6
    fd = np.column_stack(
        [(headings(x + h * e) - headings(x - h * e)) / (2 * h) for e in np.eye(len(x))]
    )
    np.testing.assert_allclose(gradient, fd, atol=1e-7)


def test_the_plan_keeps_its_sample_headings_and_its_own_optimum(window_plan):
    """The constraint and CasADi = SLSQP checks run for this mount in test_formation.py."""
    plan, kingpin = window_plan("off_axle"), window_plan("kingpin")
    assert plan.feasible, [str(v) for v in plan.violations]
    heading = plan.windows[0].tractor_heading
    assert heading is not None and heading.shape == (plan.config.n_points,)
    # The hitch offset moves the tractor 0.5 m: a different geometry, a different optimum.
    assert abs(kingpin.windows[0].objective - plan.windows[0].objective) > 1e-3


def test_integrating_the_plan_inputs_recovers_its_cart(window_plan, window):
    """Tractor speed and yaw rate from the plan drive the off-axle kinematics (tractor
    unicycle, hitch b behind its axle, cart axle l behind the hitch); the integrated cart
    axle follows the plan's within 1 mm over 100 m (the ODE rule's error, not the model's)."""
    plan, b, l = window_plan("off_axle"), VEHICLES.hitch_offset, VEHICLES.cart.hitch_length
    t = window.sample_times(300)
    s = plan.states(t)

    def rhs(time, z):
        x, y, th, th_cart = z
        u = plan.states(np.array([time]))
        v, w = float(u.tractor.speed[0]), float(u.tractor.yaw_rate[0])
        hx = v * math.cos(th) + w * b * math.sin(th)
        hy = v * math.sin(th) - w * b * math.cos(th)
        turn = (math.cos(th_cart) * hy - math.sin(th_cart) * hx) / l
        return [v * math.cos(th), v * math.sin(th), w, turn]

    z0 = [s.tractor.x[0], s.tractor.y[0], s.tractor.theta[0], s.cart.theta[0]]
    sol = solve_ivp(rhs, (t[0], t[-1]), z0, t_eval=t, rtol=1e-10, atol=1e-10)
    x, y, th, th_cart = sol.y
    cart_x = x - b * np.cos(th) - l * np.cos(th_cart)
    cart_y = y - b * np.sin(th) - l * np.sin(th_cart)
    assert np.hypot(cart_x - s.cart.x, cart_y - s.cart.y).max() < 1e-3


def test_receding_windows_keep_the_tractor_heading_nearly_continuous():
    """Headings are not tied across windows (that equation's sensitivity to the free
    coefficients is ~2e-5 rad per unit); a C2 deviation keeps the jump at a window's start
    small all the same."""
    traj = default_trajectory()
    s0 = float(traj.sigma(traj.t_start)[0])
    grid = traj.sample_times(4000)
    part = traj.window(traj.t_start, float(np.interp(s0 + 200.0, traj.sigma(grid), grid)))
    cfg = FM.PlannerConfig(window_m=80.0, commit_m=40.0)
    plan = FM.plan_formation(part, VEHICLES, config=cfg)
    assert plan.feasible and len(plan.windows) >= 3
    for w in plan.windows[1:]:
        left, right = plan.tractor_heading(np.array([w.sigma0 - 1e-9, w.sigma0 + 1e-9]))
        assert abs(left - right) < 1e-4, (w.sigma0, left - right)


def test_samples_too_far_apart_for_the_heading_rule_are_refused(window):
    """20 samples over 100 m are 5.3 m apart, more than 8 b: a clear error, not a bad plan."""
    with pytest.raises(FM.PlannerError, match=r"n_points=20 .* n_points >= 27 "):
        FM.plan_formation(window, VEHICLES, config=FM.PlannerConfig(n_points=20))
