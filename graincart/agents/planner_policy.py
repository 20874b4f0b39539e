"""The baseline policy: the flatness + CasADi formation plan, tracked by Samson's controller.

``FlatnessPlannerPolicy(env)`` reads the privileged scenario from a made ``GrainCart-v0``
(the combine trajectory, the vehicles, the offset), plans the formation once (eq. 13 in
receding windows, :func:`graincart.planners.formation.plan_formation`), samples the
tractor's reference (eqs 10-12, 18-29) and, each step, turns the Samson control law
(eqs 30-33, k1 = k2 = k3 = 0.5) on the tractor's GNSS fix and heading into the env's
action. It has the ``predict`` signature of a stable-baselines3 model so the benchmark
treats both the same way.

The unload-cycle tasks (``task=`` "approach", "depart", "even-fill") add the manoeuvres of
:mod:`graincart.agents.manoeuvres` round the formation: a route and a merge into the slot,
a peel away once the auger stops, the slot shifted so the spout meets the moving aim point.
The formation reference stands while the combine waits with a full tank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from graincart.agents import manoeuvres
from graincart.planners.formation import FormationPlan, PlannerConfig, plan_formation
from graincart.planners.routes import RouteError
from graincart.planners.tracking import SamsonGains, VehicleReference, samson_control

#: Receding windows for field-length tracks: 100 m planned, 50 m committed, 1 m samples.
DEFAULT_CONFIG = PlannerConfig(window_m=100.0, commit_m=50.0, n_points=100)


class PlannerPolicyError(RuntimeError):
    """The planner found no feasible formation plan for the env's scenario."""


@dataclass(frozen=True)
class _PlanKey:
    trajectory: int
    vehicles: object
    offset: tuple
    config: PlannerConfig
    spans: tuple | None


_PLANS: dict[_PlanKey, FormationPlan] = {}


def cached_plan(trajectory, vehicles, offset, config: PlannerConfig = DEFAULT_CONFIG, spans=None):
    """The formation plan for a scenario (on its followable ``spans``, None: all of it),
    computed once per process."""
    spans = None if spans is None else _clipped(spans, trajectory)
    key = _PlanKey(id(trajectory), vehicles, tuple(offset), config, spans)
    if key not in _PLANS:
        _PLANS[key] = plan_formation(
            trajectory, vehicles, offset=offset, config=config, spans=spans
        )
    return _PLANS[key]


def _clipped(spans, trajectory) -> tuple:
    """The spans within the trajectory's time range."""
    t0, t1 = trajectory.t_start, trajectory.t_end
    return tuple(
        replace(s, t0=max(s.t0, t0), t1=min(s.t1, t1)) for s in spans if s.t1 > t0 and s.t0 < t1
    )


class FlatnessPlannerPolicy:
    """Plan with the formation planner, track with Samson, output the env's action.

    Args:
        env: a made ``GrainCart-v0`` (wrappers allowed); one env, not a vector env.
        config: planner settings (default :data:`DEFAULT_CONFIG`).
        gains: Samson gains (default 0.5, 0.5, 0.5 as in the paper).
        reference_dt: spacing of the sampled tractor reference [s].

    Raises:
        PlannerPolicyError: the scenario has no feasible plan (the message lists where).
    """

    def __init__(
        self,
        env,
        *,
        config: PlannerConfig = DEFAULT_CONFIG,
        gains: SamsonGains | None = None,
        reference_dt: float = 0.05,
    ):
        base = env.unwrapped
        self.env = base
        self.vehicles = base.vehicles
        self.gains = gains or SamsonGains()
        traj = base.combine_trajectory
        spans = getattr(getattr(base, "task", None), "spans", None)
        self.plan = cached_plan(traj, self.vehicles, base.offset, config, spans)
        if not self.plan.feasible:
            last = self.plan.windows[-1]
            lines = "; ".join(str(v) for v in self.plan.violations[:5])
            raise PlannerPolicyError(
                f"no feasible formation plan for this scenario: window {last.sigma0:.0f}-"
                f"{last.sigma1:.0f} m along the path (continuity kept: {last.continuity}): "
                f"{lines}"
            )
        t = np.arange(traj.t_start, traj.t_end, reference_dt)
        t = np.append(t, traj.t_end)
        s = self.plan.states(t)
        self.reference = VehicleReference.from_arrays(
            t,
            s.tractor.x,
            s.tractor.y,
            theta=np.unwrap(s.tractor.theta),
            v=s.tractor.speed,
            omega=s.tractor.yaw_rate,
        )

        task = getattr(base, "task", None)
        self.task_name = getattr(getattr(task, "scenario", None), "task", "follow")
        self._phase = None  # the cycle manoeuvre under way, set at each episode's start
        self._last_time = math.inf

    def _slot(self, tau: float):
        """(pose, v, w) of the formation's tractor reference at track time ``tau`` (v and w
        zero while the combine waits with a full tank); even-fill: shifted so that the spout
        meets the aim point."""
        x, y, th, v, w = self.reference.at(tau)
        if self.env.world.combines[0].state == "idle":
            v = w = 0.0
        pose = (x, y, th)
        if self.task_name == "even-fill":
            back = self.env.task.aim_x() - self.vehicles.cart.bin_center_x
            pose = manoeuvres.shifted(pose, back, 0.0)
        return pose, v, w

    def _cycle_reference(self, st, pose):
        """(pose, v, w) to track in an unload-cycle task, or None to track the slot."""
        task, t = self.env.task, st.time_s
        scale = getattr(task, "scale", 1.0)
        if t < self._last_time:  # a new episode
            self._phase = None
            if self.task_name == "approach":
                try:
                    route = manoeuvres.approach_route(
                        task, pose, lambda tau: self._slot(tau)[0], scale
                    )
                except RouteError as err:
                    raise PlannerPolicyError(f"approach: {err}") from None
                cruise = manoeuvres.CRUISE_M_S * math.sqrt(scale)
                ref = manoeuvres.timed_route(route, t, 0.0, st.combine_speed, cruise)
                self._phase = ("route", ref)
        self._last_time = t
        if self.task_name == "depart" and self._phase is None and task.released():
            try:
                route = manoeuvres.peel_route(task, pose, scale)
            except RouteError as err:
                raise PlannerPolicyError(f"depart: {err}") from None
            cruise = st.combine_speed + 1.0
            ref = manoeuvres.timed_route(route, t, max(st.tractor_v, 0.5), 0.0, cruise)
            self._phase = ("peel", ref)
        if self._phase is None:
            return None
        kind, plan = self._phase
        if kind == "merge":
            if plan.done(t):
                self._phase = None
                return None
            rate = 0.0 if self.env.world.combines[0].state == "idle" else st.speed_scale
            return plan.reference(t, lambda dt: self._slot(st.tau + rate * dt)[0])
        end = (plan.x[-1], plan.y[-1], plan.theta[-1])
        passed = math.dist(pose[:2], end[:2]) < 10.0 and manoeuvres.offsets(pose, end)[0] < 0.0
        if kind == "route" and (t >= plan.t[-1] or passed):
            # At (or past) the route's end behind the slot: merge, or dock where the combine
            # will stand if it stops with a full tank during the merge.
            slot = self._slot(st.tau)[0]
            merge = manoeuvres.Merge.start(t, pose, slot, scale)
            tau_full = task.full_tank_tau()
            moving = self.env.world.combines[0].state != "idle"
            dock = None
            if moving and tau_full < st.tau + merge.seconds + 2.0:
                slot_full = self._slot(tau_full)[0]
                cruise = manoeuvres.DOCK_CRUISE_M_S * math.sqrt(scale)
                v0 = max(st.tractor_v, 0.0)
                dock = manoeuvres.dock_reference(t, pose, v0, slot_full, self.vehicles, cruise)
            self._phase = ("merge", merge) if dock is None else ("dock", dock)
            return self._cycle_reference(st, pose)
        if kind == "dock" and (t >= plan.t[-1] or st.spout_inside):
            self._phase = None
            return None
        x, y, th, v, w = plan.at(min(t, plan.t[-1]))
        return (x, y, th), (v if t < plan.t[-1] else 0.0), w

    def action(self) -> np.ndarray:
        """The action for the env's current state."""
        st = self.env.world.state()
        tr = self.vehicles.tractor
        pose = (st.gnss[2], st.gnss[3], st.tractor_theta)
        target = None if self.task_name == "follow" else self._cycle_reference(st, pose)
        gains = self.gains
        if target is None:
            (x_ref, y_ref, th_ref), v_ref, w_ref = self._slot(st.tau)
        else:
            (x_ref, y_ref, th_ref), v_ref, w_ref = target
            gains = manoeuvres.MANOEUVRE_GAINS
        if self.task_name != "follow":  # routes and the pymunk angle may differ by 2 pi k
            th_ref = pose[2] + math.remainder(float(th_ref) - pose[2], 2.0 * math.pi)
        v, omega = samson_control(pose, (x_ref, y_ref, th_ref), v_ref, w_ref, gains)
        v = float(np.clip(v, 0.0, tr.max_speed))
        if self.vehicles.tractor_model == "car":
            steer = math.atan2(float(omega) * tr.wheelbase, max(v, 1e-3))
            turn = steer / tr.max_steer
        else:
            turn = float(omega) / tr.max_yaw_rate
        return np.clip(np.array([2.0 * v / tr.max_speed - 1.0, turn], np.float32), -1.0, 1.0)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3-style: returns (action, state); the observation is not needed (privileged)."""
        del observation, episode_start, deterministic
        return self.action(), state
