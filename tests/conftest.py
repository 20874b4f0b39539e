"""Fixtures shared by the formation-planner tests."""

from __future__ import annotations

import numpy as np
import pytest

from graincart.field.synthetic import default_trajectory
from graincart.planners import formation as FM
from graincart.vehicles import full_scale


@pytest.fixture(scope="session")
def window():
    """100 m of the default finishing pass (its start, where the nominal plan collides)."""
    traj = default_trajectory()
    s0 = float(traj.sigma(traj.t_start)[0])
    grid = traj.sample_times(2000)
    return traj.window(traj.t_start, float(np.interp(s0 + 100.0, traj.sigma(grid), grid)))


@pytest.fixture(scope="session")
def window_plan(window):
    """``window_plan(mount, solver)``: the full-scale plan of ``window``, made once."""
    made = {}

    def plan(mount: str, solver: str = "casadi") -> FM.FormationPlan:
        if (mount, solver) not in made:
            vehicles, config = full_scale(mount=mount), FM.PlannerConfig(solver=solver)
            made[mount, solver] = FM.plan_formation(window, vehicles, config=config)
        return made[mount, solver]

    return plan
