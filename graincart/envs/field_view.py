"""``GrainCartField-v0``: one learning grain cart in the whole-field fleet world (Gymnasium)."""

from __future__ import annotations

from os import PathLike

import gymnasium as gym

from graincart.envs.fleet_control import DISPATCHERS, FleetController
from graincart.envs.fleet_v0 import MAX_CYCLES, REWARD_WEIGHTS, FleetParallelEnv
from graincart.envs.task import check_render_mode, check_weights, weighted
from graincart.field.boundaries import Field

AGENT = 0
"""The learning cart's index (``cart_0``)."""


class _BaselineBesideAgent(FleetController):
    """The model-based baseline for every machine but cart ``AGENT``: its dispatcher never
    assigns that cart (the agent's orders reach it through :meth:`order`), and with
    ``drives_agent=False`` (the drive level) it neither drives it nor moves its cycle, and
    the auger of every combine none of its carts unloads or departs from runs ``auto`` (the
    baseline switches it off when its cart leaves), so the agent's cart can fill there.

    Until :class:`FleetController` takes such carts as a keyword, this overrides its
    ``_free`` and ``_drive``."""

    def __init__(self, world, dispatcher: str, staging, drives_agent: bool, opening_s=None):
        super().__init__(world, dispatcher, staging=staging, opening_s=opening_s)
        self.drives_agent = drives_agent

    def act(self):
        out = super().act()
        if not self.drives_agent:
            w = self.world
            busy = {
                plan.combine
                for j, (plan, unit) in enumerate(zip(self.plans, w.carts, strict=True))
                if j != AGENT and unit.state in ("unloading", "departing")
            }
            for i in range(len(w.combines)):
                if i not in busy:
                    w.set_auger(i, "auto")
        return out

    def _free(self, j: int) -> bool:
        return j != AGENT and super()._free(j)

    def _drive(self, j: int) -> tuple[float, float]:
        if j == AGENT and not self.drives_agent:
            return 0.0, 0.0
        return super()._drive(j)


class GrainCartFieldEnv(gym.Env):
    """
    ## Description

    A whole field is harvested by N combines and M tractor-carts, with trucks on the field
    edge: the world of the PettingZoo env :mod:`graincart.envs.fleet_v0` (built by
    :func:`graincart.envs.fleet_setup.build_fleet`: the combines' harvest plan, the standing
    crop on a 1 m grid filled from the yield map, the carts staged beside the trucks). The
    agent is one grain cart, ``cart_0``; every other cart and every combine is run by the
    model-based baseline (:class:`graincart.envs.fleet_control.FleetController`, with the
    ``dispatcher`` chosen), which counts the agent's cart as an obstacle on its routes but
    never dispatches it. The combines call carts when their tanks fill and stop, idle, when
    a tank is full and no cart is under the auger: the agent should keep them harvesting,
    deliver the grain to the trucks and stay off the standing crop.

    ## Action Space

    As ``cart_0`` of ``graincart_fleet_v0``:

    * ``action_level="drive"``: ``Box(-1, 1, (2,), float32)``, the tractor's speed ``(a0 +
      1) / 2 * tractor.max_speed`` [m/s] and turn ``a1 *`` the turn limit (steering angle
      [rad] for the ``car`` model, yaw rate [rad/s] for ``diff``), as GrainCart-v0. The
      augers run whenever a bin is under a spout (``auto``); the cart dumps when it stands
      (< 0.5 m/s) within a truck's reach; its cycle state is recorded from what it does.
    * ``action_level="dispatch"``: ``Discrete(N + 2)``: ``i < N`` serve combine i, ``N`` go
      to the nearest truck, ``N + 1`` stage. The baseline drives the cart; an order is
      taken only while the cart is staged or returning (and a combine that another cart
      serves is not served twice), otherwise the action changes nothing.

    ## Observation Space

    ``Box(-1, 1, (14 + 8 N + 14 M + 2 K,), float32)`` (60 by default), as ``cart_0`` of
    ``graincart_fleet_v0``: the agent's own cart block, then every combine's, every cart's
    (its own again) and every truck's. Positions are from the field centre over half the
    field's larger extent plus 50 m.

    | Block | Entries |
    |-------|---------|
    | combine (8) | x, y, cos, sin of the heading, tank fill, waiting, route done, progress |
    | cart (14) | x, y, cos, sin, speed / max_speed, fill, cycle state one-hot (``CART_STATES``) |
    | truck (2) | there (not being swapped), load / capacity |

    ## Rewards

    ``reward = sum(weight[k] * term[k])`` over the terms in ``info["reward_terms"]``
    (highway-env style; weights replaced through ``reward_weights``); with the default
    weights it is ``graincart_fleet_v0``'s team reward:

    | Term | Meaning | Default weight |
    |------|---------|----------------|
    | waiting | combines idle with a full tank (count) | -1 |
    | delivered | grain into the trucks this step [t] | +1 |
    | collision | new contacts between vehicles this step | -10 |
    | crop_run_over | standing crop run over by any wheel this step [m^2] | -0.1 |

    ## Starting State

    Every combine at the start of its route with an empty tank, every cart empty and
    staged (at rest) outside the field edge beside a truck, every truck empty. The world
    has no randomness of its own: the seed only seeds ``np_random``.

    ## Episode End

    Terminated when every combine is at its route end with an empty tank (the field is
    harvested and the grain off the combines). Truncated after ``max_cycles`` steps.
    Stepping after the end without ``reset()`` raises ``RuntimeError``.

    ## Info

    ``metrics``: the harvest so far (``time_s``; the grain accounts ``initial_kg``,
    ``harvested_kg``, ``in_tanks_kg``, ``in_carts_kg``, ``delivered_kg``, ``spilled_kg`` [kg],
    which balance to rounding; ``combine_idle_s`` per combine [s]; ``collisions``;
    ``crop_run_over_m2``, ``harvested_area_m2``, ``field_area_m2``); ``reward_terms``;
    ``cart_state``: the agent's cycle state.

    ## Arguments

    ```python
    import gymnasium as gym
    import graincart

    env = gym.make("GrainCartField-v0", combines=2, carts=2, action_level="dispatch")
    ```

    Keyword-only; an unknown keyword raises ``TypeError`` naming it. The default field is
    the embedded 17.7 ha one (:func:`graincart.field.boundaries.default_field`); the rgb
    frame shows the whole field and a panel of every machine's state.

    | Keyword | Default | Meaning |
    |---------|---------|---------|
    | field | None | a ``Field``, a boundary file (.zip/.shp, GML, GeoJSON); None: the default |
    | combines | 2 | N combines |
    | carts | 2 | M tractor-carts, the agent's included |
    | trucks | 1 | K trucks, spread along the field edge |
    | action_level | "drive" | "drive" or "dispatch" (see Action Space) |
    | dispatcher | "heuristic" | the other carts' dispatcher: "heuristic" or "optimising" |
    | yield_map | None | a ``YieldMap`` of the field; default procedural (seed 0) |
    | control_dt | 0.2 | control period [s] |
    | max_cycles | 50000 | steps before truncation |
    | reward_weights | None | dict replacing some of the default weights |
    | render_mode | None | None, "rgb_array" (600 x 960 x 3 uint8), "human" (headless: hidden) |

    ``env.unwrapped`` exposes ``world`` (the fleet :class:`~graincart.envs.world.World`),
    ``controller`` (the baseline) and ``fleet`` (the ``graincart_fleet_v0`` env it wraps).

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 5}

    def __init__(
        self,
        *,
        field: Field | str | PathLike | None = None,
        combines: int = 2,
        carts: int = 2,
        trucks: int = 1,
        action_level: str = "drive",
        dispatcher: str = "heuristic",
        yield_map=None,
        control_dt: float = 0.2,
        max_cycles: int = MAX_CYCLES,
        reward_weights: dict[str, float] | None = None,
        render_mode: str | None = None,
    ):
        check_render_mode(render_mode, self.metadata)
        if dispatcher not in DISPATCHERS:
            raise ValueError(f"dispatcher must be one of {DISPATCHERS}, got {dispatcher!r}")
        self.weights = check_weights("reward_weights", reward_weights, REWARD_WEIGHTS)
        self.fleet = FleetParallelEnv(
            field=field,
            combines=combines,
            carts=carts,
            trucks=trucks,
            action_level=action_level,
            yield_map=yield_map,
            control_dt=control_dt,
            max_cycles=max_cycles,
        )
        self.world, self.dispatcher, self.render_mode = self.fleet.world, dispatcher, render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.world.control_dt)}
        self.observation_space = self.fleet.observation_space(f"cart_{AGENT}")
        self.action_space = self.fleet.action_space(f"cart_{AGENT}")
        self.controller = None
        self._renderer = None
        self._running = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"GrainCartFieldEnv.reset takes no options, got {sorted(options)}")
        fleet = self.fleet
        observations, _ = fleet.reset(seed=seed)
        drive = fleet.action_level == "drive"
        self.controller = fleet.controller = _BaselineBesideAgent(
            self.world,
            self.dispatcher,
            fleet.setup.staging,
            drives_agent=not drive,
            opening_s=fleet.setup.opening_s,
        )
        self._steps = 0
        self._running = True
        if self.render_mode == "human":
            self.render()
        terms = dict.fromkeys(self.weights, 0.0)
        return observations[f"cart_{AGENT}"], self._info(terms)

    def step(self, action):
        if not self._running:
            raise RuntimeError(
                "GrainCartFieldEnv.step() called before reset() or after the episode ended; "
                "call reset() first"
            )
        fleet, controller = self.fleet, self.controller
        drive = fleet.action_level == "drive"
        if drive:
            command = fleet._cart_command(AGENT, action)
        else:
            fleet._order(AGENT, action)
        commands, scales = controller.act()
        if drive:
            commands[AGENT] = command
        self.world.step_fleet(commands, scales)
        if drive:
            fleet._record_cycle([AGENT])
        self._steps += 1
        terms = fleet._reward_terms()
        terminated = controller.done()
        truncated = not terminated and self._steps >= fleet.max_cycles
        self._running = not (terminated or truncated)
        if self.render_mode == "human":
            self.render()
        observation = fleet._observations([f"cart_{AGENT}"])[f"cart_{AGENT}"]
        return observation, weighted(self.weights, terms), terminated, truncated, self._info(terms)

    def _info(self, terms: dict) -> dict:
        return {
            "metrics": self.fleet.metrics(),
            "reward_terms": terms,
            "cart_state": self.world.carts[AGENT].state,
        }

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "GrainCartFieldEnv.render() without a render_mode; pass "
                "render_mode='rgb_array' or 'human' when making the env"
            )
            return None
        if self.controller is None:
            raise RuntimeError("render() called before reset()")
        if self._renderer is None:
            from graincart.envs.rendering import FleetRenderer

            self._renderer = FleetRenderer(
                self.world,
                self.fleet.field.polygon,
                human=self.render_mode == "human",
                fps=self.metadata["render_fps"],
                agent=AGENT,
            )
        self._renderer.draw()
        return self._renderer.rgb_array() if self.render_mode == "rgb_array" else None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; redrawn on demand
        return state
