"""Benchmark scenarios: every registered one makes a valid env, seeds are disjoint, lookups
fail clearly; the planner is feasible on the cheap ones."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from graincart.bench import scenarios as sc
from graincart.bench.scenarios import (
    EVAL_SEEDS,
    SCENARIOS,
    TRAIN_SEEDS,
    Scenario,
    ScenarioError,
    check_eval_seeds,
    eval_seeds,
    get_scenario,
    resolve,
)

BUILTIN = (
    "paper-finishing-pass",
    "lab-robots",
    "straight",
    "headland-turn",
    "s-curve",
    "speed-changes",
    "gnss-10cm",
    "gnss-30cm",
    "actuation-delay",
    "wheel-slip",
    "off-axle-hitch",
)


def test_registry_holds_the_named_scenarios():
    assert set(BUILTIN) <= set(SCENARIOS)
    for name, scenario in SCENARIOS.items():
        assert scenario.name == name and isinstance(scenario.version, int)
        assert scenario.description
    assert SCENARIOS["gnss-30cm"].env_kwargs["gnss_noise"] == 0.3
    assert SCENARIOS["lab-robots"].env_kwargs["preset"] == "lab"
    assert SCENARIOS["off-axle-hitch"].env_kwargs["mount"] == "off_axle"


def test_real_track_scenarios_only_with_the_data():
    real = [name for name in SCENARIOS if name.startswith("montana-")]
    assert bool(real) == sc.MONTANA_2014.is_file()
    assert all(SCENARIOS[name].env_kwargs["track"] == str(sc.MONTANA_2014) for name in real)


def test_scenario_is_frozen_hashable_and_picklable():
    scenario = get_scenario("gnss-10cm")
    with pytest.raises(AttributeError):
        scenario.name = "x"
    with pytest.raises(TypeError):
        scenario.env_kwargs["gnss_noise"] = 1.0
    assert pickle.loads(pickle.dumps(scenario)) == scenario
    assert hash(scenario) == hash(pickle.loads(pickle.dumps(scenario)))
    block = scenario.to_result()
    assert block == {"name": "gnss-10cm", "version": 1, "env_kwargs": dict(scenario.env_kwargs)}


def test_get_scenario_lists_valid_names():
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'.*paper-finishing-pass"):
        get_scenario("nope")


def test_resolve():
    assert [s.name for s in resolve("all")] == list(SCENARIOS)
    assert [s.name for s in resolve("straight,s-curve")] == ["straight", "s-curve"]
    assert [s.name for s in resolve(["straight", "straight", "all"])][0] == "straight"
    assert len(resolve(["straight", "all"])) == len(SCENARIOS)
    custom = Scenario("custom", 2, "mine", {"trajectory": "straight"})
    assert resolve(custom) == [custom]
    with pytest.raises(ScenarioError, match="unknown scenario"):
        resolve(["straight", "bogus"])
    with pytest.raises(ScenarioError, match="no scenarios"):
        resolve([])


def test_seeds_are_disjoint():
    assert not set(TRAIN_SEEDS) & set(EVAL_SEEDS)
    assert check_eval_seeds(eval_seeds(3)) == [1000, 1001, 1002]
    with pytest.raises(ScenarioError, match="training seeds"):
        check_eval_seeds([1000, 5])
    with pytest.raises(ScenarioError, match="ints >= 0"):
        check_eval_seeds([-1])
    with pytest.raises(ScenarioError):
        eval_seeds(0)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_makes_a_valid_env(name):
    env = get_scenario(name).make_env()
    try:
        obs, info = env.reset(seed=EVAL_SEEDS[0])
        assert env.observation_space.contains(obs)
        for _ in range(5):  # a fixed action may collide in the tight lab formation: fine
            obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0], np.float32))
            assert np.isfinite(reward) and env.observation_space.contains(obs)
            if terminated or truncated:
                break
        assert info["end_reason"] in (None, "collision", "jackknife", "track_end")
    finally:
        env.close()


@pytest.mark.parametrize("name", ["lab-robots", "speed-changes", "s-curve"])
def test_planner_is_feasible(name):
    from graincart.agents.planner_policy import FlatnessPlannerPolicy

    env = get_scenario(name).make_env()
    try:
        FlatnessPlannerPolicy(env)  # raises PlannerPolicyError when infeasible
    finally:
        env.close()
