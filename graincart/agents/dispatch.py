"""Learned cart dispatch: ``graincart_fleet_v0`` at ``action_level="dispatch"`` as a
decision problem that asks a cart only when its order can change something.

At the dispatch level a cart takes an order only while it is ``staged`` or ``returning``
(:meth:`graincart.envs.fleet_control.FleetController.order`); on every other control step
its action is ignored. :class:`FleetDecisions` steps the fleet env with the no-op order
(``stage``) for every cart and stops when a cart must decide: when it has just entered
``staged`` or ``returning``, or :attr:`DispatchScenario.decision_s` after its last order
while it is still there (an order the controller refused, a ``stage``). The combines follow
the baseline (they call at its tank threshold).

Reward (one team reward, each cart gets the sum since its last decision):
``-combine idle [min] - 10 * new collisions - 0.1 * crop run over [m^2]``, where combine
idle is the issue's metric: time held with a full tank plus time the controller stopped a
combine to wait for a cart (``c.idle_s + controller.stop_s``, as ``graincart harvest``).

:func:`run_episode` plays one evaluation episode with a baseline dispatcher
(``"heuristic"``, ``"optimising"``) or a learned policy through the same env, so every
entry is measured on the same fields and seeds. :class:`FieldDecisions` is the same for
the one-cart Gymnasium view ``GrainCartField-v0`` (Stable-Baselines3). No RL library is
imported here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import shapely
from gymnasium import spaces

from graincart.envs.field_view import AGENT, GrainCartFieldEnv
from graincart.envs.fleet_control import DISPATCHERS, FleetController
from graincart.envs.fleet_setup import TIME_LIMIT_EXTRA_S, TIME_LIMIT_FACTOR
from graincart.envs.fleet_v0 import FleetParallelEnv
from graincart.field.boundaries import Field, default_field, load_field
from graincart.field.yieldmap import procedural_yield

TRAIN_SEEDS = range(0, 1000)
"""Training episodes draw their field seed (the procedural yield map's) from here; evaluation
seeds must lie outside it."""
DECIDES_IN = ("staged", "returning")
"""Cart states in which an order is taken."""
REWARD_WEIGHTS = {"idle_min": -1.0, "collision": -10.0, "crop_run_over_m2": -0.1}


BASELINES = DISPATCHERS
"""Baseline dispatchers by name (the fleet controller's own)."""


class DispatchError(ValueError):
    """A dispatch scenario, config or seed set that cannot be used; the message names it."""


@dataclass(frozen=True)
class DispatchScenario:
    """A fleet world for dispatch learning and ranking (units in the names).

    ``field`` is ``""`` (a ``width_m`` x ``height_m`` rectangle), ``"default"`` (the
    embedded default field) or a boundary file (what ``graincart harvest --field`` reads);
    a seed draws its procedural yield map (mean ``mean_t_ha`` t/ha). An episode is
    truncated at ``max_field_s`` of field time; None: at ``graincart harvest``'s limit
    (``TIME_LIMIT_FACTOR`` x the no-wait field time + ``TIME_LIMIT_EXTRA_S``), for whole
    boundary fields.
    """

    width_m: float = 200.0
    height_m: float = 110.0
    combines: int = 2
    carts: int = 2
    trucks: int = 1
    mean_t_ha: float = 10.0
    control_dt: float = 0.2
    decision_s: float = 10.0
    max_field_s: float | None = 2500.0
    field: str = ""

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "str":
                if not isinstance(value, str):
                    raise DispatchError(f"{f.name} must be a string, got {value!r}")
                continue
            if value is None and f.type == "float | None":
                continue
            kind = int if f.type == "int" else (int, float)
            if isinstance(value, bool) or not isinstance(value, kind) or not value > 0:
                raise DispatchError(f"{f.name} must be positive, got {value!r}")

    @property
    def field_label(self) -> str:
        """The field's name: ``200 x 110 m``, ``default field (embedded)`` or the file's."""
        if not self.field:
            return f"{self.width_m:g} x {self.height_m:g} m"
        return "default field (embedded)" if self.field == "default" else Path(self.field).name

    @property
    def field_tag(self) -> str:
        """The field in episode file names: ``""`` for the rectangle, else ``default`` or
        the file's stem."""
        return "" if not self.field else Path(self.field).stem

    @property
    def label(self) -> str:
        return f"{self.field_label}, {self.mean_t_ha:g} t/ha, {self.combines}x{self.carts}"

    def to_dict(self) -> dict:
        return asdict(self)

    def make_field(self) -> Field:
        """The field (see the class docstring); a bad boundary file raises ``FieldError``
        naming it."""
        if self.field == "default":
            return default_field()
        if self.field:
            return load_field(self.field)
        box = shapely.box(0.0, 0.0, self.width_m, self.height_m)
        return Field(box, source=f"box {self.width_m:g} x {self.height_m:g} m")

    def env_kwargs(self, seed: int) -> dict:
        """Keywords of the dispatch-level fleet env (or its one-cart view) of field seed
        ``seed``."""
        field_ = self.make_field()
        # max_field_s None: fleet() sets the limit from the field's lower bound
        limit = 1 if self.max_field_s is None else max(1, round(self.max_field_s / self.control_dt))
        return {
            "field": field_,
            "combines": self.combines,
            "carts": self.carts,
            "trucks": self.trucks,
            "action_level": "dispatch",
            "yield_map": procedural_yield(field_, mean_t_ha=self.mean_t_ha, seed=seed),
            "control_dt": self.control_dt,
            "max_cycles": limit,
        }

    def fleet(self, seed: int) -> FleetParallelEnv:
        """The dispatch-level fleet env of field seed ``seed`` (not yet reset)."""
        env = FleetParallelEnv(**self.env_kwargs(seed))
        if self.max_field_s is None:
            limit = TIME_LIMIT_FACTOR * env.setup.lower_bound_s + TIME_LIMIT_EXTRA_S
            env.max_cycles = max(1, round(limit / self.control_dt))
        return env


ALGOS = ("rllib-ppo", "sb3-ppo")
"""The blocks of a dispatch config: RLlib multi-agent PPO, Stable-Baselines3 PPO."""


def dataclass_from(cls, block, where: str):
    """``cls(**block)``; DispatchError naming ``where`` and a key or value it cannot take."""
    if block is None:
        block = {}
    if not isinstance(block, dict):
        raise DispatchError(f"{where}: expected a mapping, got {block!r}")
    block = dict(block)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(block) - names)
    if unknown:
        raise DispatchError(
            f"{where}: unknown key {unknown[0]!r}; valid: {', '.join(sorted(names))}"
        )
    if isinstance(block.get("hidden"), list):
        block["hidden"] = tuple(block["hidden"])
    try:
        return cls(**block)
    except (TypeError, DispatchError) as error:
        raise DispatchError(f"{where}: {error}") from None


def load_dispatch_config(path, algo: str) -> tuple[DispatchScenario, dict]:
    """The ``algo`` block of a dispatch config (YAML): its scenario and its ``train`` mapping
    (checked by the algorithm's own config class)."""
    import yaml

    if algo not in ALGOS:
        raise DispatchError(f"unknown algorithm {algo!r}; valid: {', '.join(ALGOS)}")
    try:
        with open(path) as fh:
            document = yaml.safe_load(fh)
    except OSError as error:
        raise DispatchError(f"{path}: cannot read ({error.strerror})") from None
    except yaml.YAMLError as error:
        raise DispatchError(f"{path}: not valid YAML ({error})") from None
    if not isinstance(document, dict) or algo not in document:
        raise DispatchError(f"{path}: no {algo!r} block")
    block = document[algo]
    if not isinstance(block, dict) or set(block) - {"scenario", "train"}:
        raise DispatchError(f"{path}: block {algo!r} takes only 'scenario' and 'train'")
    scenario = dataclass_from(DispatchScenario, block.get("scenario"), f"{path}: {algo}.scenario")
    return scenario, block.get("train") or {}


def check_eval_seeds(seeds) -> list[int]:
    """``seeds`` as ints, none of them a training seed (DispatchError otherwise)."""
    seeds = [int(s) for s in seeds]
    overlap = sorted(set(seeds) & set(TRAIN_SEEDS))
    if overlap:
        raise DispatchError(
            f"evaluation seeds {overlap[:5]} overlap the training seeds "
            f"{TRAIN_SEEDS.start}-{TRAIN_SEEDS.stop - 1}; use seeds >= {TRAIN_SEEDS.stop}"
        )
    return seeds


class _Tally:
    """The team reward's running totals of a fleet world and its controller."""

    def __init__(self, world, controller):
        self.world, self.controller = world, controller
        self.last = self.totals()

    def totals(self) -> dict[str, float]:
        w = self.world
        idle = sum(c.idle_s for c in w.combines) + sum(self.controller.stop_s)
        return {
            "idle_min": idle / 60.0,
            "collision": float(w.state().collisions),
            "crop_run_over_m2": w.crop.crop_run_over_m2,
        }

    def reward(self) -> float:
        """The team reward since the last call."""
        now = self.totals()
        reward = sum(REWARD_WEIGHTS[k] * (now[k] - self.last[k]) for k in now)
        self.last = now
        return reward


def episode_metrics(fleet: FleetParallelEnv, lower_bound_s: float) -> dict:
    """One episode's logistics metrics (times [s], grain [kg], areas [m^2])."""
    w, ctl = fleet.world, fleet.controller
    m = fleet.metrics()
    idle = [c.idle_s + s for c, s in zip(w.combines, ctl.stop_s, strict=True)]
    return {
        "finished": bool(ctl.done()),
        "field_time_s": w.time_s,
        "lower_bound_field_time_s": lower_bound_s,
        "combine_idle_s": sum(idle),
        "combine_idle_each_s": idle,
        "delivered_kg": m["delivered_kg"],
        "harvested_kg": m["harvested_kg"],
        "spilled_kg": m["spilled_kg"],
        "collisions": m["collisions"],
        "crop_run_over_m2": m["crop_run_over_m2"],
        "harvested_frac": m["harvested_area_m2"] / m["field_area_m2"],
    }


class FleetDecisions:
    """Every cart of a :class:`DispatchScenario` decides (see the module docstring).

    ``dispatcher=None``: the carts are the agents (``cart_j``, ``Discrete(N + 2)`` as
    ``fleet_v0``); their observation is ``fleet_v0``'s with, per combine, whether the
    controller stops it to wait for a cart and whether a cart serves it. With a baseline
    dispatcher no cart ever decides: :meth:`reset` plays the episode to its end.
    """

    def __init__(self, scenario: DispatchScenario, dispatcher: str | None = None):
        if dispatcher is not None and dispatcher not in BASELINES:
            raise DispatchError(f"dispatcher must be one of {list(BASELINES)}, got {dispatcher!r}")
        self.scenario, self.dispatcher = scenario, dispatcher
        self.possible_agents = [f"cart_{j}" for j in range(scenario.carts)]
        n = scenario.combines
        probe = scenario.fleet(0)
        size = probe.observation_space("cart_0").shape[0] + 2 * n
        self.observation_space = spaces.Box(-1.0, 1.0, (size,), np.float32)
        self.action_space = spaces.Discrete(n + 2)
        self.noop = n + 1
        """The ``stage`` order: no change for a staged or returning cart."""

    def reset(self, seed: int):
        """Start field seed ``seed``; the observations of the carts that decide first."""
        self.seed = seed
        self.fleet = self.scenario.fleet(seed)
        self.fleet.reset(seed=seed)
        if self.dispatcher is not None:
            world, staging = self.fleet.world, self.fleet.setup.staging
            opening = self.fleet.setup.opening_s
            self.fleet.controller = FleetController(
                world, self.dispatcher, staging=staging, opening_s=opening
            )
        self.tally = _Tally(self.fleet.world, self.fleet.controller)
        self.pending = dict.fromkeys(self.possible_agents, 0.0)
        self.last_order = {a: (None, -math.inf) for a in self.possible_agents}
        self.terminated = self.truncated = False
        self.orders = self.refused = 0
        self._deciding = self._who_decides()
        if self._deciding:  # the carts stand staged at the start: they decide before it moves
            return (
                self._observations(self._deciding),
                dict.fromkeys(self._deciding, 0.0),
                False,
                False,
            )
        return self._advance({})

    def step(self, actions: dict):
        """Give the deciding carts their orders and run to the next decision.

        Returns (observations, rewards, terminated, truncated) for the carts that decide
        next (every cart at the episode's end)."""
        for agent, action in actions.items():
            if agent not in self._deciding:
                raise DispatchError(f"{agent!r} is not deciding now; deciding: {self._deciding}")
            if not self.action_space.contains(int(action)):
                raise DispatchError(f"order of {agent!r} must be in [0, {self.noop}], got {action}")
        return self._advance(actions)

    def _advance(self, orders: dict):
        fleet, w = self.fleet, self.fleet.world
        n = self.scenario.combines
        base = {**dict.fromkeys([f"combine_{i}" for i in range(n)], 0)}
        base.update(dict.fromkeys(self.possible_agents, self.noop))
        actions = {**base, **{a: int(k) for a, k in orders.items()}}
        for agent in orders:
            self.orders += 1
            state = w.carts[int(agent.split("_")[1])].state
            self.last_order[agent] = (state, w.time_s)
        while True:
            before = [u.state for u in w.carts]
            _, _, terms, truncs, _ = fleet.step(actions)
            if orders:
                self.refused += sum(
                    int(orders[a] != self.noop and before[j] == w.carts[j].state)
                    for j, a in enumerate(self.possible_agents)
                    if a in orders
                )
                orders = {}
            actions = base
            reward = self.tally.reward()
            for agent in self.pending:
                self.pending[agent] += reward
            if not fleet.agents:
                self.terminated = bool(terms["cart_0"])
                self.truncated = bool(truncs["cart_0"])
                self._deciding = list(self.possible_agents)
                break
            self._deciding = self._who_decides()
            if self._deciding:
                break
        rewards = {a: self.pending[a] for a in self._deciding}
        for a in self._deciding:
            self.pending[a] = 0.0
        return self._observations(self._deciding), rewards, self.terminated, self.truncated

    def _who_decides(self) -> list[str]:
        if self.dispatcher is not None:
            return []
        w, out = self.fleet.world, []
        for j, agent in enumerate(self.possible_agents):
            state = w.carts[j].state
            if state not in DECIDES_IN:
                continue
            was, when = self.last_order[agent]
            if state != was or w.time_s - when >= self.scenario.decision_s - 1e-9:
                out.append(agent)
        return out

    def _observations(self, agents) -> dict:
        fleet, ctl = self.fleet, self.fleet.controller
        served = {p.combine for p in ctl.plans if p.combine is not None}
        extra = [float(x) for x in ctl.waiting] + [
            float(i in served) for i in range(self.scenario.combines)
        ]
        base = fleet._observations(agents)
        return {
            a: np.concatenate([base[a], np.asarray(extra, np.float32)]).astype(np.float32)
            for a in agents
        }

    def metrics(self) -> dict:
        out = episode_metrics(self.fleet, self.fleet.setup.lower_bound_s)
        out.update(orders=self.orders, refused_orders=self.refused)
        return out


Policy = Callable[[np.ndarray], int]
"""A learned dispatch policy: one cart's observation -> its order (deterministic)."""


def run_episode(scenario: DispatchScenario, seed: int, policy: str | Policy) -> dict:
    """One evaluation episode of field seed ``seed``: ``policy`` is a baseline dispatcher
    name or a learned policy (every cart uses it); returns :meth:`FleetDecisions.metrics`."""
    if isinstance(policy, str):
        env = FleetDecisions(scenario, dispatcher=policy)
        env.reset(seed)
        return env.metrics()
    env = FleetDecisions(scenario)
    obs, _, terminated, truncated = env.reset(seed)
    while not (terminated or truncated):
        actions = {a: int(policy(o)) for a, o in obs.items()}
        obs, _, terminated, truncated = env.step(actions)
    return env.metrics()


class FieldDecisions(gym.Env):
    """``GrainCartField-v0`` at ``action_level="dispatch"`` for one learning cart, asked only
    when its order can change something (as :class:`FleetDecisions`), for Stable-Baselines3.

    Every other cart and every combine follow the baseline ``dispatcher``. Each reset
    draws a training field seed from ``TRAIN_SEEDS`` (``options={"field_seed": s}`` picks
    one); the reward is the module's team reward.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: DispatchScenario, dispatcher: str = "heuristic"):
        if scenario.max_field_s is None:
            raise DispatchError("FieldDecisions needs a scenario with max_field_s set")
        self.scenario, self.dispatcher = scenario, dispatcher
        probe = self._view(0)
        size = probe.observation_space.shape[0] + 2 * scenario.combines
        self.observation_space = spaces.Box(-1.0, 1.0, (size,), np.float32)
        self.action_space = probe.action_space
        self.noop = scenario.combines + 1

    def _view(self, field_seed: int) -> GrainCartFieldEnv:
        return GrainCartFieldEnv(**self.scenario.env_kwargs(field_seed), dispatcher=self.dispatcher)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        field_seed = options.pop("field_seed", None)
        if options:
            raise DispatchError(f"FieldDecisions.reset: unknown options {sorted(options)}")
        if field_seed is None:
            field_seed = int(self.np_random.integers(TRAIN_SEEDS.start, TRAIN_SEEDS.stop))
        self.view = self._view(field_seed)
        self.view.reset(seed=field_seed)
        self.tally = _Tally(self.view.world, self.view.controller)
        self.last_order = (None, -math.inf)
        if self.view.world.carts[AGENT].state in DECIDES_IN:
            return self._observation(), {}
        return self._advance(None)[0], {}

    def step(self, action):
        world = self.view.world
        self.last_order = (world.carts[AGENT].state, world.time_s)
        obs, reward, terminated, truncated = self._advance(int(action))
        info = {"metrics": self.metrics()} if terminated or truncated else {}
        return obs, reward, terminated, truncated, info

    def _advance(self, action):
        view, world, reward = self.view, self.view.world, 0.0
        action = self.noop if action is None else action
        while True:
            _, _, terminated, truncated, _ = view.step(action)
            action = self.noop
            reward += self.tally.reward()
            if terminated or truncated:
                break
            state = world.carts[AGENT].state
            was, when = self.last_order
            if state in DECIDES_IN and (
                state != was or world.time_s - when >= self.scenario.decision_s - 1e-9
            ):
                break
        return self._observation(), reward, terminated, truncated

    def _observation(self) -> np.ndarray:
        view, ctl = self.view, self.view.controller
        served = {p.combine for p in ctl.plans if p.combine is not None}
        extra = [float(x) for x in ctl.waiting] + [
            float(i in served) for i in range(self.scenario.combines)
        ]
        base = view.fleet._observations([f"cart_{AGENT}"])[f"cart_{AGENT}"]
        return np.concatenate([base, np.asarray(extra, np.float32)]).astype(np.float32)

    def metrics(self) -> dict:
        return episode_metrics(self.view.fleet, self.view.fleet.setup.lower_bound_s)


def run_field_episode(env: FieldDecisions, seed: int, policy: Policy) -> dict:
    """One evaluation episode of ``env`` on field seed ``seed`` with ``policy``."""
    obs, _ = env.reset(seed=seed, options={"field_seed": seed})
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, _ = env.step(int(policy(obs)))
    return env.metrics()
