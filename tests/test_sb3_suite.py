"""Stable-Baselines3's own test files, read for SARSA: its standard callbacks, save/load and predict.

The tests follow SB3's ``tests/test_callbacks.py``, ``test_save_load.py`` and ``test_predict.py``:
one ``model_class`` parameter with SARSA next to DQN, the same assertions for each. The envs are
a Gymnasium env stepped by SB3's own ``DummyVecEnv`` + ``Monitor`` (CartPole-v1, with the Gaussian
code's ranges given for SARSA) and one of the paper's tasks, which SARSA steps with its array
VecEnv (puddle world).
"""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import (
    CallbackList,
    CheckpointCallback,
    EvalCallback,
    EveryNTimesteps,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnNoModelImprovement,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta import SARSA, KWTAPolicy

MODEL_LIST = [SARSA, DQN]
ENVS = ["CartPole-v1", "sb3_kwta/PuddleWorld-v0"]
#: CartPole's velocities are unbounded: the Gaussian code needs its ranges.
CARTPOLE_RANGE = dict(low=[-2.4, -3.0, -0.21, -3.5], high=[2.4, 3.0, 0.21, 3.5])


def small_model(model_class, env_id: str, **kwargs):
    """A fast model of either algorithm on the env ``env_id``."""
    if model_class is DQN:
        return DQN(
            "MlpPolicy",
            env_id,
            seed=0,
            learning_starts=50,
            buffer_size=1000,
            policy_kwargs=dict(net_arch=[16]),
            **kwargs,
        )
    net = dict(net="kwta", n_hidden=20, k=2, n_bins=4)
    if env_id == "CartPole-v1":
        net.update(CARTPOLE_RANGE)
    return SARSA("KWTAPolicy", env_id, seed=0, policy_kwargs=net, **kwargs)


# --- SB3's tests/test_callbacks.py ---------------------------------------------------------


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("env_id", ENVS)
def test_sb3_standard_callbacks(tmp_path, model_class, env_id):
    model = small_model(model_class, env_id)
    checkpoint = CheckpointCallback(save_freq=100, save_path=tmp_path)
    stop_on_reward = StopTrainingOnRewardThreshold(reward_threshold=1e9)  # never reached
    no_improvement = StopTrainingOnNoModelImprovement(max_no_improvement_evals=100, min_evals=1)
    evaluation = EvalCallback(
        gym.make(env_id),
        callback_on_new_best=stop_on_reward,
        callback_after_eval=no_improvement,
        best_model_save_path=tmp_path,
        log_path=tmp_path,
        eval_freq=100,
        n_eval_episodes=2,
        warn=False,
    )
    on_event = CheckpointCallback(save_freq=1, save_path=tmp_path, name_prefix="event")
    every = EveryNTimesteps(n_steps=200, callback=on_event)
    max_episodes = StopTrainingOnMaxEpisodes(max_episodes=10**6)
    callback = CallbackList([checkpoint, evaluation, every, max_episodes])
    model.learn(500, callback=callback)

    # the locals reach every child, and the callbacks' counters are the model's
    assert model.env.observation_space.contains(callback.locals["new_obs"][0])
    assert checkpoint.locals["new_obs"] is callback.locals["new_obs"]
    assert on_event.locals["new_obs"] is callback.locals["new_obs"]
    assert every.num_timesteps == every.n_calls == model.num_timesteps == 500
    # what the callbacks wrote: checkpoints every 100 steps, one per event, the evaluations
    for steps in range(100, 501, 100):
        assert (tmp_path / f"rl_model_{steps}_steps.zip").is_file()
    assert (tmp_path / "event_400_steps.zip").is_file()
    log = np.load(tmp_path / "evaluations.npz")
    assert list(log["timesteps"]) == [100, 200, 300, 400, 500] and log["results"].shape == (5, 2)
    best = model_class.load(tmp_path / "best_model.zip")
    obs = gym.make(env_id).observation_space.sample()
    assert gym.make(env_id).action_space.contains(int(best.predict(obs, deterministic=True)[0]))
    reloaded = model_class.load(tmp_path / "rl_model_500_steps.zip")
    assert reloaded.predict(obs, deterministic=True)[0] == model.predict(obs, deterministic=True)[0]

    # SB3's other ways of passing callbacks
    model.learn(200, callback=None)
    model.learn(200, callback=[checkpoint, evaluation], progress_bar=True)
    model.learn(200, callback=lambda _locals, _globals: True)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("env_id", ENVS)
def test_stop_training_on_max_episodes_stops_at_that_episode(model_class, env_id):
    stop = StopTrainingOnMaxEpisodes(max_episodes=3)
    model = small_model(model_class, env_id)
    model.learn(10**6, callback=stop)
    assert stop.n_episodes == 3
    assert stop.locals["dones"][0]  # it stopped at the step that ended the third episode
    assert model.num_timesteps < 10**6


def test_stop_training_on_max_episodes_counts_the_episodes_of_every_env():
    """SB3's test with n_envs = 2: the callback stops when each env has ended ``max_episodes``
    (40-step episodes of a random policy on puddle world)."""
    stop = StopTrainingOnMaxEpisodes(max_episodes=1)
    env = make_vec_env("sb3_kwta/PuddleWorld-v0", n_envs=2, seed=0, env_kwargs=dict(max_steps=40))
    model = SARSA(
        "KWTAPolicy",
        env,
        seed=0,
        exploration_initial_eps=1.0,
        exploration_final_eps=1.0,
        policy_kwargs=dict(net="linear", n_bins=4),
    )
    model.learn(10**6, callback=stop)
    assert stop.n_episodes // 2 == 1
    assert model.num_timesteps // 2 <= 40


# --- SB3's tests/test_save_load.py ---------------------------------------------------------


def parameters_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("env_id", ENVS)
def test_save_load_keeps_the_parameters_and_the_predictions(tmp_path, model_class, env_id):
    model = small_model(model_class, env_id)
    model.learn(300)
    space = gym.make(env_id).observation_space
    space.seed(0)
    observations = np.stack([space.sample() for _ in range(20)])
    actions = model.predict(observations, deterministic=True)[0]

    # set_parameters with modified values, get_parameters returns them. get_parameters gives the
    # model's own tensors (SB3's state_dict), which set_parameters overwrites in place: keep a copy
    params = model.get_parameters()
    params["policy"] = {k: v.clone() for k, v in params["policy"].items()}
    assert "policy" in params and "policy.optimizer" in params
    modified = {k: v + 0.01 if v.is_floating_point() else v for k, v in params["policy"].items()}
    model.set_parameters({"policy": modified}, exact_match=False)
    assert parameters_equal(model.get_parameters()["policy"], modified)
    with pytest.raises(RuntimeError, match="Missing key"):  # as SB3: torch's strict load refuses a partial dict
        model.set_parameters({"policy": {}}, exact_match=True)
    model.set_parameters({"policy": params["policy"]}, exact_match=False)
    np.testing.assert_array_equal(model.predict(observations, deterministic=True)[0], actions)

    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip")
    assert parameters_equal(loaded.get_parameters()["policy"], model.get_parameters()["policy"])
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], actions)
    # the parameters from one saved file set into another model of the same kind
    other = small_model(model_class, env_id)
    other.set_parameters(str(tmp_path / "model.zip"))
    np.testing.assert_array_equal(other.predict(observations, deterministic=True)[0], actions)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_to_and_load_from_a_file_object(model_class):
    model = small_model(model_class, "sb3_kwta/PuddleWorld-v0")
    model.learn(100)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = model_class.load(buffer)
    assert parameters_equal(loaded.get_parameters()["policy"], model.get_parameters()["policy"])


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_exclude_and_include_saved_params(tmp_path, model_class):
    model = small_model(model_class, "sb3_kwta/PuddleWorld-v0", gamma=0.9)
    model.save(tmp_path / "model.zip", exclude=["gamma"])
    assert model_class.load(tmp_path / "model.zip").gamma == 0.99  # the default, not the excluded 0.9
    model.save(tmp_path / "model.zip", exclude=["gamma"], include=["gamma"])
    assert model_class.load(tmp_path / "model.zip").gamma == 0.9


def test_kwta_policy_saves_and_loads_on_its_own(tmp_path):
    """SB3's ``policy.save`` / ``Policy.load`` (its test_save_load_policy): the network without the algorithm."""
    model = small_model(SARSA, "sb3_kwta/PuddleWorld-v0")
    model.learn(200)
    model.policy.save(tmp_path / "policy.pkl")
    policy = KWTAPolicy.load(tmp_path / "policy.pkl")
    assert (policy.net, policy.n_hidden, policy.k) == ("kwta", 20, 2)
    observations = np.random.default_rng(0).uniform(0, 1, (30, 2)).astype(np.float32)
    np.testing.assert_array_equal(
        policy.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )


# --- SB3's tests/test_predict.py -----------------------------------------------------------


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("env_id", ENVS)
def test_predict_detects_single_and_batched_observations(model_class, env_id):
    model = small_model(model_class, env_id)
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    action, state = model.predict(obs)
    assert state is None
    assert action.shape == env.action_space.shape and env.action_space.contains(int(action))

    vec_env = DummyVecEnv([lambda: gym.make(env_id), lambda: gym.make(env_id)])
    vec_obs = vec_env.reset()
    actions, _ = model.predict(vec_obs)
    assert actions.shape == (2,)
    # deterministic predictions repeat, and ignore SB3's recurrent arguments
    first = model.predict(vec_obs, deterministic=True)[0]
    again = model.predict(vec_obs, state=None, episode_start=np.ones(2, dtype=bool), deterministic=True)[0]
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_predict_refuses_an_observation_of_the_wrong_shape(model_class):
    model = small_model(model_class, "sb3_kwta/PuddleWorld-v0")
    with pytest.raises(ValueError, match="observation"):
        model.predict(np.zeros(3, dtype=np.float32))
