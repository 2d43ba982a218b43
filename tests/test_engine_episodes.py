"""A compiled stretch goes on through the episode ends that no callback acts on: it resets the
envs and draws the first actions itself, and learn() books those episodes afterwards, so that
everything a user can see (weights, draws, episodes, Monitor's records, logs) is the Python loop's."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    ConvertCallback,
    EvalCallback,
    ProgressBarCallback,
    StopTrainingOnMaxEpisodes,
)
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_kwta.engine as engine_module
from sb3_kwta import SARSA
from sb3_kwta.engine_callbacks import acts_on_episode_ends
from sb3_kwta.envs.array_vec_env import reset_env
from sb3_kwta.envs.vec_env import as_array_vec_env, make_vec_env

#: (env id, env kwargs, net, n_envs, carry_forward, trace_lambda): every task whose resets compile
#: (Acrobot-v1's do not: its own test below), every kind of step the engine keeps a pass for,
#: several envs ending episodes on the same step
CASES = [
    ("sb3_kwta/PuddleWorld-v0", {}, "linear", 1, False, 0.0),
    ("sb3_kwta/PuddleWorld-v0", {}, "regular", 3, False, 0.0),
    ("sb3_kwta/PuddleWorld-v0", {}, "kwta", 1, False, 0.0),
    ("sb3_kwta/PuddleWorld-v0", {}, "kwta", 2, True, 0.0),
    ("sb3_kwta/PuddleWorld-v0", {}, "linear", 3, False, 0.9),
    ("sb3_kwta/PuddleWorld-v0", {}, "kwta", 1, False, 0.9),
    ("sb3_kwta/MountainCar-v0", dict(max_steps=150), "kwta", 2, False, 0.0),
    ("sb3_kwta/MountainCar-v0", dict(max_steps=150, start="grid"), "linear", 1, True, 0.0),
    ("sb3_kwta/MountainCar-v0", dict(max_steps=150, start="gymnasium"), "regular", 1, False, 0.0),
    ("sb3_kwta/Acrobot-v0", dict(max_steps=100), "regular", 1, False, 0.0),
    ("sb3_kwta/Acrobot-v0", dict(max_steps=100, start="gymnasium"), "kwta", 2, False, 0.0),
    ("CartPole-v1", {}, "kwta", 3, False, 0.0),
    ("CartPole-v1", {}, "linear", 1, False, 0.9),
    ("MountainCar-v0", {}, "regular", 1, True, 0.0),
    ("CartPole-v1", {}, "regular", 16, True, 0.0),
]


class Dumps(KVWriter):
    """The values of every log dump, without the wall-clock ones."""

    def __init__(self):
        self.dumps = []

    def write(self, key_values, key_excluded, step=0):
        kept = {key: value for key, value in key_values.items() if not key.startswith("time/fps")}
        kept.pop("time/time_elapsed", None)
        self.dumps.append((step, kept))


def count_stretches(monkeypatch) -> list[int]:
    calls = [0]
    run = engine_module.CompiledEngine.run

    def counting(self, *args, **kwargs):
        calls[0] += 1
        return run(self, *args, **kwargs)

    monkeypatch.setattr(engine_module.CompiledEngine, "run", counting)
    return calls


def trained(engine, env_id, env_kwargs, net, n_envs, carry_forward, trace_lambda, n_steps=3000):
    model = SARSA(
        "KWTAPolicy",
        make_vec_env(env_id, n_envs, seed=11, env_kwargs=env_kwargs),
        learning_rate=0.005,
        seed=5,
        engine=engine,
        carry_forward=carry_forward,
        trace_lambda=trace_lambda,
        exploration_initial_eps=0.2,
        exploration_final_eps=0.02,
        policy_kwargs=dict(net=net, n_hidden=60, n_bins=10),
    )
    dumps = Dumps()
    model.set_logger(Logger(folder=None, output_formats=[dumps]))
    model.learn(n_steps, log_interval=3)
    return model, dumps.dumps


def same_state(got: SARSA, want: SARSA) -> None:
    for a, b in zip(got.policy.state_dict().values(), want.policy.state_dict().values()):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    assert got._rng.bit_generator.state == want._rng.bit_generator.state  # the agent's draws
    # the envs' own draws: every reset drew its start from the env's generator
    assert [e.np_random.bit_generator.state for e in got.env.envs] == [
        e.np_random.bit_generator.state for e in want.env.envs
    ]
    np.testing.assert_array_equal(got._last_obs, want._last_obs)
    np.testing.assert_array_equal(got._last_actions, want._last_actions)
    assert got.num_timesteps == want.num_timesteps and got._n_updates == want._n_updates
    assert got.exploration_rate == want.exploration_rate and got._episode_num == want._episode_num
    assert [(e["r"], e["l"]) for e in got.ep_info_buffer] == [(e["r"], e["l"]) for e in want.ep_info_buffer]
    assert list(got.ep_success_buffer) == list(want.ep_success_buffer)
    assert list(got.ep_td_error_buffer) == list(want.ep_td_error_buffer)


@pytest.mark.parametrize(("env_id", "env_kwargs", "net", "n_envs", "carry_forward", "trace_lambda"), CASES)
def test_a_stretch_goes_on_through_episode_ends_with_the_python_loops_run(
    monkeypatch, env_id, env_kwargs, net, n_envs, carry_forward, trace_lambda
):
    case = (env_id, env_kwargs, net, n_envs, carry_forward, trace_lambda)
    python, python_dumps = trained("python", *case)
    stretches = count_stretches(monkeypatch)
    compiled, compiled_dumps = trained("compiled", *case)
    assert compiled.engine_used == "compiled"
    same_state(compiled, python)
    # the logs are written at the same episodes (every 3rd), with the same values
    assert compiled_dumps == python_dumps and len(python_dumps) >= 2
    # and the stretches went on through the episodes between two logs
    assert compiled._episode_num >= 6 and stretches[0] < compiled._episode_num


def test_without_logs_one_stretch_runs_through_every_episode(monkeypatch):
    stretches = count_stretches(monkeypatch)
    runs = []
    for engine in ("python", "compiled"):
        model = SARSA("KWTAPolicy", make_vec_env("sb3_kwta/PuddleWorld-v0", 2, seed=3), seed=1, engine=engine)
        model.learn(4000, log_interval=None)
        runs.append(model)
    same_state(runs[1], runs[0])
    assert runs[1]._episode_num > 20 and stretches[0] == 1


def test_monitor_records_the_episodes_a_stretch_went_through(tmp_path):
    monitors = {}
    for engine in ("python", "compiled"):
        monitor = Monitor(gym.make("CartPole-v1"), filename=str(tmp_path / engine))
        env = DummyVecEnv([lambda monitor=monitor: monitor]) if engine == "python" else as_array_vec_env(monitor)
        model = SARSA("KWTAPolicy", env, seed=2, engine=engine, policy_kwargs=dict(n_hidden=40, n_bins=5))
        model.learn(2000)
        monitors[engine] = monitor
    got, want = monitors["compiled"], monitors["python"]
    assert got.get_episode_rewards() == want.get_episode_rewards() and len(want.get_episode_rewards()) > 20
    assert got.get_episode_lengths() == want.get_episode_lengths()
    got.close()
    rows = (tmp_path / "compiled.monitor.csv").read_text().splitlines()
    assert len(rows) == 2 + len(want.get_episode_rewards())


class EpisodeCounter(BaseCallback):
    """A callback that acts at episode ends: the stretches must return at each one."""

    episode_level = True

    def __init__(self):
        super().__init__()
        self.ends = 0

    def _on_step(self) -> bool:
        self.ends += int(self.locals["dones"].sum())
        return True


def test_a_callback_that_acts_on_episode_ends_sees_every_one(monkeypatch):
    stretches = count_stretches(monkeypatch)
    model = SARSA("KWTAPolicy", make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=3), seed=1)
    counter = EpisodeCounter()
    model.learn(2000, callback=counter)
    assert counter.ends == model._episode_num > 10 and stretches[0] >= model._episode_num


def test_which_callbacks_let_a_stretch_go_on_through_episode_ends(tmp_path):
    venv = make_vec_env("CartPole-v1", 1, seed=0)
    evaluation = EvalCallback(venv, eval_freq=100)
    passive = [
        ConvertCallback(None),  # learn(callback=None)
        ProgressBarCallback(),
        evaluation,
        CheckpointCallback(100, str(tmp_path)),
        CallbackList([evaluation, ProgressBarCallback()]),
    ]
    assert not any(acts_on_episode_ends(cb) for cb in passive)
    acting = [
        EpisodeCounter(),
        StopTrainingOnMaxEpisodes(5),
        ConvertCallback(lambda local_vars, global_vars: True),
        CallbackList([evaluation, EpisodeCounter()]),
    ]
    assert all(acts_on_episode_ends(cb) for cb in acting)


def test_an_env_that_renders_keeps_its_resets_in_python(monkeypatch):
    stretches = count_stretches(monkeypatch)
    venv = make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=3, env_kwargs=dict(render_mode="rgb_array"))
    assert not venv.resets_compiled()
    model = SARSA("KWTAPolicy", venv, seed=1)
    model.learn(1500, log_interval=None)
    assert model.engine_used == "compiled" and stretches[0] >= model._episode_num > 5


@pytest.mark.parametrize(
    ("env_id", "env_kwargs"),
    [
        ("sb3_kwta/PuddleWorld-v0", {}),
        ("sb3_kwta/MountainCar-v0", {}),
        ("sb3_kwta/MountainCar-v0", dict(start="grid", min_position=-1.5, max_position=0.6, n_bins=7)),
        ("sb3_kwta/MountainCar-v0", dict(start="gymnasium")),
        ("sb3_kwta/Acrobot-v0", {}),
        ("sb3_kwta/Acrobot-v0", dict(start="gymnasium")),
        ("CartPole-v1", {}),
        ("MountainCar-v0", {}),
    ],
)
def test_the_compiled_reset_draws_the_start_the_envs_reset_draws(env_id, env_kwargs):
    """reset_env against each env's own reset(), 1000 episodes from the same generator state."""
    venv = make_vec_env(env_id, 1, seed=7, env_kwargs=env_kwargs)
    venv.reset()
    twin = make_vec_env(env_id, 1, seed=7, env_kwargs=env_kwargs)
    twin.reset()
    env, reference = venv.envs[0], twin.envs[0]
    task, state, cell, params, table = venv.engine_arrays()
    starts, rngs = venv.engine_resets()
    obs = np.zeros(venv.observation_space.shape, dtype=np.float32)
    for _ in range(1000):
        reset_env(task, 0, state, cell, params, table, starts, rngs[0], obs)
        want, _ = reference.reset()
        np.testing.assert_array_equal(obs, want)
        twin._load(0)
        np.testing.assert_array_equal(state, twin.state)
        np.testing.assert_array_equal(cell, twin.cell)
    assert env.np_random.bit_generator.state == reference.np_random.bit_generator.state


def test_gymnasiums_acrobot_resets_in_python(monkeypatch):
    """Its first observation is numpy's float32 cos/sin of a float32 state: not compiled."""
    venv = make_vec_env("Acrobot-v1", 1, seed=2, env_kwargs=dict(max_episode_steps=5))
    assert not venv.resets_compiled()
    stretches = count_stretches(monkeypatch)
    runs = []
    for engine in ("python", "compiled"):
        env = make_vec_env("Acrobot-v1", 1, seed=5, env_kwargs=dict(max_episode_steps=5))
        model = SARSA("KWTAPolicy", env, seed=5, engine=engine, policy_kwargs=dict(net="regular", n_hidden=40))
        model.learn(3000, log_interval=None)
        runs.append(model)
    same_state(runs[1], runs[0])  # 600 episodes: the compiled reset's observation was off in 2 of them
    assert stretches[0] >= runs[1]._episode_num == 600


def test_the_kernel_has_one_signature_for_any_number_of_envs():
    import numba

    from sb3_kwta.engine import CompiledEngine

    signatures = set()
    for n_envs in (1, 3, 16, 17):
        model = SARSA("KWTAPolicy", make_vec_env("sb3_kwta/PuddleWorld-v0", n_envs, seed=0), seed=0)
        model._last_obs, model._last_actions = model.env.reset(), np.zeros(n_envs, dtype=np.int64)
        args = CompiledEngine(model, model.policy.closed_form_net())._call_arguments(model, 100, None)
        signatures.add(tuple(numba.typeof(arg) for arg in args))
    assert len(signatures) == 1


def test_monitor_times_the_episodes_a_stretch_went_through_by_their_step(tmp_path):
    monitor = Monitor(gym.make("CartPole-v1"), filename=str(tmp_path / "run"))
    model = SARSA("KWTAPolicy", as_array_vec_env(monitor), seed=2, policy_kwargs=dict(n_hidden=40, n_bins=5))
    model.learn(1000, log_interval=None)
    times = monitor.get_episode_times()
    assert len(times) > 20 and times == sorted(times) and len(set(times)) > len(times) // 2


def test_a_divergence_after_passed_episodes_leaves_the_model_as_the_python_loop_does():
    from sb3_kwta import DivergenceError

    models = []
    for engine in ("python", "compiled"):
        model = SARSA(
            "KWTAPolicy",
            make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=3),
            seed=1,
            engine=engine,
            learning_rate=2.0,
            policy_kwargs=dict(net="regular", n_hidden=40, n_bins=10),
        )
        with pytest.raises(DivergenceError):
            model.learn(100_000, log_interval=None)
        models.append(model)
    python, compiled = models
    assert compiled._episode_num == python._episode_num > 0
    assert compiled.num_timesteps == python.num_timesteps
    np.testing.assert_array_equal(compiled._last_obs, python._last_obs)
    np.testing.assert_array_equal(compiled._last_actions, python._last_actions)
    assert (compiled._carried is None) == (python._carried is None)
    if python._carried is not None:
        np.testing.assert_array_equal(compiled._carried[0], python._carried[0])
