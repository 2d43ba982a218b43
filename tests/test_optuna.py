"""Tuning SARSA with Optuna through the zoo: the sampler and a shared sqlite study."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("rl_zoo3")

from sb3_kwta import SARSA  # noqa: E402
from sb3_kwta.hyperparams_opt import convert_sarsa_params, sample_sarsa_params  # noqa: E402

ENV = "sb3_kwta/PuddleWorld-v0"

TUNED = {
    "normalize_step",
    "one_minus_gamma",
    "trace_lambda",
    "optimism",
    "exploration",
    "n_hidden",
    "hidden_layer",
    "k_ratio",
    "q",
    "n_bins",
    "exploration_initial_eps",
    "exploration_final_eps",
    "exploration_fraction",
}


def test_sampler_tunes_the_issue_s_hyperparameters_and_builds_a_sarsa():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    seen = set()
    for _ in range(12):
        trial = study.ask()
        kwargs = sample_sarsa_params(trial, n_actions=0, n_envs=1, additional_args={})
        step_size = "normalized_learning_rate" if trial.params["normalize_step"] else "learning_rate"
        assert set(trial.params) == TUNED | {step_size}
        assert kwargs["learning_rate"] == trial.params[step_size]
        assert kwargs["gamma"] == pytest.approx(1 - trial.params["one_minus_gamma"])
        assert kwargs["exploration_final_eps"] <= kwargs["exploration_initial_eps"]
        if trial.params["exploration"] == "none":
            assert kwargs["exploration_initial_eps"] == kwargs["exploration_final_eps"] == 0.0
        model = SARSA("KWTAPolicy", gym.make(ENV), **kwargs)
        assert model.policy.net == "kwta" and model.policy.n_hidden == trial.params["n_hidden"]
        assert model.policy.q == trial.params["q"] and model.policy.n_bins == trial.params["n_bins"]
        assert model.trace_lambda == trial.params["trace_lambda"]
        assert model.normalize_step == trial.params["normalize_step"]
        assert model.policy.q_init == (0.0 if trial.params["optimism"] == "zero" else None)
        assert model.policy.hidden_lr_scale == (0.0 if trial.params["hidden_layer"] == "frozen" else 1.0)
        seen |= {(name, trial.params[name]) for name in ("normalize_step", "optimism", "exploration", "hidden_layer")}
        study.tell(trial, 0.0)
    assert len(seen) == 8  # both choices of each switch were tried


def test_converter_rebuilds_the_sampled_arguments_from_trial_params():
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    sampled = sample_sarsa_params(trial, 0, 1, {})
    assert convert_sarsa_params(trial.params) == sampled


def test_three_trial_study_on_sqlite_is_shared_by_two_processes_and_reports_its_best_trial(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    outputs = []
    # Two processes, one after the other, add 2 + 1 trials to the same named study.
    for n_trials, seed in ((2, 0), (1, 1)):
        command = [
            sys.executable, "-m", "sb3_kwta.zoo", "train", "--algo", "sarsa", "--env", ENV,
            "-n", "400", "-optimize", "--n-trials", str(n_trials), "--n-evaluations", "1",
            "--eval-episodes", "1", "--storage", storage, "--study-name", "puddle",
            "--seed", str(seed), "--no-optim-plots", "--num-threads", "1", "-f", str(tmp_path / "logs"),
        ]  # fmt: skip
        result = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        outputs.append(result.stdout)

    study = optuna.load_study(study_name="puddle", storage=storage)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 3
    best = study.best_trial.params
    assert set(best) == TUNED | {"normalized_learning_rate" if best["normalize_step"] else "learning_rate"}
    assert "Number of finished trials:  3" in outputs[-1]
    assert f"Value:  {study.best_trial.value}" in outputs[-1]
    assert list((tmp_path / "logs" / "sarsa").glob("report_sb3_kwta-PuddleWorld-v0_1-trials-400-*.csv"))


def test_a_sarsa_trial_is_scored_by_the_mean_of_its_evaluations_on_the_compiled_engine(tmp_path):
    from sb3_kwta.envs.vec_env import make_vec_env
    from sb3_kwta.hyperparams_opt import progress_trial_eval_callback

    trial = optuna.create_study().ask()
    callback = progress_trial_eval_callback()(
        make_vec_env("CartPole-v1", 1, seed=3), trial, n_eval_episodes=2, eval_freq=500, log_path=str(tmp_path)
    )
    model = SARSA("KWTAPolicy", "CartPole-v1", seed=1)
    model.learn(2000, callback=callback)
    assert model.engine_used == "compiled"
    means = [sum(r) / len(r) for r in callback.evaluations_results]
    assert len(means) == 4 and len(set(means)) > 1
    running = [sum(means[: i + 1]) / (i + 1) for i in range(4)]
    assert list(trial.storage.get_trial(trial._trial_id).intermediate_values.values()) == pytest.approx(running)
    assert callback.last_mean_reward == pytest.approx(running[-1])  # what rl_zoo3's objective returns
