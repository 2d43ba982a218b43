"""Gymnasium's CartPole-v1, MountainCar-v0 and Acrobot-v1 compiled: the same trajectories as
Gymnasium's own envs, taken over from gym.make (and SB3's Monitor), trained by the compiled engine."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common import env_util
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta import SARSA
from sb3_kwta.envs.vec_env import (
    CartPoleVecEnv,
    GymAcrobotVecEnv,
    GymMountainCarVecEnv,
    as_array_vec_env,
    make_vec_env,
)

TASKS = {"CartPole-v1": CartPoleVecEnv, "MountainCar-v0": GymMountainCarVecEnv, "Acrobot-v1": GymAcrobotVecEnv}


def goal_seeking_action(env_id: str, obs: np.ndarray, rng: np.random.Generator) -> int:
    """Mostly a simple controller (balance the pole; pump energy along the velocity), so that
    episodes end both ways: at the goal (or the pole's fall) and at the time limit."""
    if env_id == "CartPole-v1":
        return int(rng.integers(2)) if rng.random() < 0.1 else int(obs[2] + 0.5 * obs[3] > 0)
    if rng.random() < 0.2:
        return int(rng.integers(3))
    velocity = obs[1] if env_id == "MountainCar-v0" else obs[5]  # the car's; the second link's
    return 2 if velocity > 0 else 0


@pytest.mark.parametrize("env_id", list(TASKS))
def test_100k_steps_equal_gymnasiums_own_env(env_id):
    reference = gym.make(env_id)
    venv = as_array_vec_env(gym.make(env_id))
    assert type(venv) is TASKS[env_id]
    venv.seed(7)
    obs = venv.reset()[0]
    want, _ = reference.reset(seed=7)
    np.testing.assert_array_equal(obs, want)
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(100_000):
        action = goal_seeking_action(env_id, want, rng)
        want, reward, terminated, truncated, _ = reference.step(action)
        obs, rewards, dones, infos = venv.step(np.array([action]))
        assert rewards[0] == reward and bool(dones[0]) == (terminated or truncated)
        if terminated or truncated:
            ends["terminated" if terminated else "truncated"] += 1
            assert infos[0]["TimeLimit.truncated"] == (truncated and not terminated)
            np.testing.assert_array_equal(infos[0]["terminal_observation"], want)
            want, _ = reference.reset()
        np.testing.assert_array_equal(obs[0], want)
    assert ends["terminated"] > 0 and ends["truncated"] > 0, ends


def test_a_monitor_around_the_env_keeps_recording_its_episodes(tmp_path):
    reference = Monitor(gym.make("MountainCar-v0"), filename=str(tmp_path / "reference"))
    monitored = Monitor(gym.make("MountainCar-v0"), filename=str(tmp_path / "taken_over"))
    venv = as_array_vec_env(monitored)
    assert type(venv) is GymMountainCarVecEnv
    venv.seed(3)
    venv.reset()
    reference.reset(seed=3)
    for action in np.random.default_rng(1).integers(3, size=1000):
        venv.step(np.array([action]))
        _, _, terminated, truncated, _ = reference.step(int(action))
        if terminated or truncated:
            reference.reset()
    assert monitored.get_episode_rewards() == reference.get_episode_rewards() == [-200.0] * 5
    assert monitored.get_episode_lengths() == reference.get_episode_lengths()
    assert monitored.get_total_steps() == 1000
    monitored.close()
    rows = (tmp_path / "taken_over.monitor.csv").read_text().splitlines()
    assert len(rows) == 2 + 5 and rows[1] == "r,l,t"


@pytest.mark.parametrize(
    "make_env",
    [
        lambda: gym.wrappers.ClipReward(gym.make("CartPole-v1"), 0.0, 0.5),  # a user's wrapper keeps running
        lambda: _noisy_acrobot(),  # torque noise draws from the env's generator at every step
        lambda: Monitor(gym.make("CartPole-v1"), info_keywords=("x",)),
        lambda: gym.make("Pendulum-v1"),
    ],
)
def test_envs_the_compiled_step_cannot_follow_keep_sb3s_stack(make_env):
    assert as_array_vec_env(make_env()) is None


def _noisy_acrobot() -> gym.Env:
    env = gym.make("Acrobot-v1")
    env.unwrapped.torque_noise_max = 0.1
    return env


def test_changed_constants_and_episode_caps_are_kept():
    env = gym.make("CartPole-v1", max_episode_steps=7)
    env.unwrapped.force_mag = 30.0
    reference = gym.make("CartPole-v1", max_episode_steps=7)
    reference.unwrapped.force_mag = 30.0
    venv = as_array_vec_env(env)
    assert venv.max_steps.tolist() == [7]
    venv.seed(0)
    venv.reset()
    reference.reset(seed=0)
    for t in range(7):
        obs, _, dones, infos = venv.step(np.array([1]))
        want, _, terminated, truncated, _ = reference.step(1)
        if terminated or truncated:
            np.testing.assert_array_equal(infos[0]["terminal_observation"], want)
            break
        np.testing.assert_array_equal(obs[0], want)
    assert dones[0] and t < 7


@pytest.mark.parametrize("env_id", list(TASKS))
@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_sarsa_on_the_env_id_runs_compiled_and_learns_what_sb3s_stack_learns(env_id, net):
    kwargs = dict(seed=4, policy_kwargs=dict(net=net, n_hidden=40, n_bins=5))
    compiled = SARSA("KWTAPolicy", env_id, **kwargs)
    reference = SARSA("KWTAPolicy", DummyVecEnv([lambda: Monitor(gym.make(env_id))]), engine="python", **kwargs)
    compiled.learn(3000)
    reference.learn(3000)
    assert compiled.engine_used == "compiled" and reference.engine_used == "python"
    for got, want in zip(compiled.policy.parameters(), reference.policy.parameters()):
        assert th.equal(got, want)
    assert [e["r"] for e in compiled.ep_info_buffer] == [e["r"] for e in reference.ep_info_buffer]


def test_several_envs_from_make_vec_env_learn_what_sb3s_make_vec_env_learns():
    weights = []
    for maker in (make_vec_env, env_util.make_vec_env):
        venv = maker("Acrobot-v1", n_envs=3, seed=1)
        model = SARSA("KWTAPolicy", venv, seed=1, policy_kwargs=dict(n_hidden=30, n_bins=4))
        model.learn(1500)
        weights.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert th.equal(*weights)
