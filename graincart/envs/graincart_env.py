"""``GrainCart-v0``: a tractor and grain cart following a harvesting combine (Gymnasium)."""

from __future__ import annotations

import gymnasium as gym

from graincart.envs.task import (
    Scenario,
    box,
    check_render_mode,
    checked_action,
    make_task,
    tractor_observation_names,
    weighted,
)


class GrainCartEnv(gym.Env):
    """
    ## Description

    A combine harvester drives along a recorded or synthetic path while unloading grain
    through its auger, whose spout hangs 6.6 m to its left (full-scale). A tractor pulling
    a grain cart must drive beside it so that the spout stays over the cart's bin, without
    touching the combine's body or header. This is the formation-following task of Hao,
    Laxton, Benson & Agrawal, "Differential flatness-based formation following of a
    simulated autonomous small grain harvesting system", Trans. ASAE 47(3), 2004: the cart
    should ride at a fixed offset (dx, dy) in the combine's frame (eqs 6-7).

    The agent drives the tractor; the combine is scripted. The physics is a top-down
    pymunk world (:class:`graincart.envs.world.World`): the combine is a kinematic body on
    its trajectory, the tractor a dynamic body with traction-limited drive and tyre side
    forces, the cart a dynamic body on the hitch (a pivot joint at the tractor axle,
    ``mount="kingpin"``, or ``hitch_offset`` behind it, ``"off_axle"``) whose mass grows with
    the grain. Grain mass is conserved exactly: tank + cart + spilled = initial tank +
    harvested.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, clipped to [-1, 1] (a wrong shape or a NaN/inf raises
    ``ValueError``):

    | Num | Action | Scaling |
    |-----|--------|---------|
    | 0   | forward speed | ``(a + 1) / 2 * tractor.max_speed``, in [0, max_speed] m/s |
    | 1   | turn (``tractor_model="diff"``) | yaw rate ``a * tractor.max_yaw_rate`` rad/s, left + |
    | 1   | turn (``tractor_model="car"``) | steering angle ``a * tractor.max_steer`` rad, left + |

    The drive controller tracks the commanded speed (and yaw rate) within
    ``tractor.max_accel`` and the tyres' traction limit; commands can be delayed
    (``actuation_delay``).

    ## Observation Space

    ``Box(-1, 1, (N,), float32)`` with ``N = 16 + 2 * preview_points`` (26 by default);
    every entry is normalised and clipped to [-1, 1]. Vectors are in the tractor's frame
    (x forward, y left). Positions come from GNSS fixes (noisy with ``gnss_noise``), the
    cart's from the tractor's and the hitch-angle sensor. L = 4 |combine.spout_y| (26.4 m
    full-scale), S = 4 cart.spout_radius (10 m), P = 1.5 combine.max_speed * preview_points
    * preview_dt (22.5 m).

    | Num | Observation | Normalisation |
    |-----|-------------|---------------|
    | 0   | spout minus cart-bin centre, x | / S |
    | 1   | spout minus cart-bin centre, y | / S |
    | 2   | hitch angle (tractor minus cart heading) | / (pi/2) |
    | 3   | tractor forward speed | / tractor.max_speed |
    | 4   | tractor yaw rate | / tractor.max_yaw_rate |
    | 5   | combine speed | / tractor.max_speed |
    | 6   | combine yaw rate | / tractor.max_yaw_rate |
    | 7   | combine position relative to the tractor, x | / L |
    | 8   | combine position relative to the tractor, y | / L |
    | 9   | sin(combine heading - tractor heading) | - |
    | 10  | cos(combine heading - tractor heading) | - |
    | 11+2i, 12+2i | combine path ``(i+1) * preview_dt`` s ahead minus its position, x, y | / P |
    | N-5 | combine tank fill | fraction of capacity |
    | N-4 | cart fill | fraction of capacity |
    | N-3 | auger running | 0 or 1 |
    | N-2 | previous action, speed | as given |
    | N-1 | previous action, turn | as given |

    ## Rewards

    ``reward = sum(weight[k] * term[k])`` over the terms (each in [0, 1]) returned in
    ``info["reward_terms"]`` (highway-env style; weights replaced through
    ``reward_weights``; see :meth:`FormationTask.reward_terms`):

    | Term | Meaning | Default weight |
    |------|---------|----------------|
    | formation | 1 - spout-to-bin-centre distance / S, 0 beyond S | +1 |
    | inside | spout over the bin | +1 |
    | transfer | grain into the cart this step / full auger step | +1 |
    | spill | grain spilled this step / full auger step | -2 |
    | collision | a new contact between vehicles | -100 |
    | jackknife | abs(hitch angle) > pi/2 | -100 |
    | clearance | 1 - clearance / (deviation_radius / 2), clipped | -1 |
    | control_effort | squared change of the action, / 4, averaged | -0.05 |
    | violation | steering (eq. 29 for "diff") or hitch angle past its limit (eq. 13) | -0.5 |

    ## Starting State

    The combine at the start of its trajectory with ``initial_tank_fill`` of grain; the
    cart axle at the formation offset perturbed uniformly by up to ``start_perturbation``
    metres per axis, cart and tractor headings by up to ``start_perturbation /
    cart.hitch_length`` rad, redrawn while any gap to the combine is below a quarter of
    the deviation radius (0.5 m full-scale); tractor and cart moving at the cart's nominal
    speed. The auger starts ``unload_start_s`` seconds in and runs until the tank is empty
    or the cart full.

    ## Episode End

    Terminated on a collision (any contact between tractor or cart and combine body or
    header, or tractor and cart), a jackknife (abs(hitch angle) > pi/2), or when the combine
    reaches the end of its trajectory. Truncated by the registered ``TimeLimit`` after
    2500 steps (250 s at the default 0.1 s; the default finishing pass lasts 200 s).
    Stepping after termination without ``reset()`` raises ``RuntimeError``.

    ## Info

    The same keys every step (and at reset): ``time_s``, ``spout_to_cart_m``,
    ``spout_inside_cart``, ``unloading``, ``harvested_kg``, ``tank_kg``, ``cart_kg``,
    ``transferred_kg``, ``spilled_kg`` (cumulative), ``collisions`` (cumulative contact
    begins), ``min_clearance_m`` (now; <= 0 in contact), ``steer_rad``, ``hitch_rad``,
    ``steer_violation``, ``hitch_violation``, ``cart_error_x_m``, ``cart_error_y_m`` (cart
    axle minus its eqs 6-7 position, combine frame), ``end_reason`` (None, "collision",
    "jackknife", "track_end" or "departed"), ``reward_terms`` and ``episode_metrics`` (the
    episode so far, complete on the last step: steps, time_s, harvested_kg, transferred_kg,
    spilled_kg, transfer_efficiency, collisions, min_clearance_m, spout_inside_frac,
    spout_inside_frac_unloading, mean/max_spout_to_cart_m, max_abs_hitch_rad,
    max_abs_steer_rad, steer/hitch_violation_frac, rms/max_cart_error_m, the unload-cycle
    readouts, end_reason). The unload-cycle readouts, also at the top level (None where the
    task does not define them, so always None for ``task="follow"``): ``combine_idle_s``,
    ``crop_run_over_m2``, ``merge_time_s``, ``depart_time_s``, ``fill_evenness`` (see
    :mod:`graincart.envs.cycle`).

    ## Arguments

    ```python
    import gymnasium as gym
    import graincart

    env = gym.make("GrainCart-v0", render_mode="rgb_array", trajectory="s-curve")
    ```

    Every keyword is checked: an unknown one raises ``TypeError`` listing the valid ones.
    The named trajectories ("finishing-pass", "straight", "headland-turn", "s-curve",
    "speed-changes") are synthetic (:mod:`graincart.field.synthetic`), made for the
    full-scale combine and scaled to the preset's (lengths by the header-width ratio,
    times by its square root).

    | Keyword | Default | Meaning |
    |---------|---------|---------|
    | render_mode | None | None, "rgb_array" (H x W x 3 uint8), "human" (window; headless: hidden) |
    | preset | "full-scale" | vehicle preset name ("full-scale", "lab") or a VehicleSet |
    | tractor_model | None | "car" or "diff" to override the preset's |
    | mount | None | "kingpin" or "off_axle" to override the preset's |
    | trajectory | "finishing-pass" | a name in ``task.TRAJECTORIES`` or a Trajectory |
    | track | None | path of a yield-monitor file to take the combine path from |
    | pass_index | None | pass of ``track`` to use |
    | window | None | (t0, t1) [s] of the track or trajectory to use |
    | assume_interval_s | None | a track without time: its logging interval [s] |
    | assume_speed_m_s | None | a track without time: a constant speed [m/s] instead |
    | offset | None | (dx, dy) [m], cart axle in the combine frame; default nominal_offset() |
    | gnss_noise | 0.0 | GNSS position noise std per axis [m] on observations (RTK 0.025) |
    | actuation_delay | 0.0 | command delay [s], a multiple of control_dt |
    | wheel_slip | 0.0 | fraction by which traction and side friction drop, [0, 1) |
    | control_dt | 0.1 | control period [s], at most deviation_radius / combine.max_speed |
    | physics_substeps | 2 | pymunk steps per control period |
    | initial_tank_fill | 0.8 | combine tank fill at reset, fraction |
    | unload_start_s | 5.0 | auger start after reset [s] |
    | start_perturbation | None | start offset bound [m] <= deviation_radius; 0.1 hitch_length |
    | grain_yield_kg_m2 | None | crop yield [kg/m^2]; default 3.5 t/ha scaled to the preset |
    | reward_weights | None | dict replacing some of the default weights |
    | preview_points | 5 | combine path points ahead in the observation |
    | preview_dt | 1.0 | their spacing in track time [s] |
    | task | "follow" | "follow", or an unload-cycle task: "approach", "depart", "even-fill" |

    ``env.unwrapped`` exposes ``vehicles``, ``combine_trajectory``, ``offset``,
    ``control_dt`` and ``world`` (true state through ``world.state()``) for planners.

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, **kwargs):
        check_render_mode(render_mode, self.metadata)
        self.scenario = Scenario.from_kwargs(type(self).__name__, kwargs)
        self.task = make_task(self.scenario)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt)}
        n = len(tractor_observation_names(self.scenario.preview_points))
        self.observation_space, self.action_space = box(n), box(2)
        self._running = False

    @property
    def vehicles(self):
        """The :class:`~graincart.vehicles.VehicleSet` simulated."""
        return self.task.vehicles

    @property
    def combine_trajectory(self):
        """The combine's :class:`~graincart.field.trajectory.Trajectory`."""
        return self.task.trajectory

    @property
    def offset(self) -> tuple[float, float]:
        """Formation offset (dx, dy) of the cart axle in the combine frame [m]."""
        return self.task.world.offset

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return self.task.world.control_dt

    @property
    def world(self):
        """The :class:`~graincart.envs.world.World` (true state: ``world.state()``)."""
        return self.task.world

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"GrainCartEnv.reset takes no options, got {sorted(options)}")
        self.task.reset(self.np_random)
        self._running = True
        if self.render_mode == "human":
            self.render()
        return self.task.tractor_observation(), self.task.info(self.task.reward_terms())

    def step(self, action):
        if not self._running:
            raise RuntimeError(
                "GrainCartEnv.step() called before reset() or after the episode ended "
                "(terminated); call reset() first"
            )
        task = self.task
        task.advance(tuple(checked_action(action, 2)))
        terms = task.reward_terms()
        reward = weighted(task.weights, terms)
        terminated = task.end_reason is not None
        self._running = not terminated
        if self.render_mode == "human":
            self.render()
        return task.tractor_observation(), reward, terminated, False, task.info(terms)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "GrainCartEnv.render() without a render_mode; pass render_mode='rgb_array' "
                "or 'human' when making the env"
            )
            return None
        return self.task.render(self.render_mode, self.metadata["render_fps"])

    def close(self):
        self.task.close()
