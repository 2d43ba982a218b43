"""The generic compiled engine: any env steps in Python through its VecEnv, the rest of each step
is compiled, and the run is the Python engine's, bit for bit."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
from test_engine import EpisodeRecorder, EveryStep, weights_hash

from sb3_kwta import SARSA, DivergenceError
from sb3_kwta.envs import PuddleWorldEnv


def assert_same_run(python, generic):
    (py_model, py_rec), (g_model, g_rec) = python, generic
    assert py_model.engine_used == "python" and g_model.engine_used == "generic"
    assert g_rec.episodes == py_rec.episodes  # rewards, lengths, TD errors, callback counters per episode
    assert weights_hash(g_model) == weights_hash(py_model)
    assert g_model._rng.bit_generator.state == py_model._rng.bit_generator.state
    np.testing.assert_array_equal(g_model._last_obs, py_model._last_obs)
    np.testing.assert_array_equal(g_model._last_actions, py_model._last_actions)
    assert g_model.num_timesteps == py_model.num_timesteps and g_model._n_updates == py_model._n_updates
    assert g_model.exploration_rate == py_model.exploration_rate
    assert g_model._episode_num == py_model._episode_num


def puddle_world_on_sb3s_stack(n_envs: int = 1):
    """The paper's task as any env reaches SARSA: gym.make, Monitor, DummyVecEnv (no array VecEnv)."""
    return sb3_make_vec_env("sb3_kwta/PuddleWorld-v0", n_envs, seed=11)


def trained(engine, env, n_steps, callbacks=(), **kwargs):
    kwargs.setdefault("policy_kwargs", dict(net="kwta", n_hidden=60, n_bins=10))
    kwargs.setdefault("learning_rate", 0.01)
    model = SARSA(
        "KWTAPolicy",
        env,
        seed=5,
        engine=engine,
        exploration_initial_eps=0.2,
        exploration_final_eps=0.02,
        **kwargs,
    )
    recorder = EpisodeRecorder()
    model.learn(n_steps, callback=[recorder, *callbacks])
    return model, recorder


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_generic_engine_gives_the_python_engines_run_on_an_env_it_does_not_know(net):
    kwargs = dict(policy_kwargs=dict(net=net, n_hidden=60, n_bins=10))
    python = trained("python", puddle_world_on_sb3s_stack(), 4000, **kwargs)
    generic = trained("compiled", puddle_world_on_sb3s_stack(), 4000, **kwargs)
    assert_same_run(python, generic)
    assert len(python[1].episodes) >= 5


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(carry_forward=True),
        dict(trace_lambda=0.9),
        dict(normalize_step=True, learning_rate=0.2),
    ],
    ids=["carry_forward", "traces", "normalize_step"],
)
def test_generic_engine_matches_with_several_envs_and_the_options_beyond_the_paper(kwargs):
    python = trained("python", puddle_world_on_sb3s_stack(3), 3000, **kwargs)
    generic = trained("compiled", puddle_world_on_sb3s_stack(3), 3000, **kwargs)
    assert_same_run(python, generic)
    if "trace_lambda" in kwargs:
        for a, b in zip(python[0]._traces, generic[0]._traces):
            np.testing.assert_array_equal(a, b)


def test_generic_engine_on_discrete_observations_and_truncated_episodes():
    """FrozenLake's integer observations (one-hot code), and a time limit that truncates: the
    truncated step bootstraps, as in the Python engine."""

    def env():
        return gym.wrappers.TimeLimit(gym.make("FrozenLake-v1", is_slippery=True).unwrapped, max_episode_steps=7)

    kwargs = dict(policy_kwargs=dict(net="regular", n_hidden=20), gamma=0.95)
    python = trained("python", env(), 3000, **kwargs)
    generic = trained("auto", env(), 3000, **kwargs)
    assert_same_run(python, generic)
    assert any(length == 7 for _, _, length, *_ in python[1].episodes)  # some episodes were truncated


def test_auto_takes_the_generic_engine_and_the_log_line_says_so(capsys):
    model = SARSA("KWTAPolicy", puddle_world_on_sb3s_stack(), verbose=1, seed=0)
    model.learn(200)
    assert model.engine_used == "generic"
    assert "generic engine" in capsys.readouterr().out
    assert trained("auto", puddle_world_on_sb3s_stack(), 200, callbacks=[EveryStep()])[0].engine_used == "python"


def test_sb3s_eval_callback_evaluates_as_on_the_python_engine(tmp_path):
    def run(engine):
        evaluator = EvalCallback(
            sb3_make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=3, env_kwargs=dict(max_steps=50)),
            eval_freq=700,
            n_eval_episodes=3,
            log_path=str(tmp_path / engine),
            verbose=0,
        )
        model, recorder = trained(engine, puddle_world_on_sb3s_stack(), 3000, callbacks=[evaluator])
        return model, recorder, evaluator

    *python, py_eval = run("python")
    *generic, g_eval = run("compiled")
    assert_same_run(python, generic)
    assert g_eval.evaluations_timesteps == py_eval.evaluations_timesteps == [700, 1400, 2100, 2800]
    np.testing.assert_array_equal(g_eval.evaluations_results, py_eval.evaluations_results)


def test_an_error_in_the_envs_step_reaches_the_user_unchanged():
    class FailingStep(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            self.steps = 0

        def step(self, action):
            self.steps += 1
            if self.steps == 50:
                raise RuntimeError("the simulator lost its connection")
            return self.env.step(action)

    model = SARSA("KWTAPolicy", FailingStep(PuddleWorldEnv()), seed=0)
    with pytest.raises(RuntimeError, match="^the simulator lost its connection$"):
        model.learn(1000)
    assert model.engine_used == "generic"


def test_generic_engine_raises_divergence_like_the_python_engine():
    for engine in ("python", "compiled"):
        env = sb3_make_vec_env("sb3_kwta/MountainCar-v0", 1, seed=0)
        model = SARSA(
            "KWTAPolicy", env, learning_rate=5.0, seed=0, engine=engine, policy_kwargs=dict(net="regular", n_hidden=300)
        )
        with pytest.raises(DivergenceError, match="SARSA diverged at timestep"):
            model.learn(5000)
        assert model.engine_used == ("python" if engine == "python" else "generic")


def test_the_generic_kernel_is_made_ready_before_any_callback_starts_its_clock(monkeypatch):
    import sb3_kwta.engine as engine

    events = []
    prepare = engine._prepare_kernel
    monkeypatch.setattr(
        engine, "_prepare_kernel", lambda kernel, args: events.append(kernel.__name__) or prepare(kernel, args)
    )

    class StartRecorder(EpisodeRecorder):
        def _on_training_start(self) -> None:
            events.append("callback started")

    model = SARSA("KWTAPolicy", puddle_world_on_sb3s_stack(), seed=0)
    model.learn(200, callback=StartRecorder())
    assert model.engine_used == "generic"
    assert events == ["run_generic_steps", "callback started"]


def test_rewards_of_a_subprocvecenv_keep_their_float64_digits():
    """SubprocVecEnv stacks the envs' Python floats as float64 (DummyVecEnv keeps float32): the TD
    error takes them as they come, on both engines (puddle world's reward -11.7157... has more
    digits than float32)."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    def run(engine):
        env = sb3_make_vec_env(PuddleWorldEnv, 2, seed=1, vec_env_cls=SubprocVecEnv)  # a class: picklable
        try:
            return trained(engine, env, 2000)
        finally:
            env.close()

    assert_same_run(run("python"), run("compiled"))


def test_an_interrupted_stretch_leaves_the_model_as_the_python_engine_does():
    """The env fails mid-episode (or Ctrl-C): the weights, counters, epsilon, episode sums and the
    step under way's s and a are those of the Python engine, which a caller may save."""

    class FailsAt(gym.Wrapper):
        def __init__(self, env, at):
            super().__init__(env)
            self.calls, self.at = 0, at

        def step(self, action):
            self.calls += 1
            if self.calls == self.at:
                raise KeyboardInterrupt
            return self.env.step(action)

    models = {}
    for engine in ("python", "compiled"):
        model = SARSA("KWTAPolicy", FailsAt(PuddleWorldEnv(), at=777), seed=0, engine=engine)
        with pytest.raises(KeyboardInterrupt):
            model.learn(3000)
        models[engine] = model
    python, generic = models["python"], models["compiled"]
    assert generic.engine_used == "generic"
    assert weights_hash(generic) == weights_hash(python)
    assert generic.num_timesteps == python.num_timesteps == 776 and generic._n_updates == python._n_updates
    assert generic.exploration_rate == python.exploration_rate
    np.testing.assert_array_equal(generic._ep_steps, python._ep_steps)
    np.testing.assert_array_equal(generic._ep_abs_td_sum, python._ep_abs_td_sum)
    np.testing.assert_array_equal(generic._last_obs, python._last_obs)
    np.testing.assert_array_equal(generic._last_actions, python._last_actions)


def test_a_discrete_action_space_must_start_at_zero():
    class ShiftedActions(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            self.action_space = gym.spaces.Discrete(4, start=1)

    with pytest.raises(ValueError, match=r"needs a Discrete action space that starts at 0; got Discrete\(4, start=1\)"):
        SARSA("KWTAPolicy", ShiftedActions(PuddleWorldEnv()))
