"""Stable-Baselines3 PPO for one cart's dispatch on ``GrainCartField-v0``
(:class:`graincart.agents.dispatch.FieldDecisions`): the agent is ``cart_0``, the baseline
runs the combines and any other cart.

:func:`train_sb3` writes to the run folder ``model.zip`` (saved after every rollout,
atomically), ``progress.jsonl`` (per rollout: env steps = decisions, episodes, mean episode
return, wall time) and ``run.json``. :func:`load_sb3_policy` gives the deterministic policy.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from graincart.agents.dispatch import (
    REWARD_WEIGHTS,
    DispatchError,
    DispatchScenario,
    FieldDecisions,
)
from graincart.atomic import atomic_path


@dataclass(frozen=True)
class Sb3Config:
    """PPO settings (stable-baselines3 names) of a dispatch training run."""

    time_budget_s: float = 600.0
    """Stop after the first rollout that ends past this wall time [s]."""
    max_timesteps: int = 100_000
    """Decisions at most."""
    dispatcher: str = "heuristic"
    """The baseline dispatcher of the carts other than the agent's."""
    n_steps: int = 128
    batch_size: int = 64
    n_epochs: int = 8
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    hidden: tuple[int, ...] = (64, 64)


def train_sb3(
    scenario: DispatchScenario,
    config: Sb3Config,
    out: str | os.PathLike,
    *,
    seed: int = 0,
    log=print,
) -> Path:
    """Train PPO on :class:`FieldDecisions` (see the module docstring); returns the folder."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run = {"algo": "sb3-ppo", "train_seed": seed, "scenario": scenario.to_dict()}
    run["reward_weights"] = REWARD_WEIGHTS
    run["config"] = {f.name: getattr(config, f.name) for f in fields(config)}
    with atomic_path(out / "run.json") as tmp:
        Path(tmp).write_text(json.dumps(run, indent=1) + "\n")
    progress = out / "progress.jsonl"
    progress.unlink(missing_ok=True)
    env = FieldDecisions(scenario, dispatcher=config.dispatcher)
    env.reset(seed=seed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        ent_coef=config.ent_coef,
        policy_kwargs={"net_arch": list(config.hidden)},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    start = time.monotonic()
    returns: list[float] = []

    class Progress(BaseCallback):
        """Logs and saves after every rollout; stops at the time budget."""

        episode_return, over_budget = 0.0, False

        def _on_step(self) -> bool:
            self.episode_return += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                returns.append(self.episode_return)
                self.episode_return = 0.0
            return not self.over_budget

        def _on_rollout_end(self) -> None:
            wall = round(time.monotonic() - start, 1)
            row = {
                "env_steps": self.num_timesteps,
                "episodes": len(returns),
                "episode_return_mean": float(np.mean(returns[-5:])) if returns else None,
                "wall_s": wall,
            }
            with progress.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            _save(self.model, out)
            log(
                f"{row['env_steps']} decisions, {row['episodes']} episodes, return "
                f"{row['episode_return_mean']}, {wall} s"
            )
            self.over_budget = wall >= config.time_budget_s

    model.learn(total_timesteps=config.max_timesteps, callback=Progress())
    _save(model, out)
    return out


def _save(model, out: Path) -> None:
    """``out/model.zip``, replaced only once written."""
    with atomic_path(out / "model.zip") as tmp:
        model.save(tmp.with_suffix(".zip"))  # SB3 appends .zip to other names
        tmp.with_suffix(".zip").replace(tmp)


def load_sb3_policy(run_dir: str | os.PathLike):
    """The deterministic policy of a run folder: observation -> order (int)."""
    from stable_baselines3 import PPO

    path = Path(run_dir) / "model.zip"
    if not path.is_file():
        raise DispatchError(f"{run_dir}: no trained policy (model.zip missing)")
    model = PPO.load(path, device="cpu")

    def policy(obs: np.ndarray) -> int:
        action, _ = model.predict(np.asarray(obs, np.float32), deterministic=True)
        return int(action)

    return policy
