"""Run policies on benchmark scenarios and write one results file per episode.

:func:`run_episode` plays one episode and returns its result (:mod:`graincart.bench.results`);
:func:`evaluate` runs every (policy, scenario, seed, episode) on an engine and writes
``<policy>__<scenario>__seed<k>__ep<j>.json`` (``<policy>__train<t>__...`` in an entry of
several training runs, for the run of training seed ``t``) atomically under ``out_dir``.
Engines: ``"local"``, a spawn-safe process pool; ``"ray"``, a Ray task per run
(:mod:`graincart.bench.ray_engine`; Ray is imported only then). A file already holding the
same run is kept, so a rerun continues.

Policies are given as picklable specs ``(kind, path)``: ``("planner", None)`` is
:class:`~graincart.agents.planner_policy.FlatnessPlannerPolicy`; the trained kinds (``"ppo"``,
``"sac"``, ``"residual"``) are loaded from the model directory ``path`` by
:func:`graincart.agents.loading.load_policy`. Policies are built in the worker, never pickled.
A learned policy's training seed (its run's ``config.yaml``) goes into every result as
``policy.train_seed``; one entry name may hold several training runs of one kind, whose spread
the leaderboard shows.

Seeds: episode 0 of seed ``k`` resets the env with ``seed=k``; episode ``j > 0`` with a seed
derived from ``(k, j)`` by :func:`reset_seed`, so every entry is reproducible on its own.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from graincart.agents.loading import KINDS, PolicyLoadError, load_policy, model_directory, run_spec
from graincart.bench.metrics import EpisodeAccumulator
from graincart.bench.results import (
    ResultsError,
    build_result,
    graincart_version,
    read_results,
    write_result,
)
from graincart.bench.scenarios import Scenario, check_eval_seeds, resolve

PLANNER = "planner"
POLICY_KINDS = (PLANNER, *KINDS)
"""The planner, and the trained kinds loaded by :func:`graincart.agents.loading.load_policy`."""
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
ENGINES = ("local", "ray")
"""Where the runs execute: a local process pool, or Ray tasks (a local Ray or a cluster)."""


class EvaluationError(ValueError):
    """Invalid evaluation arguments, or a run that failed (the message names the run)."""


class PolicySpec(NamedTuple):
    """A picklable policy description: ``kind`` and model ``path`` (None for the planner)."""

    kind: str
    path: str | None = None


def policy_spec(spec: PolicySpec | tuple | str) -> PolicySpec:
    """Check ``spec`` (``(kind, path)``, ``"planner"`` or ``"kind:path"``) before running.

    Raises :class:`EvaluationError` for an unknown kind, a planner with a path, or a learned
    policy whose path is not a model directory (or its ``model.zip``).
    """
    if isinstance(spec, str):
        kind, _, path = spec.partition(":")
        spec = (kind, path or None)
    try:
        kind, path = spec
    except (TypeError, ValueError):
        raise EvaluationError(
            f"policy spec must be (kind, path), 'planner' or 'kind:path', got {spec!r}"
        ) from None
    if kind not in POLICY_KINDS:
        raise EvaluationError(f"unknown policy kind {kind!r}; valid: {', '.join(POLICY_KINDS)}")
    if kind == PLANNER:
        if path is not None:
            raise EvaluationError(f"the planner policy takes no model path, got {path!r}")
        return PolicySpec(kind, None)
    if path is None:
        raise EvaluationError(f"{kind} policy needs a model path: '{kind}:DIR'")
    try:
        directory = model_directory(path)
    except PolicyLoadError as error:
        raise EvaluationError(f"{kind} policy: {error}") from None
    return PolicySpec(kind, str(directory))


def make_policy(spec: PolicySpec | tuple | str, env):
    """The policy of ``spec`` for the made ``env``."""
    kind, path = policy_spec(spec)
    if kind == PLANNER:
        from graincart.agents.planner_policy import FlatnessPlannerPolicy

        return FlatnessPlannerPolicy(env)
    return load_policy(kind, path, env)


def train_seed(spec: PolicySpec) -> int | None:
    """The training seed of a checked learned ``spec`` (its run's ``config.yaml``); None for the
    planner."""
    if spec.kind == PLANNER:
        return None
    try:
        return run_spec(Path(spec.path)).seed
    except PolicyLoadError as error:
        raise EvaluationError(f"{spec.kind} policy: {error}") from None


def reset_seed(seed: int, episode: int) -> int:
    """The env seed of ``episode`` under ``seed``: ``seed`` itself for episode 0."""
    if episode == 0:
        return seed
    return int(np.random.SeedSequence(seed, spawn_key=(episode,)).generate_state(1)[0])


def _limit_threads() -> None:
    """One BLAS/torch thread per worker (the pool already uses the cores)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def run_episode(
    policy_factory: Callable[[Any], Any],
    scenario: Scenario | str,
    seed: int,
    *,
    episode: int = 0,
    policy_info: Mapping[str, Any] | None = None,
    command: list[str] | None = None,
) -> dict[str, Any]:
    """Play one episode of ``scenario`` with ``policy_factory(env)``; returns the result dict.

    ``policy_info`` is the result's ``policy`` block ({name, kind, path, train_seed}; default:
    the factory's name, kind "custom"). The mean ``predict`` wall-clock time per step is split
    by :func:`compute_block`.
    ``command`` defaults to this process's command line.
    """
    (scenario,) = resolve(scenario)
    if policy_info is None:
        name = getattr(policy_factory, "__name__", type(policy_factory).__name__)
        policy_info = {"name": name, "kind": "custom", "path": None}
    env = scenario.make_env()
    try:
        policy = policy_factory(env)
        _limit_threads()
        dt_s = env.unwrapped.control_dt
        accumulator = EpisodeAccumulator()
        obs, _ = env.reset(seed=reset_seed(seed, episode))
        done = False
        while not done:
            start = time.perf_counter()
            action, _ = policy.predict(obs, deterministic=True)
            compute_s = time.perf_counter() - start
            obs, _, terminated, truncated, info = env.step(action)
            accumulator.add_step(info, dt_s, compute_s)
            done = terminated or truncated
    finally:
        env.close()
    metrics = accumulator.episode_metrics()
    return build_result(
        policy=dict(policy_info),
        scenario=scenario.to_result(),
        seed=seed,
        episode=episode,
        metrics=metrics,
        compute=compute_block(policy, metrics["compute_ms_per_step"], accumulator.n_steps),
        command=command,
    )


def compute_block(policy, ms_per_step: float, n_steps: int) -> dict[str, float | None]:
    """The results' ``compute`` block: the per-step time split into the planner's part (the
    policy's ``planner_seconds``, cumulative, if it has one; all of it for a policy with a
    ``plan`` and no such counter) and the learned part, and the plan's solve time."""
    ms = ms_per_step
    plan = getattr(policy, "plan", None)
    plan_s = None if plan is None else float(plan.solve_time_s)
    planner_s = getattr(policy, "planner_seconds", None)
    if planner_s is None:
        planned = plan is not None
        return {
            "planner_ms_per_step": ms if planned else None,
            "policy_ms_per_step": None if planned else ms,
            "plan_s": plan_s,
        }
    planner_ms = 1000.0 * planner_s / max(n_steps, 1)
    return {
        "planner_ms_per_step": planner_ms,
        "policy_ms_per_step": max(ms - planner_ms, 0.0),
        "plan_s": plan_s,
    }


def result_name(
    policy: str, scenario: str, seed: int, episode: int, train_seed: int | None = None
) -> str:
    """The results file name of one run (with ``__train<t>`` for training seed ``t``)."""
    trained = "" if train_seed is None else f"__train{train_seed}"
    return f"{policy}{trained}__{scenario}__seed{seed}__ep{episode}.json"


class _Run(NamedTuple):
    policy: str
    spec: PolicySpec
    train_seed: int | None
    scenario: Scenario
    seed: int
    episode: int
    path: Path
    command: list[str]

    def policy_info(self) -> dict[str, Any]:
        """The results' ``policy`` block."""
        kind, path = self.spec
        return {"name": self.policy, "kind": kind, "path": path, "train_seed": self.train_seed}


def _execute(run: _Run) -> str:
    """Worker: play one run and write its file."""
    result = run_episode(
        functools.partial(make_policy, run.spec),
        run.scenario,
        run.seed,
        episode=run.episode,
        policy_info=run.policy_info(),
        command=run.command,
    )
    return str(write_result(run.path, result))


def _init_worker() -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    _limit_threads()


def check_policy_name(name: str) -> str:
    """``name`` if it can name an entry (and its results files); else :class:`EvaluationError`."""
    if not isinstance(name, str) or not _NAME.match(name) or "__" in name:
        raise EvaluationError(f"policy name {name!r}: use letters, digits, '.', '-', '_' (no '__')")
    return name


def _entry_runs(name: str, given) -> list[tuple[PolicySpec, int | None]]:
    """The checked (spec, training seed) of entry ``name``: one spec, or a list of training runs
    of one learned kind with distinct training seeds."""
    check_policy_name(name)
    specs = [policy_spec(spec) for spec in (given if isinstance(given, list) else [given])]
    if not specs:
        raise EvaluationError(f"policy {name!r}: no model given")
    runs = [(spec, train_seed(spec)) for spec in specs]
    if len(runs) > 1:
        kinds = sorted({spec.kind for spec in specs})
        if len(kinds) > 1 or PLANNER in kinds:
            raise EvaluationError(
                f"policy {name!r}: several models under one name must be training runs of one "
                f"learned kind, got {kinds}"
            )
        seen: dict[int | None, str] = {}
        for spec, seed in runs:
            if seed in seen:
                raise EvaluationError(
                    f"policy {name!r}: {spec.path} and {seen[seed]} have the same training seed "
                    f"{seed}; one entry's runs need distinct training seeds"
                )
            seen[seed] = spec.path
    return runs


def _plan_runs(policies, scenarios, seeds, episodes, out_dir, command) -> list[_Run]:
    if not isinstance(policies, Mapping) or not policies:
        raise EvaluationError("policies must be a non-empty dict {name: (kind, path)}")
    entries = {name: _entry_runs(name, given) for name, given in policies.items()}
    scenarios = resolve(scenarios)
    seeds = check_eval_seeds(seeds)
    if not seeds:
        raise EvaluationError("no seeds given")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise EvaluationError(f"episodes must be an int >= 1, got {episodes!r}")
    out_dir = Path(out_dir)
    return [
        _Run(
            name, spec, t, s, seed, ep, out_dir / result_name(name, s.name, seed, ep, key), command
        )
        for name, runs in entries.items()
        for spec, t in runs
        for key in [t if len(runs) > 1 else None]  # names tell apart the runs of one entry
        for s in scenarios
        for seed in dict.fromkeys(seeds)
        for ep in range(episodes)
    ]


def _entry(result: Mapping[str, Any]) -> dict[str, Any]:
    """What makes two results files the same benchmark entry: the package version, the policy
    (name, kind, model path), the scenario (name, version, env kwargs), seed and episode."""
    policy = dict(result["policy"])
    if policy["path"] is not None:
        policy["path"] = os.path.normpath(policy["path"])
    return {
        "graincart_version": result["graincart_version"],
        "policy": policy,
        "scenario": result["scenario"],
        "seed": result["seed"],
        "episode": result["episode"],
    }


def _without_existing(runs: list[_Run]) -> tuple[list[_Run], int]:
    """``runs`` less those whose file already holds the identical entry, and how many those
    are. Files holding another entry, or no readable result, raise :class:`EvaluationError`
    naming the first and how many there are."""
    todo, kept, clashes = [], 0, []
    for run in runs:
        if not run.path.exists():
            todo.append(run)
            continue
        planned = _entry(
            {
                "graincart_version": graincart_version(),
                "policy": run.policy_info(),
                "scenario": run.scenario.to_result(),
                "seed": run.seed,
                "episode": run.episode,
            }
        )
        try:
            (found,) = read_results(run.path)
        except ResultsError as error:
            clashes.append(str(error))
            continue
        found = _entry(found)
        if found == planned:
            kept += 1
            continue
        key = next(k for k in planned if planned[k] != found[k])
        clashes.append(f"{run.path} holds another run: {key} {found[key]!r}, not {planned[key]!r}")
    if clashes:
        raise EvaluationError(
            f"{clashes[0]} ({len(clashes)} of {len(runs)} results files would be overwritten); "
            "pass --overwrite (overwrite=True) to replace them, or another --out"
        )
    return todo, kept


def check_engine(engine: str, workers: int, address: str | None) -> None:
    """Raise :class:`EvaluationError` for an unknown engine, bad ``workers`` or an ``address``
    without the ray engine."""
    if engine not in ENGINES:
        raise EvaluationError(f"engine {engine!r}: valid: {', '.join(ENGINES)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise EvaluationError(f"workers must be an int >= 0, got {workers!r}")
    if address is not None and engine != "ray":
        raise EvaluationError(f"address {address!r} needs the ray engine")
    if engine == "ray" and address is None and workers < 1:
        raise EvaluationError("the ray engine needs workers >= 1 (the CPUs of its local Ray)")


def evaluate(
    policies: Mapping[str, PolicySpec | tuple | str],
    scenarios: str | Scenario | Iterable[str | Scenario],
    seeds: Iterable[int],
    episodes: int,
    out_dir: str | os.PathLike,
    *,
    workers: int = 2,
    progress: bool = True,
    command: list[str] | None = None,
    overwrite: bool = False,
    engine: str = "local",
    address: str | None = None,
) -> list[Path]:
    """Run every (policy, scenario, seed, episode) and write its results file; returns the paths.

    ``policies`` maps result names to specs (:func:`policy_spec`) or to lists of specs (the
    training runs of one learned entry, distinct training seeds); ``scenarios`` as for
    :func:`~graincart.bench.scenarios.resolve`; ``seeds`` must be evaluation seeds
    (:func:`~graincart.bench.scenarios.check_eval_seeds`). Everything is checked before any
    run starts. ``engine="local"``: ``workers`` processes (spawned) run the episodes,
    ``workers=0`` runs them in this process; the first failing run cancels the rest and raises
    :class:`EvaluationError` naming it. ``engine="ray"``: a Ray task per run on a local Ray
    with ``workers`` CPUs started for the call, or on the cluster at ``address``
    (:mod:`graincart.bench.ray_engine`); every run is tried and one :class:`EvaluationError`
    names all that failed. ``command`` (default: this process's command line) is recorded in
    every file. Paths are returned in run order (policy, training seed, scenario, seed,
    episode).

    Existing files: one holding the identical entry (:func:`_entry`: same package version,
    policy name, kind, model path and training seed, scenario, seed and episode) is kept and
    its run skipped, so an interrupted benchmark continues where it stopped; one holding
    another entry (or nothing readable) is an error before any run starts. ``overwrite=True``
    reruns and replaces them all (e.g. after retraining a model at the same path).
    """
    check_engine(engine, workers, address)
    command = list(sys.orig_argv if command is None else command)
    runs = _plan_runs(policies, scenarios, seeds, episodes, out_dir, command)
    todo, kept = (runs, 0) if overwrite else _without_existing(runs)
    from tqdm.auto import tqdm

    if kept and progress:
        tqdm.write(
            f"{kept} of {len(runs)} results already in {out_dir} for the identical entries: "
            "kept (--overwrite reruns them)",
            file=sys.stderr,
        )
    bar = tqdm(total=len(todo), desc="evaluate", unit="ep", disable=not (progress and todo))
    try:
        if engine == "ray" and todo:
            from graincart.bench.ray_engine import ray_session, run_tasks

            with ray_session(workers, address):
                failures = run_tasks(todo, _execute, bar)
            _raise_failures(failures, len(todo))
        elif workers == 0:
            for run in todo:
                _checked(run, lambda run=run: _execute(run))
                bar.update()
        elif todo:
            _run_pool(todo, workers, bar)
    finally:
        bar.close()
    return [run.path for run in runs]


def _describe(run: _Run) -> str:
    trained = "" if run.train_seed is None else f" (training seed {run.train_seed})"
    return f"{run.policy}{trained} on {run.scenario.name}, seed {run.seed}, episode {run.episode}"


def _raise_failures(failures: list[tuple[_Run, str]], n_runs: int) -> None:
    """One :class:`EvaluationError` naming every failed run, if any."""
    if failures:
        named = "; ".join(f"{_describe(run)}: {reason}" for run, reason in failures)
        raise EvaluationError(
            f"{len(failures)} of {n_runs} runs failed (the others are written; a rerun "
            f"skips them): {named}"
        )


def _checked(run: _Run, call: Callable[[], Any]) -> Any:
    try:
        return call()
    except Exception as error:
        raise EvaluationError(f"run {_describe(run)} failed: {error!r}") from error


def _run_pool(runs: list[_Run], workers: int, bar) -> None:
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(runs)), mp_context=context, initializer=_init_worker
    )
    try:
        futures = {pool.submit(_execute, run): run for run in runs}
        for future in as_completed(futures):
            _checked(futures[future], future.result)
            bar.update()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
