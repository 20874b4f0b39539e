"""``graincart_fleet_v0``: N combines and M tractor-carts harvest a whole field (PettingZoo).

:func:`parallel_env` makes the parallel env, :func:`env` its AEC version. The world is
:func:`graincart.envs.fleet_setup.build_fleet`'s (the combines' harvest plan, the crop grid
from the yield map, trucks on the field edge, carts staged beside them).

## Agents, actions

``combine_0 .. combine_{N-1}`` and ``cart_0 .. cart_{M-1}``.

* ``"drive"``: cart_j ``Box(-1, 1, (2,))``, tractor speed ``(a0 + 1) / 2 * max_speed`` and
  turn ``a1 * turn limit`` (as GrainCart-v0); combine_i ``Box(-1, 1, (1,))``, its speed scale
  ``(a + 1) / 2`` along its route.
* ``"dispatch"``: cart_j ``Discrete(N + 2)``, ``i < N`` serve combine i, ``N`` go to a truck,
  ``N + 1`` stage; combine_i ``Discrete(2)``, ``1`` call a cart now (``0``: the call comes at
  the heuristic's tank threshold).

At the ``"drive"`` level the augers run whenever a bin is under the spout, a cart dumps
when it stands (< 0.5 m/s) within a truck's reach, and the world records the cart's cycle
state from what it does. At the ``"dispatch"`` level the model-based baseline
(:class:`~graincart.envs.fleet_control.FleetController`) drives: a cart's order is taken
only when it is staged or returning (it decides only when something changes); the
combines keep their speed.

## Observations

``Box(-1, 1, (d,), float32)``: the agent's own block, then every combine's, cart's and
truck's. Combine block (8): x, y (from the field centre, / half its larger extent), cos and
sin of the heading, tank fill, waiting (idle), route done, route progress. Cart block (14):
x, y, cos, sin, speed / max_speed, fill, cycle state one-hot (8, ``CART_STATES``). Truck
block (2): there (not being swapped), load / capacity.

## Rewards

One team reward for every agent, per step: ``-(combines waiting) + delivered kg / 1000
- 10 * new collisions - crop run over m^2 / 10`` (waiting: held with a full tank or, at the
dispatch level, stopped by the baseline to wait for a cart, as ``graincart harvest`` counts
idle), the sum
of its terms weighted by :data:`REWARD_WEIGHTS`.

## Episode end

Terminated when every combine is at its route end with an empty tank; truncated after
``max_cycles`` steps. ``infos[agent]["metrics"]`` holds the grain accounts, idle times,
collisions, crop run over and areas.
"""

from __future__ import annotations

import math
from os import PathLike

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from graincart.envs.fleet_control import FleetController
from graincart.envs.fleet_setup import build_fleet
from graincart.envs.task import box, check_joint_actions, checked_action, weighted
from graincart.envs.world import CART_STATES, CART_TRANSITIONS
from graincart.field.boundaries import Field, default_field, load_field

ACTION_LEVELS = ("drive", "dispatch")
MAX_CYCLES = 50_000
"""Default steps before truncation."""
COMBINE_BLOCK, CART_BLOCK, TRUCK_BLOCK = 8, 6 + len(CART_STATES), 2
REWARD_WEIGHTS = {"waiting": -1.0, "delivered": 1.0, "collision": -10.0, "crop_run_over": -0.1}
"""The team reward's weights of its terms: combines waiting (count), grain delivered this
step [t], new collisions, crop run over this step [m^2]."""


class FleetParallelEnv(ParallelEnv):
    """The fleet env (see the module docstring).

    Args:
        field: a :class:`~graincart.field.boundaries.Field`, a boundary file, or None (the
            embedded default field).
        combines, carts, trucks: fleet sizes.
        action_level: ``"drive"`` or ``"dispatch"``.
        yield_map: the field's yield (default procedural, seed 0).
        control_dt: control period [s].
        max_cycles: steps before truncation.
    """

    metadata = {"name": "graincart_fleet_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        field: Field | str | PathLike | None = None,
        combines: int = 2,
        carts: int = 2,
        trucks: int = 1,
        action_level: str = "drive",
        yield_map=None,
        control_dt: float = 0.2,
        max_cycles: int = MAX_CYCLES,
        render_mode: str | None = None,
    ):
        if action_level not in ACTION_LEVELS:
            raise ValueError(f"action_level must be one of {ACTION_LEVELS}, got {action_level!r}")
        if render_mode is not None:
            raise ValueError("graincart_fleet_v0 has no render modes yet (render_mode=None)")
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"max_cycles must be a positive int, got {max_cycles!r}")
        if field is None:
            field = default_field()
        elif not isinstance(field, Field):
            field = load_field(field)
        self.field, self.action_level, self.max_cycles = field, action_level, max_cycles
        self.render_mode = None
        self.setup = build_fleet(
            field,
            yield_map,
            combines=combines,
            carts=carts,
            trucks=trucks,
            control_dt=control_dt,
        )
        self.world = self.setup.world
        n, m = len(self.world.combines), len(self.world.carts)
        self.possible_agents = [f"combine_{i}" for i in range(n)] + [f"cart_{j}" for j in range(m)]
        self.agents: list[str] = []
        x0, y0, x1, y1 = field.polygon.bounds
        self._centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        self._scale = 1.0 / (0.5 * max(x1 - x0, y1 - y0) + 50.0)
        shared = n * COMBINE_BLOCK + m * CART_BLOCK + len(self.world.trucks) * TRUCK_BLOCK
        self._obs = {
            **{f"combine_{i}": box(COMBINE_BLOCK + shared) for i in range(n)},
            **{f"cart_{j}": box(CART_BLOCK + shared) for j in range(m)},
        }
        if action_level == "drive":
            acts = {**{f"combine_{i}": box(1) for i in range(n)}}
            acts.update({f"cart_{j}": box(2) for j in range(m)})
        else:
            acts = {f"combine_{i}": spaces.Discrete(2) for i in range(n)}
            acts.update({f"cart_{j}": spaces.Discrete(n + 2) for j in range(m)})
        self._act = acts

    def observation_space(self, agent: str) -> spaces.Box:
        return self._space(self._obs, agent)

    def action_space(self, agent: str):
        return self._space(self._act, agent)

    def _space(self, table: dict, agent: str):
        try:
            return table[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents: {self.possible_agents}") from None

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start the harvest again (``options`` are not used)."""
        if seed is not None or not hasattr(self, "_np_random"):
            self._np_random, _ = seeding.np_random(seed)
        w = self.world
        w.reset(self._np_random)
        dispatcher = "external" if self.action_level == "dispatch" else "heuristic"
        self.controller = FleetController(
            w, dispatcher, staging=self.setup.staging, opening_s=self.setup.opening_s
        )
        for i in range(len(w.combines)):
            w.set_auger(i, "auto")
        self.agents = list(self.possible_agents)
        self._cycles = 0
        self._previous = self._tallies()
        self._still_s = [0.0] * len(w.carts)
        return self._observations(), self._infos()

    def step(self, actions: dict):
        check_joint_actions("FleetParallelEnv", self.agents, actions)
        w = self.world
        if self.action_level == "drive":
            commands, scales = self._drive(actions)
        else:
            commands, scales = self._dispatch(actions)
        w.step_fleet(commands, scales)
        if self.action_level == "drive":
            self._record_cycle(range(len(w.carts)))
        self._cycles += 1
        reward = weighted(REWARD_WEIGHTS, self._reward_terms())
        done = self.controller.done()
        truncated = not done and self._cycles >= self.max_cycles
        observations, infos = self._observations(), self._infos()
        rewards = dict.fromkeys(self.agents, reward)
        terminations = dict.fromkeys(self.agents, done)
        truncations = dict.fromkeys(self.agents, truncated)
        if done or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _drive(self, actions):
        w = self.world
        commands = [self._cart_command(j, actions[f"cart_{j}"]) for j in range(len(w.carts))]
        scales = [
            0.5 * (checked_action(actions[f"combine_{i}"], 1, f"action of 'combine_{i}'")[0] + 1)
            for i in range(len(w.combines))
        ]
        return commands, scales

    def _dispatch(self, actions):
        w, ctl = self.world, self.controller
        n = len(w.combines)
        for i in range(n):
            if _discrete(actions[f"combine_{i}"], 2, f"combine_{i}") == 1:
                ctl.calls.setdefault(i, w.time_s)
        for j in range(len(w.carts)):
            self._order(j, actions[f"cart_{j}"])
        return ctl.act()

    def _cart_command(self, j: int, action) -> tuple[float, float]:
        """Tractor j's (speed [m/s], turn) of its drive-level action."""
        w, tr = self.world, self.world.vehicles.tractor
        limit = tr.max_steer if w.vehicles.tractor_model == "car" else tr.max_yaw_rate
        a = checked_action(action, 2, f"action of 'cart_{j}'")
        return 0.5 * (a[0] + 1.0) * tr.max_speed, a[1] * limit

    def _order(self, j: int, action) -> None:
        """Cart j's dispatch-level action as an order to the controller."""
        n = len(self.world.combines)
        k = _discrete(action, n + 2, f"cart_{j}")
        if k < n:
            self.controller.order(j, "serve", k)
        else:
            self.controller.order(j, "truck" if k == n else "stage")

    def _record_cycle(self, carts) -> None:
        """At the drive level, the cycle state the driving of each cart in ``carts``
        (indices) amounts to."""
        w = self.world
        filling = set()
        for c in w.combines:
            if c.flowing:
                target = w._cart_under_spout(c)
                if target is not None:
                    filling.add(id(target))
        for j in carts:
            unit = w.carts[j]
            speed = math.hypot(unit.tr[3], unit.tr[4])
            self._still_s[j] = self._still_s[j] + w.control_dt if speed < 0.5 else 0.0
            near = any(
                math.dist(unit.ka[:2], (t.x, t.y)) < t.reach_m and w.truck_ready(k)
                for k, t in enumerate(w.trucks)
            )
            if id(unit) in filling:
                state = "unloading"
            elif near and unit.cart_kg > 0.0 and self._still_s[j] > 0.0:
                state = "dumping"
            elif self._still_s[j] > 5.0:
                state = "staged"
            elif unit.state in ("unloading", "departing"):
                state = "departing" if self._still_s[j] == 0.0 else "to_truck"
            else:
                state = (
                    "to_truck"
                    if unit.cart_kg > 0.5 * w.vehicles.cart.capacity_kg
                    else ("rendezvous" if unit.cart_kg == 0.0 else "returning")
                )
            _move(w, j, state)

    # ------------------------------------------------------------------ readouts
    def _reward_terms(self) -> dict[str, float]:
        """This step's reward terms (see :data:`REWARD_WEIGHTS`), from the tallies."""
        now = self._tallies()
        before, self._previous = self._previous, now
        return {
            "waiting": (now["idle_s"] - before["idle_s"]) / self.world.control_dt,
            "delivered": (now["delivered_kg"] - before["delivered_kg"]) / 1000.0,
            "collision": float(now["collisions"] - before["collisions"]),
            "crop_run_over": now["crop_run_over_m2"] - before["crop_run_over_m2"],
        }

    def _tallies(self) -> dict:
        w = self.world
        return {
            "idle_s": sum(self._idle_s()),
            "delivered_kg": w.ledger()["delivered_kg"],
            "collisions": w.state().collisions,
            "crop_run_over_m2": w.crop.crop_run_over_m2,
        }

    def _blocks(self):
        w, (cx, cy), k = self.world, self._centre, self._scale
        combines = []
        for c in w.combines:
            x, y, th = c.pose
            span = c.track.t_end - c.track.t_start
            combines.append(
                [
                    (x - cx) * k,
                    (y - cy) * k,
                    math.cos(th),
                    math.sin(th),
                    c.tank_kg / w.vehicles.combine.tank_capacity_kg,
                    float(c.held),
                    float(c.state == "done"),
                    (c.tau - c.track.t_start) / span,
                ]
            )
        carts = []
        for unit in w.carts:
            x, y, th, vx, vy, _ = unit.tr
            onehot = [float(unit.state == s) for s in CART_STATES]
            carts.append(
                [
                    (x - cx) * k,
                    (y - cy) * k,
                    math.cos(th),
                    math.sin(th),
                    math.hypot(vx, vy) / w.vehicles.tractor.max_speed,
                    unit.cart_kg / w.vehicles.cart.capacity_kg,
                    *onehot,
                ]
            )
        trucks = [
            [float(w.truck_ready(q)), w.truck_kg[q] / t.capacity_kg] for q, t in enumerate(w.trucks)
        ]
        return combines, carts, trucks

    def _observations(self, agents=None) -> dict:
        """Each agent's observation (of ``agents``, default every possible agent)."""
        combines, carts, trucks = self._blocks()
        shared = [x for block in (*combines, *carts, *trucks) for x in block]
        out = {}
        for agent in self.possible_agents if agents is None else agents:
            kind, index = agent.split("_")
            own = (combines if kind == "combine" else carts)[int(index)]
            obs = np.asarray([*own, *shared], dtype=np.float32)
            out[agent] = np.clip(obs, -1.0, 1.0, out=obs)
        return out

    def _idle_s(self) -> list[float]:
        """Each combine's idle time [s]: held with a full tank, and at the dispatch level
        also stopped by the baseline to wait for a cart (as ``graincart harvest`` counts)."""
        stops = self.controller.stop_s if self.action_level == "dispatch" else None
        return [c.idle_s + (stops[i] if stops else 0.0) for i, c in enumerate(self.world.combines)]

    def metrics(self) -> dict:
        """The harvest so far: grain accounts [kg], idle [s], collisions, areas [m^2]."""
        w = self.world
        return {
            **w.ledger(),
            "time_s": w.time_s,
            "combine_idle_s": self._idle_s(),
            "collisions": w.state().collisions,
            "crop_run_over_m2": w.crop.crop_run_over_m2,
            "harvested_area_m2": w.crop.harvested_area_m2,
            "field_area_m2": w.crop.field_area_m2,
        }

    def _infos(self) -> dict:
        metrics = self.metrics()
        return {a: {"metrics": metrics} for a in self.possible_agents}

    def render(self):
        """No render modes yet (see ``graincart harvest`` for the map and Gantt chart)."""
        return None

    def close(self):
        pass


def _discrete(action, n: int, agent: str) -> int:
    """``action`` as an int in [0, n); ValueError naming the agent otherwise."""
    try:
        k = int(np.asarray(action).item())
    except (TypeError, ValueError):
        raise ValueError(
            f"action of {agent!r} must be an int in [0, {n}), got {action!r}"
        ) from None
    if not 0 <= k < n:
        raise ValueError(f"action of {agent!r} must be an int in [0, {n}), got {action!r}")
    return k


def _move(world, j: int, state: str) -> None:
    """Move cart j to ``state`` by the cycle's shortest chain of allowed moves."""
    start = world.carts[j].state
    if start == state:
        return
    previous, frontier = {start: None}, [start]
    while frontier and state not in previous:
        nxt = []
        for s in frontier:
            for t in CART_TRANSITIONS[s]:
                if t not in previous:
                    previous[t] = s
                    nxt.append(t)
        frontier = nxt
    chain = [state]
    while previous[chain[-1]] != start:
        chain.append(previous[chain[-1]])
    for s in reversed(chain):
        world.set_cart_state(j, s)


def parallel_env(**kwargs) -> FleetParallelEnv:
    """The PettingZoo parallel fleet env (keywords as :class:`FleetParallelEnv`)."""
    return FleetParallelEnv(**kwargs)


def env(**kwargs):
    """The AEC version of :func:`parallel_env`."""
    return parallel_to_aec(parallel_env(**kwargs))
