"""PettingZoo version of GrainCart: the combine and the tractor both learn."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from graincart.envs.task import (
    COMBINE_REWARD_WEIGHTS,
    FormationTask,
    Scenario,
    box,
    check_joint_actions,
    check_render_mode,
    check_weights,
    checked_action,
    combine_observation_names,
    tractor_observation_names,
    weighted,
)

COMBINE_SPEED_RANGE = (0.5, 1.2)
"""Default (slowest, fastest) combine speed scale of the trim action."""
MAX_CYCLES = 2500
"""Default steps before truncation (as GrainCart-v0's TimeLimit)."""


class _Combine:
    """The combine's role: trims its speed along the track."""

    def __init__(self, task: FormationTask, speed_range: tuple[float, float], weights):
        self.task, self.speed_range, self.weights = task, speed_range, weights
        n = len(combine_observation_names(task.scenario.preview_points))
        self.observation_space, self.action_space = box(n), box(1)

    def control(self, action: list[float], controls: dict) -> None:
        """Trim a in [-1, 1] -> speed scale: 1 at 0, linear to each end of the range."""
        lo, hi = self.speed_range
        a = action[0]
        controls["speed_scale"] = 1.0 + a * ((1.0 - lo) if a < 0 else (hi - 1.0))

    def observe(self) -> np.ndarray:
        return self.task.combine_observation(self.speed_range)

    def terms(self) -> dict[str, float]:
        return self.task.combine_reward_terms(self.speed_range)


class _Tractor:
    """The tractor's role: as in GrainCart-v0."""

    def __init__(self, task: FormationTask):
        self.task, self.weights = task, task.weights
        n = len(tractor_observation_names(task.scenario.preview_points))
        self.observation_space, self.action_space = box(n), box(2)

    def control(self, action: list[float], controls: dict) -> None:
        controls["action"] = tuple(action)

    def observe(self) -> np.ndarray:
        return self.task.tractor_observation()

    def terms(self) -> dict[str, float]:
        return self.task.reward_terms()


class GrainCartParallelEnv(ParallelEnv):
    """
    ## Description

    GrainCart-v0 (see :class:`~graincart.envs.graincart_env.GrainCartEnv`, which documents
    the world, the tractor's action, observation and reward terms, the starting state and
    the info) with the combine as a second agent: it may trim its speed along its track
    to help the tractor keep the formation, at a cost in harvesting time. Agents are built
    from the formation list ``FORMATION`` (one combine and one tractor-cart now; the names
    carry an index for more).

    ## Agents and Action Spaces

    | Agent | Action | Scaling |
    |-------|--------|---------|
    | combine_0 | ``Box(-1, 1, (1,))`` trim | speed scale: 1 at 0, linear to lo at -1, hi at +1 |
    | tractor_0 | ``Box(-1, 1, (2,))`` | as GrainCart-v0 |

    The speed scale is the rate of the combine's track time; (lo, hi) is
    ``combine_speed_range``.

    ## Observation Spaces

    tractor_0: as GrainCart-v0. combine_0: ``Box(-1, 1, (16 + 2 * preview_points,))``,
    in the combine's frame, clipped; L, S, P as in GrainCart-v0:

    | Num | Observation | Normalisation |
    |-----|-------------|---------------|
    | 0   | combine speed | / (1.5 combine.max_speed) |
    | 1   | combine yaw rate | / tractor.max_yaw_rate |
    | 2   | current speed trim (inverse of the action map) | - |
    | 3, 4 | spout minus cart-bin centre, x, y | / S |
    | 5, 6 | cart axle minus its formation position (eqs 6-7), x, y | / L |
    | 7, 8 | sin, cos of cart heading - combine heading | - |
    | 9, 10 | tractor position relative to the combine, x, y | / L |
    | 11  | min clearance tractor/cart to combine | / L |
    | 12  | progress along the track | fraction |
    | 13+2i, 14+2i | own path ``(i+1) * preview_dt * speed scale`` s ahead, x, y | / P |
    | N-3, N-2, N-1 | tank fill, cart fill, auger running | fractions, 0/1 |

    ## Rewards

    tractor_0: as GrainCart-v0. combine_0: the weighted sum of formation (+1), inside
    (+1), transfer (+1), spill (-2), collision (-100) (shared with the tractor) and
    slowdown (-1): ``max(0, 1 - speed scale) / (1 - combine_speed_range[0])``. Per-term
    values are in each agent's ``info["reward_terms"]``.

    ## Episode End

    All agents terminate together on a collision, a jackknife or the end of the track,
    and are truncated after ``max_cycles`` steps; ``agents`` is then empty. Stepping then
    raises ``RuntimeError``.

    ## Arguments

    The scenario keywords of GrainCart-v0 plus ``combine_speed_range`` ((slowest,
    fastest) speed scale, default (0.5, 1.2)), ``combine_reward_weights`` (dict) and
    ``max_cycles`` (default 2500). Unknown keywords raise ``TypeError``.
    ``graincart.envs.parallel_env(**kwargs)`` makes this env and
    ``graincart.envs.env(**kwargs)`` its AEC version.

    ## Version History

    * v0: Initial version.
    """

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "name": "graincart_v0",
        "is_parallelizable": True,
        "render_fps": 10,
    }
    FORMATION = (("combine", 0), ("tractor", 0))

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        combine_speed_range: tuple[float, float] = COMBINE_SPEED_RANGE,
        combine_reward_weights: dict[str, float] | None = None,
        max_cycles: int = MAX_CYCLES,
        **kwargs,
    ):
        own = ("combine_speed_range", "combine_reward_weights", "max_cycles")
        check_render_mode(render_mode, self.metadata)
        self.scenario = Scenario.from_kwargs(type(self).__name__, kwargs, own)
        if self.scenario.task != "follow":
            raise ValueError(
                f"{type(self).__name__}: task={self.scenario.task!r} is a GrainCart-v0 task; "
                "the two-agent env runs task='follow' only"
            )
        try:
            lo, hi = (float(x) for x in combine_speed_range)
        except (TypeError, ValueError):
            raise ValueError(
                f"combine_speed_range must be (slowest, fastest), got {combine_speed_range!r}"
            ) from None
        if not (0.0 <= lo < 1.0 < hi <= 1.5):
            raise ValueError(
                f"combine_speed_range={combine_speed_range!r} must satisfy "
                "0 <= slowest < 1 < fastest <= 1.5"
            )
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"max_cycles must be a positive int, got {max_cycles!r}")
        self.max_cycles = max_cycles
        self.render_mode = render_mode
        self.task = FormationTask(self.scenario)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.task.world.control_dt)}
        weights = check_weights(
            "combine_reward_weights", combine_reward_weights, COMBINE_REWARD_WEIGHTS
        )
        roles = {
            "combine": lambda: _Combine(self.task, (lo, hi), weights),
            "tractor": lambda: _Tractor(self.task),
        }
        self._roles = {f"{role}_{i}": roles[role]() for role, i in self.FORMATION}
        self.possible_agents = list(self._roles)
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> spaces.Box:
        return self._role(agent).observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._role(agent).action_space

    def _role(self, agent: str):
        try:
            return self._roles[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents: {self.possible_agents}") from None

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode (``options`` are not used)."""
        if seed is not None or not hasattr(self, "_np_random"):
            self._np_random, _ = seeding.np_random(seed)
        self.task.reset(self._np_random)
        self.agents = list(self.possible_agents)
        self._cycles = 0
        observations = {a: r.observe() for a, r in self._roles.items()}
        return observations, self._infos()

    def _infos(self) -> dict[str, dict]:
        base = self.task.info({})
        return {a: {**base, "reward_terms": r.terms()} for a, r in self._roles.items()}

    def step(self, actions: dict):
        check_joint_actions("GrainCartParallelEnv", self.agents, actions)
        controls = {}
        for agent, role in self._roles.items():
            size = role.action_space.shape[0]
            role.control(checked_action(actions[agent], size, f"action of {agent!r}"), controls)
        self.task.advance(**controls)
        self._cycles += 1
        done = self.task.end_reason is not None
        truncated = not done and self._cycles >= self.max_cycles
        observations = {a: r.observe() for a, r in self._roles.items()}
        infos = self._infos()
        rewards = {a: weighted(r.weights, infos[a]["reward_terms"]) for a, r in self._roles.items()}
        terminations = dict.fromkeys(self.agents, done)
        truncations = dict.fromkeys(self.agents, truncated)
        if done or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def render(self):
        """The frame as (H, W, 3) uint8 ("rgb_array"), drawn in a window ("human")."""
        return self.task.render(self.render_mode, self.metadata["render_fps"])

    def close(self):
        self.task.close()


def parallel_env(**kwargs) -> GrainCartParallelEnv:
    """The PettingZoo parallel GrainCart env (keywords as :class:`GrainCartParallelEnv`)."""
    return GrainCartParallelEnv(**kwargs)


def env(**kwargs):
    """The AEC version of :func:`parallel_env`."""
    return parallel_to_aec(parallel_env(**kwargs))
