"""Learned cart dispatch: the decision env's semantics and reward, RLlib multi-agent PPO on a
local Ray (started and shut down, no process left), legal and seed-deterministic actions of
the trained policy, the SB3 view, and clear errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from graincart.agents.dispatch import (
    DECIDES_IN,
    REWARD_WEIGHTS,
    DispatchError,
    DispatchScenario,
    FieldDecisions,
    FleetDecisions,
    check_eval_seeds,
    dataclass_from,
    run_episode,
    run_field_episode,
)

SHORT = DispatchScenario(combines=2, carts=2, max_field_s=150.0)
"""Two and a half minutes of harvest: the carts are called and decide in it."""


def _random_episode(env: FleetDecisions, seed: int):
    rng = np.random.default_rng(seed)
    obs, rewards, terminated, truncated = env.reset(seed)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    decided_in = set()
    while not (terminated or truncated):
        for agent, r in rewards.items():
            returns[agent] += r
        for agent in obs:
            decided_in.add(env.fleet.world.carts[int(agent[-1])].state)
            assert env.observation_space.contains(obs[agent])
        obs, rewards, terminated, truncated = env.step(
            {a: int(rng.integers(env.action_space.n)) for a in obs}
        )
    for agent, r in rewards.items():
        returns[agent] += r
    return returns, decided_in


def test_carts_decide_only_where_an_order_counts_and_the_reward_telescopes():
    env = FleetDecisions(SHORT)
    returns, decided_in = _random_episode(env, 1000)
    assert decided_in <= set(DECIDES_IN)
    assert env.orders > 0
    m = env.metrics()
    # each cart's rewards since its decisions add up to the team reward of the whole episode
    total = (
        REWARD_WEIGHTS["idle_min"] * m["combine_idle_s"] / 60.0
        + REWARD_WEIGHTS["collision"] * m["collisions"]
        + REWARD_WEIGHTS["crop_run_over_m2"] * m["crop_run_over_m2"]
    )
    for r in returns.values():
        assert r == pytest.approx(total, abs=1e-9)
    assert m["field_time_s"] == pytest.approx(SHORT.max_field_s)
    grain = m["harvested_kg"] - m["delivered_kg"] - m["spilled_kg"]
    assert grain >= -1e-6  # what is not delivered is still in tanks and carts


def test_orders_from_carts_that_do_not_decide_or_outside_the_space_are_refused():
    env = FleetDecisions(SHORT)
    obs, *_ = env.reset(1000)
    assert sorted(obs) == ["cart_0", "cart_1"]  # both staged at the start
    with pytest.raises(DispatchError, match="must be in"):
        env.step({"cart_0": SHORT.combines + 2})
    obs, *_ = env.step({"cart_0": 0, "cart_1": SHORT.combines + 1})  # serve combine 0; stage
    assert list(obs) == ["cart_1"]  # still staged, asked again decision_s later
    assert env.fleet.world.time_s == pytest.approx(SHORT.decision_s)
    assert env.fleet.world.carts[0].state not in DECIDES_IN
    with pytest.raises(DispatchError, match="not deciding"):
        env.step({"cart_0": 1})


def test_evaluation_seeds_must_not_be_training_seeds_and_configs_name_bad_keys():
    assert check_eval_seeds([1000, 1001]) == [1000, 1001]
    with pytest.raises(DispatchError, match="overlap the training seeds"):
        check_eval_seeds([999, 1000])
    with pytest.raises(DispatchError, match="x.yaml: rllib-ppo.scenario: unknown key 'cartz'"):
        dataclass_from(DispatchScenario, {"cartz": 2}, "x.yaml: rllib-ppo.scenario")
    with pytest.raises(DispatchError, match="carts must be positive"):
        DispatchScenario(carts=0)


def test_the_sb3_view_plays_the_same_episode_as_the_fleet_for_one_cart():
    scenario = DispatchScenario(combines=2, carts=1, max_field_s=150.0)

    def serve_the_fuller(obs):  # a fixed rule: serve the combine with the fuller tank
        fills = [obs[14 + 8 * i + 4] for i in range(2)]
        return int(np.argmax(fills))

    via_fleet = run_episode(scenario, 1001, serve_the_fuller)
    via_view = run_field_episode(FieldDecisions(scenario), 1001, serve_the_fuller)
    for key in ("field_time_s", "combine_idle_s", "delivered_kg", "harvested_kg", "collisions"):
        assert via_view[key] == via_fleet[key]


def test_rllib_ppo_trains_on_a_local_ray_and_its_policy_is_legal_and_deterministic(
    ray_root, tmp_path, monkeypatch
):
    pytest.importorskip("ray.rllib")
    from graincart.agents.rllib_dispatch import RllibConfig, load_rllib_policy, train_rllib
    from graincart.bench.ray_engine import ray_session

    config = RllibConfig(
        max_iterations=1, train_batch_size_per_learner=16, minibatch_size=8, num_epochs=1
    )
    scenario = DispatchScenario(combines=2, carts=2, max_field_s=60.0)
    monkeypatch.chdir(tmp_path)  # a relative run folder, as on the command line
    with ray_session(2):
        train_rllib(scenario, config, "run", seed=0, log=lambda _: None)
    assert not ray_root.processes()  # Ray's raylet, GCS and workers are gone
    progress = [json.loads(line) for line in (tmp_path / "run/progress.jsonl").open()]
    assert progress[0]["iteration"] == 1 and progress[0]["env_steps"] >= 16
    assert json.loads((tmp_path / "run/run.json").read_text())["train_seed"] == 0

    policy = load_rllib_policy("run")
    env = FleetDecisions(scenario)
    actions = []

    def recorded(obs):
        action = policy(obs)
        assert env.action_space.contains(action)
        actions.append(action)
        return action

    first = run_episode(scenario, 1000, recorded)
    again = run_episode(scenario, 1000, recorded)
    assert first == again  # the greedy policy on a seed plays the same episode
    assert actions[: len(actions) // 2] == actions[len(actions) // 2 :]
    assert first["orders"] == len(actions) // 2 > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--policy", "heuristic", "--seeds", "5"], "evaluation seeds [5] overlap"),
        (["--policy", "ppo:models/ppo"], "expected heuristic, optimising, rllib-ppo:DIR"),
        (["--policy", "rllib-ppo:nowhere"], "nowhere is not a train-dispatch run folder"),
        (["--policy", "heuristic", "--fleet", "2-1"], "--fleet '2-1': expected NxM"),
        (["--policy", "heuristic", "--field", "nowhere.zip"], "nowhere.zip: file not found"),
        (["--policy", "heuristic", "--field", "pyproject.toml"], "unknown boundary format"),
    ],
)
def test_rank_dispatch_rejects_bad_input_in_one_line(tmp_path, capsys, argv, message):
    from graincart.cli import main

    assert main(["rank-dispatch", *argv, "--out", str(tmp_path), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("graincart: error: ") and message in err and err.count("\n") == 1


def _board_metrics(idle_s: float, finished: bool) -> dict:
    """An episode's metrics for a board: combine idle ``idle_s`` [s], field time 900 s plus
    that against a bound of 880 s."""
    return {
        "finished": finished,
        "field_time_s": 900.0 + idle_s,
        "lower_bound_field_time_s": 880.0,
        "combine_idle_s": idle_s,
        "delivered_kg": 1.0,
        "collisions": 0,
        "crop_run_over_m2": 0.0,
    }


def test_the_board_pairs_seeds_and_ranks_by_combine_idle(tmp_path):
    from graincart.bench.dispatch_board import render_board

    scenario = DispatchScenario(combines=2, carts=1).to_dict()
    idle = {"heuristic": {1000: 100.0, 1001: 300.0}, "learned": {1000: 40.0, 1001: 320.0}}
    (tmp_path / "episodes").mkdir()
    for name, by_seed in idle.items():
        for seed, value in by_seed.items():
            metrics = _board_metrics(value, finished=seed == 1000)
            record = {"entry": name, "seed": seed, "scenario": scenario, "metrics": metrics}
            (tmp_path / f"episodes/{name}__{seed}.json").write_text(json.dumps(record))
    text = render_board(tmp_path, "graincart rank-dispatch ...").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    assert [r.split("|")[1].strip() for r in rows] == ["`learned`", "`heuristic`"]  # 180 < 200
    learned = [c.strip() for c in rows[0].split("|")]
    assert learned[3] == "1/2" and learned[4].startswith("180 [")
    assert learned[6].startswith("-20 [-60, 20]")  # paired: -60 and +20 s
    assert "graincart rank-dispatch ..." in text


SHARED = Path(
    os.environ.get(
        "GRAINCART_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"
    )
)


def test_an_episode_on_a_boundary_field_records_the_field(tmp_path):
    """A short episode on the Fields2Cover parcel (17 ha): its file is named by the field,
    its record keeps it, and the field is the boundary's, not the rectangle."""
    from graincart.bench.dispatch_board import episode_path, play

    gml = SHARED / "fields/fields2cover_NL_test1.xml"
    if not gml.is_file():
        pytest.skip(f"../shared/data not found: {gml}")
    scenario = DispatchScenario(combines=1, carts=1, max_field_s=30.0, field=str(gml))
    path = episode_path(tmp_path, "heuristic", scenario, 1000)
    assert path.name == "heuristic__fields2cover_NL_test1__1x1__seed1000.json"
    path.parent.mkdir()
    play(("heuristic", "heuristic", None, scenario.to_dict(), 1000, str(path)))
    record = json.loads(path.read_text())
    assert DispatchScenario(**record["scenario"]) == scenario
    m = record["metrics"]
    assert m["field_time_s"] == pytest.approx(30.0, abs=0.3)  # truncated at max_field_s
    # the 17 ha parcel's no-wait field time, far beyond the 2.2 ha rectangle's 690 s
    assert m["lower_bound_field_time_s"] > 3000.0
    whole = DispatchScenario(combines=1, carts=1, max_field_s=None, field=str(gml)).fleet(1000)
    limit = 3.0 * whole.setup.lower_bound_s + 1800.0  # graincart harvest's limit
    assert whole.max_cycles == round(limit / scenario.control_dt)


def test_boards_on_different_fields_do_not_mix(tmp_path):
    """The same entry, fleet and seed on the rectangle and the default field: two episode
    files, one section per field, each paired only with its own field's heuristic."""
    from graincart.bench.dispatch_board import episode_path, render_board

    idle = {"": {"heuristic": 100.0, "optimising": 40.0}, "default": {"heuristic": 500.0}}
    idle["default"]["optimising"] = 700.0
    (tmp_path / "episodes").mkdir()
    paths = set()
    for field, entries in idle.items():
        scenario = DispatchScenario(combines=2, carts=1, field=field)
        for name, value in entries.items():
            metrics = _board_metrics(value, finished=True)
            record = {"entry": name, "seed": 1000, "scenario": scenario.to_dict()}
            path = episode_path(tmp_path, name, scenario, 1000)
            path.write_text(json.dumps({**record, "metrics": metrics}))
            paths.add(path)
    assert len(paths) == 4
    text = render_board(tmp_path).read_text()
    sections = text.split("\n## ")[1:]
    assert [s.splitlines()[0] for s in sections] == ["200 x 110 m", "default field (embedded)"]
    for section, delta in zip(sections, ("-60", "200"), strict=True):
        row = next(r for r in section.splitlines() if r.startswith("| `optimising`"))
        assert row.split("|")[6].strip().startswith(f"{delta} [")
