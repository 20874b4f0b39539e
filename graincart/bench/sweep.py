"""Training sweeps: one algorithm over several training seeds, then the benchmark and leaderboard.

:func:`sweep` trains ``algo`` once per training seed into ``OUT/runs/<algo>-seed<k>/``, an
ordinary run folder (:func:`graincart.agents.train.train`), each run a Ray task or a local
process; benches the planner and the entry ``algo`` (one training run per seed: the run's
``best/`` model of the periodic evaluation when it has one, else its final model) on the
evaluation seeds into ``OUT/results/`` (:func:`~graincart.bench.evaluate.evaluate`, the same
engine); and renders ``OUT/LEADERBOARD.md``, where the learned entry is scored per training run
and its CIs show the spread over training seeds.

Seeds: a run of training seed ``k`` seeds its ``n_envs`` training envs ``k .. k + n_envs - 1``
and its periodic-evaluation env ``k + EVAL_SEED_OFFSET``; :func:`check_train_seeds` refuses any
of those in :data:`~graincart.bench.scenarios.EVAL_SEEDS`, so neither training nor the
selection of ``best/`` ever sees an evaluation seed.

Rerun: a run folder holding its final model is kept, one with a checkpoint is resumed, and the
bench skips the results already written.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from graincart.agents.config import TrainConfig, algo_class
from graincart.agents.train import EVAL_SEED_OFFSET, MODEL_FILE, latest_checkpoint, train
from graincart.bench.evaluate import PLANNER, check_engine, check_policy_name, evaluate
from graincart.bench.leaderboard import render_leaderboard
from graincart.bench.results import read_results
from graincart.bench.scenarios import EVAL_SEEDS, TRAIN_SEEDS, check_eval_seeds, resolve

RUNS_DIR = "runs"
RESULTS_DIR = "results"


class SweepError(ValueError):
    """Invalid sweep arguments, or training runs that failed (the message names them)."""


def check_train_seeds(seeds: Iterable[int], n_envs: int) -> list[int]:
    """``seeds`` as a list of distinct training seeds whose training and periodic-evaluation
    env seeds all lie outside :data:`EVAL_SEEDS`; raises :class:`SweepError` naming the seed."""
    seeds = list(seeds)
    if not seeds:
        raise SweepError("no training seeds given")
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, int) or s < 0]
    if bad:
        raise SweepError(f"training seeds must be ints >= 0, got {bad}")
    if len(set(seeds)) < len(seeds):
        raise SweepError(f"training seeds {seeds} repeat a seed")
    for seed in seeds:
        env_seeds = [*range(seed, seed + n_envs), seed + EVAL_SEED_OFFSET]
        if any(s in EVAL_SEEDS for s in env_seeds):
            raise SweepError(
                f"training seed {seed} overlaps the evaluation seeds {EVAL_SEEDS.start}.."
                f"{EVAL_SEEDS.stop - 1} (its {n_envs} training envs are seeded {seed}.."
                f"{seed + n_envs - 1}); use training seeds in {TRAIN_SEEDS.start}.."
                f"{TRAIN_SEEDS.stop - n_envs}"
            )
        if seed not in TRAIN_SEEDS:
            raise SweepError(
                f"training seed {seed} is outside the training seeds "
                f"{TRAIN_SEEDS.start}..{TRAIN_SEEDS.stop - 1}"
            )
    return seeds


@dataclass(frozen=True)
class TrainingRun:
    """One run of a sweep: ``algo`` with ``config`` and ``seed`` into ``run_dir``."""

    algo: str
    seed: int
    run_dir: Path
    config: TrainConfig
    timesteps: int | None

    def describe(self) -> str:
        return f"{self.algo} training seed {self.seed} ({self.run_dir})"

    def finished(self) -> bool:
        """Whether the run folder holds its final model (a rerun keeps it)."""
        return (self.run_dir / MODEL_FILE).is_file()

    def model_dir(self) -> Path:
        """The model the bench ranks: ``best/`` (periodic evaluation) if saved, else the final."""
        best = self.run_dir / "best"
        return best if (best / MODEL_FILE).is_file() else self.run_dir


def train_run(run: TrainingRun) -> str:
    """Train ``run`` (resume it from its newest checkpoint; keep it when already finished);
    returns its run folder."""
    if run.finished():
        return str(run.run_dir)
    resume = latest_checkpoint(run.run_dir) is not None
    train(
        None if resume else run.algo,
        None if resume else run.config,
        run.run_dir,
        seed=run.seed,
        timesteps=run.timesteps,
        resume=resume,
        progress=False,
    )
    return str(run.run_dir)


def sweep(
    algo: str,
    config: TrainConfig,
    seeds: Iterable[int],
    out_dir: str | os.PathLike,
    *,
    timesteps: int | None = None,
    name: str | None = None,
    engine: str = "local",
    workers: int = 2,
    address: str | None = None,
    scenarios="all",
    eval_seeds: Iterable[int] = EVAL_SEEDS[:10],
    episodes: int = 1,
    progress: bool = True,
    command: list[str] | None = None,
) -> Path:
    """Train ``algo`` with ``config`` for every training seed, bench the planner and the runs,
    render the leaderboard; returns ``OUT/LEADERBOARD.md``.

    The runs are benched as one entry named ``name`` (default ``algo``), so a results folder
    can hold several sweeps of one algorithm, or a sweep beside a single run named ``algo``.
    Everything is checked before the first run starts. ``engine="ray"``: a Ray task per
    training run needing ``config.n_envs`` CPUs, on a local Ray with ``workers`` CPUs or the
    cluster at ``address``, then the bench on the same Ray. ``engine="local"``: up to
    ``workers // n_envs`` runs at a time in spawned processes (``workers=0``: one after the
    other in this process). Every run is tried; if any fails, :class:`SweepError` names them
    all and nothing is benched.
    """
    algo_class(algo)
    entry = check_policy_name(algo if name is None else name)
    if entry == PLANNER:
        raise SweepError(f"the entry name {PLANNER!r} is the baseline's")
    check_engine(engine, workers, address)
    seeds = check_train_seeds(seeds, config.n_envs)
    if timesteps is not None and (
        isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1
    ):
        raise SweepError(f"timesteps must be an int >= 1, got {timesteps!r}")
    if engine == "ray" and address is None and workers < config.n_envs:
        raise SweepError(
            f"each training run needs n_envs = {config.n_envs} CPUs; the local Ray has "
            f"--workers {workers}"
        )
    scenarios, eval_seeds = resolve(scenarios), check_eval_seeds(eval_seeds)
    if not eval_seeds:
        raise SweepError("no evaluation seeds given")
    out_dir = Path(out_dir)
    runs = [
        TrainingRun(algo, seed, out_dir / RUNS_DIR / f"{algo}-seed{seed}", config, timesteps)
        for seed in seeds
    ]
    command = list(sys.orig_argv if command is None else command)

    def bench() -> None:
        evaluate(
            {PLANNER: PLANNER, entry: [f"{algo}:{run.model_dir()}" for run in runs]},
            scenarios,
            eval_seeds,
            episodes,
            out_dir / RESULTS_DIR,
            workers=workers,
            progress=progress,
            command=command,
            engine=engine,
            address=address,
        )

    pending = [run for run in runs if not run.finished()]
    from tqdm.auto import tqdm

    bar = tqdm(
        total=len(runs),
        initial=len(runs) - len(pending),
        desc=f"train {algo}",
        unit="run",
        disable=not progress,
    )
    try:
        if engine == "ray" and pending:
            from graincart.bench.ray_engine import cluster_cpus, ray_session, run_tasks

            with ray_session(workers, address):
                if cluster_cpus() < config.n_envs:
                    raise SweepError(
                        f"each training run needs n_envs = {config.n_envs} CPUs; the largest "
                        f"node of the Ray cluster has {cluster_cpus():g}"
                    )
                failures = run_tasks(pending, train_run, bar, num_cpus=config.n_envs)
                _raise_failures(failures, len(runs), out_dir)
                bar.close()
                bench()
        else:
            processes = max(workers // config.n_envs, 1) if workers else 0
            failures = _train_locally(pending, processes, bar)
            _raise_failures(failures, len(runs), out_dir)
            bar.close()
            bench()
    finally:
        bar.close()
    return render_leaderboard(read_results(out_dir / RESULTS_DIR), out_dir)


def _train_locally(runs: list[TrainingRun], processes: int, bar) -> list[tuple[TrainingRun, str]]:
    """Train ``runs`` in ``processes`` spawned processes at most (0: in this process); returns
    the failed runs with their errors."""
    failures = []
    if not runs:
        return failures
    if processes == 0:
        for run in runs:
            try:
                train_run(run)
            except Exception as error:
                failures.append((run, repr(error)))
            bar.update()
        return failures
    pool = ProcessPoolExecutor(
        max_workers=min(max(processes, 1), len(runs)),
        mp_context=multiprocessing.get_context("spawn"),
    )
    try:
        futures = {pool.submit(train_run, run): run for run in runs}
        for future in as_completed(futures):
            error = future.exception()
            if error is not None:
                failures.append((futures[future], repr(error)))
            bar.update()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return sorted(failures, key=lambda failure: failure[0].seed)


def _raise_failures(failures: list[tuple[TrainingRun, str]], n_runs: int, out_dir: Path) -> None:
    if failures:
        named = "; ".join(f"{run.describe()}: {reason}" for run, reason in failures)
        raise SweepError(
            f"{len(failures)} of {n_runs} training runs failed (the others are in "
            f"{out_dir / RUNS_DIR}; a rerun keeps them): {named}"
        )
