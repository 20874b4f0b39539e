"""Formation planner (eq. 13): nominal collides, optimised satisfies every constraint,
CasADi and SLSQP agree (kingpin and off-axle hitch), infeasibility is reported with where
and why."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graincart.field.synthetic import default_trajectory
from graincart.planners import formation as FM
from graincart.vehicles import VehicleError, full_scale


@pytest.fixture(scope="module", params=["kingpin", "off_axle"])
def plans(request, window_plan):
    """CasADi and SLSQP plans of the 100 m window, for both hitch mounts (fig. 1)."""
    return {name: window_plan(request.param, name) for name in ("casadi", "slsqp")}


def test_nominal_collides_and_optimised_does_not(plans, window):
    plan = plans["casadi"]
    assert plan.feasible, [str(v) for v in plan.violations]
    t = window.sample_times(500)  # five times denser than the optimiser's samples
    assert len(plan.collision_times(t, nominal=True)) > 0
    assert len(plan.collision_times(t)) == 0


def test_every_constraint_holds_at_every_sample(plans, window):
    plan = plans["casadi"]
    vs = plan.vehicles
    t = window.sample_times(500)
    s = plan.states(t)
    assert np.abs(s.tractor.steer).max() <= vs.tractor.max_steer
    assert np.abs(s.hitch).max() <= vs.max_hitch
    spout_gap = np.linalg.norm(s.spout - s.bin_center, axis=1)
    assert spout_gap.max() <= vs.cart.spout_radius + 1e-6
    qx, qy = plan.deviation_jets(window.sigma(t), order=0)
    assert np.hypot(qx[0], qy[0]).max() <= vs.deviation_radius + 1e-6
    gaps, _ = FM.pair_gaps(plan.poses(t), vs)
    assert gaps.min() >= 0.0


def test_casadi_and_slsqp_agree_on_the_optimum(plans, window):
    # The same objective and the same deviation path (within 1 mm over the window). Not the
    # same coefficients: the polynomial basis is ill-conditioned, and on the off-axle mount
    # coefficients 2e-3 apart trace paths 3e-5 m apart (scipy 1.17.1, casadi 3.8.2).
    a, b = plans["casadi"], plans["slsqp"]
    assert a.windows[0].objective == pytest.approx(b.windows[0].objective, rel=1e-6)
    sigma = np.linspace(*[float(x) for x in window.sigma([window.t_start, window.t_end])], 400)
    (ax, ay), (bx, by) = a.deviation_jets(sigma, order=0), b.deviation_jets(sigma, order=0)
    assert np.hypot(ax[0] - bx[0], ay[0] - by[0]).max() < 1e-3


def test_minimax_objective_is_the_largest_deviation(plans, window):
    plan = plans["casadi"]
    sigma = np.linspace(*[float(x) for x in window.sigma([window.t_start, window.t_end])], 100)
    qx, qy = plan.deviation_jets(sigma, order=0)
    assert plan.windows[0].objective == pytest.approx(np.max(qx[0] ** 2 + qy[0] ** 2), rel=1e-5)


def test_receding_windows_are_continuous():
    traj = default_trajectory()
    cfg = FM.PlannerConfig(window_m=80.0, commit_m=40.0, continuity=2)
    s0 = float(traj.sigma(traj.t_start)[0])
    t_grid = traj.sample_times(4000)
    t1 = float(np.interp(s0 + 200.0, traj.sigma(t_grid), t_grid))
    plan = FM.plan_formation(traj.window(traj.t_start, t1), full_scale(), config=cfg)
    assert plan.feasible and len(plan.windows) >= 3
    for w in plan.windows[1:]:
        left = plan.deviation_jets(np.array([w.sigma0 - 1e-7]), order=2)
        right = plan.deviation_jets(np.array([w.sigma0 + 1e-7]), order=2)
        for d in range(3):
            assert left[0][d][0] == pytest.approx(right[0][d][0], abs=1e-4)
            assert left[1][d][0] == pytest.approx(right[1][d][0], abs=1e-4)


def test_relaxed_continuity_rescues_a_window_and_keeps_what_it_records():
    """On the S-curve, the second 100 m window cannot inherit the first one's curvature of
    the deviation: strict C2 windows fail, relaxing that junction plans the whole pass."""
    from graincart.field.synthetic import s_curve

    traj, vehicles = s_curve(), full_scale()
    strict = FM.PlannerConfig(window_m=100.0, commit_m=50.0, relax_continuity=False)
    assert not FM.plan_formation(traj, vehicles, config=strict).feasible
    plan = FM.plan_formation(traj, vehicles, config=FM.PlannerConfig(window_m=100.0, commit_m=50.0))
    assert plan.feasible
    kept = [w.continuity for w in plan.windows]
    assert kept[0] is None and min(kept[1:]) < 2
    for w in plan.windows[1:]:
        left = plan.deviation_jets(np.array([w.sigma0 - 1e-7]), order=2)
        right = plan.deviation_jets(np.array([w.sigma0 + 1e-7]), order=2)
        for d in range(w.continuity + 1):
            for axis in (0, 1):
                assert left[axis][d][0] == pytest.approx(right[axis][d][0], abs=1e-4)


def test_infeasible_plan_says_which_constraint_fails_where(window):
    """A 0.2 m deviation radius cannot clear the header: the plan reports, never pretends."""
    vs = full_scale(deviation_radius=0.2)
    plan = FM.plan_formation(window, vs)
    assert not plan.feasible
    assert plan.violations
    kinds = {v.constraint for v in plan.violations}
    assert kinds & {"collision", "deviation"}
    v = plan.violations[0]
    assert window.t_start <= v.time_s <= window.t_end
    assert math.isfinite(v.value) and str(v).startswith(v.constraint)
    failed = [w for w in plan.windows if not w.feasible]
    status = failed[0].status  # the SQP fails: the values are the nominal formation's
    assert status != "Solve_Succeeded" and v.solver_status == status and v.nominal
    assert f"(solver: {status}; values of the nominal formation)" in str(v)
    assert not np.any(failed[0].coeffs), "a failed window keeps no diverged iterate"
    assert plan.windows[-1].sigma1 == pytest.approx(float(window.sigma(window.t_end)[0]))


def test_shift_polynomial_is_exact():
    rng = np.random.default_rng(0)
    c = rng.normal(size=5)
    shifted = FM.shift_polynomial(c, 0.3, 0.7)
    u = np.linspace(0, 1, 11)
    np.testing.assert_allclose(np.polyval(shifted[::-1], u), np.polyval(c[::-1], 0.3 + 0.7 * u))


def test_bad_inputs_raise_clear_errors(window):
    with pytest.raises(VehicleError, match="inside the combine"):
        FM.plan_formation(window, full_scale(), offset=(0.0, 1.0))
    with pytest.raises(FM.PlannerError, match="order"):
        FM.PlannerConfig(order=0)
    with pytest.raises(FM.PlannerError, match="solver"):
        FM.PlannerConfig(solver="cfsqp")
    with pytest.raises(FM.PlannerError, match="window_m"):
        FM.PlannerConfig(window_m=-1.0)


def _recorded(solver):
    """``solver`` whose ``solve`` records the number of samples of each NLP call."""
    calls = []
    inner = solver.solve

    def solve(prob):
        calls.append(len(prob.samples.tau))
        return inner(prob)

    solver.solve = solve
    return solver, calls


def _screened_and_full(window, n_points, sample_slots=FM.PlannerConfig.sample_slots):
    """Window solves with ``sample_slots`` and of the full problem: (config, [(Window, bad,
    NLP sizes)]) for screened, then full."""
    traj, vs = window, full_scale()
    offset = tuple(float(v) for v in vs.nominal_offset())
    s0, s1 = (float(x) for x in traj.sigma([traj.t_start, traj.t_end]))
    samples = FM.WindowSamples.from_trajectory(traj, s0, s1, n_points)
    times = FM._time_of_sigma(traj, samples.sigma)
    out = []
    for slots in (sample_slots, None):
        cfg = FM.PlannerConfig(n_points=n_points, sample_slots=slots)
        solver, calls = _recorded(FM.CasadiSolver(vs, offset, cfg))
        win, bad = FM._solve_window(
            solver, samples, np.zeros((2, 0)), np.zeros(10), vs, offset, cfg, times
        )
        out.append((win, bad, calls))
    return out


def test_a_failed_nlp_solve_reports_sqpmethods_status_and_the_next_converges(window):
    """CasadiSolver.solve reads the status of a failed solve (sqpmethod raises on it): at
    an iteration limit of 2 from the zero start, Maximum_Iterations_Exceeded and that
    iterate; the same NLP then converges from the start again (a fresh qpOASES memory)."""
    traj, vs = window, full_scale()
    offset = tuple(float(v) for v in vs.nominal_offset())
    s0, s1 = (float(x) for x in traj.sigma([traj.t_start, traj.t_end]))
    samples = FM.WindowSamples.from_trajectory(traj, s0, s1, 100)
    fixed, subset = np.zeros((2, 0)), np.arange(0, 100, 9)
    affine = FM._affine_columns(samples, fixed, 5, offset)
    gaps, _ = FM.pair_gaps(FM.formation_poses(np.zeros(10), samples, vs, offset), vs)
    slots = FM.slots_from_gaps(gaps[subset], vs, 6, vs.clearance_margin)
    outcomes = []
    for max_iter in (2, 50):
        solver = FM.CasadiSolver(vs, offset, FM.PlannerConfig(max_iter=max_iter))
        for _ in range(2):  # the second solve runs on the memory the first left
            prob = FM._Problem(
                FM._subsample(samples, subset),
                fixed,
                slots,
                np.zeros(10),
                subset=subset,
                affine=affine,
            )
            outcomes.append(solver.solve(prob))
    (x_a, _, failed), (x_b, _, again), (x_c, z, solved), (_, _, solved_again) = outcomes
    assert failed == again == "Maximum_Iterations_Exceeded"
    np.testing.assert_array_equal(x_a, x_b)  # the failure's memory was not reused
    assert solved == solved_again == FM.SOLVED and np.isfinite(z)
    assert np.abs(x_a - x_c).max() > 1e-3  # the failed iterate is not the optimum


def _assert_same_optimum(screened, full, n_points):
    (win, bad, _), (ref, ref_bad, ref_calls) = screened, full
    assert ref_calls == [n_points] * len(ref_calls) and not ref_bad
    assert win.status == "Solve_Succeeded" and not bad, [str(v) for v in bad]
    assert win.objective == pytest.approx(ref.objective, rel=1e-6)
    np.testing.assert_allclose(win.coeffs, ref.coeffs, atol=1e-4)


def test_screened_solve_reaches_the_full_optimum(window):
    screened, full = _screened_and_full(window, 100)
    assert max(screened[2]) <= FM.PlannerConfig.sample_slots  # never fell back
    _assert_same_optimum(screened, full, 100)


@pytest.mark.slow
def test_screened_solve_reaches_the_full_optimum_at_1000_points(window):
    screened, full = _screened_and_full(window, 1000)
    assert max(screened[2]) <= FM.PlannerConfig.sample_slots
    _assert_same_optimum(screened, full, 1000)


@pytest.mark.parametrize("slots", [5, 14])
def test_window_needing_more_samples_than_slots_falls_back(window, slots):
    """5 slots cannot hold the first subset, 14 not the final one: both solve every sample."""
    screened, full = _screened_and_full(window, 100, sample_slots=slots)
    assert screened[2][-1] == 100
    _assert_same_optimum(screened, full, 100)


def _limit_breaks(plan: FM.FormationPlan, t) -> dict:
    """Independent check on the plan's time-domain states: samples breaking each limit."""
    v = plan.vehicles
    st = plan.states(t)
    qx, qy = plan.deviation_jets(plan.trajectory.sigma(t), order=0)
    gaps, _ = FM.pair_gaps(plan.poses(t), v, v.clearance_margin)
    spout = np.linalg.norm(st.spout - st.bin_center, axis=1)
    return {
        "steer": int((np.abs(st.tractor.steer) > v.tractor.max_steer + 1e-6).sum()),
        "hitch": int((np.abs(st.hitch) > v.max_hitch + 1e-6).sum()),
        "spout": int((spout > v.cart.spout_radius + 1e-6).sum()),
        "deviation": int((np.hypot(qx[0], qy[0]) > v.deviation_radius + 1e-6).sum()),
        "collision": int((gaps.min(axis=1) < -1e-6).sum()),
    }


def test_a_plan_that_holds_only_at_the_solver_samples_is_not_reported_feasible(window):
    """12 samples per 100 m: the solution that holds at its samples overlaps circles between
    them (as FarmerB 2015 pass 2's steering of 1.158 rad, reported feasible, did between its
    first two samples). The plan backs its solver's limits off, checks every window densely
    and retries; what it reports feasible holds at every time."""
    vs, cfg = full_scale(), FM.PlannerConfig(n_points=12)
    s0, s1 = (float(x) for x in window.sigma([window.t_start, window.t_end]))
    samples = FM.WindowSamples.from_trajectory(window, s0, s1, cfg.n_points)
    times = FM._time_of_sigma(window, samples.sigma)
    solver = FM.CasadiSolver(vs, vs.nominal_offset(), cfg)
    args = (np.zeros((2, 0)), np.zeros(10), vs, vs.nominal_offset(), cfg, times)
    win, at_samples = FM._solve_window(solver, samples, *args)
    assert win.status == "Solve_Succeeded" and not at_samples
    between = FM.check_window(window, win.coeffs, s0, s1, vs, vs.nominal_offset(), cfg)
    assert {v.constraint for v in between} == {"collision"}
    plan = FM.plan_formation(window, vs, config=cfg)
    assert plan.feasible  # its solver's limits are backed off (FM.BACKOFF)
    for w in plan.windows:
        assert not FM.check_window(window, w.coeffs, w.sigma0, w.sigma1, vs, plan.offset, cfg)
    breaks = _limit_breaks(plan, np.arange(window.t_start, window.t_end, 0.02))
    assert not any(breaks.values()), breaks


def test_planning_goes_on_past_an_unfollowable_span():
    """Spans: an unfollowable middle span gets a zero-deviation placeholder; the spans on
    either side are planned from fresh starts, and the report covers the whole time."""
    from graincart.planners.followability import Span

    traj = default_trajectory()
    t0, t1 = traj.t_start, traj.t_start + 120.0
    part = traj.window(t0, t1)
    spans = [
        Span(t0, t0 + 50, True),
        Span(t0 + 50, t0 + 60, False, "tight_turn"),
        Span(t0 + 60, t1, True),
    ]
    plan = FM.plan_formation(part, full_scale(), config=FM.PlannerConfig(window_m=100), spans=spans)
    report = plan.span_report()
    assert [s["followable"] for s in report] == [True, False, True]
    assert report[1]["reason"] == "tight_turn" and report[1]["status"] == "unfollowable"
    assert report[0]["t0_s"] == pytest.approx(t0) and report[-1]["t1_s"] == pytest.approx(t1)
    assert plan.followable_s == pytest.approx(110.0, abs=0.5)
    assert plan.feasible and plan.planned_s == pytest.approx(plan.followable_s)
    placeholder = plan.windows[1]
    assert not placeholder.followable and not np.any(placeholder.coeffs)
