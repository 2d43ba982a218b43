"""SB3 conventions that an SB3 user relies on, checked with SARSA next to SB3's DQN.

Written the way Stable-Baselines3's own tests are (``tests/test_callbacks.py``,
``test_logger.py``, ``test_train_eval_mode.py``, ``test_save_load.py``, ``test_spaces.py``):
one ``model_class`` parameter over the algorithms, the same assertion for each. Where a
convention is SARSA's own reading of SB3's contract (what a "rollout" is for a one-step online
method), the test says so.
"""

from __future__ import annotations

import ast
import copy
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from _chain import ChainEnv
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

import sb3_kwta
from sb3_kwta import SARSA, KWTAPolicy, SpaceError

MODEL_LIST = [SARSA, DQN]
TASKS = ["sb3_kwta/PuddleWorld-v0", "sb3_kwta/MountainCar-v0", "sb3_kwta/Acrobot-v0"]
PACKAGE = Path(sb3_kwta.__file__).resolve().parent


def small_model(model_class, env, **kwargs):
    """A fast model of either algorithm; DQN updates from the first step on."""
    if model_class is DQN:
        kwargs = dict(learning_starts=0, buffer_size=500, train_freq=1, policy_kwargs=dict(net_arch=[8]), **kwargs)
    else:
        kwargs = dict(policy_kwargs=dict(net="regular", n_hidden=8, n_bins=4), **kwargs)
    return model_class("MlpPolicy", env, seed=0, **kwargs)


# --- 1. the array VecEnv of a used env -----------------------------------------------------


def used_env(env_id: str, render_mode: str | None = "rgb_array") -> gym.Env:
    env = gym.make(env_id, render_mode=render_mode)
    env.reset(seed=0)
    for action in (0, 1, 2):
        env.step(action % env.action_space.n)
    return env


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("how", ["constructor", "set_env", "load"])
def test_vec_env_keeps_the_envs_render_mode(tmp_path, model_class, how):
    env = used_env("sb3_kwta/PuddleWorld-v0")
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*render_mode.*")
        if how == "constructor":
            model = small_model(model_class, env)
        elif how == "set_env":
            model = small_model(model_class, "sb3_kwta/PuddleWorld-v0")
            model.set_env(env)
        else:
            small_model(model_class, "sb3_kwta/PuddleWorld-v0").save(tmp_path / "model")
            model = model_class.load(tmp_path / "model", env=env)
    vec_env = model.get_env()
    assert vec_env.render_mode == "rgb_array"
    frame = vec_env.render()
    assert isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] == 3


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("env_id", TASKS)
def test_load_without_reset_continues_the_env_from_its_state_or_refuses(tmp_path, model_class, env_id):
    small_model(model_class, env_id).save(tmp_path / "model")
    env = used_env(env_id, render_mode=None)
    twin = copy.deepcopy(env)  # what the env does next, stepped on its own
    model = model_class.load(tmp_path / "model", env=env, force_reset=False)
    if model_class is DQN:  # SB3's stack refuses: its Monitor has seen no reset
        with pytest.raises(RuntimeError, match="needs reset"):
            model.get_env().step(np.array([1]))
        return
    for action in (1, 0, 1):
        expected, reward, terminated, truncated, _ = twin.step(action)
        obs, rewards, dones, _ = model.get_env().step(np.array([action]))
        np.testing.assert_array_equal(obs[0], expected)
        assert rewards[0] == reward and dones[0] == (terminated or truncated)


class FirstStep(BaseCallback):
    """Keeps the first step's s, a and s' as learn() hands them to the callbacks."""

    def _on_step(self) -> bool:
        if self.n_calls == 1:
            self.first = (self.locals["obs"].copy(), self.locals["actions"].copy(), self.locals["new_obs"].copy())
        return True


@pytest.mark.parametrize("env_id", TASKS)
def test_a_model_loaded_without_reset_learns_on_from_the_envs_state(tmp_path, env_id):
    trained = small_model(SARSA, env_id)
    trained.learn(50)  # its saved _last_obs is a state of its own env, not of the one given at load
    trained.save(tmp_path / "model")
    env = gym.make(env_id)
    env.reset(seed=3)
    for action in (0, 1, 2):
        current = env.step(action % env.action_space.n)[0]  # the observation the env is at
    twin = copy.deepcopy(env)
    model = SARSA.load(tmp_path / "model", env=env, force_reset=False)
    first = FirstStep()
    model.learn(1, callback=first, reset_num_timesteps=False)
    obs, actions, new_obs = first.first
    np.testing.assert_array_equal(obs[0], current)  # the update's s is the env's state, not the saved one
    np.testing.assert_array_equal(new_obs[0], twin.step(int(actions[0]))[0])


def test_set_env_without_reset_of_a_wrapped_or_the_same_env_keeps_the_saved_state():
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_kwta.envs.vec_env import make_vec_env

    model = small_model(SARSA, make_vec_env("sb3_kwta/MountainCar-v0", 2, seed=0))
    model.learn(30)
    obs, actions = model._last_obs.copy(), model._last_actions.copy()
    model.set_env(model.get_env(), force_reset=False)  # its own env again: nothing changes, as in SB3
    np.testing.assert_array_equal(model._last_obs, obs)
    np.testing.assert_array_equal(model._last_actions, actions)
    normalized = VecNormalize(make_vec_env("sb3_kwta/MountainCar-v0", 2, seed=1))
    normalized.reset()
    model.set_env(normalized, force_reset=False)  # a wrapper: SB3's rule, the saved observation stays
    np.testing.assert_array_equal(model._last_obs, obs)


@pytest.mark.parametrize("how", ["load", "set_env"])
def test_a_fresh_env_given_without_reset_is_reset_before_learning(tmp_path, how):
    trained = small_model(SARSA, "sb3_kwta/PuddleWorld-v0")
    trained.learn(50)
    trained.save(tmp_path / "model")
    fresh = gym.make("sb3_kwta/PuddleWorld-v0")  # never reset: it has no state to continue from
    if how == "load":
        model = SARSA.load(tmp_path / "model", env=fresh, force_reset=False)
    else:
        model = SARSA.load(tmp_path / "model")
        model.set_env(fresh, force_reset=False)
    assert model._last_obs is None  # learn() resets it, as after force_reset=True
    first = FirstStep()
    model.learn(1, callback=first, reset_num_timesteps=False)
    assert model.observation_space.contains(first.first[0][0])


# --- 2. rollout hooks ----------------------------------------------------------------------


class RecordEvents(BaseCallback):
    """Records on_rollout_start ("start"), on_step ("step" or, when an episode ended, "done")
    and on_rollout_end ("end"); stops after ``stop_after`` steps if given."""

    def __init__(self, stop_after: int | None = None) -> None:
        super().__init__()
        self.events: list[str] = []
        self.stop_after = stop_after

    def _on_rollout_start(self) -> None:
        self.events.append("start")

    def _on_step(self) -> bool:
        self.events.append("done" if self.locals["dones"].any() else "step")
        return self.stop_after is None or self.n_calls < self.stop_after

    def _on_rollout_end(self) -> None:
        self.events.append("end")


def hooks_only(events: list[str]) -> list[str]:
    return [e for e in events if e in ("start", "end")]


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_rollout_hooks_open_and_close_every_rollout(model_class):
    callback = RecordEvents()
    small_model(model_class, ChainEnv(n=4, max_steps=6)).learn(40, callback=callback)
    events = callback.events
    assert events[0] == "start" and events[-1] == "end"
    hooks = hooks_only(events)
    assert hooks == ["start", "end"] * (len(hooks) // 2) and len(hooks) >= 4
    # every rollout holds at least one step
    for i, event in enumerate(events[:-1]):
        if event == "start":
            assert events[i + 1] in ("step", "done")


def test_sarsa_rollout_is_the_stretch_of_steps_up_to_an_episode_end():
    callback = RecordEvents()
    SARSA("MlpPolicy", ChainEnv(n=4, max_steps=6), seed=0).learn(40, callback=callback)
    events = callback.events
    for i, event in enumerate(events):
        if event == "done" and i + 1 < len(events):
            assert events[i + 1] == "end"
        if event == "end" and i + 1 < len(events):
            assert events[i - 1] == "done" and events[i + 1] == "start"
    # the last rollout may end with learn() mid-episode: it is closed all the same
    assert events[-1] == "end"


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_a_callback_that_stops_training_gets_no_rollout_end(model_class):
    callback = RecordEvents(stop_after=3)
    small_model(model_class, ChainEnv(n=6, max_steps=50)).learn(100, callback=callback)
    events = callback.events
    assert events.count("step") == 3 and events[-1] == "step"
    assert events.count("start") == events.count("end") + 1


class EpisodeEvents(BaseCallback):
    """Records the rollout hooks and episode ends with the step count; episode-level, so the
    compiled engine may run with it (``SARSA(engine=...)``)."""

    episode_level = True

    def __init__(self) -> None:
        super().__init__()
        self.events: list[tuple[str, int]] = []

    def _on_rollout_start(self) -> None:
        self.events.append(("start", self.model.num_timesteps))

    def _on_step(self) -> bool:
        if self.locals["dones"].any():
            self.events.append(("done", self.model.num_timesteps))
        return True

    def _on_rollout_end(self) -> None:
        self.events.append(("end", self.model.num_timesteps))


def test_both_engines_call_the_rollout_hooks_at_the_same_steps_and_leave_the_train_values():
    events = {}
    for engine in ("python", "compiled"):
        model = SARSA("MlpPolicy", "sb3_kwta/PuddleWorld-v0", engine=engine, seed=0,
                      policy_kwargs=dict(n_hidden=20, n_bins=5))  # fmt: skip
        callback = EpisodeEvents()
        model.learn(500, callback=callback)
        assert model.engine_used == engine
        assert model.logger.name_to_value["train/n_updates"] == model._n_updates == 500
        events[engine] = callback.events
    assert events["python"] == events["compiled"]
    assert [e for e, _ in events["python"]].count("end") >= 3


# --- 3. logger values --------------------------------------------------------------------


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("log_interval", [None, 1])
def test_train_values_stay_in_the_logger_after_learn(model_class, log_interval):
    model = small_model(model_class, ChainEnv(n=4, max_steps=6), learning_rate=0.01)
    model.learn(30, log_interval=log_interval)
    values = model.logger.name_to_value
    assert "train/n_updates" in values and "train/learning_rate" in values
    assert values["train/n_updates"] == model._n_updates > 0
    assert values["train/learning_rate"] == pytest.approx(0.01)


def test_sarsa_records_its_td_error_where_an_episode_produces_it():
    model = SARSA("MlpPolicy", ChainEnv(n=4, max_steps=6), seed=0)

    class ReadTDError(BaseCallback):
        seen: list[float] = []

        def _on_step(self) -> bool:
            if self.locals["dones"].any():
                self.seen.append(self.model.logger.name_to_value["train/td_error"])
            return True

    model.learn(30, callback=ReadTDError(), log_interval=None)
    assert ReadTDError.seen and ReadTDError.seen[-1] == pytest.approx(np.mean(model.ep_td_error_buffer))
    assert model.logger.name_to_value["train/td_error"] == pytest.approx(np.mean(model.ep_td_error_buffer))


# --- 4. training mode --------------------------------------------------------------------


class DropoutKWTAPolicy(KWTAPolicy):
    """KWTAPolicy with dropout on its features: training and evaluation mode differ."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.q_net.features_extractor = th.nn.Sequential(self.q_net.features_extractor, th.nn.Dropout(0.5))


def dropout_model(model_class):
    env = ChainEnv(n=4, max_steps=6)
    if model_class is DQN:
        policy_kwargs = dict(net_arch=[8], features_extractor_class=DropoutFeatures)
        return DQN(
            "MlpPolicy", env, learning_starts=0, buffer_size=500, train_freq=1, seed=0, policy_kwargs=policy_kwargs
        )
    return SARSA(DropoutKWTAPolicy, env, gradient="autograd", seed=0, policy_kwargs=dict(net="regular", n_hidden=8))


class DropoutFeatures(BaseFeaturesExtractor):
    """Flatten + dropout, as SB3's FlattenBatchNormDropoutExtractor of test_train_eval_mode.py."""

    def __init__(self, observation_space: gym.Space) -> None:
        super().__init__(observation_space, int(np.prod(observation_space.shape)))
        self.dropout = th.nn.Dropout(0.5)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.dropout(th.flatten(observations, start_dim=1))


def learned_weights(model) -> list[np.ndarray]:
    model.learn(40)
    return [p.detach().numpy().copy() for p in model.policy.q_net.parameters()]


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_learning_does_not_depend_on_whether_predict_ran_first(model_class):
    plain = learned_weights(dropout_model(model_class))
    model = dropout_model(model_class)
    model.predict(np.zeros(1, dtype=np.float32), deterministic=True)  # leaves evaluation mode
    assert not model.policy.training
    after_predict = learned_weights(model)
    for a, b in zip(plain, after_predict):
        np.testing.assert_array_equal(a, b)


def test_sarsa_learns_in_training_mode_and_predicts_in_evaluation_mode():
    model = dropout_model(SARSA)
    modes = []

    class RecordMode(BaseCallback):
        def _on_step(self) -> bool:
            modes.append(self.model.policy.training)
            return True

    model.predict(np.zeros(1, dtype=np.float32), deterministic=True)
    model.learn(10, callback=RecordMode())
    assert modes and all(modes)
    model.predict(np.zeros(1, dtype=np.float32), deterministic=True)
    assert not model.policy.training


# --- 5. policy names, action spaces, imports ----------------------------------------------


@pytest.mark.parametrize("policy", ["CnnPolicy", "MultiInputPolicy"])
def test_sb3_policy_names_sarsa_lacks_say_why(policy):
    with pytest.raises(ValueError, match=rf"SARSA has no policy '{policy}'.*1-D Box observation space"):
        SARSA(policy, "sb3_kwta/PuddleWorld-v0")


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_continuous_actions_raise_an_assertion_error_as_in_sb3(model_class):
    with pytest.raises(AssertionError):
        model_class("MlpPolicy", "Pendulum-v1")


def test_continuous_actions_error_is_also_a_value_error_that_says_what_is_needed():
    with pytest.raises(ValueError, match="Discrete action space") as error:
        SARSA("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(low=[-1, -1, -8], high=[1, 1, 8]))
    assert isinstance(error.value, SpaceError)


def imported_modules(path: Path) -> set[str]:
    """Every module that ``path`` imports, at top level or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def test_sarsa_and_checkpoint_import_no_circle():
    assert "sb3_kwta.checkpoint" not in imported_modules(PACKAGE / "sarsa.py")
    # model_file imports only the package's errors, which import nothing of it
    assert {m for m in imported_modules(PACKAGE / "model_file.py") if m.startswith("sb3_kwta")} == {"sb3_kwta.errors"}
    assert not {m for m in imported_modules(PACKAGE / "errors.py") if m.startswith("sb3_kwta")}
    # a fresh interpreter that starts with checkpoint imports it and sarsa without a partial module
    result = subprocess.run([sys.executable, "-c", "import sb3_kwta.checkpoint"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


# --- TensorBoard (SB3's test_tensorboard.py) -----------------------------------------------


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_tensorboard_runs_are_numbered_and_hold_the_logged_scalars(tmp_path, model_class):
    pytest.importorskip("tensorboard")  # as SB3's test_tensorboard.py: only with the `tensorboard` extra
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    name = model_class.__name__
    model = small_model(model_class, ChainEnv(n=4, max_steps=6), tensorboard_log=str(tmp_path))
    model.learn(60, log_interval=1)
    model.learn(60, log_interval=1, reset_num_timesteps=False)
    assert (tmp_path / f"{name}_1").is_dir() and not (tmp_path / f"{name}_2").is_dir()
    model.learn(60, tb_log_name="again")
    model.learn(60, tb_log_name="again")
    assert (tmp_path / "again_1").is_dir() and (tmp_path / "again_2").is_dir()

    events = EventAccumulator(str(tmp_path / f"{name}_1"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "rollout/exploration_rate", "train/learning_rate", "time/fps"} <= tags


def test_tensorboard_comes_with_an_extra_of_sb3s_requirement():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    extras = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["tensorboard"] == ["tensorboard>=2.9.1"]  # the requirement of stable-baselines3[extra]
    assert "tensorboard>=2.9.1" in extras["dev"]  # so the TensorBoard tests run in CI, not skip
    assert "seaborn" in extras["zoo"]  # rl_zoo3's plot scripts import it


@pytest.mark.parametrize(
    ("env_id", "policy_kwargs"),
    [
        ("sb3_kwta/PuddleWorld-v0", dict(net="kwta")),
        ("CartPole-v1", dict(net="regular")),
        ("MountainCar-v0", dict(net="linear", code="tile")),
        ("Taxi-v4", {}),
    ],
)
def test_predict_gives_the_torch_modules_greedy_actions(env_id, policy_kwargs):
    """SARSA.predict takes the compiled forward pass; the actions are the torch module's arg max."""
    model = SARSA("KWTAPolicy", env_id, seed=0, policy_kwargs=policy_kwargs)
    model.learn(2000)
    model.observation_space.seed(1)
    obs = np.stack([model.observation_space.sample() for _ in range(500)])
    actions, _ = model.predict(obs, deterministic=True)
    torch_actions, _ = model.policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, torch_actions)
    single, _ = model.predict(obs[0], deterministic=True)
    assert single.shape == () and single == torch_actions[0]
