"""The compiled engine (sb3_kwta.engine) learns exactly what the Python loop learns, and learn() picks it."""

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback, ProgressBarCallback
from stable_baselines3.common.utils import LinearSchedule

from sb3_kwta import SARSA, DivergenceError
from sb3_kwta.callbacks import FrozenTestCallback, MountainCarEpsilon, PuddleWorldEpsilon, StopOnConvergence
from sb3_kwta.checkpoint import ResumableCheckpointCallback, load_checkpoint
from sb3_kwta.encoding import GaussianEncoder
from sb3_kwta.engine_loops import schedule_params
from sb3_kwta.envs.vec_env import make_vec_env
from sb3_kwta.kwta import kwta, kwta_into, sigmoid_into, top_k_pair

# hidden layers above 512 units take top_k_pair's sampled-threshold path
TASKS = {
    "sb3_kwta/PuddleWorld-v0": dict(n_bins=20, n_hidden=220, learning_rate=0.005),
    "sb3_kwta/MountainCar-v0": dict(n_bins=60, n_hidden=600, learning_rate=0.001),
    "sb3_kwta/Acrobot-v0": dict(n_bins=20, n_hidden=600, learning_rate=0.0001),
}


class EpisodeRecorder(BaseCallback):
    """Every finished episode as SARSA reports it, and the callback counters at that step."""

    episode_level = True

    def __init__(self):
        super().__init__()
        self.episodes = []

    def _on_step(self) -> bool:
        for i in np.flatnonzero(self.locals["dones"]):
            info = self.locals["infos"][i]
            self.episodes.append(
                (
                    int(i),
                    info["episode"]["r"],
                    info["episode"]["l"],
                    info.get("is_success"),  # only the paper's tasks report it
                    info["td_error"],
                    info["td_error_signed"],
                    self.n_calls,
                    self.num_timesteps,
                )
            )
        return True


class EveryStep(BaseCallback):
    """A user's callback that may act at any step: it keeps the Python engine."""

    def _on_step(self) -> bool:
        return True


def weights_hash(model: SARSA) -> str:
    digest = hashlib.sha256()
    for name, tensor in model.policy.state_dict().items():
        digest.update(name.encode() + tensor.numpy().tobytes())
    return digest.hexdigest()


def trained(
    engine: str,
    env_id: str,
    net: str,
    n_steps: int,
    n_envs: int = 1,
    carry_forward: bool = False,
    callbacks=(),
    **kwargs,
):
    cfg = TASKS[env_id]
    model = SARSA(
        "KWTAPolicy",
        make_vec_env(env_id, n_envs, seed=11),
        learning_rate=cfg["learning_rate"],
        seed=5,
        engine=engine,
        carry_forward=carry_forward,
        exploration_initial_eps=0.2,
        exploration_final_eps=0.02,
        policy_kwargs=dict(net=net, n_hidden=cfg["n_hidden"], n_bins=cfg["n_bins"]),
        **kwargs,
    )
    recorder = EpisodeRecorder()
    model.learn(n_steps, callback=[recorder, *callbacks])
    return model, recorder


def assert_same_run(python, compiled):
    (py_model, py_rec), (c_model, c_rec) = python, compiled
    assert py_model.engine_used == "python" and c_model.engine_used == "compiled"
    assert c_rec.episodes == py_rec.episodes  # rewards, lengths, successes, TD errors, counters per episode
    assert weights_hash(c_model) == weights_hash(py_model)  # every update, so every action, was the same
    assert c_model._rng.bit_generator.state == py_model._rng.bit_generator.state  # the same draws
    np.testing.assert_array_equal(c_model._last_obs, py_model._last_obs)
    np.testing.assert_array_equal(c_model._last_actions, py_model._last_actions)
    assert c_model.num_timesteps == py_model.num_timesteps and c_model._n_updates == py_model._n_updates
    assert c_model.exploration_rate == py_model.exploration_rate
    assert c_model._episode_num == py_model._episode_num


@pytest.mark.slow
@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
@pytest.mark.parametrize("env_id", list(TASKS))
def test_compiled_engine_gives_the_python_loops_run_for_10000_steps(env_id, net):
    python = trained("python", env_id, net, 10_000)
    compiled = trained("compiled", env_id, net, 10_000)
    assert_same_run(python, compiled)
    assert len(python[1].episodes) >= (3 if "Puddle" in env_id else 0)


@pytest.mark.parametrize(("n_envs", "carry_forward"), [(4, False), (3, True), (1, True)])
@pytest.mark.parametrize("net", ["linear", "kwta"])
def test_compiled_engine_matches_with_several_envs_and_the_carried_forward_loop(net, n_envs, carry_forward):
    env_id = "sb3_kwta/PuddleWorld-v0"
    python = trained("python", env_id, net, 3000, n_envs, carry_forward)
    compiled = trained("compiled", env_id, net, 3000, n_envs, carry_forward)
    assert_same_run(python, compiled)
    assert len(python[1].episodes) > 20


def test_compiled_engine_matches_under_the_papers_episode_callbacks():
    """Epsilon changed by a callback at episode ends, a stopping rule and a frozen test phase."""
    env_id = "sb3_kwta/PuddleWorld-v0"

    def callbacks():
        return [
            PuddleWorldEpsilon(td_threshold=0.6),
            StopOnConvergence(td_threshold=1e-9, window=5, max_episodes=150),
            FrozenTestCallback(make_vec_env(env_id, 1, seed=3), eval_every_episodes=40),
        ]

    py_cbs, c_cbs = callbacks(), callbacks()
    python = trained("python", env_id, "kwta", 50_000, callbacks=py_cbs)
    compiled = trained("compiled", env_id, "kwta", 50_000, callbacks=c_cbs)
    assert_same_run(python, compiled)
    assert py_cbs[0].decay_started and python[0].exploration_rate < 0.1  # epsilon did move
    assert c_cbs[1].stop_reason == py_cbs[1].stop_reason == "max_episodes"
    assert c_cbs[2].results == py_cbs[2].results and len(c_cbs[2].results) == 3


def test_auto_takes_the_compiled_engine_only_where_it_can_run():
    env_id = "sb3_kwta/PuddleWorld-v0"
    assert trained("auto", env_id, "kwta", 200)[0].engine_used == "compiled"
    assert trained("auto", env_id, "kwta", 200, callbacks=[EveryStep()])[0].engine_used == "python"
    assert trained("auto", env_id, "kwta", 200, gradient="autograd")[0].engine_used == "python"
    model = SARSA("KWTAPolicy", make_vec_env(env_id, 1), engine="auto", learning_rate=lambda p: 0.001 * p)
    model.learn(100)
    assert model.engine_used == "python"


@pytest.mark.parametrize("engine", ["auto", "compiled"])
def test_a_callback_that_sets_a_constant_learning_rate_at_training_start_gets_the_compiled_engine(engine):
    """The engine is chosen after on_training_start (the authors' adaptive rates replace the
    schedule there), though its kernel is made ready before."""
    from sb3_kwta.paper.callbacks import AuthorsAdaptiveRates

    model = SARSA(
        "KWTAPolicy", make_vec_env("sb3_kwta/PuddleWorld-v0", 1), engine=engine, learning_rate=lambda p: 0.001 * p
    )
    model.learn(100, callback=AuthorsAdaptiveRates())
    assert model.engine_used == "compiled" and model.kernel_preparation is not None


@pytest.mark.parametrize(
    ("kwargs", "callbacks", "reason"),
    [
        (dict(gradient="autograd"), [], "the update is not the closed form"),
        (dict(learning_rate=lambda p: 0.001 * p), [], "the learning-rate schedule"),
        (dict(), [EveryStep()], "callback EveryStep is not episode-level"),
    ],
)
def test_compiled_refuses_with_the_reason(kwargs, callbacks, reason):
    model = SARSA("KWTAPolicy", make_vec_env("sb3_kwta/PuddleWorld-v0", 1), engine="compiled", **kwargs)
    with pytest.raises(ValueError, match=f"^engine='compiled' cannot run here: {reason}"):
        model.learn(10, callback=callbacks)


def test_engine_must_be_a_known_name():
    with pytest.raises(ValueError, match=r"^engine must be one of \('auto', 'python', 'compiled'\), got 'numba'$"):
        SARSA("KWTAPolicy", "sb3_kwta/PuddleWorld-v0", engine="numba")


def test_compiled_engine_raises_divergence_like_the_python_loop():
    for engine in ("python", "compiled"):
        model = SARSA(
            "KWTAPolicy",
            make_vec_env("sb3_kwta/MountainCar-v0", 1, seed=0),
            learning_rate=5.0,
            seed=0,
            engine=engine,
            policy_kwargs=dict(net="regular", n_hidden=300, n_bins=60),
        )
        with pytest.raises(DivergenceError, match="SARSA diverged at timestep"):
            model.learn(5000)
        assert model.engine_used == engine


def test_progress_bar_counts_every_step_on_the_compiled_engine():
    model = SARSA("KWTAPolicy", make_vec_env("sb3_kwta/PuddleWorld-v0", 2, seed=0), seed=0)
    bar = ProgressBarCallback()
    model.learn(1000, callback=bar)
    assert model.engine_used == "compiled"
    assert bar.pbar.n == 1000 and bar.n_calls == 500


@pytest.mark.parametrize("carry_forward", [False, True])
def test_checkpoint_resume_on_the_compiled_engine_equals_the_uninterrupted_run(tmp_path, carry_forward):
    """Also for the authors' carried loop, whose pass on s is part of what a mid-episode
    checkpoint must bring back."""
    env_id, total, save_freq = "sb3_kwta/PuddleWorld-v0", 6000, 500

    def run(path, n_steps, model=None, callback=None):
        callback = callback or ResumableCheckpointCallback(
            save_freq,
            path,
            [MountainCarEpsilon(initial_epsilon=0.3, decay=0.97, floor=0.01)],
            save_on_training_end=False,
        )
        if model is None:
            model = SARSA(
                "KWTAPolicy",
                make_vec_env(env_id, 2, seed=4),
                seed=9,
                policy_kwargs=dict(n_hidden=40),
                carry_forward=carry_forward,
            )
        model.learn(n_steps - model.num_timesteps, callback=callback, reset_num_timesteps=model.num_timesteps == 0)
        return model, callback

    reference, _ = run(tmp_path / "ref.zip", total)
    assert reference.engine_used == "compiled"
    path = tmp_path / "run.zip"
    run(path, 2 * save_freq * 2 + 130)  # "killed" 65 steps after its second checkpoint
    callback = ResumableCheckpointCallback(
        save_freq, path, [MountainCarEpsilon(initial_epsilon=0.3, decay=0.97, floor=0.01)]
    )
    resumed = load_checkpoint(path, make_vec_env(env_id, 2, seed=4), callbacks=callback)
    assert resumed.num_timesteps == 2 * save_freq * 2
    resumed, _ = run(path, total, resumed, callback)
    assert resumed.engine_used == "compiled"
    assert weights_hash(resumed) == weights_hash(reference)
    assert resumed._rng.bit_generator.state == reference._rng.bit_generator.state
    assert resumed.exploration_rate == reference.exploration_rate and resumed._episode_num == reference._episode_num


# --- the compiled kernels are the torch modules' arithmetic --------------------------------


def test_compiled_population_code_equals_the_torch_encoder():
    encoder = GaussianEncoder([-1.2, -0.07], [0.5, 0.07], n_bins=60)
    obs = np.random.default_rng(0).uniform([-1.3, -0.08], [0.6, 0.08], size=(200, 2)).astype(np.float32)
    np.testing.assert_allclose(encoder.encode_numpy(obs), encoder(th.from_numpy(obs)).numpy(), rtol=3e-7, atol=1e-30)


@pytest.mark.parametrize("zero_losers", [False, True])
@pytest.mark.parametrize(("n", "k"), [(10, 1), (220, 22), (2604, 260), (8400, 840)])
def test_compiled_kwta_equals_the_torch_kwta(n, k, zero_losers):
    eta = th.randn(8, n, generator=th.Generator().manual_seed(n)) * 3
    want = kwta(eta, k, q=0.3, shunt=1.0, zero_losers=zero_losers).numpy()
    got = eta.numpy().copy()
    for row in got:
        kwta_into(row, k, np.float32(0.3), np.float32(1.0), zero_losers)
    np.testing.assert_allclose(got, want, rtol=3e-7, atol=1e-7)
    assert ((got > 1 / (1 + np.e)).sum(axis=1) == k).all()


@pytest.mark.parametrize("n", [5, 100, 513, 4000])
def test_top_k_pair_is_exact_with_ties_and_constant_rows(n):
    rng = np.random.default_rng(n)
    for trial in range(60):
        eta = rng.normal(size=n).astype(np.float32)
        if trial % 3 == 0:
            eta = np.round(eta, 1)  # many ties
        if trial % 10 == 0:
            eta[:] = 2.5
        if trial % 7 == 0:
            eta[: n // 2] = -100.0  # half the row far below: the sample misses the top
        k = max(1, n // 10)
        top = np.sort(eta)[::-1]
        assert top_k_pair(eta, k) == (top[k], top[k - 1])


def test_compiled_sigmoid_is_within_two_ulp_and_never_overflows():
    z = np.linspace(-120, 120, 200_001).astype(np.float32)
    got = z.copy()
    sigmoid_into(got)
    want = 1.0 / (1.0 + np.exp(-z.astype(np.float64)))
    inside = np.abs(z) < 80
    np.testing.assert_allclose(got[inside], want[inside], rtol=2.5 * 2**-23)
    assert np.all(np.isfinite(got)) and got.min() >= np.finfo(np.float32).tiny and got.max() == 1.0


def test_schedule_params_reads_sb3_schedules_and_nothing_else():
    assert schedule_params(LinearSchedule(0.1, 0.01, 0.5)) == (1, 0.1, 0.01, 0.5)
    assert schedule_params(SARSA("KWTAPolicy", "sb3_kwta/PuddleWorld-v0", learning_rate=0.003).lr_schedule) == (
        0,
        0.003,
        0.003,
        1.0,
    )
    assert schedule_params(lambda progress: 0.1) is None
    json.dumps(schedule_params(LinearSchedule(0.1, 0.01, 0.5)))


def test_stale_numba_caches_are_dropped_when_any_source_changes(tmp_path):
    """numba checks a cache against its own file only; the engine inlines other modules' code."""
    from sb3_kwta._numba_cache import drop_stale_caches

    (tmp_path / "envs" / "__pycache__").mkdir(parents=True)
    (tmp_path / "engine.py").write_text("x = 1\n")
    (tmp_path / "envs" / "step.py").write_text("y = 1\n")
    stamp = tmp_path / "__pycache__" / "stamp"
    cached = tmp_path / "envs" / "__pycache__" / "step.run-3.py311.nbi"
    cached.write_text("compiled")
    assert drop_stale_caches(tmp_path, stamp) and not cached.exists()  # no stamp yet
    cached.write_text("compiled")
    assert not drop_stale_caches(tmp_path, stamp) and cached.exists()  # nothing changed
    (tmp_path / "envs" / "step.py").write_text("y = 2\n")  # another module than the cached function's
    assert drop_stale_caches(tmp_path, stamp) and not cached.exists()


@pytest.mark.slow
def test_the_log_line_says_whether_the_kernel_was_compiled_or_loaded_from_numbas_cache(tmp_path):
    script = (
        "from sb3_kwta import SARSA\n"
        "from sb3_kwta.envs.vec_env import make_vec_env\n"
        "model = SARSA('KWTAPolicy', make_vec_env('sb3_kwta/PuddleWorld-v0', 1, seed=0), seed=0, verbose=1)\n"
        "model.learn(100)\n"
        "print('kernel:', model.kernel_preparation[1])\n"
        "model.learn(100)\n"
        "print('again:', model.kernel_preparation)\n"
        "from sb3_kwta.engine_loops import run_steps\n"
        "print('compilations:', len(run_steps.overloads), sum(run_steps.stats.cache_misses.values()))\n"
    )
    environ = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}  # an empty cache: the first process compiles

    def run() -> str:
        return subprocess.run([sys.executable, "-c", script], env=environ, capture_output=True, text=True,
                              check=True).stdout  # fmt: skip

    first, second = run(), run()
    assert "SARSA: compiled engine (kernel compiled in " in first and "kernel: compiled" in first
    assert "SARSA: compiled engine (kernel loaded from numba's cache in " in second and "kernel: cache" in second
    # one kernel per process, and the calls after the first made no other
    assert "compilations: 1 1" in first and "compilations: 1 0" in second
    for out in (first, second):  # the second learn() of a process finds the kernel in memory
        assert "again: (0.0, 'memory')" in out and "SARSA: compiled engine\n" in out


def test_the_kernel_is_made_ready_before_any_callback_starts_its_clock(monkeypatch):
    """The frozen tests' training CPU seconds start at on_training_start: numba's compile, 15 s on
    a first run, must not fall inside them."""
    import sb3_kwta.engine as engine

    events = []
    prepare = engine._prepare_kernel
    monkeypatch.setattr(
        engine, "_prepare_kernel", lambda kernel, args: events.append("kernel ready") or prepare(kernel, args)
    )

    class StartRecorder(EpisodeRecorder):
        def _on_training_start(self) -> None:
            events.append("callback started")

    model = SARSA("KWTAPolicy", make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=0), seed=0)
    model.learn(200, callback=StartRecorder())
    assert model.engine_used == "compiled"
    assert events == ["kernel ready", "callback started"]


class TimestepsSeen(BaseCallback):
    """Child of EveryNTimesteps: the steps at which it fired."""

    def __init__(self):
        super().__init__()
        self.at = []

    def _on_step(self) -> bool:
        self.at.append(self.model.num_timesteps)
        return True


def _with_sb3_callbacks(engine: str, folder, reward_threshold: float):
    from stable_baselines3.common.callbacks import (
        CheckpointCallback,
        EveryNTimesteps,
        StopTrainingOnNoModelImprovement,
        StopTrainingOnRewardThreshold,
    )
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    model = SARSA("KWTAPolicy", make_vec_env("CartPole-v1", 2, seed=1), seed=2, engine=engine)
    evaluation = EvalCallback(
        sb3_make_vec_env("CartPole-v1", 1, seed=9),
        eval_freq=450,
        n_eval_episodes=2,
        log_path=str(folder),
        best_model_save_path=str(folder),
        callback_on_new_best=StopTrainingOnRewardThreshold(reward_threshold),
        callback_after_eval=StopTrainingOnNoModelImprovement(max_no_improvement_evals=50),
    )
    fired = TimestepsSeen()
    callbacks = [evaluation, CheckpointCallback(700, str(folder / "checkpoints")), EveryNTimesteps(1500, fired)]
    model.learn(8000, callback=callbacks)
    return model, evaluation, fired


@pytest.mark.parametrize("reward_threshold", [1e9, 60.0])
def test_sb3s_scheduled_callbacks_run_on_the_compiled_engine_with_the_python_engines_results(
    tmp_path, reward_threshold
):
    runs = {engine: _with_sb3_callbacks(engine, tmp_path / engine, reward_threshold) for engine in ("python", "auto")}
    (py_model, py_eval, py_fired), (c_model, c_eval, c_fired) = runs["python"], runs["auto"]
    assert c_model.engine_used == "compiled"
    assert c_model.num_timesteps == py_model.num_timesteps
    assert (c_model.num_timesteps < 8000) == (reward_threshold < 1e9)  # the new-best stop fired, at the same step
    assert c_eval.evaluations_timesteps == py_eval.evaluations_timesteps and len(c_eval.evaluations_timesteps) > 0
    np.testing.assert_array_equal(c_eval.evaluations_results, py_eval.evaluations_results)
    assert c_fired.at == py_fired.at and len(c_fired.at) > 0
    assert weights_hash(c_model) == weights_hash(py_model)
    saved = sorted(p.name for p in (tmp_path / "python" / "checkpoints").iterdir())
    assert saved and saved == sorted(p.name for p in (tmp_path / "auto" / "checkpoints").iterdir())
    for name in saved:
        got = SARSA.load(tmp_path / "auto" / "checkpoints" / name)
        want = SARSA.load(tmp_path / "python" / "checkpoints" / name)
        assert weights_hash(got) == weights_hash(want)
    assert (tmp_path / "auto" / "best_model.zip").exists()


def _regular_mid_episode(engine: str) -> SARSA:
    model = SARSA(
        "KWTAPolicy",
        make_vec_env("sb3_kwta/PuddleWorld-v0", 1, seed=3),
        seed=1,
        engine=engine,
        learning_rate=0.005,
        exploration_initial_eps=0.2,
        exploration_final_eps=0.02,
        policy_kwargs=dict(net="regular", n_hidden=60, n_bins=20),
    )
    model.learn(150)  # stops mid-episode: the update's pass on s is kept for the next learn()
    assert model._carried is not None
    return model


def test_a_kept_pass_is_not_used_by_a_learn_that_does_not_keep_one():
    """Turning traces on between two learn() calls: both engines start from a fresh pass on s."""
    runs = []
    for engine in ("python", "compiled"):
        model = _regular_mid_episode(engine)
        model.trace_lambda = 0.5
        model.learn(600, reset_num_timesteps=False)
        runs.append((weights_hash(model), model._episode_num))
    assert runs[0] == runs[1]
    autograd = _regular_mid_episode("python")
    autograd.gradient = "autograd"  # no closed form: the kept pass cannot be used either
    autograd.learn(10, reset_num_timesteps=False)
    assert autograd.num_timesteps == 160


def test_new_weights_between_two_learns_drop_the_kept_pass():
    """set_parameters between learn() calls: q(s, .) of the next step is a pass at the new weights."""
    import copy

    new_weights = _regular_mid_episode("python").get_parameters()
    model = _regular_mid_episode("compiled")
    model.set_parameters(new_weights)
    fresh = copy.deepcopy(model)  # the same state, env included...
    fresh._carried = None  # ...with no pass kept: learn() makes one at the weights it has now
    for m in (model, fresh):
        m.learn(40, reset_num_timesteps=False)
    assert weights_hash(model) == weights_hash(fresh)
