"""GrainCart environments: ``GrainCart-v0`` (Gymnasium) and its PettingZoo versions.

* :class:`GrainCartEnv` — the tractor is the agent, the combine scripted;
  ``gymnasium.make("GrainCart-v0")`` after ``import graincart``.
* :class:`GrainCartParallelEnv` — combine and tractor are agents;
  :func:`parallel_env` makes it, :func:`env` its AEC version.
* :class:`World` — the pymunk world under both, with its true :class:`WorldState`.
* :mod:`graincart.envs.fleet_v0` — N combines and M carts harvest a whole field
  (PettingZoo); :mod:`graincart.envs.field_view` its one-cart Gymnasium view
  ``GrainCartField-v0``.
"""

from graincart.envs.graincart_env import GrainCartEnv
from graincart.envs.parallel import GrainCartParallelEnv, env, parallel_env
from graincart.envs.task import Scenario
from graincart.envs.world import World, WorldError, WorldState

__all__ = [
    "GrainCartEnv",
    "GrainCartParallelEnv",
    "Scenario",
    "World",
    "WorldError",
    "WorldState",
    "env",
    "parallel_env",
]
