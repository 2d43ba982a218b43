"""Behaviour shared by the three environments: the Gymnasium/SB3 contract."""

import subprocess
import sys

import gymnasium as gym
import gymnasium.utils.env_checker
import numpy as np
import pytest
import stable_baselines3.common.env_checker

import sb3_kwta  # noqa: F401  (registers the ids)
from sb3_kwta.envs import AcrobotEnv, MountainCarEnv, PuddleWorldEnv

ENV_IDS = {
    "sb3_kwta/PuddleWorld-v0": PuddleWorldEnv,
    "sb3_kwta/MountainCar-v0": MountainCarEnv,
    "sb3_kwta/Acrobot-v0": AcrobotEnv,
}
ENV_CLASSES = [PuddleWorldEnv, MountainCarEnv, AcrobotEnv]
# Constructor arguments that make the start distribution random (Acrobot starts at rest by default).
RANDOM_START = {PuddleWorldEnv: {}, MountainCarEnv: {}, AcrobotEnv: {"start": "gymnasium"}}


def rollout(env, seed, n_steps=30, action_seed=123):
    actions = np.random.default_rng(action_seed).integers(env.action_space.n, size=n_steps)
    obs, _ = env.reset(seed=seed)
    trajectory = [obs]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(int(a))
        trajectory.append(np.append(obs, reward))
        if terminated or truncated:
            obs, _ = env.reset()
            trajectory.append(obs)
    return trajectory


# The checkers report many problems as warnings: make those failures.
@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_passes_gymnasium_env_checker(env_id):
    gymnasium.utils.env_checker.check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_passes_stable_baselines3_env_checker(env_cls):
    stable_baselines3.common.env_checker.check_env(env_cls(), warn=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_make_builds_the_env_without_time_limit(env_id):
    env = gym.make(env_id)
    assert isinstance(env.unwrapped, ENV_IDS[env_id])
    assert env.spec.max_episode_steps is None
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.step(env.action_space.sample())


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_make_passes_constructor_arguments(env_id):
    env = gym.make(env_id, max_steps=7)
    assert env.unwrapped.max_steps == 7


def test_gymnasium_make_with_module_prefix_works_in_a_fresh_interpreter():
    code = (
        "import sys, gymnasium as gym\n"
        "env = gym.make('sb3_kwta:sb3_kwta/PuddleWorld-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.dtype)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["PuddleWorldEnv", "float32"]


@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_same_seed_gives_identical_trajectories(env_cls):
    a = rollout(env_cls(**RANDOM_START[env_cls]), seed=5)
    b = rollout(env_cls(**RANDOM_START[env_cls]), seed=5)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_different_seeds_give_different_starts(env_cls):
    env = env_cls(**RANDOM_START[env_cls])
    starts = {tuple(env.reset(seed=seed)[0]) for seed in range(10)}
    assert len(starts) > 1


def test_acrobot_default_start_is_hanging_at_rest_whatever_the_seed():
    env = AcrobotEnv()
    for seed in range(3):
        np.testing.assert_array_equal(env.reset(seed=seed)[0], np.zeros(4, dtype=np.float32))


@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_truncates_after_max_steps_without_terminating(env_cls):
    env = env_cls(max_steps=3)
    env.reset(seed=0)
    if env_cls is PuddleWorldEnv:
        env.reset(options={"start": (0.0, 0.0)})
    flags = [env.step(1)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_info_reports_is_success_false_on_an_unsuccessful_step(env_cls):
    env = env_cls(max_steps=1)
    env.reset(seed=0)
    if env_cls is PuddleWorldEnv:
        env.reset(options={"start": (0.0, 0.0)})
    *_, terminated, truncated, info = env.step(1)
    assert truncated and info["is_success"] is False


@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_render_returns_an_rgb_uint8_picture(env_cls):
    env = env_cls(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.min() < 128 < frame.max()  # something is drawn


@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_metadata_declares_only_rgb_array(env_cls):
    assert env_cls.metadata["render_modes"] == ["rgb_array"]


@pytest.mark.parametrize(
    ("env_cls", "kwargs", "name"),
    [
        (PuddleWorldEnv, {"layout": "nowhere"}, "layout"),
        (PuddleWorldEnv, {"step_size": 0.0}, "step_size"),
        (PuddleWorldEnv, {"step_size": -0.05}, "step_size"),
        (PuddleWorldEnv, {"step_size": 0.3}, "step_size"),
        (PuddleWorldEnv, {"max_steps": 0}, "max_steps"),
        (PuddleWorldEnv, {"noise_std": -0.1}, "noise_std"),
        (PuddleWorldEnv, {"render_mode": "human"}, "render_mode"),
        (MountainCarEnv, {"max_steps": 0}, "max_steps"),
        (MountainCarEnv, {"max_steps": 2.5}, "max_steps"),
        (MountainCarEnv, {"force": 0.0}, "force"),
        (MountainCarEnv, {"start": "left"}, "start"),
        (MountainCarEnv, {"render_mode": "human"}, "render_mode"),
        (AcrobotEnv, {"max_steps": -1}, "max_steps"),
        (AcrobotEnv, {"integrator": "leapfrog"}, "integrator"),
        (AcrobotEnv, {"dynamics": "nips"}, "dynamics"),
        (AcrobotEnv, {"start": "up"}, "start"),
    ],
)
def test_bad_constructor_argument_raises_value_error_naming_it(env_cls, kwargs, name):
    with pytest.raises(ValueError, match=name):
        env_cls(**kwargs)


@pytest.mark.parametrize(
    ("env_cls", "kwargs", "allowed"),
    [
        (PuddleWorldEnv, {"layout": "nowhere"}, "rafati2015"),
        (AcrobotEnv, {"integrator": "leapfrog"}, "rk4"),
        (AcrobotEnv, {"dynamics": "nips"}, "sutton1996"),
        (MountainCarEnv, {"start": "left"}, "gymnasium"),
    ],
)
def test_bad_choice_error_lists_the_allowed_values(env_cls, kwargs, allowed):
    with pytest.raises(ValueError, match=allowed):
        env_cls(**kwargs)


@pytest.mark.parametrize("env_cls", ENV_CLASSES)
def test_invalid_action_raises_value_error(env_cls):
    env = env_cls()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(7)


def test_demo_runs_each_task_and_saves_one_png_per_task(tmp_path, capsys):
    from sb3_kwta.paper.demo import main

    paths = main(out_dir=tmp_path / "demo")
    assert [p.name for p in paths] == ["puddle_world.png", "mountain_car.png", "acrobot.png"]
    assert all(p.stat().st_size > 1000 and p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    assert capsys.readouterr().out.count("length") == 3
