"""The gymnasium env: API contract (check_env), determinism, registration, actions, episode ends and rendering."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import racesim.envs
from racesim.envs.race_car_env import COLLISION_PENALTY, RaceCarEnv
from racesim.lidar import LidarConfig
from racesim.messages import Collision
from racesim.render import PARTICLE_COLOUR
from racesim.simulator import SimConfig
from racesim.vesc import VescConfig

ROOT = Path(__file__).resolve().parents[2]
ENV_ID = racesim.envs.RACE_CAR_ENV_ID
INTO_THE_NORTH_WALL = (0.0, 0.0, math.pi / 2)  # the south hallway is 2.2 m wide: the wall is 1.1 m ahead


def same(a, b):
    """Exact equality of nested observations / infos (dicts, lists, arrays, dataclasses, numbers)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return type(a) is type(b) and a == b


def rollout(env, seed, actions):
    """Observations, rewards, flags and infos of a run of ``actions``, resetting (unseeded) when an episode ends."""
    records = [env.reset(seed=seed)]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        records.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            records.append(env.reset())
    return records


def random_actions(count, seed=0):
    """Random steering, mostly forward speeds (so that a run hits walls and resets): ``(count, 2)`` float32."""
    return np.random.default_rng(seed).uniform([-1.0, -0.1], [1.0, 0.5], size=(count, 2)).astype(np.float32)


def drive_until_collision(env, action=(0.0, 0.3), max_steps=120):
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(np.array(action, dtype=np.float32))
        if terminated:
            return obs, reward, terminated, truncated, info
    raise AssertionError(f"no collision in {max_steps} steps")


def test_registered_through_a_string_entry_point():
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "racesim.envs.race_car_env:RaceCarEnv"
    assert spec.max_episode_steps is None  # the env truncates by its own time_limit


def test_check_env_passes_without_warnings():
    # pytest turns warnings into errors, so any check_env warning fails this test. check_env also makes the env
    # in every render mode from its spec (human included: headless, it must show nothing and not fail).
    env = gymnasium.make(ENV_ID)
    check_env(env.unwrapped)
    env.close()


def test_the_module_prefix_form_imports_the_registering_package():
    code = (
        "import sys, gymnasium\n"
        "assert 'racesim.envs' not in sys.modules\n"
        "env = gymnasium.make('racesim.envs:racesim/RaceCar-v0', time_limit=1.0)\n"
        "print(type(env.unwrapped).__name__, env.unwrapped.time_limit, 'racesim.envs' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split() == ["RaceCarEnv", "1.0", "True"]


def test_same_seed_same_rollout_different_seed_different_rollout():
    actions = random_actions(200)
    first = rollout(RaceCarEnv(), 3, actions)
    second = rollout(RaceCarEnv(), 3, actions)
    assert any(len(record) == 5 and record[2] for record in first)  # the run includes a crash and a reset
    assert len(first) == len(second) and same(first, second)
    other = rollout(RaceCarEnv(), 4, actions)
    assert not np.array_equal(first[0][0]["scan"], other[0][0]["scan"])  # lidar noise differs from the first scan


def test_a_seeded_reset_does_not_depend_on_what_came_before():
    actions = random_actions(60, seed=1)
    used = RaceCarEnv()
    used.reset(seed=0, options={"pose": INTO_THE_NORTH_WALL})
    drive_until_collision(used)  # the old car rests against the wall, its joints warm
    after = rollout(used, 11, actions)
    fresh = rollout(RaceCarEnv(), 11, actions)
    assert same(after, fresh)
    cars = [body for body in used.world.space.bodies if body.body_type == body.DYNAMIC]
    assert cars == [used.simulator.car.body]  # the old car left the world


def test_make_on_the_stata_basement(stata_map, monkeypatch):
    env = gymnasium.make(ENV_ID, map="stata_basement")
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    np.testing.assert_array_equal(info["ground_truth"]["pose"], [0.0, 0.0, 0.0])  # the RSS simulator's start
    assert np.isfinite(obs["scan"]).all() and (obs["scan"] < env.unwrapped.sim_config.lidar.range_max).sum() > 500
    obs, *_ = env.step(np.array([0.0, 0.2], dtype=np.float32))
    assert obs in env.observation_space
    env.close()


def test_reset_options_pose_and_a_fresh_clock():
    env = RaceCarEnv()
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.array([0.5, 0.5], dtype=np.float32))
    obs, info = env.reset(options={"pose": (5.0, 0.0, math.pi)})
    np.testing.assert_allclose(info["ground_truth"]["pose"], [5.0, 0.0, -math.pi], atol=1e-12)  # wrapped to [-pi, pi)
    np.testing.assert_array_equal(info["ground_truth"]["velocity"], np.zeros(3))
    np.testing.assert_array_equal(info["odometry_pose"], np.zeros(3))
    np.testing.assert_array_equal(obs["odom"], np.zeros(3, dtype=np.float32))
    assert info["time"] == 0.0 and info["collisions"] == []
    # Without options the next episode is back at start_pose.
    _, info = env.reset()
    np.testing.assert_array_equal(info["ground_truth"]["pose"], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"pos": (0.0, 0.0, 0.0)})


def test_a_pose_inside_a_wall_is_refused():
    with pytest.raises(ValueError, match="inside a wall"):
        RaceCarEnv(start_pose=(0.0, 5.0, 0.0))
    env = RaceCarEnv()
    with pytest.raises(ValueError, match="inside a wall"):
        env.reset(seed=0, options={"pose": (0.0, 1.0, 0.0)})  # 0.1 m from the north wall: the body overlaps it
    with pytest.raises(ValueError, match="finite"):
        env.reset(seed=0, options={"pose": (0.0, math.nan, 0.0)})


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)])
def test_a_non_finite_action_raises_before_the_physics(bad):
    env = RaceCarEnv()
    env.reset(seed=0)
    env.step(np.array([0.0, 0.2], dtype=np.float32))
    before = env.simulator.ground_truth()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array(bad, dtype=np.float32))
    after = env.simulator.ground_truth()
    assert after.stamp == before.stamp and np.array_equal(after.pose, before.pose)


def test_an_action_of_the_wrong_shape_raises():
    env = RaceCarEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))


def test_an_out_of_range_action_is_clipped_and_reported():
    env = RaceCarEnv()
    env.reset(seed=0)
    car = env.sim_config.car
    *_, info = env.step(np.array([2.0, -3.0], dtype=np.float32))
    assert info["action_clipped"] is True
    assert info["command"] == {"steering": car.max_steering, "speed": -car.max_speed}
    *_, info = env.step(np.array([-0.5, 0.25], dtype=np.float32))
    assert info["action_clipped"] is False
    assert info["command"] == pytest.approx({"steering": -0.5 * car.max_steering, "speed": 0.25 * car.max_speed})


def test_driving_into_a_wall_terminates_with_the_collision_in_info():
    env = RaceCarEnv()
    env.reset(seed=0, options={"pose": INTO_THE_NORTH_WALL})
    obs, reward, terminated, truncated, info = drive_until_collision(env)
    assert terminated is True and truncated is False
    assert info["collisions"] and all(isinstance(c, Collision) for c in info["collisions"])
    hit = info["collisions"][0]
    assert hit.other == "wall" and hit.speed > 0.5
    assert 0.9 < hit.position[1] < 1.3  # on the north wall of the south hallway
    assert reward < -COLLISION_PENALTY / 2
    assert obs in env.observation_space


def test_the_episode_is_truncated_at_the_time_limit():
    env = RaceCarEnv(time_limit=0.5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, dtype=np.float32))[3] for _ in range(20)]
    assert flags == [False] * 19 + [True]  # 20 steps of 1/40 s


def test_reward_is_the_forward_distance_of_the_step():
    env = RaceCarEnv()
    env.reset(seed=0)
    for _ in range(40):
        _, reward, _, _, info = env.step(np.array([0.0, 0.2], dtype=np.float32))
    assert reward == pytest.approx(info["ground_truth"]["velocity"][0] * env.step_duration)
    assert reward == pytest.approx(2.0 / 40, rel=1e-3)  # cruising at 2 m/s


def test_no_return_and_too_close_map_into_the_scan_space():
    # With range_min = 1.5 m the walls 1.1 m to either side of the car are too close (-inf); down the hallway
    # nothing is within 10 m (+inf).
    config = SimConfig(lidar=LidarConfig(range_min=1.5, p_dropout=0.0, p_random=0.0, p_short=0.0))
    env = RaceCarEnv(sim_config=config)
    obs, _ = env.reset(seed=0)
    raw = env._scan.ranges
    assert np.isneginf(raw).any() and np.isposinf(raw).any()
    assert obs in env.observation_space
    np.testing.assert_array_equal(obs["scan"][np.isneginf(raw)], 0.0)
    np.testing.assert_array_equal(obs["scan"][np.isposinf(raw)], config.lidar.range_max)
    np.testing.assert_array_equal(obs["scan"][np.isfinite(raw)], raw[np.isfinite(raw)])
    env.simulator.lidar_blocked = True  # every beam +inf
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    np.testing.assert_array_equal(obs["scan"], np.full(1081, config.lidar.range_max, dtype=np.float32))


def test_the_odometry_twist_is_clipped_to_its_bounds():
    # A VESC reading six times too fast reports 60 m/s at full speed: beyond the 20 m/s bound.
    env = RaceCarEnv(sim_config=SimConfig(vesc=VescConfig(speed_scale_error=5.0)))
    env.reset(seed=0)
    for _ in range(40):
        obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
    high = env.observation_space["odom"].high
    assert obs["odom"][0] == high[0] == np.float32(2 * env.sim_config.car.max_speed)
    assert obs in env.observation_space


def distinct_colours(frame):
    return len(np.unique(frame.reshape(-1, 3), axis=0))


def near(frame, rgb, tolerance=40):
    return int((np.abs(frame.astype(int) - np.array(rgb)).max(axis=-1) < tolerance).sum())


def test_rgb_array_render_with_and_without_particles():
    env = RaceCarEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"pose": (3.0, 0.0, 0.0)})
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert distinct_colours(frame) > 10  # map, walls, rays, hits, car
    particle_rgb = tuple(int(PARTICLE_COLOUR[i : i + 2], 16) for i in (1, 3, 5))
    assert near(frame, particle_rgb) == 0
    particles = np.random.default_rng(0).normal([3.0, 0.0, 0.0], [1.0, 0.3, 0.3], size=(200, 3))
    env.set_particles(particles)
    with_particles = env.render()
    assert with_particles.shape == frame.shape and with_particles.dtype == np.uint8
    assert near(with_particles, particle_rgb) > 50
    env.set_particles(None)
    assert np.array_equal(env.render(), frame)  # drawing is a pure function of the scene
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        env.set_particles(np.zeros((5, 2)))
    env.close()
    env.close()
