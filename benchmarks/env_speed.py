"""GrainCart-v0 environment steps per second, beside CartPole-v1 measured in the same run.

Measures, with ``gymnasium.make`` (wrappers included):

* random actions, single process;
* GrainCartField-v0 (one learning cart in the 2x2 whole-field world on the default field,
  the baseline running every other machine), random actions, single process
  (``--field-steps``; its reset, which plans the field, is not timed);
* a policy (``--policy planner``: ``graincart.agents.planner_policy.FlatnessPlannerPolicy``,
  constructed with the env; called obs -> action, or through an SB3-style
  ``predict(obs) -> (action, state)``; reported unavailable where it does not exist);
* random actions in a stable-baselines3 ``SubprocVecEnv`` of 2 processes (env steps/s,
  both processes together).

Usage::

    .venv/bin/python benchmarks/env_speed.py [--steps 20000] [--field-steps 2000]
        [--policy planner] [--repeat 1] [--json]
    .venv/bin/python benchmarks/env_speed.py --profile   # where the step time goes
"""

from __future__ import annotations

import argparse
import cProfile
import importlib
import io
import json
import pstats
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import graincart  # noqa: F401  (registers GrainCart-v0)

GRAINCART, FIELD, CARTPOLE = "GrainCart-v0", "GrainCartField-v0", "CartPole-v1"


def steps_per_second(
    env_id: str, steps: int, policy: Callable[[gym.Env], Callable] | None = None
) -> float:
    """Env steps per CPU second of this process over ``steps`` steps (resets included),
    random actions or ``policy(env)``: CPU time, so that other jobs on a shared machine
    slow the numbers less (the ratio to CartPole is the figure to compare)."""
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    act = _as_callable(policy(env)) if policy else None
    actions = None if act else [env.action_space.sample() for _ in range(steps)]
    start = time.process_time()
    for i in range(steps):
        obs, _, terminated, truncated, _ = env.step(act(obs) if act else actions[i])
        if terminated or truncated:
            obs, _ = env.reset()
    elapsed = time.process_time() - start
    env.close()
    return steps / elapsed


def _as_callable(policy) -> Callable:
    """obs -> action of a callable policy or of one with an SB3-style ``predict``."""
    if hasattr(policy, "predict"):
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    return policy


def subproc_steps_per_second(env_id: str, steps: int, n_envs: int = 2) -> float:
    """Env steps per wall second (all processes) of random actions in an SB3 SubprocVecEnv."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = make_vec_env(env_id, n_envs=n_envs, seed=0, vec_env_cls=SubprocVecEnv)
    vec.reset()
    space = vec.action_space
    space.seed(0)
    rounds = max(1, steps // n_envs)
    actions = [np.stack([space.sample() for _ in range(n_envs)]) for _ in range(rounds)]
    start = time.perf_counter()
    for a in actions:
        vec.step(a)
    elapsed = time.perf_counter() - start
    vec.close()
    return rounds * n_envs / elapsed


def planner_policy() -> Callable[[gym.Env], Callable] | None:
    """``FlatnessPlannerPolicy`` if graincart.agents.planner_policy provides it, else None."""
    try:
        module = importlib.import_module("graincart.agents.planner_policy")
    except ImportError:
        return None
    return getattr(module, "FlatnessPlannerPolicy", None)


def profile(steps: int, top: int = 25) -> str:
    """cProfile of ``steps`` random GrainCart steps, sorted by own time."""
    profiler = cProfile.Profile()
    profiler.enable()
    steps_per_second(GRAINCART, steps)
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="steps per measurement")
    parser.add_argument(
        "--field-steps", type=int, default=2000, help=f"steps of {FIELD} (0: skip it)"
    )
    parser.add_argument("--policy", choices=("planner",), help="also time this policy")
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="one-process figures: the best of this many runs, CartPole and GrainCart "
        "alternating (other jobs on a shared machine only ever slow a run down)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--profile", action="store_true", help="print a cProfile and exit")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if args.field_steps < 0:
        parser.error(f"--field-steps must be >= 0, got {args.field_steps}")
    if args.repeat < 1:
        parser.error(f"--repeat must be >= 1, got {args.repeat}")
    if args.profile:
        print(profile(args.steps))
        return {}

    cartpole = graincart_random = 0.0
    for _ in range(args.repeat):
        cartpole = max(cartpole, steps_per_second(CARTPOLE, 5 * args.steps))
        graincart_random = max(graincart_random, steps_per_second(GRAINCART, args.steps))
    result: dict[str, float | str | None] = {
        "cartpole_sps": cartpole,
        "graincart_random_sps": graincart_random,
        "graincart_planner_sps": None,
        "field_random_sps": (
            steps_per_second(FIELD, args.field_steps) if args.field_steps else None
        ),
    }
    if args.policy == "planner":
        policy = planner_policy()
        if policy is None:
            result["planner"] = "unavailable: graincart.agents.planner_policy.FlatnessPlannerPolicy"
        else:
            result["graincart_planner_sps"] = steps_per_second(GRAINCART, args.steps, policy)
    result["graincart_subproc2_sps"] = subproc_steps_per_second(GRAINCART, args.steps)
    result["cartpole_subproc2_sps"] = subproc_steps_per_second(CARTPOLE, args.steps)
    keys = ("graincart_random_sps", "graincart_planner_sps", "field_random_sps")
    for key in (*keys, "graincart_subproc2_sps"):
        base = "cartpole_subproc2_sps" if "subproc" in key else "cartpole_sps"
        value = result[key]
        result[key.replace("_sps", "_vs_cartpole")] = (
            None if value is None else value / result[base]
        )

    if args.json:
        print(json.dumps(result))
    else:
        rows = [
            ("random, 1 process", "graincart_random_sps", "cartpole_sps"),
            ("planner policy, 1 process", "graincart_planner_sps", "cartpole_sps"),
            (f"{FIELD} random", "field_random_sps", "cartpole_sps"),
            ("random, SubprocVecEnv x2", "graincart_subproc2_sps", "cartpole_subproc2_sps"),
        ]
        print(f"{'':28s}{GRAINCART:>16s}{CARTPOLE:>16s}{'ratio':>9s}")
        for label, ours, theirs in rows:
            value = result[ours]
            shown = "n/a" if value is None else f"{value:,.0f}"
            ratio = "" if value is None else f"{value / result[theirs]:.3f}"
            print(f"{label:28s}{shown:>16s}{result[theirs]:>16,.0f}{ratio:>9s}")
        if "planner" in result:
            print(f"planner policy {result['planner']}")
    return result


if __name__ == "__main__":
    main()
