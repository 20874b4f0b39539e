"""GrainCartField-v0: Gymnasium's and SB3's checkers, registration, keywords, determinism,
pickling, the grain ledger and the reward terms, the agent's cart outside the baseline's
dispatch, rendering and a PPO smoke run."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
import shapely
from gymnasium.utils.env_checker import check_env

import graincart  # noqa: F401  (registers GrainCartField-v0)
from graincart.envs.field_view import GrainCartFieldEnv
from graincart.envs.fleet_v0 import REWARD_WEIGHTS
from graincart.envs.rendering import FIELD as FIELD_COLOUR
from graincart.field.boundaries import Field

FIELD = Field(shapely.box(0.0, 0.0, 200.0, 110.0), "", (0.0, 0.0), "box 200 x 110 m", ())
LEVELS = ["drive", "dispatch"]
STILL = np.array([-1.0, 0.0], np.float32)  # drive level: speed 0, no turn


def make(level="drive", **kw):
    return GrainCartFieldEnv(field=FIELD, action_level=level, **kw)


def test_gymnasium_env_checker_default_arguments():
    """``check_env(env.unwrapped)`` as a user runs it, on the default field and fleet."""
    check_env(gym.make("GrainCartField-v0").unwrapped)


@pytest.mark.parametrize("level", LEVELS)
def test_gymnasium_and_sb3_checkers_at_both_levels(level):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(make(level, render_mode="rgb_array"))
    sb3_check_env(make(level), warn=True)


@pytest.mark.parametrize("level", LEVELS)
def test_spaces_are_cart_0s_of_the_fleet_env(level):
    env = make(level, combines=2, carts=3, trucks=2)
    fleet = env.unwrapped.fleet
    assert env.observation_space == fleet.observation_space("cart_0")
    assert env.action_space == fleet.action_space("cart_0")
    assert env.observation_space.shape == (14 + 8 * 2 + 14 * 3 + 2 * 2,)
    if level == "dispatch":
        assert env.action_space == gym.spaces.Discrete(2 + 2)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, fleet._observations()["cart_0"])


def test_unknown_or_bad_keywords_name_themselves():
    with pytest.raises(TypeError, match="carts_number"):
        gym.make("GrainCartField-v0", field=FIELD, carts_number=2)
    with pytest.raises(ValueError, match="dispatcher"):
        make(dispatcher="greedy")
    with pytest.raises(ValueError, match="action_level"):
        make("steer")
    with pytest.raises(ValueError, match="reward_weights"):
        make(reward_weights={"idle": -1.0})
    with pytest.raises(ValueError, match="render_mode"):
        make(render_mode="video")
    env = make("dispatch")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="cart_0"):
        env.step(7)
    with pytest.raises(RuntimeError, match="reset"):
        make().step(STILL)


def _rollout(env, seed, steps):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [(obs, 0.0, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        trace.append((obs, reward, info))
        if terminated or truncated:
            break
    return trace


@pytest.mark.parametrize("level", LEVELS)
def test_same_seed_same_episode_bit_for_bit(level):
    a = _rollout(make(level), 7, 400)
    b = _rollout(make(level), 7, 400)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb and ia["metrics"] == ib["metrics"]


@pytest.mark.parametrize("level", LEVELS)
def test_pickled_env_steps_on_identically(level):
    """Pickled between contacts (pymunk drops a contact in progress: a clone made during
    one steps on differently)."""
    env = make(level, render_mode="rgb_array")
    *_, (_, _, info) = _rollout(env, 5, 20)
    assert info["metrics"]["collisions"] == 0
    env.render()  # the renderer is not pickled, and redrawn after
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(50):
        action = env.action_space.sample()
        first, second = env.step(action), clone.step(action)
        np.testing.assert_array_equal(first[0], second[0])
        assert first[1:4] == second[1:4]
    np.testing.assert_array_equal(env.render(), clone.render())


def test_episode_ends_with_the_field_harvested_grain_conserved_and_terms_summed():
    """A whole dispatch-level episode: at every step the grain accounts balance; the sums
    of the delivered, collision and crop terms are the metrics' totals; at termination
    the field is harvested and the combines' tanks are empty."""
    env = make("dispatch", reward_weights={"delivered": 2.0})
    trace = _rollout(env, 3, 20_000)
    *_, (_, _, last) = trace
    for _, reward, info in trace:
        m, terms = info["metrics"], info["reward_terms"]
        inflow = m["initial_kg"] + m["harvested_kg"]
        stock = m["in_tanks_kg"] + m["in_carts_kg"] + m["delivered_kg"] + m["spilled_kg"]
        assert stock == pytest.approx(inflow, rel=1e-12, abs=1e-9)
        weights = {**REWARD_WEIGHTS, "delivered": 2.0}
        assert reward == pytest.approx(sum(weights[k] * v for k, v in terms.items()))
    m = last["metrics"]
    assert env.unwrapped.controller.done()
    assert m["harvested_area_m2"] >= 0.98 * m["field_area_m2"]
    assert m["in_tanks_kg"] < 2.0 and m["harvested_kg"] > 0.0
    total = {k: sum(info["reward_terms"][k] for _, _, info in trace) for k in REWARD_WEIGHTS}
    assert total["delivered"] == pytest.approx(m["delivered_kg"] / 1000.0, rel=1e-9)
    assert total["collision"] == m["collisions"]
    assert total["crop_run_over"] == pytest.approx(m["crop_run_over_m2"], rel=1e-9)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_the_baseline_never_dispatches_the_agents_cart():
    """A drive-level agent that stands still stays staged where it was while the baseline
    calls the other cart to the combines; a dispatch-level agent that always stages does
    too, and one ordered to serve a combine is called at once."""

    def called(world, cart):
        return any(kind == "cart" and i == cart and s == "called" for _, kind, i, s in world.log)

    env = make("drive")
    env.reset(seed=0)
    world = env.unwrapped.world
    start = world.carts[0].tr[:2]
    for _ in range(2500):  # 500 s: the tanks call at 60 % after about 375 s
        *_, info = env.step(STILL)
    assert info["cart_state"] == "staged"
    assert world.carts[0].tr[:2] == pytest.approx(start, abs=0.05)
    assert called(world, 1)

    env = make("dispatch")
    env.reset(seed=0)
    stage = 2 + 1  # N + 1 with N = 2 combines
    for _ in range(2500):
        *_, info = env.step(stage)
    world = env.unwrapped.world
    assert info["cart_state"] == "staged" and called(world, 1)
    assert [e for e in world.log if e[1:3] == ("cart", 0)] == [(0.0, "cart", 0, "staged")]
    env.reset(seed=0)
    *_, info = env.step(1)  # serve combine 1
    assert env.unwrapped.controller.plans[0].combine == 1
    assert info["cart_state"] in ("called", "rendezvous")


def test_at_the_drive_level_the_augers_the_baseline_left_run_for_the_agent():
    """The baseline switches a combine's auger off as its cart departs; at the drive level
    every auger that no baseline cart unloads or departs from is back on ``auto``, so the
    agent's cart can fill under it. The agent drives off to the side and stops, out of the
    other cart's way, which then unloads a combine and leaves it."""
    env = make("drive")
    env.reset(seed=0)
    world, plans = env.unwrapped.world, env.unwrapped.controller.plans
    for step in range(5000):  # 1,000 s
        action = np.array([-0.5, -1.0], np.float32) if step < 50 else STILL
        env.step(action)
        at = {plans[1].combine} if world.carts[1].state in ("unloading", "departing") else set()
        assert {i for i, c in enumerate(world.combines) if c.auger != "auto"} <= at
    departed = [t for t, kind, i, state in world.log if (kind, i, state) == ("cart", 1, "to_truck")]
    assert departed  # the baseline's cart unloaded and left


def test_rgb_frame_shows_the_field_and_the_fleet():
    env = make("drive", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (600, 960, 3) and first.dtype == np.uint8
    for _ in range(1500):
        env.step(STILL)
    later = env.render()

    def standing(frame):  # pixels of the standing crop's colour
        return int((frame == FIELD_COLOUR).all(axis=2).sum())

    # the field (200 x 110 m of the 280 x 190 m drawn) is about 40 % of the 730 x 600 map
    assert 0.3 * 730 * 600 < standing(first) < 0.45 * 730 * 600
    assert standing(later) < 0.8 * standing(first)  # the combines have cut crop


def test_human_mode_without_a_display_renders_off_screen(monkeypatch):
    from graincart.envs import rendering

    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(rendering, "_warned_headless", False)
    with pytest.warns(UserWarning, match="off-screen window"):
        env = make(render_mode="human")
        env.reset(seed=0)
        assert env.render() is None
        env.step(STILL)
        env.close()


@pytest.mark.parametrize("level", LEVELS)
def test_ppo_smoke_run(level):
    """SB3 PPO learns for a few hundred steps and its policy acts in the action space."""
    from stable_baselines3 import PPO

    env = make(level, max_cycles=300)
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
        obs, *_ = env.step(action)
