"""GrainCart: autonomous grain-cart formation following.

A tractor pulling a grain cart drives beside a harvesting combine so that the combine's
unloading auger stays over the cart, without collision: the differential-flatness
formation following of Hao, Laxton, Benson & Agrawal (Trans. ASAE 47(3), 2004).

Layers, each importing only those before it: :mod:`graincart.vehicles` (geometry and
presets), :mod:`graincart.field` (tracks and trajectories), :mod:`graincart.planners`,
:mod:`graincart.envs` (pymunk world, Gymnasium and PettingZoo envs),
:mod:`graincart.agents`, :mod:`graincart.bench`.

Importing the package registers the Gymnasium envs ``GrainCart-v0`` and
``GrainCartField-v0`` (one learning cart in the whole-field fleet world); the env modules
and pymunk load only when one is made::

    import gymnasium as gym
    import graincart

    env = gym.make("GrainCart-v0")  # or gym.make("graincart:GrainCart-v0")
"""

import gymnasium

__version__ = "0.1.0"

MAX_EPISODE_STEPS = 2500
"""GrainCart-v0's TimeLimit: 250 s at the default 0.1 s control period (the default
finishing pass lasts 200 s)."""

gymnasium.register(
    id="GrainCart-v0",
    entry_point="graincart.envs.graincart_env:GrainCartEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)

gymnasium.register(
    id="GrainCartField-v0",
    entry_point="graincart.envs.field_view:GrainCartFieldEnv",
)
