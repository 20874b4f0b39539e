"""Tests for graincart.bench.metrics (episode metrics) and graincart.bench.results (files)."""

import json
import math
import os

import pytest

from graincart.bench.metrics import CYCLE_KEYS, METRICS, EpisodeAccumulator, MetricsError
from graincart.bench.results import (
    SCHEMA_VERSION,
    ResultsError,
    build_result,
    read_results,
    validate_result,
    write_result,
)

# --- metrics ------------------------------------------------------------------------------------


def _info(**overrides):
    """A valid per-step info dict: idle, nothing unloaded, no violations."""
    info = {
        "time_s": 0.0,
        "spout_to_cart_m": 4.0,
        "spout_inside_cart": False,
        "unloading": False,
        "harvested_kg": 0.0,
        "tank_kg": 0.0,
        "cart_kg": 0.0,
        "transferred_kg": 0.0,
        "spilled_kg": 0.0,
        "collisions": 0,
        "min_clearance_m": 3.0,
        "steer_rad": 0.0,
        "hitch_rad": 0.0,
        "steer_violation": False,
        "hitch_violation": False,
        "cart_error_x_m": 0.0,
        "cart_error_y_m": 0.0,
        "reward_terms": {},
    }
    info.update(overrides)
    return info


def _hand_episode():
    """Four steps with uneven control periods; expected values are worked out in the test."""
    steps = [
        (_info(spout_to_cart_m=5.0, cart_error_x_m=1.0, cart_error_y_m=-0.5), 0.1, 0.001),
        (
            _info(
                unloading=True,
                spout_to_cart_m=1.0,
                spout_inside_cart=True,
                transferred_kg=10.0,
                min_clearance_m=2.0,
                steer_violation=True,
                cart_error_x_m=-1.0,
                cart_error_y_m=0.5,
            ),
            0.1,
            0.002,
        ),
        (
            _info(
                unloading=True,
                spout_to_cart_m=3.0,
                transferred_kg=10.0,
                spilled_kg=5.0,
                collisions=1,
                min_clearance_m=0.5,
                hitch_violation=True,
                cart_error_x_m=2.0,
                cart_error_y_m=-0.5,
            ),
            0.2,
            0.003,
        ),
        (
            _info(
                unloading=True,
                spout_to_cart_m=2.0,
                spout_inside_cart=True,
                transferred_kg=30.0,
                spilled_kg=5.0,
                collisions=1,
                min_clearance_m=1.0,
                cart_error_y_m=0.5,
            ),
            0.1,
            0.002,
        ),
    ]
    accumulator = EpisodeAccumulator()
    for info, dt_s, compute_s in steps:
        accumulator.add_step(info, dt_s, compute_s)
    return accumulator.episode_metrics()


def test_episode_metrics_have_exactly_the_documented_keys():
    assert set(_hand_episode()) == set(METRICS)


def test_episode_metrics_match_hand_computation():
    metrics = _hand_episode()
    # Unloading steps 1-3 last 0.1 + 0.2 + 0.1 = 0.4 s.
    assert metrics["unloading_time_s"] == pytest.approx(0.4)
    assert metrics["spout_dist_mean_m"] == pytest.approx((1.0 * 0.1 + 3.0 * 0.2 + 2.0 * 0.1) / 0.4)
    assert metrics["spout_dist_max_m"] == 3.0
    assert metrics["spout_inside_frac"] == pytest.approx((0.1 + 0.1) / 0.4)
    assert metrics["transferred_kg"] == 30.0
    assert metrics["spilled_kg"] == 5.0
    assert metrics["unloaded_kg"] == 35.0
    assert metrics["transferred_pct"] == pytest.approx(100 * 30 / 35)
    assert metrics["spilled_pct"] == pytest.approx(100 * 5 / 35)
    assert metrics["collisions"] == 1
    assert metrics["min_clearance_m"] == 0.5
    assert metrics["steer_violation_s"] == pytest.approx(0.1)
    assert metrics["hitch_violation_s"] == pytest.approx(0.2)
    assert metrics["cart_error_x_mean_abs_m"] == pytest.approx((0.1 + 0.1 + 0.4 + 0.0) / 0.5)
    assert metrics["cart_error_y_mean_abs_m"] == pytest.approx(0.5)
    assert metrics["compute_ms_per_step"] == pytest.approx(2.0)
    assert metrics["episode_length_s"] == pytest.approx(0.5)


def test_spout_p95_is_the_time_weighted_inverted_cdf_percentile():
    accumulator = EpisodeAccumulator()
    for distance in range(1, 21):
        accumulator.add_step(_info(unloading=True, spout_to_cart_m=float(distance)), 0.1, 0.0)
    # The CDF reaches 0.95 at the 19th of 20 equally long steps.
    assert accumulator.episode_metrics()["spout_dist_p95_m"] == 19.0
    # A 0.5 m step lasting as long as the 20 others together holds half the weight, so the
    # CDF (2.0 s + k * 0.1 s) / 4.0 s reaches 0.95 at the 18th of the others.
    accumulator.add_step(_info(unloading=True, spout_to_cart_m=0.5), 2.0, 0.0)
    assert accumulator.episode_metrics()["spout_dist_p95_m"] == 18.0


def test_episode_without_unloading_reports_none_not_nan():
    accumulator = EpisodeAccumulator()
    for _ in range(3):
        accumulator.add_step(_info(), 0.1, 0.0)
    metrics = accumulator.episode_metrics()
    assert metrics["unloading_time_s"] == 0.0
    assert metrics["unloaded_kg"] == 0.0
    undefined = {key for key, value in metrics.items() if value is None}
    assert undefined == {
        "spout_dist_mean_m",
        "spout_dist_p95_m",
        "spout_dist_max_m",
        "spout_inside_frac",
        "transferred_pct",
        "spilled_pct",
        *CYCLE_KEYS,  # no unload-cycle task: the info has none of them
    }
    assert all(math.isfinite(value) for value in metrics.values() if value is not None)


def test_infinite_clearance_is_accepted():
    accumulator = EpisodeAccumulator()
    accumulator.add_step(_info(min_clearance_m=math.inf), 0.1, 0.0)
    assert accumulator.episode_metrics()["min_clearance_m"] == math.inf


@pytest.mark.parametrize(
    ("info", "dt_s", "compute_s", "message"),
    [
        ({k: v for k, v in _info().items() if k != "unloading"}, 0.1, 0.0, "'unloading'"),
        (_info(collisions=1.5), 0.1, 0.0, "'collisions'"),
        (_info(unloading=1), 0.1, 0.0, "'unloading'"),
        (_info(spout_to_cart_m=math.nan), 0.1, 0.0, "'spout_to_cart_m'"),
        (_info(min_clearance_m=-math.inf), 0.1, 0.0, "'min_clearance_m'"),
        (_info(), 0.0, 0.0, "dt_s"),
        (_info(), 0.1, -1.0, "compute_s"),
        (_info(), None, 0.0, "dt_s"),
    ],
)
def test_bad_steps_raise_naming_the_field(info, dt_s, compute_s, message):
    with pytest.raises(MetricsError, match=message):
        EpisodeAccumulator().add_step(info, dt_s, compute_s)


def test_decreasing_cumulative_counter_is_rejected():
    accumulator = EpisodeAccumulator()
    accumulator.add_step(_info(transferred_kg=10.0), 0.1, 0.0)
    with pytest.raises(MetricsError, match=r"step 1: .*'transferred_kg'\] decreased"):
        accumulator.add_step(_info(transferred_kg=2.0), 0.1, 0.0)
    assert accumulator.n_steps == 1


def test_empty_episode_is_an_error():
    with pytest.raises(MetricsError, match="at least one step"):
        EpisodeAccumulator().episode_metrics()


# --- results ------------------------------------------------------------------------------------


def _result(seed=0, *, policy="planner", scenario="straight", metrics=None):
    return build_result(
        policy={"name": policy, "kind": "planner", "path": None},
        scenario={"name": scenario, "version": 1, "env_kwargs": {"speed_mps": 2.5}},
        seed=seed,
        episode=0,
        metrics=_hand_episode() if metrics is None else metrics,
        compute={"planner_ms_per_step": 1.5, "policy_ms_per_step": None, "plan_s": 2.0},
        command=["graincart", "bench", "--seed", str(seed)],
    )


def test_build_result_fills_the_schema():
    result = _result()
    assert result["schema_version"] == SCHEMA_VERSION
    assert result["command"] == ["graincart", "bench", "--seed", "0"]
    assert set(result["host"]) == {"python", "platform"}
    assert "+00:00" in result["created"]


def test_write_then_read_round_trips(tmp_path):
    result = _result()
    path = write_result(tmp_path / "run.json", result)
    assert read_results(path) == [result]
    assert list(tmp_path.iterdir()) == [path]


def test_non_finite_metrics_are_written_as_null(tmp_path):
    metrics = dict(_hand_episode(), min_clearance_m=math.inf, spout_dist_mean_m=math.nan)
    path = write_result(tmp_path / "run.json", _result(metrics=metrics))
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    (read_back,) = read_results(path)
    assert read_back["metrics"]["min_clearance_m"] is None
    assert read_back["metrics"]["spout_dist_mean_m"] is None


def test_failed_write_leaves_no_file(tmp_path):
    result = _result()
    result["scenario"]["env_kwargs"]["callback"] = object()
    with pytest.raises(ResultsError, match="not JSON-serialisable"):
        write_result(tmp_path / "run.json", result)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    path = write_result(tmp_path / "run.json", _result(seed=1))
    before = path.read_bytes()

    def failing_fsync(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OSError, match="disk full"):
        write_result(path, _result(seed=2))
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


def test_write_rejects_an_invalid_result_before_writing(tmp_path):
    result = _result()
    del result["seed"]
    with pytest.raises(ResultsError, match=r"run\.json.*'seed'"):
        write_result(tmp_path / "run.json", result)
    assert list(tmp_path.iterdir()) == []


def _broken(mutate):
    """A fresh valid result changed by ``mutate``."""
    result = _result()
    mutate(result)
    return result


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda r: r.pop("command"), r"missing field\(s\) \['command'\]"),
        (lambda r: r["policy"].pop("kind"), r"missing field\(s\) \['policy.kind'\]"),
        (lambda r: r["metrics"].pop("collisions"), r"\['metrics.collisions'\]"),
        (lambda r: r.update(extra=1), r"unknown field\(s\) \['extra'\]"),
        (lambda r: r.update(seed="0"), r"field 'seed' must be an int >= 0, got '0' \(str\)"),
        (lambda r: r.update(episode=True), r"field 'episode' must be an int >= 0"),
        (lambda r: r.update(schema_version=1), r"'schema_version' must be 4"),
        (lambda r: r["metrics"].update(collisions="1"), r"'metrics.collisions' must be a number"),
        (lambda r: r.update(command="graincart bench"), r"'command' must be a non-empty list"),
        (lambda r: r.update(created="2024-05-01T12:00:00"), r"'created' must be an ISO 8601"),
        (lambda r: r.update(policy="planner"), r"field 'policy' must be an object"),
        (
            lambda r: r["compute"].update(planner_ms_per_step=-1.0),
            r"'compute.planner_ms_per_step' must be a number >= 0",
        ),
    ],
)
def test_read_results_names_the_file_and_the_bad_field(tmp_path, mutate, message):
    (tmp_path / "bad.json").write_text(json.dumps(_broken(mutate)))
    with pytest.raises(ResultsError, match=rf"bad\.json: .*{message}"):
        read_results(tmp_path)


def test_validate_result_accepts_a_built_result():
    validate_result(_result())


def test_read_results_rejects_nan_tokens_and_invalid_json(tmp_path):
    nan_file = tmp_path / "nan.json"
    nan_file.write_text(
        json.dumps(_result()).replace('"min_clearance_m": 0.5', '"min_clearance_m": NaN')
    )
    with pytest.raises(ResultsError, match=r"nan\.json: invalid JSON: .*NaN"):
        read_results(nan_file)
    truncated = tmp_path / "truncated.json"
    truncated.write_text(json.dumps(_result())[:-10])
    with pytest.raises(ResultsError, match=r"truncated\.json: invalid JSON"):
        read_results(truncated)


def test_read_results_rejects_duplicate_runs(tmp_path):
    write_result(tmp_path / "a.json", _result())
    write_result(tmp_path / "b.json", _result())
    with pytest.raises(ResultsError, match=r"b\.json: duplicates .*a\.json"):
        read_results(tmp_path)


def test_read_results_reads_a_tree_in_path_order_or_given_files(tmp_path):
    second = write_result(tmp_path / "ppo" / "s1.json", _result(seed=1, policy="ppo"))
    first = write_result(tmp_path / "planner" / "s0.json", _result(seed=0))
    from_dir = read_results(tmp_path)
    assert [(r["policy"]["name"], r["seed"]) for r in from_dir] == [("planner", 0), ("ppo", 1)]
    assert read_results([second, first]) == from_dir[::-1]


def test_read_results_takes_several_folders_and_finds_duplicates_across_them(tmp_path):
    for folder, seeds in (("a", (0, 1)), ("b", (2,))):
        for seed in seeds:
            write_result(tmp_path / folder / f"run{seed}.json", _result(seed=seed))
    results = read_results([tmp_path / "a", tmp_path / "b"])
    assert sorted(r["seed"] for r in results) == [0, 1, 2]
    write_result(tmp_path / "b" / "again.json", _result(seed=0))
    with pytest.raises(ResultsError, match="again.json"):
        read_results([tmp_path / "a", tmp_path / "b"])


def test_a_version_3_file_reads_as_version_4_without_the_cycle_metrics(tmp_path):
    old = _result()
    old["schema_version"] = 3
    for key in CYCLE_KEYS:
        del old["metrics"][key]
    (tmp_path / "old.json").write_text(json.dumps(old))
    (result,) = read_results(tmp_path)
    assert result["schema_version"] == SCHEMA_VERSION
    assert {key: result["metrics"][key] for key in CYCLE_KEYS} == dict.fromkeys(CYCLE_KEYS)
    assert result["metrics"]["transferred_kg"] == old["metrics"]["transferred_kg"]


def test_a_version_2_file_reads_as_version_3_without_a_training_seed(tmp_path):
    old = _result()
    old["schema_version"] = 2
    del old["policy"]["train_seed"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    (result,) = read_results(tmp_path)
    assert result["schema_version"] == SCHEMA_VERSION == 4
    assert result["policy"] == {
        "name": "planner",
        "kind": "planner",
        "path": None,
        "train_seed": None,
    }


def test_runs_of_two_training_seeds_are_not_duplicates(tmp_path):
    for train_seed in (0, 1):
        result = _result()
        result["policy"].update(kind="ppo", path="runs/x", train_seed=train_seed)
        write_result(tmp_path / f"t{train_seed}.json", result)
    assert sorted(r["policy"]["train_seed"] for r in read_results(tmp_path)) == [0, 1]
