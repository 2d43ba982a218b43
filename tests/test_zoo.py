"""RL Baselines3 Zoo runs SARSA: ``python -m sb3_kwta.zoo train|enjoy``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3")

from sb3_kwta import SARSA  # noqa: E402
from sb3_kwta.zoo import HYPERPARAMS_DIR, register, zoo_arguments  # noqa: E402

ENV = "sb3_kwta/PuddleWorld-v0"
RUN = "sb3_kwta-PuddleWorld-v0"  # the zoo's folder name for ENV ("/" -> "-")


def run_zoo(*args: str, cwd: Path) -> str:
    # One torch thread: the suite runs two workers on two cores.
    result = subprocess.run(
        [sys.executable, "-m", "sb3_kwta.zoo", *args, "--num-threads", "1"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result.stdout


def test_register_adds_sarsa_to_the_zoo_tables():
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    register()
    assert ALGOS["sarsa"] is SARSA
    assert "sarsa" in HYPERPARAMS_SAMPLER and "sarsa" in HYPERPARAMS_CONVERTER
    assert ALGOS["dqn"].__name__ == "DQN"  # the zoo's own entries stay


def test_train_reads_the_repository_sarsa_yml_by_default():
    args = zoo_arguments("train", ["--algo", "sarsa", "--env", ENV])
    assert args[-2:] == ["--conf-file", str(HYPERPARAMS_DIR / "sarsa.yml")]
    own = zoo_arguments("train", ["--algo", "sarsa", "--env", ENV, "-conf", "mine.yml"])
    assert "--conf-file" not in own


def test_optimize_defaults_to_a_shared_sqlite_study_without_the_epsilon_callbacks(tmp_path):
    args = zoo_arguments("train", ["--algo", "sarsa", "--env", ENV, "-f", str(tmp_path), "-optimize"])
    assert args[args.index("--storage") + 1] == f"sqlite:///{tmp_path / 'sarsa' / 'optuna.db'}"
    assert args[args.index("--study-name") + 1] == "sarsa_sb3_kwta-PuddleWorld-v0"
    assert args[args.index("-params") + 1] == "callback:None"
    with_params = zoo_arguments("train", ["--algo", "sarsa", "-optimize", "-params", "gamma:0.9", "--storage", "x.log"])
    assert with_params[with_params.index("-params") + 1 :][:2] == ["callback:None", "gamma:0.9"]
    assert with_params.count("--storage") == 1


def test_enjoy_on_our_envs_does_not_open_a_window():
    assert "--no-render" in zoo_arguments("enjoy", ["--algo", "sarsa", "--env", ENV])


def test_zoo_trains_sarsa_into_its_usual_folder_and_enjoy_replays_it(tmp_path):
    out = run_zoo(
        "train", "--algo", "sarsa", "--env", ENV, "-n", "1000", "-f", "logs", "--seed", "3",
        "--eval-freq", "500", "--eval-episodes", "1", "--verbose", "0", cwd=tmp_path,
    )  # fmt: skip
    assert "Loading hyperparameters from: " + str(HYPERPARAMS_DIR / "sarsa.yml") in out
    run = tmp_path / "logs" / "sarsa" / f"{RUN}_1"
    for name in (f"{RUN}.zip", "best_model.zip", "evaluations.npz", "0.monitor.csv"):
        assert (run / name).is_file(), name
    for name in ("config.yml", "args.yml", "command.txt"):
        assert (run / RUN / name).is_file(), name

    model = SARSA.load(run / f"{RUN}.zip")
    assert model.num_timesteps == 1000
    assert model.policy.n_hidden == 220 and model.policy.n_bins == 20  # from hyperparams/sarsa.yml
    assert model.lr_schedule(1.0) == 0.005

    replay = run_zoo("enjoy", "--algo", "sarsa", "--env", ENV, "-f", "logs", "-n", "160", cwd=tmp_path)
    assert "Mean reward:" in replay
