"""The hyperparameter files, the overrides and the command-line interface."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from sb3_kwta.paper.cli import main
from sb3_kwta.paper.experiment import (
    ConfigError,
    algorithm_kwargs,
    build_callbacks,
    build_model,
    load_config,
    load_model,
    make_env,
)
from sb3_kwta.paper.run_config import (
    TASKS,
    eval_kwargs,
    kwargs_to_str,
    parse_overrides,
    read_hyperparams,
    resolve_config,
)
from sb3_kwta.zoo import HYPERPARAMS_DIR


def _zoo_callback_names(entry):
    """The dotted names and kwargs as rl_zoo3's get_callback_list reads them."""
    out = []
    for item in entry.get("callback") or []:
        if isinstance(item, dict):
            assert len(item) == 1
            name = next(iter(item))
            out.append((name, item[name] or {}))
        else:
            out.append((item, {}))
    return out


@pytest.mark.parametrize("algo", ["sarsa", "dqn"])
def test_yaml_files_have_an_entry_per_task_in_zoo_format(algo):
    entries = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())
    # sarsa.yml also has untuned entries for Gymnasium's classic control (benchmarks/learning.py)
    gymnasium_tasks = {"CartPole-v1", "MountainCar-v0", "Acrobot-v1"} if algo == "sarsa" else set()
    assert set(entries) == set(TASKS.values()) | gymnasium_tasks
    for env_id, entry in entries.items():
        keys = {"n_timesteps", "policy", "policy_kwargs", "gamma", "learning_rate", "n_envs"}
        assert keys | ({"env_kwargs"} if env_id in TASKS.values() else set()) <= set(entry)
        assert isinstance(entry["policy_kwargs"], str) and entry["policy_kwargs"].startswith("dict(")
        assert isinstance(eval_kwargs(entry["policy_kwargs"]), dict)  # as the zoo evaluates it
        for name, _ in _zoo_callback_names(entry):
            assert "." in name


def test_sarsa_entries_carry_the_papers_settings():
    pw = read_hyperparams("sarsa", "puddle_world")
    assert eval_kwargs(pw["policy_kwargs"]) == dict(net="kwta", n_hidden=220, k_ratio=0.1, n_bins=20)
    assert (pw["learning_rate"], pw["gamma"], pw["env_kwargs"]["max_steps"]) == (0.005, 0.99, 80)
    mc = read_hyperparams("sarsa", "mountain_car")
    assert eval_kwargs(mc["policy_kwargs"])["n_hidden"] == 2604 and mc["learning_rate"] == 0.001
    ac = read_hyperparams("sarsa", "acrobot")
    assert eval_kwargs(ac["policy_kwargs"])["n_hidden"] == 8400 and ac["env_kwargs"]["max_steps"] == 2000
    caps = {
        t: dict(_zoo_callback_names(read_hyperparams("sarsa", t)))["sb3_kwta.callbacks.StopOnConvergence"][
            "max_episodes"
        ]
        for t in TASKS
    }
    assert caps == {"puddle_world": 44100, "mountain_car": 200000, "acrobot": 200000}


@pytest.mark.parametrize("task", list(TASKS))
@pytest.mark.parametrize(
    "algo,net", [("sarsa", "linear"), ("sarsa", "regular"), ("sarsa", "kwta"), ("dqn", "mlp"), ("dqn", "kwta")]
)
def test_every_entry_builds_a_model(algo, net, task):
    small = {"policy_kwargs": {"n_hidden": 20}} if net in ("regular", "kwta") else {}
    config = resolve_config(algo, task, net, hyperparams=small)
    env = make_env(config)
    model = build_model(config, env)
    assert model.policy is not None
    assert len(build_callbacks(config["hyperparams"])) == len(config["hyperparams"].get("callback") or [])
    env.close()


def test_net_override_changes_only_the_network():
    config = resolve_config("sarsa", "mountain_car", "regular")
    kwargs = eval_kwargs(config["hyperparams"]["policy_kwargs"])
    assert kwargs == dict(net="regular", n_hidden=2604, k_ratio=0.1, n_bins=60)


def test_overrides_merge_policy_kwargs_and_replace_other_keys():
    over = parse_overrides(["learning_rate:0.01", "policy_kwargs:dict(n_hidden=100)", "env_kwargs:dict(max_steps=40)"])
    config = resolve_config("sarsa", "puddle_world", "kwta", hyperparams=over, n_episodes=7)
    entry = config["hyperparams"]
    assert entry["learning_rate"] == 0.01
    assert eval_kwargs(entry["policy_kwargs"]) == dict(net="kwta", n_hidden=100, k_ratio=0.1, n_bins=20)
    assert entry["env_kwargs"]["max_steps"] == 40
    assert entry["n_timesteps"] == 7 * 40
    assert algorithm_kwargs(config)["policy_kwargs"]["n_hidden"] == 100


def test_dqn_kwta_uses_the_papers_network_with_adam():
    import torch as th

    config = resolve_config("dqn", "puddle_world", "kwta")
    kwargs = eval_kwargs(config["hyperparams"]["policy_kwargs"])
    assert config["hyperparams"]["policy"] == "KWTAPolicy"
    assert kwargs["n_hidden"] == 220 and kwargs["optimizer_class"] is th.optim.Adam
    assert eval_kwargs(kwargs_to_str(kwargs)) == kwargs


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: resolve_config("sarsa", "Pendulum-v1"), "unknown env"),
        (lambda: resolve_config("ppo", "puddle_world"), "unknown algo"),
        (lambda: resolve_config("sarsa", "puddle_world", "mlp"), "unknown net"),
        (lambda: resolve_config("sarsa", "puddle_world", hyperparams={"lerning_rate": 1}), "unknown hyperparameter"),
        (lambda: parse_overrides(["learning_rate"]), "key:value"),
    ],
)
def test_user_mistakes_raise_a_clear_config_error(call, message):
    with pytest.raises(ConfigError, match=message):
        call()


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--env", "nowhere"],
        ["train", "--algo", "ppo"],
        ["train", "--net", "cnn"],
        ["train", "--algo", "sarsa", "--net", "mlp"],
        ["train", "--hyperparams", "bogus:1"],
    ],
)
def test_cli_user_mistakes_exit_with_a_message_not_a_traceback(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("hyperparams", "message"),
    [
        ("env_kwargs:5", "env_kwargs must be a dict, got 5"),
        ("gamma:[0.9]", "gamma must be a number in [0, 1], got [0.9]"),
        ("n_envs:'two'", "n_envs must be an integer >= 1, got 'two'"),
    ],
)
def test_a_wrong_type_in_hyperparams_names_the_parameter(tmp_path, capsys, hyperparams, message):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--n-episodes", "3", "--out", str(tmp_path / "run"), "--hyperparams", hyperparams])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("algo", "where", "policy", "allowed"),
    [
        (
            "sarsa",
            "hyperparams",
            "KWTAPolicy",
            "bias, code, hidden_lr_scale, high, init_range, k, k_ratio, low, n_bins, n_hidden, ",
        ),
        (
            "sarsa",
            "file",
            "KWTAPolicy",
            "bias, code, hidden_lr_scale, high, init_range, k, k_ratio, low, n_bins, n_hidden, ",
        ),
        ("dqn", "hyperparams", "MlpPolicy", "activation_fn, features_extractor_class, features_extractor_kwargs, "),
    ],
)
def test_a_misspelt_policy_kwargs_key_is_one_line_naming_the_allowed_keys(tmp_path, algo, where, policy, allowed):
    argv = ["train", "--algo", algo, "--n-episodes", "3", "--out", "run", "--no-progress", "--no-eval"]
    if where == "file":
        entry = {**read_hyperparams(algo, "puddle_world"), "policy_kwargs": "dict(n_hiden=10)"}
        (tmp_path / f"{algo}.yml").write_text(yaml.safe_dump({"sb3_kwta/PuddleWorld-v0": entry}))
        argv += ["--hyperparams-dir", "."]
    else:
        argv += ["--hyperparams", "policy_kwargs:dict(n_hiden=10)"]
    result = subprocess.run(
        [sys.executable, "-m", "sb3_kwta", *argv], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    source = "--hyperparams" if where == "hyperparams" else f"the sb3_kwta/PuddleWorld-v0 entry of {algo}.yml"
    assert result.returncode == 2 and result.stderr.startswith(
        f"sb3-kwta: error: policy_kwargs of {source}: unknown key(s) n_hiden for {policy}; allowed: {allowed}"
    )
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


def sb3_kwta_error(*argv: str, cwd: Path) -> str:
    """The one line ``python -m sb3_kwta ...`` prints on stderr when it refuses, with status 2."""
    result = subprocess.run(
        [sys.executable, "-m", "sb3_kwta", *argv], cwd=cwd, capture_output=True, text=True, timeout=600
    )
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr[-3000:]
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (
            ["train", "--n-episodes", "0"],
            "sb3-kwta train: error: argument --n-episodes: expected an integer >= 1, got 0 "
            "(sb3-kwta train --help lists the options)",
        ),
        (
            ["reproduce", "--workers", "0"],
            "sb3-kwta reproduce: error: argument --workers: expected an integer >= 1, got 0 "
            "(sb3-kwta reproduce --help lists the options)",
        ),
        (
            ["nope"],
            "sb3-kwta: error: argument command: invalid choice: 'nope' (choose from 'demo', 'train', 'evaluate', "
            "'ablation', 'plot', 'reproduce') (sb3-kwta --help lists the options)",
        ),
    ],
)
def test_a_usage_error_is_one_line_naming_the_option_and_what_it_allows(tmp_path, argv, line):
    assert sb3_kwta_error(*argv, cwd=tmp_path) == line


def test_a_yaml_file_that_does_not_parse_is_one_line_naming_it_and_the_place(tmp_path):
    (tmp_path / "hp").mkdir()
    (tmp_path / "hp" / "sarsa.yml").write_text("sb3_kwta/PuddleWorld-v0:\n  gamma: [0.9\n")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.zip").touch()
    (tmp_path / "run" / "config.yml").write_text("algo: [sarsa\n")
    problem = "is not valid YAML: while parsing a flow sequence: expected ',' or ']', but got '<stream end>'"
    assert sb3_kwta_error("train", "--hyperparams-dir", "hp", "--out", "new", cwd=tmp_path) == (
        f"sb3-kwta: error: hp/sarsa.yml {problem} (line 3, column 1)"
    )
    for command in ("evaluate", "plot"):
        assert (
            sb3_kwta_error(command, "run", cwd=tmp_path)
            == f"sb3-kwta: error: run/config.yml {problem} (line 2, column 1)"
        )
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["demo", "--out", "file"], "sb3-kwta: error: file is a file where a folder is needed"),
        (
            ["train", "--n-episodes", "3", "--out", "file/run"],
            "sb3-kwta: error: file is a file where a folder is needed (for file/run)",
        ),
    ],
)
def test_an_out_that_is_a_file_is_named_as_the_file_in_the_way(tmp_path, argv, line):
    (tmp_path / "file").write_text("mine")
    assert sb3_kwta_error(*argv, cwd=tmp_path) == line
    assert (tmp_path / "file").read_text() == "mine"


@pytest.mark.parametrize("count", ["buffer_size:-1", "batch_size:0", "learning_starts:-5", "target_update_interval:0"])
def test_a_dqn_count_below_its_least_value_is_refused(tmp_path, count):
    key, value = count.split(":")
    least = 0 if key == "learning_starts" else 1
    line = sb3_kwta_error(
        "train", "--algo", "dqn", "--n-episodes", "3", "--out", "run", "--hyperparams", count, cwd=tmp_path
    )
    assert line == f"sb3-kwta: error: {key} must be a number >= {least}, got {value}"
    assert not (tmp_path / "run").exists()


def test_train_writes_model_config_and_curves(tmp_path: Path):
    out = tmp_path / "run"
    main(
        [
            "train",
            "--env",
            "puddle_world",
            "--net",
            "linear",
            "--seed",
            "3",
            "--n-episodes",
            "5",
            "--hyperparams",
            "learning_rate:0.01",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    for name in ("model.zip", "config.yml", "episodes.csv", "summary.json", "evaluation.json"):
        assert (out / name).exists(), name
    assert len(pd.read_csv(out / "episodes.csv")) == 5
    assert json.loads((out / "summary.json").read_text())["engine"] == "compiled"
    config = load_config(out)
    assert config["seed"] == 3 and config["hyperparams"]["learning_rate"] == 0.01
    model = load_model(out)
    assert model.policy.net == "linear"
    assert json.loads((out / "summary.json").read_text())["episodes"] == 5
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert 0.0 <= evaluation["success_rate"] <= 1.0
    assert not (out / "tensorboard").exists()  # as SB3: TensorBoard only when asked for


def test_train_writes_tensorboard_logs_when_asked(tmp_path: Path):
    pytest.importorskip("tensorboard")  # in the dev extra; the package itself needs it only for this
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "run"
    main(
        [
            "train",
            "--env",
            "puddle_world",
            "--net",
            "linear",
            "--n-episodes",
            "250",
            "--out",
            str(out),
            "--no-progress",
            "--no-eval",
            "--tensorboard",
        ]
    )  # the logs are written every 100 episodes
    (run,) = (out / "tensorboard").iterdir()
    events = EventAccumulator(str(run))
    events.Reload()
    assert len(events.Scalars("rollout/ep_rew_mean")) == 2 and "train/td_error" in events.Tags()["scalars"]
    assert json.loads((out / "summary.json").read_text())["tensorboard"] is True


def test_evaluate_and_plot_commands_on_a_saved_run(tmp_path: Path, capsys):
    out = tmp_path / "run"
    main(
        [
            "train",
            "--n-episodes",
            "3",
            "--out",
            str(out),
            "--no-progress",
            "--no-eval",
            "--hyperparams",
            "policy_kwargs:dict(n_hidden=30)",
        ]
    )
    main(["evaluate", str(out)])
    assert "success_rate" in capsys.readouterr().out
    main(["plot", str(out), "--out", str(tmp_path / "fig")])
    assert (tmp_path / "fig" / "puddle_world_3x3.png").exists()


def test_evaluate_rejects_a_folder_that_is_not_a_run(tmp_path: Path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", str(tmp_path)])
    assert exc.value.code == 2 and "not a run folder" in capsys.readouterr().err


def test_train_with_the_authors2015_preset_and_evaluate_with_both_scorings(tmp_path: Path, capsys):
    out = tmp_path / "run"
    main(
        [
            "train",
            "--net",
            "kwta",
            "--preset",
            "authors2015",
            "--n-episodes",
            "3",
            "--out",
            str(out),
            "--no-progress",
            "--no-eval",
            "--hyperparams",
            "policy_kwargs:dict(n_hidden=30)",
        ]
    )
    entry = load_config(out)["hyperparams"]
    assert "bias=False" in entry["policy_kwargs"] and "q=0.75" in entry["policy_kwargs"]
    assert "n_hidden=30" in entry["policy_kwargs"] and entry["carry_forward"] is True
    model = load_model(out)
    assert model.policy.bias is False and model.policy.q == 0.75
    main(["evaluate", str(out), "--scoring", "both"])
    printed = capsys.readouterr().out
    assert "authors_mse" in printed and '"mse"' in printed
    assert (out / "authors_cells.csv").exists()


def test_ablation_plan_counts_the_runs_per_stage(capsys):
    main(["ablation", "--plan"])
    assert "{1: 440, 2: 120, 3: 10}; total 570" in capsys.readouterr().out


def _commands():
    import argparse

    from sb3_kwta.paper.cli import build_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return list(sub.choices)


@pytest.mark.parametrize("command", _commands())
def test_every_command_prints_its_help(command, capsys):
    # argparse formats help strings with %: a literal "%" in one (e.g. "10 %") crashes --help
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    assert f"usage: sb3-kwta {command}" in capsys.readouterr().out


def test_plot_of_a_gymnasium_run_is_named_after_its_task_not_acrobot(tmp_path: Path, capsys):
    out = tmp_path / "run"
    main(["train", "--env", "CartPole-v1", "-n", "600", "--out", str(out), "--no-progress", "--no-eval"])
    capsys.readouterr()
    main(["plot", str(out), "--out", str(tmp_path / "fig")])
    assert capsys.readouterr().out.strip() == f"saved {tmp_path / 'fig' / 'CartPole-v1_curves.png'}"
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == ["CartPole-v1_curves.png"]
