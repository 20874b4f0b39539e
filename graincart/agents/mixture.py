"""One env made of several: each episode plays one of them, drawn with the env's own RNG.

Training on a mix of combine paths (straight, headland turn, the finishing pass) in every
worker keeps each rollout varied without one worker per path. Spaces must agree.
"""

from __future__ import annotations

import gymnasium as gym


class EnvMixture(gym.Env):
    """Draw one of ``envs`` per episode (uniformly, from ``np_random``) and play it.

    Each reset reseeds the drawn env from this env's RNG, so ``reset(seed=k)`` then the
    following resets reproduce the same sequence of episodes. ``info["mixture_index"]`` is
    the index of the env playing.
    """

    def __init__(self, envs: list[gym.Env]):
        if not envs:
            raise ValueError("EnvMixture needs at least one env")
        first = envs[0]
        for i, env in enumerate(envs[1:], 1):
            if env.observation_space != first.observation_space:
                raise ValueError(
                    f"EnvMixture: env {i} observation space {env.observation_space} differs "
                    f"from env 0's {first.observation_space}"
                )
            if env.action_space != first.action_space:
                raise ValueError(
                    f"EnvMixture: env {i} action space {env.action_space} differs from env 0's "
                    f"{first.action_space}"
                )
        self.envs = list(envs)
        self.observation_space = first.observation_space
        self.action_space = first.action_space
        self.metadata = first.metadata
        self.render_mode = first.render_mode
        self.active = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.active = int(self.np_random.integers(len(self.envs)))
        inner_seed = int(self.np_random.integers(2**31))
        observation, info = self.envs[self.active].reset(seed=inner_seed, options=options)
        return observation, {**info, "mixture_index": self.active}

    def step(self, action):
        observation, reward, terminated, truncated, info = self.envs[self.active].step(action)
        return observation, reward, terminated, truncated, {**info, "mixture_index": self.active}

    def render(self):
        return self.envs[self.active].render()

    def close(self):
        for env in self.envs:
            env.close()
