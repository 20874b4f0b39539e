"""`graincart sweep`: tiny budgets on a local Ray with 2 CPUs (2 training seeds, 256 steps,
one scenario and evaluation seed), failing runs named, and seeds refused before training."""

from __future__ import annotations

import contextlib
import io
import json
import time

import pytest
import yaml

from graincart.agents.train import EVAL_SEED_OFFSET
from graincart.bench.results import read_results
from graincart.bench.scenarios import EVAL_SEEDS
from graincart.bench.sweep import SweepError, check_train_seeds
from graincart.cli import main

TINY = {
    "n_timesteps": 256,
    "n_envs": 1,
    "train_envs": [{"trajectory": "straight"}],
    "eval_env": {"trajectory": "straight"},
    "eval_freq": 128,
    "checkpoint_freq": 128,
    "policy_kwargs": {"net_arch": [16]},
    "n_steps": 64,
    "batch_size": 32,
    "n_epochs": 1,
}


def _config(tmp_path, **changes):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({"GrainCart-v0": {**TINY, **changes}}))
    return path


def _run(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(a) for a in argv])
    return code, err.getvalue()


def _sweep(tmp_path, config, *extra):
    return [
        "sweep",
        "--algo",
        "ppo",
        "--config",
        config,
        "--out",
        tmp_path / "sweep",
        "--scenarios",
        "straight",
        "--eval-seeds",
        "1000",
        "--quiet",
        *extra,
    ]


def test_sweep_on_ray_trains_benches_and_ranks_per_training_seed(ray_root, tmp_path):
    pytest.importorskip("ray")
    argv = _sweep(tmp_path, _config(tmp_path), "--seeds", "0-1", "--engine", "ray")
    code, err = _run(argv)
    assert code == 0, err
    out = tmp_path / "sweep"
    for seed in (0, 1):
        run = yaml.safe_load((out / "runs" / f"ppo-seed{seed}" / "config.yaml").read_text())
        assert (run["seed"], run["total_timesteps"]) == (seed, 256)
    results = read_results(out / "results")
    learned = sorted(
        (r["policy"]["train_seed"], r["policy"]["path"])
        for r in results
        if r["policy"]["kind"] == "ppo"
    )
    assert learned == [(s, str(out / "runs" / f"ppo-seed{s}" / "best")) for s in (0, 1)]
    assert all(r["command"] == ["graincart", *map(str, argv)] for r in results)
    board = (out / "LEADERBOARD.md").read_text()
    assert "| `ppo` | ppo | 2 runs x 1 |" in board
    assert "| `ppo` | ppo | 1 | 2 runs |" in board  # the aggregate counts training runs

    # A rerun keeps the trained runs and the results: no training, no Ray.
    files = sorted(out.rglob("*.json")) + sorted(out.rglob("model.zip"))
    stamps = [path.stat().st_mtime_ns for path in files]
    start = time.perf_counter()
    assert _run(argv)[0] == 0
    assert time.perf_counter() - start < 10.0
    assert [path.stat().st_mtime_ns for path in files] == stamps


def test_failed_training_runs_are_named_and_nothing_is_benched(tmp_path):
    """Both runs fail in the env (the cart starts inside the combine); the error names each."""
    config = _config(tmp_path, train_envs=[{"trajectory": "straight", "offset": [0.0, 0.0]}])
    code, err = _run(_sweep(tmp_path, config, "--seeds", "3,4", "--workers", "0"))
    assert code == 1 and err.count("\n") == 1
    assert "2 of 2 training runs failed" in err
    assert f"ppo training seed 3 ({tmp_path / 'sweep' / 'runs' / 'ppo-seed3'})" in err
    assert "ppo training seed 4" in err
    assert not (tmp_path / "sweep" / "results").exists()


@pytest.mark.parametrize(
    ("extra", "changes", "message"),
    [
        (
            ["--seeds", "998-1000"],
            {},
            "training seed 1000 overlaps the evaluation seeds 1000..1999",
        ),
        (["--seeds", "999"], {"n_envs": 2}, "training seed 999 overlaps the evaluation seeds"),
        (["--seeds", "2500"], {}, "training seed 2500 is outside the training seeds 0..999"),
        (["--seeds", "0,0"], {}, "repeat a seed"),
        (["--eval-seeds", "5"], {}, "training seeds"),
        (["--scenarios", "nope"], {}, "unknown scenario 'nope'"),
        (["--engine", "ray", "--workers", "1"], {"n_envs": 2}, "needs n_envs = 2 CPUs"),
        (["--timesteps", "0"], {}, "timesteps must be an int >= 1"),
        (["--name", "planner"], {}, "the entry name 'planner' is the baseline's"),
        (["--name", "ppo__5"], {}, "policy name 'ppo__5'"),
    ],
)
def test_bad_input_is_refused_before_training(extra, changes, message, tmp_path):
    code, err = _run(_sweep(tmp_path, _config(tmp_path, **changes), *extra))
    assert code == 1 and err.startswith("graincart: error: ") and err.count("\n") == 1
    assert message in err
    assert not (tmp_path / "sweep").exists()


def test_selection_never_sees_an_evaluation_seed():
    """The largest accepted seed for n_envs envs keeps every training env seed and the
    periodic evaluation's below the evaluation seeds; one more overlaps."""
    for n_envs in (1, 2, 8):
        last = EVAL_SEEDS.start - n_envs
        (seed,) = check_train_seeds([last], n_envs)
        assert seed + n_envs - 1 < EVAL_SEEDS.start
        assert seed + EVAL_SEED_OFFSET not in EVAL_SEEDS
        with pytest.raises(SweepError, match="overlaps the evaluation seeds"):
            check_train_seeds([last + 1], n_envs)


def test_named_sweep_benches_its_runs_as_one_entry_beside_the_planner(tmp_path):
    """--name: the runs' results carry the entry name and their own training seeds, the
    planner's are the baseline (local engine, in this process)."""
    code, err = _run(
        _sweep(tmp_path, _config(tmp_path), "--seeds", "0-1", "--workers", "0", "--name", "p5")
    )
    assert code == 0, err
    results = read_results(tmp_path / "sweep" / "results")
    names = sorted((r["policy"]["name"], r["policy"]["train_seed"]) for r in results)
    assert names == [("p5", 0), ("p5", 1), ("planner", None)]
    assert "| `p5` | ppo | 2 runs x 1 |" in (tmp_path / "sweep" / "LEADERBOARD.md").read_text()


def test_results_of_a_learned_policy_record_its_training_seed(tmp_path):
    """bench on a run folder: `policy.train_seed` is the seed in the run's config.yaml."""
    from graincart.agents.config import parse_block
    from graincart.agents.train import train

    run = train(
        "ppo",
        parse_block({**TINY, "eval_freq": 0}, "ppo", "test"),
        tmp_path / "run",
        seed=7,
        timesteps=64,
        progress=False,
    )
    code, err = _run(
        ["bench", "--policy", f"ppo:{run}", "--scenarios", "straight", "--seeds", "1000"]
        + ["--workers", "0", "--out", tmp_path / "results", "--quiet"]
    )
    assert code == 0, err
    (path,) = (tmp_path / "results").iterdir()
    assert path.name == "ppo__straight__seed1000__ep0.json"  # one run: no training seed in it
    assert json.loads(path.read_text())["policy"]["train_seed"] == 7

    code, err = _run(
        ["bench", "--policy", f"ppo:{run}", "--policy", f"ppo:{run}", "--seeds", "1000"]
        + ["--out", tmp_path / "x"]
    )
    assert code == 1 and "have the same training seed 7" in err
    code, err = _run(["bench", "--policy", "planner", "--policy", "planner", "--seeds", "1000"])
    assert code == 1 and "the name 'planner' is given twice" in err
