"""The array VecEnvs give exactly the transitions of SB3's Monitor + DummyVecEnv over the single envs."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common import env_util
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta import SARSA
from sb3_kwta.envs.vec_env import (
    AcrobotVecEnv,
    ArrayVecEnv,
    CartPoleVecEnv,
    GymAcrobotVecEnv,
    GymMountainCarVecEnv,
    MountainCarVecEnv,
    PuddleWorldVecEnv,
    make_vec_env,
)

CASES = [
    ("sb3_kwta/PuddleWorld-v0", dict(max_steps=15)),
    ("sb3_kwta/PuddleWorld-v0", dict(max_steps=15, layout="sutton1996")),
    ("sb3_kwta/MountainCar-v0", dict(max_steps=40)),
    ("sb3_kwta/MountainCar-v0", dict(max_steps=40, start="gymnasium", force=0.0015)),
    ("sb3_kwta/MountainCar-v0", dict(max_steps=40, start="grid", min_position=-1.5, max_position=0.6)),
    ("sb3_kwta/Acrobot-v0", dict(max_steps=30, start="gymnasium")),
    ("sb3_kwta/Acrobot-v0", dict(max_steps=30, dynamics="book", integrator="rk4")),
    ("CartPole-v1", {}),
    ("CartPole-v1", dict(max_episode_steps=20, sutton_barto_reward=True)),
    ("MountainCar-v0", dict(max_episode_steps=50, goal_velocity=0.01)),
    ("Acrobot-v1", dict(max_episode_steps=40)),
]


def rollouts(venv, n_steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    steps = [venv.reset()]
    for _ in range(n_steps):
        actions = rng.integers(venv.action_space.n, size=venv.num_envs)
        steps.append(venv.step(actions))
    return steps


def comparable(info: dict) -> dict:
    info = dict(info)
    if "episode" in info:
        info["episode"] = {key: info["episode"][key] for key in ("r", "l")}  # "t" is wall-clock time
    return info


@pytest.mark.parametrize(("env_id", "env_kwargs"), CASES)
def test_array_vec_env_steps_exactly_like_dummy_vec_env_of_single_envs(env_id, env_kwargs):
    fast = make_vec_env(env_id, n_envs=4, seed=5, env_kwargs=env_kwargs)
    reference = env_util.make_vec_env(env_id, n_envs=4, seed=5, env_kwargs=env_kwargs)
    assert isinstance(fast, ArrayVecEnv) and not isinstance(reference, ArrayVecEnv)
    got, want = rollouts(fast, 600), rollouts(reference, 600)
    np.testing.assert_array_equal(got[0], want[0])
    n_done = 0
    for (obs, rew, done, infos), (obs_r, rew_r, done_r, infos_r) in zip(got[1:], want[1:]):
        np.testing.assert_array_equal(obs, obs_r)
        np.testing.assert_array_equal(rew, rew_r)
        assert rew.dtype == rew_r.dtype and obs.dtype == obs_r.dtype
        np.testing.assert_array_equal(done, done_r)
        for info, info_r in zip(infos, infos_r):
            info_r = {k: v for k, v in info_r.items() if k != "terminal_observation"}
            info = {k: v for k, v in info.items() if k != "terminal_observation"}
            assert comparable(info) == comparable(info_r)
        for i in np.flatnonzero(done):
            np.testing.assert_array_equal(infos[i]["terminal_observation"], infos_r[i]["terminal_observation"])
            assert set(infos[i]["episode"]) == {"r", "l", "t"}
        n_done += done.sum()
    assert n_done > 0  # truncations (and for most cases terminations) were exercised


def test_the_exactness_cases_include_goal_steps():
    # guards the exactness test above against only ever seeing truncations
    for env_id, env_kwargs in (CASES[0], CASES[2]):
        steps = rollouts(make_vec_env(env_id, n_envs=4, seed=5, env_kwargs=env_kwargs), 600)
        assert any(info["is_success"] for _, _, _, infos in steps[1:] for info in infos), env_id


def test_make_vec_env_returns_the_array_vec_env_of_each_task():
    assert isinstance(make_vec_env("sb3_kwta/PuddleWorld-v0", 2), PuddleWorldVecEnv)
    assert isinstance(make_vec_env("sb3_kwta/MountainCar-v0", 2), MountainCarVecEnv)
    assert isinstance(make_vec_env("sb3_kwta/Acrobot-v0", 2), AcrobotVecEnv)
    assert isinstance(make_vec_env("CartPole-v1", 2), CartPoleVecEnv)
    assert isinstance(make_vec_env("MountainCar-v0", 2), GymMountainCarVecEnv)
    assert isinstance(make_vec_env("Acrobot-v1", 2), GymAcrobotVecEnv)


def test_make_vec_env_falls_back_to_sb3_for_other_ids_and_options_it_cannot_step():
    for venv in (
        make_vec_env("Pendulum-v1", 2, seed=0),
        make_vec_env("sb3_kwta/PuddleWorld-v0", 2, seed=0, env_kwargs=dict(noise_std=0.01)),
        make_vec_env("CartPole-v1", 2, seed=0, wrapper_class=__import__("gymnasium").wrappers.RecordEpisodeStatistics),
    ):
        assert type(venv) is DummyVecEnv
        assert all(venv.env_is_wrapped(Monitor))


def test_array_vec_env_reports_monitor_wrapping_for_evaluate_policy():
    assert make_vec_env("sb3_kwta/PuddleWorld-v0", 3).env_is_wrapped(Monitor) == [True] * 3


def test_get_attr_and_env_method_see_the_current_state():
    venv = make_vec_env("sb3_kwta/MountainCar-v0", 2, seed=1)
    venv.reset()
    obs, *_ = venv.step(np.array([2, 0]))
    np.testing.assert_array_equal(np.stack(venv.get_attr("state")).astype(np.float32), obs)
    assert venv.get_attr("_elapsed_steps") == [1, 1]
    puddle = make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=1)
    puddle.reset()
    obs, *_ = puddle.step(np.array([0]))
    assert puddle.get_attr("position")[0] == pytest.approx(tuple(obs[0]))


def test_env_method_reset_with_a_start_is_picked_up_by_the_arrays():
    venv = make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=1)
    venv.reset()
    venv.env_method("reset", options={"start": (0.95, 1.0)})
    obs, rewards, dones, infos = venv.step(np.array([2]))  # East reaches the goal (1, 1)
    assert dones[0] and infos[0]["is_success"] and rewards[0] == 0.0


def test_puddle_world_vec_env_refuses_move_noise():
    with pytest.raises(ValueError, match="noise_std"):
        PuddleWorldVecEnv([lambda: __import__("sb3_kwta").PuddleWorldEnv(noise_std=0.01)])


@pytest.mark.parametrize("env_id", ["sb3_kwta/PuddleWorld-v0", "sb3_kwta/MountainCar-v0"])
def test_sarsa_learns_identically_on_the_array_vec_env(env_id):
    weights = {}
    for name, maker in (("array", make_vec_env), ("dummy", env_util.make_vec_env)):
        venv = maker(env_id, n_envs=3, seed=2, env_kwargs=dict(max_steps=25))
        model = SARSA("KWTAPolicy", venv, seed=2, policy_kwargs=dict(net="kwta", n_hidden=30, n_bins=6))
        model.learn(900)
        weights[name] = th.cat([p.detach().flatten() for p in model.policy.parameters()])
        assert model._episode_num > 0 and len(model.ep_info_buffer) > 0
    assert th.equal(weights["array"], weights["dummy"])
