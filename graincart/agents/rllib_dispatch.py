"""Multi-agent PPO (RLlib) for cart dispatch: one policy shared by every cart of
:class:`graincart.agents.dispatch.FleetDecisions`, trained on a local Ray or a cluster.

:func:`train_rllib` runs RLlib's PPO (new API stack, torch) with
``policy_mapping_fn = lambda agent: "cart"`` in the Ray this process has initialised (the
command line wraps it in :func:`graincart.bench.ray_engine.ray_session`: a local Ray with
``--workers`` CPUs shut down after, or the cluster at ``--address``). Each training episode
draws its field seed from :data:`~graincart.agents.dispatch.TRAIN_SEEDS`. It writes to the
run folder:

* ``cart/``: the shared policy's RLModule (``RLModule.from_checkpoint`` loads it; tens of kB);
* ``progress.jsonl``: per iteration the env steps, episodes, mean episode return, wall time;
* ``run.json``: the scenario, the config and the training seed.

After every iteration the policy is saved (atomically: written beside and renamed), so an
interrupted run keeps its last one. :func:`load_rllib_policy` returns the greedy policy
(argmax of the logits): deterministic per observation.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from graincart.agents.dispatch import (
    REWARD_WEIGHTS,
    TRAIN_SEEDS,
    DispatchError,
    DispatchScenario,
    FleetDecisions,
)
from graincart.atomic import atomic_path

POLICY = "cart"
ENV_NAME = "graincart_dispatch"


@dataclass(frozen=True)
class RllibConfig:
    """PPO settings of a dispatch training run (RLlib names)."""

    time_budget_s: float = 900.0
    """Stop after the first iteration that ends past this wall time [s]."""
    max_iterations: int = 1000
    train_batch_size_per_learner: int = 256
    """Decisions (all carts together) per PPO update."""
    minibatch_size: int = 64
    num_epochs: int = 8
    lr: float = 3e-4
    gamma: float = 0.99
    lambda_: float = 0.95
    entropy_coeff: float = 0.01
    hidden: tuple[int, ...] = (64, 64)


class RllibFleetDecisions(MultiAgentEnv):
    """:class:`FleetDecisions` as an RLlib ``MultiAgentEnv``; ``env_config`` holds the
    :class:`DispatchScenario` fields. A reset with a seed seeds the draw of training field
    seeds; every episode draws one from ``TRAIN_SEEDS``."""

    def __init__(self, env_config: dict | None = None):
        super().__init__()
        self.decisions = FleetDecisions(DispatchScenario(**(env_config or {})))
        self.possible_agents = list(self.decisions.possible_agents)
        self.agents = list(self.possible_agents)
        self.observation_spaces = dict.fromkeys(self.agents, self.decisions.observation_space)
        self.action_spaces = dict.fromkeys(self.agents, self.decisions.action_space)
        self._rng = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        field_seed = int(self._rng.integers(TRAIN_SEEDS.start, TRAIN_SEEDS.stop))
        obs, _, _, _ = self.decisions.reset(field_seed)
        return obs, {a: {} for a in obs}

    def step(self, action_dict):
        obs, rewards, terminated, truncated = self.decisions.step(action_dict)
        ended = terminated or truncated
        terminateds = {a: terminated for a in obs} | {"__all__": terminated}
        truncateds = {a: truncated for a in obs} | {"__all__": truncated and not terminated}
        infos = {a: {} for a in obs}
        if ended:
            infos = {a: {"metrics": self.decisions.metrics()} for a in obs}
        return obs, rewards, terminateds, truncateds, infos


def ppo_config(scenario: DispatchScenario, config: RllibConfig, seed: int):
    """The RLlib ``PPOConfig`` of a run: one shared policy, sampling in the driver."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env(ENV_NAME, RllibFleetDecisions)
    module = RLModuleSpec(model_config={"fcnet_hiddens": list(config.hidden)})
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=scenario.to_dict())
        .framework("torch")
        .env_runners(num_env_runners=0, rollout_fragment_length="auto")
        .learners(num_learners=0)
        .multi_agent(policies={POLICY}, policy_mapping_fn=lambda agent_id, *a, **k: POLICY)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY: module}))
        .training(
            train_batch_size_per_learner=config.train_batch_size_per_learner,
            minibatch_size=config.minibatch_size,
            num_epochs=config.num_epochs,
            lr=config.lr,
            gamma=config.gamma,
            lambda_=config.lambda_,
            entropy_coeff=config.entropy_coeff,
        )
        .debugging(seed=seed, log_level="ERROR")
        .reporting(metrics_num_episodes_for_smoothing=5)
    )


def _save_policy(algo, out: Path) -> None:
    """The shared RLModule to ``out/cart``, replacing the old one only once written."""
    tmp = Path(tempfile.mkdtemp(prefix=".cart-", dir=out))
    algo.get_module(POLICY).save_to_path(tmp / POLICY)
    target = out / POLICY
    old = out / ".cart-old"
    if target.exists():
        target.rename(old)
    (tmp / POLICY).rename(target)
    shutil.rmtree(old, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)


def train_rllib(
    scenario: DispatchScenario,
    config: RllibConfig,
    out: str | os.PathLike,
    *,
    seed: int = 0,
    resume: bool = False,
    log=print,
) -> Path:
    """Train the shared cart policy in the initialised Ray (see the module docstring);
    returns the run folder. ``resume``: start from the folder's saved policy (its weights;
    the optimiser starts afresh) and append to its progress, for another ``time_budget_s``."""
    import ray

    if not ray.is_initialized():
        raise DispatchError("train_rllib needs an initialised Ray (see ray_engine.ray_session)")
    torch.set_num_threads(1)
    out = Path(out).resolve()  # RLlib reads a relative path as a URI
    out.mkdir(parents=True, exist_ok=True)
    progress = out / "progress.jsonl"
    done_rows = []
    if resume:
        if not (out / POLICY).is_dir():
            raise DispatchError(f"{out}: nothing to resume ({POLICY}/ missing)")
        run = json.loads((out / "run.json").read_text())
        scenario, seed = DispatchScenario(**run["scenario"]), run["train_seed"]
        done_rows = [json.loads(line) for line in progress.read_text().splitlines()]
        run["resumed"] = [*run.get("resumed", []), len(done_rows)]
    else:
        run = {"algo": "rllib-ppo", "train_seed": seed, "scenario": scenario.to_dict()}
        run["reward_weights"] = REWARD_WEIGHTS
        progress.unlink(missing_ok=True)
    run["config"] = {f.name: getattr(config, f.name) for f in fields(config)}
    with atomic_path(out / "run.json") as tmp:
        Path(tmp).write_text(json.dumps(run, indent=1) + "\n")
    algo = ppo_config(scenario, config, seed + len(done_rows)).build_algo()
    if resume:  # into the learner, then to the env runners (RLlib skips the local one)
        algo.restore_from_path(out / POLICY, component=f"learner_group/learner/rl_module/{POLICY}")
        algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group)
    steps0 = done_rows[-1]["env_steps"] if done_rows else 0
    episodes0 = done_rows[-1]["episodes"] if done_rows else 0
    wall0 = done_rows[-1]["wall_s"] if done_rows else 0.0
    start = time.monotonic()
    try:
        for iteration in range(len(done_rows) + 1, config.max_iterations + 1):
            result = algo.train()
            runners = result.get("env_runners", {})
            row = {
                "iteration": iteration,
                "env_steps": steps0 + int(runners.get("num_env_steps_sampled_lifetime", 0)),
                "episodes": episodes0 + int(runners.get("num_episodes_lifetime", 0)),
                "episode_return_mean": runners.get("episode_return_mean"),
                "wall_s": round(wall0 + time.monotonic() - start, 1),
            }
            with progress.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            _save_policy(algo, out)
            log(
                f"iteration {iteration}: {row['episodes']} episodes, return "
                f"{row['episode_return_mean']}, {row['wall_s']} s"
            )
            if time.monotonic() - start >= config.time_budget_s:
                break
    finally:
        algo.stop()
    return out


def load_rllib_policy(run_dir: str | os.PathLike):
    """The greedy shared policy of a run folder: observation -> order (int)."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    path = Path(run_dir).resolve() / POLICY
    if not path.is_dir():
        raise DispatchError(f"{run_dir}: no trained policy ({POLICY}/ missing)")
    module = RLModule.from_checkpoint(path)
    module.eval()

    def policy(obs: np.ndarray) -> int:
        with torch.no_grad():
            batch = {"obs": torch.as_tensor(np.asarray(obs, np.float32)[None])}
            logits = module.forward_inference(batch)["action_dist_inputs"]
        return int(torch.argmax(logits, dim=-1)[0])

    return policy
