"""What the Gymnasium and PettingZoo envs share: the scenario keywords, the world they
build, and the observations, reward terms, info and episode metrics computed from it."""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field, fields
from os import PathLike
from pathlib import Path

import numpy as np
from gymnasium import spaces
from scipy.interpolate import BSpline

from graincart.envs.world import MAX_SPEED_FACTOR, World, WorldState
from graincart.field import load_track, synthetic
from graincart.field.trajectory import Trajectory
from graincart.planners.followability import followable_spans
from graincart.planners.formation import PlannerConfig, plan_formation
from graincart.vehicles import VehicleSet, preset

TRAJECTORIES = ("finishing-pass", "straight", "headland-turn", "s-curve", "speed-changes")
"""Named synthetic combine paths (generated for the full-scale combine)."""
TASKS = ("follow", "approach", "depart", "even-fill")
"""The single-pair tasks (``task=``): follow in formation from a start in formation (the
paper's), and the unload-cycle tasks of :mod:`graincart.envs.cycle`."""
CYCLE_METRICS = (
    "combine_idle_s",
    "crop_run_over_m2",
    "merge_time_s",
    "depart_time_s",
    "fill_evenness",
)
"""Unload-cycle readouts in every info and ``episode_metrics``: None where the task does not
define them (see :meth:`FormationTask.cycle_metrics`)."""
JACKKNIFE_RAD = math.pi / 2
"""|hitch angle| beyond which the episode ends as a jackknife [rad] (Lamiraux-Laumond)."""
SPOUT_SCALE_RADII = 4.0
"""Spout errors are normalised by this many ``cart.spout_radius`` (10 m full-scale)."""
POSITION_SCALE_REACH = 4.0
"""Relative positions are normalised by this many ``|combine.spout_y|`` (26 m full-scale)."""

TRACTOR_REWARD_WEIGHTS = {
    "formation": 1.0,
    "inside": 1.0,
    "transfer": 1.0,
    "spill": -2.0,
    "collision": -100.0,
    "jackknife": -100.0,
    "clearance": -1.0,
    "control_effort": -0.05,
    "violation": -0.5,
}
"""Default weights of the tractor's reward terms (see :meth:`FormationTask.reward_terms`)."""
COMBINE_REWARD_WEIGHTS = {
    "formation": 1.0,
    "inside": 1.0,
    "transfer": 1.0,
    "spill": -2.0,
    "collision": -100.0,
    "slowdown": -1.0,
}
"""Default weights of the combine's reward terms (PettingZoo)."""


def box(n: int) -> spaces.Box:
    """``Box(-1, 1, (n,), float32)``: every observation and action space of the envs."""
    return spaces.Box(-1.0, 1.0, (n,), np.float32)


def check_render_mode(render_mode: str | None, metadata: dict) -> None:
    """ValueError unless ``render_mode`` is None or one of ``metadata["render_modes"]``."""
    if render_mode is not None and render_mode not in metadata["render_modes"]:
        raise ValueError(
            f"render_mode={render_mode!r}: expected None or one of {metadata['render_modes']}"
        )


def check_joint_actions(env_name: str, agents: list[str], actions: dict) -> None:
    """RuntimeError when no episode runs (``agents`` empty), ValueError unless ``actions``
    has exactly one entry per live agent (a PettingZoo parallel ``step``)."""
    if not agents:
        raise RuntimeError(
            f"{env_name}.step() called before reset() or after the episode ended; "
            "call reset() first"
        )
    missing = sorted(set(agents) - set(actions))
    unknown = sorted(set(actions) - set(agents))
    if missing or unknown:
        raise ValueError(
            f"actions need exactly the live agents {agents}: missing {missing}, unknown {unknown}"
        )


_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))
"""Action dtypes whose ``tolist`` gives the float64 values directly."""


def checked_action(action, size: int, name: str = "action") -> list[float]:
    """``action`` as ``size`` floats clipped to [-1, 1]; ValueError naming ``name`` if it
    is not real numbers (strings, complex numbers, objects and booleans are refused, not
    converted), has another shape, or is not finite."""
    if type(action) is np.ndarray and action.dtype in _FLOATS and action.shape == (size,):
        values = action.tolist()  # the float64 values astype would give, without a copy
    else:
        try:
            raw = np.asarray(action)
        except (TypeError, ValueError):  # e.g. ragged nesting
            raw = None
        if raw is None or raw.dtype.kind not in "iuf":
            raise ValueError(f"{name} must be {size} real numbers, got {action!r}")
        a = raw.astype(np.float64)
        if a.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got shape {a.shape}")
        values = a.tolist()
    if not all(map(math.isfinite, values)):
        raise ValueError(f"{name} must be finite, got {values}")
    return [-1.0 if x < -1.0 else 1.0 if x > 1.0 else x for x in values]  # min(max(x, -1), 1)


def weighted(weights: dict[str, float], terms: dict[str, float]) -> float:
    """The reward: ``sum(weights[k] * terms[k])``."""
    return sum([weights[k] * v for k, v in terms.items()])


def check_weights(name: str, weights, defaults: dict[str, float]) -> dict[str, float]:
    """``defaults`` updated with ``weights`` (a mapping of known term names to numbers)."""
    if weights is None:
        return dict(defaults)
    if not hasattr(weights, "items"):
        raise ValueError(f"{name} must be a dict of term -> weight, got {weights!r}")
    unknown = sorted(set(weights) - set(defaults))
    if unknown:
        raise ValueError(f"{name}: unknown reward terms {unknown}; valid terms: {list(defaults)}")
    out = dict(defaults)
    for key, value in weights.items():
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not (number and math.isfinite(value)):
            raise ValueError(f"{name}[{key!r}] must be a finite number, got {value!r}")
        out[key] = float(value)
    return out


@dataclass(frozen=True)
class Scenario:
    """Every scenario keyword of the envs, with its default (see ``GrainCartEnv``)."""

    preset: str | VehicleSet = "full-scale"
    tractor_model: str | None = None
    mount: str | None = None
    trajectory: str | Trajectory = "finishing-pass"
    track: str | PathLike | None = None
    pass_index: int | None = None
    window: tuple[float, float] | None = None
    assume_interval_s: float | None = None
    assume_speed_m_s: float | None = None
    offset: tuple[float, float] | None = None
    gnss_noise: float = 0.0
    actuation_delay: float = 0.0
    wheel_slip: float = 0.0
    control_dt: float = 0.1
    physics_substeps: int = 2
    initial_tank_fill: float = 0.8
    unload_start_s: float = 5.0
    start_perturbation: float | None = None
    grain_yield_kg_m2: float | None = None
    reward_weights: dict[str, float] | None = field(default=None, hash=False)
    preview_points: int = 5
    preview_dt: float = 1.0
    task: str = "follow"

    @classmethod
    def from_kwargs(cls, owner: str, kwargs: dict, extra: tuple[str, ...] = ()) -> Scenario:
        """The scenario of ``kwargs``; an unknown keyword raises TypeError listing the
        valid ones (``extra`` are the owner's own keywords, already taken out)."""
        valid = [f.name for f in fields(cls)]
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise TypeError(
                f"{owner} got unknown keyword argument(s) {unknown}; valid keywords: "
                f"{sorted([*valid, *extra, 'render_mode'])}"
            )
        return cls(**kwargs)

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task={self.task!r}: expected one of {TASKS}")
        k = self.preview_points
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 0 <= k <= 50:
            raise ValueError(f"preview_points must be an int in [0, 50], got {k!r}")
        dt = self.preview_dt
        if isinstance(dt, bool) or not isinstance(dt, int | float) or not 0 < dt < math.inf:
            raise ValueError(f"preview_dt must be a positive number [s], got {dt!r}")
        if self.track is None and self.pass_index is not None:
            raise ValueError("pass_index selects a pass of a real track: give track= too")
        assumed = (self.assume_interval_s, self.assume_speed_m_s)
        if self.track is None and any(a is not None for a in assumed):
            raise ValueError("assume_interval_s / assume_speed_m_s are for a track= file")
        if self.track is not None and self.trajectory != "finishing-pass":
            raise ValueError("give either trajectory= or track=, not both")
        if not (isinstance(self.trajectory, Trajectory) or self.trajectory in TRAJECTORIES):
            raise ValueError(
                f"trajectory={self.trajectory!r}: expected one of {TRAJECTORIES} or a Trajectory"
            )

    def vehicle_set(self) -> VehicleSet:
        """The preset with ``tractor_model`` and ``mount`` replaced where given."""
        changes = {k: getattr(self, k) for k in ("tractor_model", "mount") if getattr(self, k)}
        if isinstance(self.preset, VehicleSet):
            return self.preset.with_(**changes)
        if not isinstance(self.preset, str):
            raise ValueError(f"preset must be a preset name or a VehicleSet, got {self.preset!r}")
        return preset(self.preset, **changes)

    def combine_path(self, vehicles: VehicleSet):
        """(trajectory, harvest_rate_kg_s, spans) of the combine; the rate is None unless a
        real track logs grain flow; ``spans`` (:mod:`graincart.planners.followability`) are
        None for the synthetic paths (followable throughout). A real track's trajectory
        starts at :func:`real_track_start` and ends with its last followable span."""
        rate = None
        if self.track is not None:
            track = load_track(
                Path(self.track),
                assume_interval_s=self.assume_interval_s,
                assume_speed_m_s=self.assume_speed_m_s,
            )
            if self.pass_index is not None or self.window is not None:
                track = track.select(pass_index=self.pass_index, window=self.window)
            flow = track.columns.get("flow")
            if flow is not None and np.isfinite(flow).any():
                rate = functools.partial(np.interp, xp=track.t, fp=np.nan_to_num(flow))
            trajectory = track.trajectory()
            spans = followable_spans(
                trajectory, vehicles, offset=self.offset, fixes=(track.t, track.xy)
            )
            if not any(s.followable for s in spans):
                reasons = sorted({s.reason for s in spans})
                raise ValueError(
                    f"track={self.track!r} pass_index={self.pass_index}: the formation cannot "
                    f"follow any of it ({', '.join(reasons)}); pick another pass "
                    f"(graincart passes --track FILE lists them with their followable time)"
                )
            t0, deviation = real_track_start(trajectory, vehicles, self.offset, spans)
            t1 = max(s.t1 for s in spans if s.followable)
            trajectory = trajectory.window(t0, t1)
            return trajectory, rate, (spans, deviation)
        if isinstance(self.trajectory, Trajectory):
            trajectory = self.trajectory
        else:
            scale = vehicles.combine.header_width / preset("full-scale").combine.header_width
            trajectory = named_trajectory(self.trajectory, round(scale, 12))
        if self.window is not None:
            try:
                t0, t1 = self.window
            except (TypeError, ValueError):
                raise ValueError(f"window must be (t0, t1) [s], got {self.window!r}") from None
            trajectory = trajectory.window(t0, t1)
        return trajectory, rate, None


START_WINDOWS_M = (100.0, 50.0)
"""Receding windows [m] (length, advance) of the plan that finds a real track's start (the
planner policy's); it plans ``START_SEARCH_M`` of the first followable span."""
START_SEARCH_M = 200.0


def real_track_start(trajectory: Trajectory, vehicles: VehicleSet, offset, spans):
    """(t0 [s], (ddx, ddy) [m]): the first time of the first followable span at which the
    planned formation (receding windows from the span's start) is feasible and clear of
    the combine, and the planned deviation there."""
    first = next(s for s in spans if s.followable)
    t_end = min(first.t1, _time_after(trajectory, first.t0, START_SEARCH_M))
    part = trajectory.window(first.t0, t_end)
    window, commit = START_WINDOWS_M
    plan = plan_formation(
        part, vehicles, offset=offset, config=PlannerConfig(window_m=window, commit_m=commit)
    )
    for span in plan.span_report():
        if not span["feasible"]:
            continue
        t = np.linspace(
            span["t0_s"], span["t1_s"], max(50, int((span["t1_s"] - span["t0_s"]) / 0.1))
        )
        hits = set(plan.collision_times(t).tolist())
        clear = [x for x in t if x not in hits]
        if clear:
            qx, qy = plan.deviation_jets(part.sigma(clear[0]), order=0)
            return float(clear[0]), (float(qx[0][0]), float(qy[0][0]))
    raise ValueError(
        f"{trajectory.name}: no clear planned formation in the first {START_SEARCH_M:g} m of "
        f"its first followable span ({first.t0:.1f}-{first.t1:.1f} s): "
        + "; ".join(str(v) for v in plan.violations[:3])
    )


def _time_after(trajectory: Trajectory, t0: float, distance_m: float) -> float:
    """The time [s] the combine has driven ``distance_m`` after ``t0`` (or its end)."""
    grid = np.linspace(t0, trajectory.t_end, 2000)
    sigma = trajectory.sigma(grid)
    return float(grid[min(np.searchsorted(sigma, sigma[0] + distance_m), len(grid) - 1)])


@functools.cache
def named_trajectory(name: str, scale: float = 1.0) -> Trajectory:
    """A named synthetic path for a combine ``scale`` times full size: lengths times
    ``scale``, times by ``sqrt(scale)`` (Froude scaling, as the lab preset's speeds)."""
    field_ = synthetic.default_field
    trajectory = {
        "finishing-pass": synthetic.default_trajectory,
        "straight": lambda: field_().straight_pass(),
        "headland-turn": lambda: field_().headland_turn(),
        "s-curve": synthetic.s_curve,
        "speed-changes": synthetic.speed_changes,
    }[name]()
    if scale == 1.0:
        return trajectory
    ts = math.sqrt(scale)
    path, progress = trajectory.path, trajectory.progress
    return Trajectory(
        BSpline(path.t * scale, path.c * scale, path.k),
        BSpline(progress.t * ts, progress.c * scale, progress.k),
        name=f"{trajectory.name} x{scale:g}",
        t_bounds=(trajectory.t_start * ts, trajectory.t_end * ts),
    )


@functools.cache
def _unit_bounds(n: int) -> tuple[np.ndarray, np.ndarray]:
    """float32 arrays of n times -1 and of n times 1."""
    return np.full(n, -1.0, np.float32), np.full(n, 1.0, np.float32)


def _clip_unit(obs: np.ndarray) -> np.ndarray:
    """``obs`` (float32) clipped to [-1, 1] in place: the ufuncs with bounds of its own
    shape and dtype (``np.clip`` with float bounds takes 2 us more)."""
    lower, upper = _unit_bounds(obs.size)
    return np.maximum(np.minimum(obs, upper, out=obs), lower, out=obs)


def _to_frame(x: float, y: float, theta: float) -> tuple[float, float]:
    """World vector (x, y) in a frame rotated by ``theta``."""
    c, s = math.cos(theta), math.sin(theta)
    return c * x + s * y, c * y - s * x


class FormationTask:
    """The world of a scenario and everything the envs compute from its state.

    Call :meth:`reset`, then per step :meth:`advance` with the tractor's normalised
    action and the combine's speed scale; read :attr:`state`, :attr:`end_reason`, the
    observations, :meth:`reward_terms` and :meth:`info`.
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.vehicles = scenario.vehicle_set()
        trajectory, rate, real = scenario.combine_path(self.vehicles)
        self.spans, start_deviation = real if real else (None, (0.0, 0.0))
        """Followability spans of a real track (None: followable throughout)."""
        options = dict(
            offset=scenario.offset,
            start_deviation=start_deviation,
            auger_off=[(s.t0, s.t1) for s in self.spans or () if not s.followable],
            control_dt=scenario.control_dt,
            physics_substeps=scenario.physics_substeps,
            initial_tank_fill=scenario.initial_tank_fill,
            unload_start_s=scenario.unload_start_s,
            grain_yield_kg_m2=scenario.grain_yield_kg_m2,
            harvest_rate_kg_s=rate,
            gnss_noise=scenario.gnss_noise,
            actuation_delay=scenario.actuation_delay,
            wheel_slip=scenario.wheel_slip,
            start_perturbation=scenario.start_perturbation,
        )
        options.update(self.world_options(trajectory))
        self.world = World(self.vehicles, trajectory, **options)
        self.weights = check_weights(
            "reward_weights", scenario.reward_weights, TRACTOR_REWARD_WEIGHTS
        )
        v = self.vehicles
        tr, c, cart = v.tractor, v.combine, v.cart
        self.turn_limit = tr.max_steer if v.tractor_model == "car" else tr.max_yaw_rate
        self._spout_scale = 1.0 / (SPOUT_SCALE_RADII * cart.spout_radius)
        self._pos_scale = 1.0 / (POSITION_SCALE_REACH * abs(c.spout_y))
        k, dt = scenario.preview_points, scenario.preview_dt
        self._preview_dt = [dt * (i + 1) for i in range(k)]
        self._preview_scale = 1.0 / (MAX_SPEED_FACTOR * c.max_speed * max(k, 1) * dt)
        self._grain_step = c.unload_rate_kg_s * scenario.control_dt
        self._margin = 0.5 * v.deviation_radius
        self._hitch = (cart.hitch_length, v.hitch_offset)  # [m]: the cart from the tractor
        self.state: WorldState | None = None
        self._renderer = None

    def world_options(self, trajectory: Trajectory) -> dict:
        """:class:`World` keywords of the task that add to or replace the scenario's (the
        unload-cycle tasks' crop grid, start and auger); none for following."""
        del trajectory
        return {}

    @property
    def trajectory(self) -> Trajectory:
        return self.world.trajectory

    def aim_x(self) -> float:
        """Where along the cart the spout should aim now, x in the cart body frame [m]: the
        bin centre (the even-fill task moves it)."""
        return self.vehicles.cart.bin_center_x

    def aim_distance(self) -> float:
        """Spout to the aim point [m] (the bin centre: ``state.spout_to_cart_m``)."""
        return self.state.spout_to_cart_m

    def cycle_metrics(self) -> dict:
        """The :data:`CYCLE_METRICS` so far, None where the task does not define them:
        ``combine_idle_s`` (the combine held with a full tank) and ``crop_run_over_m2``
        (tractor and cart wheels on standing crop) need the crop grid of the approach and
        depart tasks; ``merge_time_s`` (approach: first time the spout is over the bin),
        ``depart_time_s`` (depart: from the auger's stop to the cart's departure) and
        ``fill_evenness`` (even-fill: 1 - total-variation distance of the bin's fill profile
        from a level fill, in [0, 1])."""
        return dict.fromkeys(CYCLE_METRICS)

    # ------------------------------------------------------------------ stepping
    def reset(self, rng: np.random.Generator) -> None:
        self.world.reset(rng)
        self.state = self.world.state()
        self._derive()
        self.action = (2.0 * self.state.tractor_v / self.vehicles.tractor.max_speed - 1.0, 0.0)
        self.end_reason: str | None = None
        self._delta_action = 0.0
        self._transfer = self._spill = 0.0
        self._new_contact = False
        s = self.state
        self._m = {
            "steps": 0,
            "inside": 0,
            "unloading": 0,
            "inside_unloading": 0,
            "distance_sum": 0.0,
            "distance_max": 0.0,
            "min_clearance_m": s.min_clearance_m,
            "max_abs_hitch_rad": abs(s.hitch_rad),
            "max_abs_steer_rad": abs(s.steer_rad),
            "steer_violations": 0,
            "hitch_violations": 0,
            "cart_error_sq": 0.0,
            "cart_error_max": 0.0,
        }

    def command(self, action: tuple[float, float]) -> tuple[float, float]:
        """Tractor (speed [m/s], turn) of a normalised action in [-1, 1]^2."""
        return (
            0.5 * (action[0] + 1.0) * self.vehicles.tractor.max_speed,
            action[1] * self.turn_limit,
        )

    def advance(self, action: tuple[float, float], speed_scale: float = 1.0) -> None:
        """One control step: the tractor's clipped normalised action, the combine's rate."""
        prev = self.state
        da, db = action[0] - self.action[0], action[1] - self.action[1]
        self._delta_action = 0.125 * (da * da + db * db)
        self.action = action
        self.world.step(*self.command(action), speed_scale)
        s = self.state = self.world.state()
        self._derive()
        self._transfer = (s.transferred_kg - prev.transferred_kg) / self._grain_step
        self._spill = (s.spilled_kg - prev.spilled_kg) / self._grain_step
        self._new_contact = s.collisions > prev.collisions
        if self._new_contact:
            self.end_reason = "collision"
        elif abs(s.hitch_rad) > JACKKNIFE_RAD:
            self.end_reason = "jackknife"
        elif s.track_done:
            self.end_reason = "track_end"
        self._update_metrics()

    def _derive(self) -> None:
        """The limit violations and the formation error of the new state."""
        s, v = self.state, self.vehicles
        self.steer_violation = abs(s.steer_rad) > v.tractor.max_steer
        self.hitch_violation = abs(s.hitch_rad) > v.max_hitch
        x, y = _to_frame(s.cart_x - s.combine_x, s.cart_y - s.combine_y, s.combine_theta)
        self._cart_error = (x - self.world.offset[0], y - self.world.offset[1])

    def _update_metrics(self) -> None:
        s, m = self.state, self._m
        ex, ey = self._cart_error
        err = math.hypot(ex, ey)
        m["steps"] += 1
        m["inside"] += s.spout_inside
        m["unloading"] += s.unloading
        m["inside_unloading"] += s.spout_inside and s.unloading
        m["distance_sum"] += s.spout_to_cart_m
        m["steer_violations"] += self.steer_violation
        m["hitch_violations"] += self.hitch_violation
        m["cart_error_sq"] += err * err
        # running extremes (comparisons: the builtins max and min cost more)
        if s.spout_to_cart_m > m["distance_max"]:
            m["distance_max"] = s.spout_to_cart_m
        if abs(s.hitch_rad) > m["max_abs_hitch_rad"]:
            m["max_abs_hitch_rad"] = abs(s.hitch_rad)
        if abs(s.steer_rad) > m["max_abs_steer_rad"]:
            m["max_abs_steer_rad"] = abs(s.steer_rad)
        if err > m["cart_error_max"]:
            m["cart_error_max"] = err
        if s.min_clearance_m < m["min_clearance_m"]:
            m["min_clearance_m"] = s.min_clearance_m

    # ------------------------------------------------------------------ readouts
    def cart_error(self) -> tuple[float, float]:
        """Cart axle minus its formation position (eqs 6-7), combine frame [m] (true)."""
        return self._cart_error

    def _observed(self) -> tuple[float, float, float, float]:
        """(spout minus bin centre, cart axle minus combine) [m, world axes] as sensed: the
        GNSS fixes, the headings and the hitch-angle sensor (the cart pose follows from
        the tractor's)."""
        s, v = self.state, self.vehicles
        xc, yc, xt, yt = s.gnss
        ct, st = math.cos(s.tractor_theta), math.sin(s.tractor_theta)
        ck, sk = math.cos(s.cart_theta), math.sin(s.cart_theta)
        (l, b), bin_x = self._hitch, self.aim_x()
        kx, ky = xt - b * ct - l * ck - xc, yt - b * st - l * sk - yc
        cc, sc = math.cos(s.combine_theta), math.sin(s.combine_theta)
        spout_x, spout_y = v.combine.spout_x, v.combine.spout_y
        return (
            cc * spout_x - sc * spout_y - kx - bin_x * ck,
            sc * spout_x + cc * spout_y - ky - bin_x * sk,
            kx,
            ky,
        )

    def _preview(self, c: float, sn: float, out: list[float]) -> None:
        """Append to ``out`` the combine positions ahead (track time ``k * preview_dt *
        speed_scale``) minus its current one, in a frame at the heading of cosine ``c`` and
        sine ``sn``, normalised."""
        s = self.state
        self.world.track.ahead(
            s.tau,
            self._preview_dt,
            s.speed_scale,
            (s.combine_x, s.combine_y),
            c,
            sn,
            self._preview_scale,
            out,
        )

    def _grain(self) -> list[float]:
        s, v = self.state, self.vehicles
        return [
            s.tank_kg / v.combine.tank_capacity_kg,
            s.cart_kg / v.cart.capacity_kg,
            float(s.unloading),
        ]

    def tractor_observation(self) -> np.ndarray:
        """The tractor's observation (table in ``GrainCartEnv``), clipped to [-1, 1]."""
        s, tr = self.state, self.vehicles.tractor
        th = s.tractor_theta
        c, sn = math.cos(th), math.sin(th)
        ox, oy = self._observed()[:2]
        xc, yc, xt, yt = s.gnss
        rx, ry = xc - xt, yc - yt
        rel = s.combine_theta - th
        k, p = self._spout_scale, self._pos_scale
        values = [  # vectors in the tractor frame (_to_frame, inlined)
            (c * ox + sn * oy) * k,
            (c * oy - sn * ox) * k,
            s.hitch_rad / JACKKNIFE_RAD,
            s.tractor_v / tr.max_speed,
            s.tractor_omega / tr.max_yaw_rate,
            s.combine_speed / tr.max_speed,
            s.combine_yaw_rate / tr.max_yaw_rate,
            (c * rx + sn * ry) * p,
            (c * ry - sn * rx) * p,
            math.sin(rel),
            math.cos(rel),
        ]
        self._preview(c, sn, values)
        values += self._grain()
        values += self.action
        obs = np.array(values, dtype=np.float32)
        return _clip_unit(obs)

    def combine_observation(self, speed_range: tuple[float, float]) -> np.ndarray:
        """The combine's observation (table in ``GrainCartParallelEnv``), clipped to [-1, 1]."""
        s, v = self.state, self.vehicles
        th = s.combine_theta
        sx, sy, kx, ky = self._observed()
        ex, ey = _to_frame(sx, sy, th)
        fx, fy = _to_frame(kx, ky, th)
        fx, fy = fx - self.world.offset[0], fy - self.world.offset[1]
        xc, yc, xt, yt = s.gnss
        rx, ry = _to_frame(xt - xc, yt - yc, th)
        rel = s.cart_theta - th
        lo, hi = speed_range
        trim = (s.speed_scale - 1.0) / ((1.0 - lo) if s.speed_scale < 1.0 else (hi - 1.0))
        track = self.world.track
        k, p = self._spout_scale, self._pos_scale
        values = [
            s.combine_speed / (MAX_SPEED_FACTOR * v.combine.max_speed),
            s.combine_yaw_rate / v.tractor.max_yaw_rate,
            trim,
            ex * k,
            ey * k,
            fx * p,
            fy * p,
            math.sin(rel),
            math.cos(rel),
            rx * p,
            ry * p,
            s.min_clearance_m * p,
            (s.tau - track.t_start) / (track.t_end - track.t_start),
        ]
        self._preview(math.cos(th), math.sin(th), values)
        values += self._grain()
        obs = np.array(values, dtype=np.float32)
        return _clip_unit(obs)

    def reward_terms(self) -> dict[str, float]:
        """The tractor's reward terms this step, each in [0, 1]:

        formation: 1 - spout-to-bin-centre distance / (4 spout radii), 0 beyond (positive,
        so that staying in formation pays more than ending the episode); inside: 1 while
        the spout is over the bin; transfer, spill: grain moved into the cart / spilled
        this step, per the auger's full step; collision: 1 on a new contact; jackknife: 1
        past ``JACKKNIFE_RAD``; clearance: 1 - clearance / margin (margin =
        ``deviation_radius / 2``), clipped; control_effort: mean squared change of the
        normalised action, / 4; violation: 1 if the steering or hitch limit is exceeded.
        """
        s = self.state
        # max(f, 0.0) and min(max(g, 0.0), 1.0) as comparisons (the builtins cost more)
        f = 1.0 - self.aim_distance() * self._spout_scale
        g = 1.0 - s.min_clearance_m / self._margin
        return {
            "formation": 0.0 if f < 0.0 else f,
            "inside": float(s.spout_inside),
            "transfer": self._transfer,
            "spill": self._spill,
            "collision": float(self._new_contact),
            "jackknife": float(self.end_reason == "jackknife"),
            "clearance": 0.0 if g < 0.0 else 1.0 if g > 1.0 else g,
            "control_effort": self._delta_action,
            "violation": float(self.steer_violation or self.hitch_violation),
        }

    def combine_reward_terms(self, speed_range: tuple[float, float]) -> dict[str, float]:
        """The combine's terms: the tractor's shared ones, and slowdown: how far below its
        recorded speed it runs, 1 at the slowest trim."""
        t = self.reward_terms()
        terms = {k: t[k] for k in ("formation", "inside", "transfer", "spill", "collision")}
        terms["slowdown"] = max(0.0, 1.0 - self.state.speed_scale) / (1.0 - speed_range[0])
        return terms

    def info(self, terms: dict[str, float]) -> dict:
        """The per-step info (same keys every step; see ``GrainCartEnv``)."""
        s = self.state
        ex, ey = self._cart_error
        return {
            "time_s": s.time_s,
            "spout_to_cart_m": s.spout_to_cart_m,
            "spout_inside_cart": s.spout_inside,
            "unloading": s.unloading,
            "harvested_kg": s.harvested_kg,
            "tank_kg": s.tank_kg,
            "cart_kg": s.cart_kg,
            "transferred_kg": s.transferred_kg,
            "spilled_kg": s.spilled_kg,
            "collisions": s.collisions,
            "min_clearance_m": s.min_clearance_m,
            "steer_rad": s.steer_rad,
            "hitch_rad": s.hitch_rad,
            "steer_violation": self.steer_violation,
            "hitch_violation": self.hitch_violation,
            "cart_error_x_m": ex,
            "cart_error_y_m": ey,
            "end_reason": self.end_reason,
            "reward_terms": terms,
            **(cycle := self.cycle_metrics()),
            "episode_metrics": self.episode_metrics(cycle),
        }

    def episode_metrics(self, cycle: dict | None = None) -> dict:
        """Summary of the episode so far (complete on its last step); the two ratios are
        None until grain has moved or the auger has run; with the :data:`CYCLE_METRICS`
        (``cycle``: already computed this step)."""
        s, m = self.state, self._m
        n = m["steps"] or 1  # max(steps, 1)
        moved = s.transferred_kg + s.spilled_kg
        return {
            "steps": m["steps"],
            "time_s": s.time_s,
            "harvested_kg": s.harvested_kg,
            "transferred_kg": s.transferred_kg,
            "spilled_kg": s.spilled_kg,
            "transfer_efficiency": s.transferred_kg / moved if moved > 0 else None,
            "collisions": s.collisions,
            "min_clearance_m": m["min_clearance_m"],
            "spout_inside_frac": m["inside"] / n,
            "spout_inside_frac_unloading": (
                m["inside_unloading"] / m["unloading"] if m["unloading"] else None
            ),
            "mean_spout_to_cart_m": m["distance_sum"] / n,
            "max_spout_to_cart_m": m["distance_max"],
            "max_abs_hitch_rad": m["max_abs_hitch_rad"],
            "max_abs_steer_rad": m["max_abs_steer_rad"],
            "steer_violation_frac": m["steer_violations"] / n,
            "hitch_violation_frac": m["hitch_violations"] / n,
            "rms_cart_error_m": math.sqrt(m["cart_error_sq"] / n),
            "max_cart_error_m": m["cart_error_max"],
            **(self.cycle_metrics() if cycle is None else cycle),
            "end_reason": self.end_reason,
        }

    # ------------------------------------------------------------------ rendering
    def render(self, mode: str | None, fps: float):
        """The current frame: (H, W, 3) uint8 for "rgb_array", drawn in a window for
        "human" (None), nothing for None."""
        if mode is None:
            return None
        if self.state is None:
            raise RuntimeError("render() called before reset()")
        if self._renderer is None:
            if mode == "rgb_array" and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            ):
                os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
            from graincart.envs.rendering import Renderer

            self._renderer = Renderer(
                self.vehicles, self.world.track, human=mode == "human", fps=fps
            )
        self._renderer.draw(self.state)
        return self._renderer.rgb_array() if mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; redrawn on demand
        return state


def tractor_observation_names(preview_points: int) -> list[str]:
    """Names of the tractor observation entries, in order."""
    return [
        "spout_err_x",
        "spout_err_y",
        "hitch",
        "tractor_speed",
        "tractor_yaw_rate",
        "combine_speed",
        "combine_yaw_rate",
        "combine_rel_x",
        "combine_rel_y",
        "combine_rel_sin",
        "combine_rel_cos",
        *_preview_names(preview_points),
        *_GRAIN_NAMES,
        "prev_action_speed",
        "prev_action_turn",
    ]


def combine_observation_names(preview_points: int) -> list[str]:
    """Names of the combine observation entries, in order."""
    return [
        "speed",
        "yaw_rate",
        "speed_trim",
        "spout_err_x",
        "spout_err_y",
        "cart_error_x",
        "cart_error_y",
        "cart_rel_sin",
        "cart_rel_cos",
        "tractor_rel_x",
        "tractor_rel_y",
        "min_clearance",
        "progress",
        *_preview_names(preview_points),
        *_GRAIN_NAMES,
    ]


_GRAIN_NAMES = ("tank_fill", "cart_fill", "unloading")


def _preview_names(k: int) -> list[str]:
    return [f"preview_{i}_{axis}" for i in range(1, k + 1) for axis in "xy"]


def make_task(scenario: Scenario) -> FormationTask:
    """The task of ``scenario.task``: :class:`FormationTask` for ``"follow"``, else the
    unload-cycle task of :mod:`graincart.envs.cycle`."""
    if scenario.task == "follow":
        return FormationTask(scenario)
    from graincart.envs.cycle import CYCLE_TASKS  # they build on this module

    return CYCLE_TASKS[scenario.task](scenario)
