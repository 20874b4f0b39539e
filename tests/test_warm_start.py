"""The receding windows' warm start (formation.warm_start, PlannerConfig.warm_start)."""

from pathlib import Path

import numpy as np
import pytest

from graincart.field import load_track
from graincart.field.synthetic import default_trajectory
from graincart.planners import formation as FM
from graincart.planners.formation import shift_polynomial, warm_start
from graincart.vehicles import full_scale, preset


def _values(coeffs, tau):
    return np.polynomial.polynomial.polyval(tau, coeffs)


def test_warm_start_follows_the_previous_deviation_and_holds_its_end():
    # A previous quartic over its window, seen from the next window (half advance): the new
    # window covers it up to tau = 0.5.
    prev = np.array([[0.3, -0.4, 0.9, -1.2, 0.6], [-0.2, 0.5, -0.3, 0.8, -0.5]])
    shifted = np.stack([shift_polynomial(c, 0.5, 1.0) for c in prev])
    n_fixed = 3  # continuity up to the second derivative
    free = warm_start(shifted, n_fixed, overlap=0.5)
    coeffs = np.hstack([shifted[:, :n_fixed], free.reshape(2, -1)])
    tau = np.linspace(0.0, 1.0, 201)
    target = np.stack([_values(c, np.minimum(tau, 0.5)) for c in shifted])
    start = np.stack([_values(c, tau) for c in coeffs])
    raw = np.stack([_values(c, tau) for c in shifted])
    # Closer to "follow, then hold" than the raw shifted polynomial, which extrapolates.
    assert np.abs(start - target).max() < 0.5 * np.abs(raw - target).max()
    # The kept coefficients give the same value, slope and curvature at the junction.
    assert coeffs[:, :n_fixed] == pytest.approx(shifted[:, :n_fixed])


def test_a_deviation_the_window_can_hold_is_kept_exactly():
    shifted = np.array([[0.7, 0.0, 0.0, 0.0, 0.0], [-0.1, 0.0, 0.0, 0.0, 0.0]])
    assert warm_start(shifted, 1, overlap=0.5) == pytest.approx(np.zeros(8), abs=1e-12)
    assert warm_start(shifted, 0, overlap=0.5) == pytest.approx(
        np.r_[0.7, 0, 0, 0, 0, -0.1, 0, 0, 0, 0], abs=1e-12
    )


def _receding_pass(length_m: float = 240.0):
    """The first ``length_m`` of the default path: a straight run into the headland turn."""
    traj = default_trajectory()
    s0 = float(traj.sigma(traj.t_start)[0])
    t_grid = traj.sample_times(4000)
    t1 = float(np.interp(s0 + length_m, traj.sigma(t_grid), t_grid))
    return traj.window(traj.t_start, t1)


def test_warm_started_receding_windows_reach_the_cold_plan():
    """Each window after the first starts from the previous solution shifted to it; the
    optimum is the zero start's: same windows, feasibility and continuity, objectives
    within the solver's tolerance, and every window passes the independent check."""
    traj, vehicles = _receding_pass(), full_scale()
    common = {"window_m": 80.0, "commit_m": 40.0}
    warm = FM.plan_formation(traj, vehicles, config=FM.PlannerConfig(**common))
    cold_cfg = FM.PlannerConfig(**common, warm_start=False)
    cold = FM.plan_formation(traj, vehicles, config=cold_cfg)
    assert warm.feasible and cold.feasible and len(warm.windows) >= 4
    assert [w.attempt for w in warm.windows] == ["cold"] + ["warm"] * (len(warm.windows) - 1)
    assert {w.attempt for w in cold.windows} == {"cold"}
    for a, b in zip(warm.windows, cold.windows, strict=True):
        assert (a.sigma0, a.sigma1, a.continuity) == pytest.approx(
            (b.sigma0, b.sigma1, b.continuity)
        )
        assert a.objective == pytest.approx(b.objective, rel=1e-5, abs=1e-9)
        assert not FM.check_window(
            traj, a.coeffs, a.sigma0, a.sigma1, vehicles, warm.offset, warm.config
        )


def test_a_failed_warm_solve_falls_back_to_the_zero_start(monkeypatch):
    """A warm start the solver cannot recover from (far outside the deviation radius):
    each window falls back to the zero start and the plan is the cold plan."""
    traj, vehicles = _receding_pass(160.0), full_scale()
    common = {"window_m": 80.0, "commit_m": 40.0}
    cold = FM.plan_formation(traj, vehicles, config=FM.PlannerConfig(**common, warm_start=False))
    monkeypatch.setattr(FM, "warm_start", lambda shifted, *_: np.full(2 * (5 - 3), 1e6))
    plan = FM.plan_formation(traj, vehicles, config=FM.PlannerConfig(**common))
    assert plan.feasible and {w.attempt for w in plan.windows} == {"cold"}
    for a, b in zip(plan.windows, cold.windows, strict=True):
        np.testing.assert_allclose(a.coeffs, b.coeffs, rtol=1e-6, atol=1e-9)


TRACKS = Path(__file__).resolve().parents[2] / "shared" / "data" / "tracks"


def test_a_failed_solve_does_not_fail_the_windows_after_it():
    """FarmerI 2016 pass 7: the window at 50 m cannot keep the first one's curvature (its
    C2 solves fail, C1 holds). qpOASES hot-starts each QP from the last one; from the
    failed solves' state the next windows' C2 solves failed as well, warm or cold, so
    every later window lost its C2 junction. From a fresh memory they hold C2, warm."""
    path = TRACKS / "FarmerI_YE_YLD_2016_henrys.zip"
    if not path.exists():
        pytest.skip(f"../shared/data not found: {path}")
    chosen = load_track(path, assume_speed_m_s=2.0).select(pass_index=7)
    traj = chosen.trajectory()
    t_grid = traj.sample_times(4000)
    s0 = float(traj.sigma(traj.t_start)[0])
    part = traj.window(traj.t_start, float(np.interp(s0 + 260.0, traj.sigma(t_grid), t_grid)))
    config = FM.PlannerConfig(window_m=100.0, commit_m=50.0)
    plan = FM.plan_formation(part, preset("full-scale"), config=config)
    assert plan.feasible
    kept = [(w.attempt, w.continuity) for w in plan.windows]
    assert kept[1] == ("cold", 1)  # C2 fails here: the failed solves come first
    assert kept[2:] == [("warm", 2)] * (len(kept) - 2) and len(kept) >= 4
