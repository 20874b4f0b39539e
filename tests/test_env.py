"""GrainCart-v0: API checkers, registration, keywords, determinism, info, rendering."""

import math
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import graincart
from graincart.envs import GrainCartEnv
from graincart.envs.task import (
    CYCLE_METRICS,
    TRACTOR_REWARD_WEIGHTS,
    TRAJECTORIES,
    tractor_observation_names,
)
from graincart.field.trajectory import Trajectory

INFO_KEYS = {
    "time_s",
    "spout_to_cart_m",
    "spout_inside_cart",
    "unloading",
    "harvested_kg",
    "tank_kg",
    "cart_kg",
    "transferred_kg",
    "spilled_kg",
    "collisions",
    "min_clearance_m",
    "steer_rad",
    "hitch_rad",
    "steer_violation",
    "hitch_violation",
    "cart_error_x_m",
    "cart_error_y_m",
    "end_reason",
    "reward_terms",
    "episode_metrics",
    *CYCLE_METRICS,
}
METRIC_KEYS = {
    "transferred_kg",
    "spilled_kg",
    "collisions",
    "min_clearance_m",
    "spout_inside_frac",
    "mean_spout_to_cart_m",
}
SHARED_TRACK = Path(__file__).resolve().parents[1].parent / "shared/data/tracks"


def straight(speed=2.0, duration=60.0) -> Trajectory:
    t = np.arange(0.0, duration + 1.0, 1.0)
    return Trajectory.from_samples(t, np.c_[speed * t, np.zeros_like(t)])


def hold(env, speed_mps: float, turn: float = 0.0) -> np.ndarray:
    """The action commanding ``speed_mps`` and a normalised ``turn``."""
    return np.array([2.0 * speed_mps / env.unwrapped.vehicles.tractor.max_speed - 1.0, turn])


@pytest.mark.filterwarnings("ignore:.*alternative render modes")
def test_gymnasium_env_checker():
    check_env(GrainCartEnv(render_mode="rgb_array"))


def test_stable_baselines3_env_checker():
    sb3_check_env(GrainCartEnv(), warn=True)


def test_registered_ids_and_light_package_import():
    for env_id in ("GrainCart-v0", "graincart:GrainCart-v0"):
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, GrainCartEnv)
        assert env.spec.max_episode_steps == graincart.MAX_EPISODE_STEPS
    default = env.unwrapped.combine_trajectory
    assert graincart.MAX_EPISODE_STEPS * env.unwrapped.control_dt > default.duration
    code = (
        "import sys, gymnasium, graincart; assert 'pymunk' not in sys.modules; "
        "gymnasium.make('GrainCart-v0').reset(seed=0); "
        "assert 'stable_baselines3' not in sys.modules and 'pygame' not in sys.modules; "
        "print(graincart.__version__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "0.1.0"


def test_unknown_keyword_names_itself_and_lists_the_valid_ones():
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['gnss_nosie'\]") as e:
        gym.make("GrainCart-v0", gnss_nosie=0.1)
    assert "gnss_noise" in str(e.value) and "preview_points" in str(e.value)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"preset": "tiny"}, "preset"),
        ({"tractor_model": "tank"}, "tractor_model"),
        ({"mount": "roof"}, "mount"),
        ({"trajectory": "spiral"}, "trajectory"),
        ({"trajectory": 3}, "trajectory"),
        ({"pass_index": 2}, "track"),
        ({"reward_weights": {"speed": 1.0}}, "speed"),
        ({"reward_weights": {"spill": "a lot"}}, "spill"),
        ({"preview_points": -1}, "preview_points"),
        ({"preview_dt": 0.0}, "preview_dt"),
        ({"control_dt": -0.1}, "control_dt"),
        ({"control_dt": 5}, r"control_dt=5 s exceeds deviation_radius / combine.max_speed = 0.667"),
        ({"start_perturbation": 100}, r"start_perturbation=100 m exceeds .*deviation_radius=2 m"),
        ({"preset": "lab", "start_perturbation": 0.5}, "deviation_radius=0.2 m"),
        ({"gnss_noise": -1.0}, "gnss_noise"),
        ({"actuation_delay": 0.05}, "actuation_delay"),
        ({"render_mode": "ascii"}, "render_mode"),
    ],
)
def test_bad_scenario_values_name_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GrainCartEnv(**kwargs)


@pytest.mark.parametrize("preset", ["full-scale", "lab"])
def test_the_largest_accepted_control_dt_and_start_perturbation_do_not_collide(preset):
    """At the bounds the planner policy follows the straight pass, and starts perturbed by
    up to deviation_radius keep clear of the combine for the first steps."""
    from graincart.agents.planner_policy import FlatnessPlannerPolicy
    from graincart.vehicles import preset as make_preset

    v = make_preset(preset)
    env = GrainCartEnv(
        preset=preset, trajectory="straight", control_dt=v.deviation_radius / v.combine.max_speed
    )
    obs, _ = env.reset(seed=0)
    policy = FlatnessPlannerPolicy(env)
    for _ in range(60):
        obs, _, terminated, _, info = env.step(policy.predict(obs)[0])
        assert not terminated and info["collisions"] == 0
    for seed in range(20):
        env = GrainCartEnv(preset=preset, start_perturbation=v.deviation_radius)
        env.reset(seed=seed)
        for _ in range(3):
            _, _, terminated, _, info = env.step(hold(env, env.world.state().combine_speed))
        assert not terminated and info["collisions"] == 0, seed


def test_spaces_and_observation_bounds():
    env = GrainCartEnv(preview_points=3)
    obs, info = env.reset(seed=0)
    assert env.observation_space.shape == (len(tractor_observation_names(3)),) == (22,)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert set(info) == INFO_KEYS
    names = dict(zip(tractor_observation_names(3), obs, strict=True))
    assert names["tank_fill"] == pytest.approx(0.8)
    assert names["cart_fill"] == 0.0
    assert names["combine_rel_cos"] == pytest.approx(1.0, abs=0.05)
    assert names["combine_rel_y"] < 0  # the combine is to the tractor's right


@pytest.mark.parametrize("mount", ["kingpin", "off_axle"])
def test_noise_free_observation_matches_the_true_geometry(mount):
    env = GrainCartEnv(mount=mount)
    obs, _ = env.reset(seed=1)
    for _ in range(10):
        obs, *_ = env.step(hold(env, 2.0, 0.2))
    s, v = env.world.state(), env.vehicles
    names = dict(zip(tractor_observation_names(5), obs, strict=True))
    c, sn = math.cos(s.tractor_theta), math.sin(s.tractor_theta)
    dx, dy = s.spout_x - s.bin_x, s.spout_y - s.bin_y
    scale = 4.0 * v.cart.spout_radius  # the table's S
    assert names["spout_err_x"] * scale == pytest.approx(c * dx + sn * dy, abs=0.01)
    assert names["spout_err_y"] * scale == pytest.approx(c * dy - sn * dx, abs=0.01)
    assert names["hitch"] == pytest.approx(s.hitch_rad / (math.pi / 2), abs=1e-6)
    assert names["tractor_speed"] == pytest.approx(s.tractor_v / v.tractor.max_speed, abs=1e-6)


def test_malformed_actions_raise_and_out_of_range_actions_are_clipped():
    env = GrainCartEnv()
    env.reset(seed=0)
    for bad, match in (([0.0], "shape"), ([[0.0, 0.0]], "shape"), ([np.nan, 0.0], "finite")):
        with pytest.raises(ValueError, match=match):
            env.step(bad)
    refused = (
        ["fast", "left"],
        ["0.5", "0.1"],  # numeric strings: numpy would parse them
        np.array(["0.5", "0.1"]),
        [0.5 + 1j, 0.0],  # numpy would drop the imaginary part
        np.array([0.5, 0.1], dtype=complex),
        np.array([0.5, 0.1], dtype=object),
        [True, False],
        [[0.5], 0.1],  # ragged
        None,
    )
    for bad in refused:
        with pytest.raises(ValueError, match="action must be 2 real numbers"):
            env.step(bad)
    assert env.step(np.array([0, 1], dtype=np.int64))[0].shape == env.observation_space.shape
    a = GrainCartEnv()
    b = GrainCartEnv()
    a.reset(seed=1)
    b.reset(seed=1)
    assert np.array_equal(a.step([5.0, -3.0])[0][:-2], b.step([1.0, -1.0])[0][:-2])


def test_info_has_the_same_keys_every_step_and_the_reward_is_the_weighted_sum():
    env = gym.make("GrainCart-v0")
    _, info = env.reset(seed=0)
    keys, term_keys = set(info), set(info["reward_terms"])
    assert term_keys == set(TRACTOR_REWARD_WEIGHTS)
    for _ in range(60):
        _, reward, terminated, truncated, info = env.step(hold(env, 2.0))
        assert set(info) == keys and set(info["reward_terms"]) == term_keys
        assert all(0.0 <= v <= 1.0 for v in info["reward_terms"].values())
        weighted = sum(TRACTOR_REWARD_WEIGHTS[k] * v for k, v in info["reward_terms"].items())
        assert reward == pytest.approx(weighted)
        assert not (terminated or truncated)
    assert METRIC_KEYS <= set(info["episode_metrics"])
    assert info["episode_metrics"]["steps"] == 60


def test_reward_weights_replace_defaults():
    env = GrainCartEnv(reward_weights={"inside": 0.0, "formation": 0.0})
    env.reset(seed=0)
    _, reward, *_, info = env.step(hold(env, 2.0))
    expected = {**TRACTOR_REWARD_WEIGHTS, "inside": 0.0, "formation": 0.0}
    assert reward == pytest.approx(sum(expected[k] * v for k, v in info["reward_terms"].items()))


def pursuit(env) -> np.ndarray:
    """Pure pursuit of the tractor's nominal formation point (privileged world state)."""
    u = env.unwrapped
    s, v, (dx, dy) = u.world.state(), u.vehicles, u.offset
    ahead = dx + v.cart.hitch_length + v.hitch_offset
    c, sn = math.cos(s.combine_theta), math.sin(s.combine_theta)
    lookahead = 0.75 * v.cart.hitch_length
    tx = s.combine_x + c * (ahead + lookahead) - sn * dy - s.tractor_x
    ty = s.combine_y + sn * (ahead + lookahead) + c * dy - s.tractor_y
    lag = c * (tx - c * lookahead) + sn * (ty - sn * lookahead)
    bearing = math.atan2(ty, tx) - s.tractor_theta
    curvature = 2.0 * math.sin(bearing) / math.hypot(tx, ty)
    speed = s.combine_speed + 0.5 * lag
    if v.tractor_model == "car":
        turn = math.atan(curvature * v.tractor.wheelbase) / v.tractor.max_steer
    else:
        turn = curvature * max(speed, 0.1) / v.tractor.max_yaw_rate
    return np.clip(hold(env, speed, turn), -1.0, 1.0)


def _rollout(seed: int, steps: int, **kwargs):
    env = gym.make("GrainCart-v0", **kwargs)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        a = pursuit(env) + 0.1 * env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info))
        assert not (terminated or truncated)
    return out


def test_same_seed_gives_bit_identical_rollouts():
    kwargs = {"gnss_noise": 0.1, "actuation_delay": 0.2, "wheel_slip": 0.2}
    a, b = _rollout(5, 320, **kwargs), _rollout(5, 320, **kwargs)
    assert np.array_equal(a[0], b[0])
    for (oa, ra, *_, ia), (ob, rb, *_, ib) in zip(a[1:], b[1:], strict=True):
        assert np.array_equal(oa, ob) and ra == rb and ia == ib
    c = _rollout(6, 20, **kwargs)
    assert not np.array_equal(a[0], c[0])
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(a[1:21], c[1:], strict=True))


def test_gnss_noise_changes_observations_not_physics():
    quiet, noisy = (GrainCartEnv(gnss_noise=g, start_perturbation=0.0) for g in (0.0, 0.3))
    for env in (quiet, noisy):
        env.reset(seed=2)
        for _ in range(30):
            obs, *_, info = env.step(hold(env, 2.0))
    assert quiet.world.state().tractor_x == noisy.world.state().tractor_x
    assert not np.allclose(quiet.task.tractor_observation(), noisy.task.tractor_observation())


def test_pickled_env_steps_on_identically():
    env = GrainCartEnv(render_mode="rgb_array")
    env.reset(seed=3)
    env.render()
    for _ in range(5):
        env.step(hold(env, 2.0, 0.1))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        a, b = env.step(hold(env, 2.2, -0.1)), clone.step(hold(env, 2.2, -0.1))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[4] == b[4]
    assert clone.render().shape == env.render().shape


def test_collision_terminates():
    env = GrainCartEnv(trajectory=straight(), offset=(-2.0, 6.0), start_perturbation=0.0)
    env.reset(seed=0)
    for _ in range(80):
        _, reward, terminated, _, info = env.step(hold(env, 3.0, -1.0))  # hard right
        if terminated:
            break
    assert terminated and info["end_reason"] == "collision"
    assert info["collisions"] >= 1 and info["min_clearance_m"] <= 0.0
    assert info["reward_terms"]["collision"] == 1.0 and reward < -50
    assert info["episode_metrics"]["collisions"] == info["collisions"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(hold(env, 2.0))


def test_jackknife_terminates():
    env = GrainCartEnv(trajectory=straight(), tractor_model="diff", start_perturbation=0.0)
    env.reset(seed=0)
    for _ in range(200):
        _, _, terminated, _, info = env.step(hold(env, 1.0, 1.0))  # slow and hard left
        if terminated:
            break
    assert info["end_reason"] == "jackknife" and abs(info["hitch_rad"]) > math.pi / 2
    assert info["hitch_violation"] and info["collisions"] == 0


def test_end_of_track_terminates_with_the_episode_metrics():
    env = gym.make("GrainCart-v0", trajectory=straight(duration=20.0), start_perturbation=0.0)
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(hold(env, 2.0))
        steps += 1
        if terminated or truncated:
            break
    duration = env.unwrapped.combine_trajectory.duration
    assert terminated and info["end_reason"] == "track_end"
    assert steps == math.ceil(duration / 0.1 - 1e-9)
    m = info["episode_metrics"]
    assert m["steps"] == steps and m["collisions"] == 0 and m["spilled_kg"] == 0.0
    assert m["transferred_kg"] == info["transferred_kg"] > 0
    assert m["spout_inside_frac"] == 1.0 and 0 < m["mean_spout_to_cart_m"] < 1.0


def test_time_limit_truncates():
    env = gym.make("GrainCart-v0", max_episode_steps=5)
    env.reset(seed=0)
    results = [env.step(hold(env, 2.0)) for _ in range(5)]
    assert results[-1][3] and not results[-1][2]
    assert results[-1][4]["episode_metrics"]["steps"] == 5


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
@pytest.mark.parametrize(
    ("preset", "model", "mount"), [("full-scale", "car", "off_axle"), ("lab", "diff", "kingpin")]
)
def test_every_named_trajectory_and_vehicle_variant_runs(trajectory, preset, model, mount):
    env = GrainCartEnv(preset=preset, tractor_model=model, mount=mount, trajectory=trajectory)
    obs, _ = env.reset(seed=0)
    speed = env.world.state().combine_speed
    for _ in range(20):
        obs, _, terminated, _, _ = env.step(hold(env, speed))
        assert env.observation_space.contains(obs) and not terminated
    assert env.vehicles.tractor_model == model and env.vehicles.mount == mount


def test_real_track_pass():
    path = SHARED_TRACK / "agleader_MO_sample1.txt"
    if not path.exists():
        pytest.skip(f"shared data absent: {path}")
    env = GrainCartEnv(track=str(path), pass_index=3)
    env.reset(seed=0)
    assert env.combine_trajectory.duration == pytest.approx(82.0)
    env.step(hold(env, 1.5))
    # Pass 0 begins in a turn tighter than the formation follows: the episode starts after
    # it; pass 2's nominal offset touches the combine at its first time, the plan does not.
    first = GrainCartEnv(track=str(path), pass_index=0)
    assert first.task.spans[0].reason == "tight_turn"
    assert first.combine_trajectory.t_start >= first.task.spans[1].t0 > 0.0
    for k in (0, 2):
        env = GrainCartEnv(track=str(path), pass_index=k)
        env.reset(seed=0)
        assert env.world.state().min_clearance_m > 0.0


def test_rgb_array_frames(tmp_path):
    env = GrainCartEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 8  # field, vehicles, text
    env.step(hold(env, 2.0))
    assert not np.array_equal(frame, env.render())
    env.close()


def test_gymnasium_env_checker_default_arguments():
    """``check_env(env.unwrapped)`` as a user runs it: every render mode, human included
    (off-screen without a display, as CartPole-v1)."""
    check_env(gym.make("GrainCart-v0").unwrapped)


def test_human_mode_without_a_display_renders_off_screen_with_one_warning(monkeypatch):
    from graincart.envs import rendering

    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(rendering, "_warned_headless", False)
    with pytest.warns(UserWarning, match="off-screen window") as caught:
        for _ in range(2):
            env = GrainCartEnv(render_mode="human")
            env.reset(seed=0)
            assert env.render() is None
            env.step(hold(env, 2.0))
            env.close()
    assert sum("off-screen" in str(w.message) for w in caught) == 1


@pytest.mark.parametrize("preset", ["full-scale", "lab"])
def test_frame_scale_bar_measures_the_drawn_world(preset):
    """The scale bar's drawn length is its label's metres at the vehicles' drawing scale, and
    the label is a round 1, 2 or 5 times a power of ten."""
    env = GrainCartEnv(render_mode="rgb_array", preset=preset)
    env.reset(seed=0)
    frame = env.render()
    renderer = env.task._renderer
    row = frame[frame.shape[0] - 14, :200]
    dark = np.flatnonzero((row < 40).all(axis=1))
    drawn_px = dark.max() - dark.min()
    assert drawn_px == pytest.approx(renderer._scale_m * renderer.px_per_m, abs=1.5)
    mantissa = renderer._scale_m / 10 ** math.floor(math.log10(renderer._scale_m))
    assert round(mantissa, 9) in (1.0, 2.0, 5.0)
    assert renderer.view_m / 12.5 < renderer._scale_m <= renderer.view_m / 5
    env.close()


def test_record_video_writes_an_mp4(tmp_path):
    env = gym.make("GrainCart-v0", render_mode="rgb_array")
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), disable_logger=True)
    env.reset(seed=0)
    for _ in range(15):
        env.step(hold(env, 2.0))
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000
