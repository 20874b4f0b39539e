"""Residual RL on the planner: the agent's action is a bounded correction to the baseline's.

The executed action is ``clip(a_planner + scale * clip(a_rl, -1, 1), -1, 1)`` where
``a_planner`` is :class:`~graincart.agents.planner_policy.FlatnessPlannerPolicy`'s action for
the current state. The agent observes the env's observation, then ``a_planner``, then the
meaning of the turn action (+1: yaw rate, differential drive; -1: steering angle, car-like),
3 more entries. With ``a_rl = 0`` the agent is the planner, so training starts from the
baseline and only has to learn what the model leaves out (sensor noise, delays, slip).
:class:`ResidualPlanner` holds this logic once; :class:`ResidualPlannerWrapper` applies it to an
env for training and :mod:`graincart.agents.loading` to a loaded model for evaluation.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from graincart.agents.planner_policy import FlatnessPlannerPolicy
from graincart.envs.task import box, checked_action

EXTRA_OBSERVATIONS = 3
"""Entries the residual agent observes beyond the env's: planner action (2), turn kind."""


class ResidualPlanner:
    """The planner's action and the residual combination for one made ``GrainCart-v0``.

    Args:
        env: the env (wrappers allowed); the planner plans its scenario once.
        scale: bound of the correction, in action units (> 0).
    """

    def __init__(self, env, scale: float):
        if not (isinstance(scale, int | float) and 0 < scale <= 2):
            raise ValueError(f"residual scale must be a number in (0, 2], got {scale!r}")
        self.scale = float(scale)
        self.planner = FlatnessPlannerPolicy(env)
        self.planner_action = np.zeros(2, np.float32)
        diff = self.planner.vehicles.tractor_model == "diff"
        self.turn_kind = np.array([1.0 if diff else -1.0], np.float32)
        self.planner_seconds = 0.0
        """Wall-clock time spent in the planner's actions so far [s]."""

    def observe(self, observation) -> np.ndarray:
        """The agent's observation: ``observation``, the planner's action for now, the turn
        kind."""
        start = time.perf_counter()
        self.planner_action = self.planner.action()
        self.planner_seconds += time.perf_counter() - start
        obs = np.asarray(observation, np.float32)
        return np.concatenate([obs, self.planner_action, self.turn_kind])

    def combine(self, residual) -> np.ndarray:
        """The executed action for the agent's ``residual`` (2 numbers, clipped to [-1, 1])."""
        correction = self.scale * np.asarray(checked_action(residual, 2, "residual action"))
        return np.clip(self.planner_action + correction, -1.0, 1.0).astype(np.float32)


class ResidualPlannerWrapper(gym.Wrapper):
    """``GrainCart-v0`` seen by a residual agent (observation + planner action, correction).

    ``info["planner_action"]`` and ``info["executed_action"]`` report each step's split.
    """

    def __init__(self, env: gym.Env, scale: float = 0.3):
        super().__init__(env)
        self.residual = ResidualPlanner(env, scale)
        self.observation_space = box(env.observation_space.shape[0] + EXTRA_OBSERVATIONS)

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        return self.residual.observe(observation), info

    def step(self, action):
        planner_action = self.residual.planner_action
        executed = self.residual.combine(action)
        observation, reward, terminated, truncated, info = self.env.step(executed)
        info = {**info, "planner_action": planner_action, "executed_action": executed}
        return self.residual.observe(observation), reward, terminated, truncated, info
