"""Nothing a user saved is overwritten, no file from someone else runs code, every error is one line.

Each test runs the real command (``python -m sb3_kwta ...``) in a subprocess, as the user would type it.
"""

from __future__ import annotations

import base64
import json
import math
import os
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

from sb3_kwta.errors import ExpressionError
from sb3_kwta.expressions import parse_expression
from sb3_kwta.strict_json import dumps

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ["train", "--env", "puddle_world", "--net", "linear", "--n-episodes", "3", "--no-progress", "--no-eval"]
#: a YAML / pickle gadget that creates a file if it is ever evaluated or unpickled
GADGET = "[c for c in ().__class__.__base__.__subclasses__() if c.__name__ == 'Popen'][0](['touch', '{}'])"


def sb3_kwta(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sb3_kwta", *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def one_line_error(result: subprocess.CompletedProcess) -> str:
    """The error a command printed: exactly one line on stderr, exit status 2, no traceback."""
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    return lines[0]


def copy_run_with(trained: Path, run: Path, change) -> Path:
    """A copy of the run folder ``trained`` whose ``model.zip`` entries ``change(entries)`` edits in place."""
    shutil.copytree(trained, run)
    with zipfile.ZipFile(trained / "model.zip") as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    change(entries)
    with zipfile.ZipFile(run / "model.zip", "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return run


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A finished puddle-world run folder (3 episodes of the Linear network)."""
    folder = tmp_path_factory.mktemp("runs")
    result = sb3_kwta(*TRAIN, "--out", folder / "run", cwd=folder)
    assert result.returncode == 0, result.stderr
    return folder / "run"


def test_allowed_expressions_parse_to_their_values():
    import torch as th

    assert parse_expression("dict(n_hidden=220, k_ratio=0.1, net='kwta')") == {
        "n_hidden": 220,
        "k_ratio": 0.1,
        "net": "kwta",
    }
    assert parse_expression("dict(low=[-1.2, -0.07], activation_fn=nn.ReLU, optimizer_class=th.optim.Adam)") == {
        "low": [-1.2, -0.07],
        "activation_fn": th.nn.ReLU,
        "optimizer_class": th.optim.Adam,
    }
    assert parse_expression("{'a': (1, -2), 'b': None}") == {"a": (1, -2), "b": None}


@pytest.mark.parametrize(
    "text, refused",
    [
        (GADGET.format("x"), "calling [c for c in ().__class__"),
        ("__import__('os').system('true')", "calling __import__('os').system is not allowed"),
        ("dict(a=open('f'))", "calling open is not allowed"),
        ("dict(a=nn.Module)", "the name nn.Module is not allowed"),
        ("dict(a=1 + 2)", "1 + 2 (a BinOp) is not allowed"),
        ("dict(**x)", "dict() with positional or '**' arguments"),
        ("dict(a=1", "is not a valid expression"),
    ],
)
def test_other_expressions_are_refused_naming_what_is_not_allowed(text, refused):
    with pytest.raises(ExpressionError, match="allowed: literals") as info:
        parse_expression(text)
    assert refused in str(info.value)


def test_a_hyperparameter_file_cannot_run_code(tmp_path):
    marker = tmp_path / "pwned"
    entries = yaml.safe_load((ROOT / "hyperparams" / "sarsa.yml").read_text())
    entries["sb3_kwta/PuddleWorld-v0"]["policy_kwargs"] = GADGET.format(marker)
    (tmp_path / "hp").mkdir()
    (tmp_path / "hp" / "sarsa.yml").write_text(yaml.safe_dump(entries))
    result = sb3_kwta(*TRAIN, "--hyperparams-dir", tmp_path / "hp", "--out", tmp_path / "run", cwd=tmp_path)
    assert "policy_kwargs" in one_line_error(result)
    assert not marker.exists() and not (tmp_path / "run").exists()


def test_evaluate_reads_a_model_without_unpickling_its_payload(trained, tmp_path):
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (subprocess.call, (["touch", str(marker)],))

    def payload_in_data(entries: dict[str, bytes]) -> None:
        data = json.loads(entries["data"])
        data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(Payload())).decode()  # as SB3 does
        entries["data"] = json.dumps(data).encode()

    run = copy_run_with(trained, tmp_path / "run", payload_in_data)
    result = sb3_kwta("evaluate", run, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert not marker.exists()
    assert json.loads((run / "evaluation.json").read_text())["success_rate"] >= 0
    trusted = sb3_kwta("evaluate", run, "--trust-pickle", cwd=tmp_path)  # SB3's loader runs the payload
    assert marker.exists() and trusted.returncode != 0


def test_a_model_whose_tensors_need_unpickling_is_refused_naming_the_trust_option(trained, tmp_path):
    def pickled_tensors(entries: dict[str, bytes]) -> None:
        entries["policy.pth"] = pickle.dumps({"weight": object()})

    run = copy_run_with(trained, tmp_path / "run", pickled_tensors)
    assert "--trust-pickle" in one_line_error(sb3_kwta("evaluate", run, cwd=tmp_path))


def test_a_truncated_model_is_one_line_naming_the_file(trained, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    content = (run / "model.zip").read_bytes()
    (run / "model.zip").write_bytes(content[: len(content) // 2])
    line = one_line_error(sb3_kwta("evaluate", run, cwd=tmp_path))
    assert "model.zip" in line and "truncated" in line


def test_resume_without_a_checkpoint_refuses_and_a_finished_run_is_left_as_it_is(trained, tmp_path):
    before = (trained / "model.zip").read_bytes()
    done = sb3_kwta(*TRAIN, "--out", trained, "--resume", cwd=tmp_path)
    assert done.returncode == 0 and "finished run" in done.stdout and "nothing changed" in done.stdout
    again = sb3_kwta(*TRAIN, "--out", trained, cwd=tmp_path)
    assert "already holds a run" in one_line_error(again)
    assert (trained / "model.zip").read_bytes() == before
    missing = sb3_kwta(*TRAIN, "--out", tmp_path / "typo", "--resume", cwd=tmp_path)
    assert "no checkpoint.zip" in one_line_error(missing) and not (tmp_path / "typo").exists()


def test_a_run_killed_before_its_first_checkpoint_says_to_delete_it_with_or_without_resume(tmp_path):
    killed = tmp_path / "killed"  # what a run killed in its first steps leaves: its config, no checkpoint
    killed.mkdir()
    (killed / "config.yml").write_text("algo: sarsa\n")
    for extra in ([], ["--resume"]):
        line = one_line_error(sb3_kwta(*TRAIN, "--out", killed, *extra, cwd=tmp_path))
        assert "no checkpoint to resume from" in line and "delete the folder" in line, line
    assert sorted(p.name for p in killed.iterdir()) == ["config.yml"]  # nothing deleted or written


def test_a_real_resume_says_from_which_step(tmp_path):
    from sb3_kwta.paper.experiment import train_run
    from sb3_kwta.paper.run_config import resolve_config

    out = tmp_path / "run"  # a run killed after a checkpoint: one paused mid-run is the same folder
    config = resolve_config("sarsa", "puddle_world", "linear", seed=0, n_episodes=400)
    train_run(config, out, checkpoint_every=500, resume=True, stop_at_episodes=20)
    assert (out / "checkpoint.zip").exists()
    args = ["--n-episodes", "400", "--checkpoint-every", "500", "--out", out, "--resume"]
    result = sb3_kwta(*TRAIN[:-4], *args, "--no-progress", "--no-eval", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "resuming" in result.stdout and "from step" in result.stdout
    # a truncated checkpoint is one line naming it, before any training
    train_run(config, tmp_path / "cut", checkpoint_every=500, resume=True, stop_at_episodes=20)
    content = (tmp_path / "cut" / "checkpoint.zip").read_bytes()
    (tmp_path / "cut" / "checkpoint.zip").write_bytes(content[: len(content) // 2])
    cut = sb3_kwta(*TRAIN[:-4], *args[:-2], tmp_path / "cut", "--resume", "--no-progress", cwd=tmp_path)
    assert "checkpoint.zip" in one_line_error(cut) and "resuming" not in cut.stdout


@pytest.mark.parametrize(
    "args, names",
    [
        (["evaluate", "RUN", "--n-test-episodes", "0"], "--n-test-episodes"),
        (["evaluate", "RUN", "--n-test-episodes", "-3"], "--n-test-episodes"),
        ([*TRAIN[:-4], "--n-episodes", "-5"], "--n-episodes"),
        (["reproduce", "--seeds", "0"], "--seeds"),
    ],
)
def test_numeric_arguments_are_checked_by_name(args, names, trained, tmp_path):
    result = sb3_kwta(*[str(trained) if a == "RUN" else a for a in args], cwd=tmp_path)
    assert result.returncode == 2 and names in result.stderr and "expected an integer >= 1" in result.stderr


def test_an_out_that_is_a_file_and_a_refused_setting_leave_no_trace(tmp_path):
    (tmp_path / "file").write_text("mine")
    assert "is a file" in one_line_error(sb3_kwta(*TRAIN, "--out", tmp_path / "file", cwd=tmp_path))
    assert (tmp_path / "file").read_text() == "mine"
    bad = sb3_kwta(*TRAIN, "--hyperparams", "learning_rate:-1", "--out", tmp_path / "neg", cwd=tmp_path)
    assert "learning_rate" in one_line_error(bad)
    assert not (tmp_path / "neg").exists()


def test_debug_shows_the_traceback(tmp_path):
    (tmp_path / "file").write_text("mine")
    result = sb3_kwta("--debug", *TRAIN, "--out", tmp_path / "file", cwd=tmp_path)
    assert result.returncode != 0 and "Traceback" in result.stderr and "ConfigError" in result.stderr


def test_written_json_is_strict():
    text = dumps({"mse": math.nan, "best": [math.inf, 1.0], "n": 3})

    def refuse(constant):
        raise ValueError(constant)

    assert json.loads(text, parse_constant=refuse) == {"mse": None, "best": [None, 1.0], "n": 3}


def test_the_zoo_bridge_refuses_a_misspelt_key_and_a_gadget_in_one_line(tmp_path):
    pytest.importorskip("rl_zoo3")
    entries = yaml.safe_load((ROOT / "hyperparams" / "sarsa.yml").read_text())
    entry = entries["sb3_kwta/PuddleWorld-v0"]
    marker = tmp_path / "pwned"
    for name, change in (("typo", {"learning_rat": 0.01}), ("gadget", {"policy_kwargs": GADGET.format(marker)})):
        conf = tmp_path / f"{name}.yml"
        conf.write_text(yaml.safe_dump({"sb3_kwta/PuddleWorld-v0": {**entry, **change}}))
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "sb3_kwta.zoo",
                "train",
                "--algo",
                "sarsa",
                "--env",
                "sb3_kwta/PuddleWorld-v0",
                "-n",
                "100",
                "-f",
                str(tmp_path / "logs"),
                "--conf-file",
                str(conf),
            ],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        lines = result.stderr.strip().splitlines()
        assert result.returncode != 0 and len(lines) == 1 and "sb3_kwta.zoo: error" in lines[0], result.stderr
        assert ("learning_rat" if name == "typo" else "policy_kwargs") in lines[0]
    assert not marker.exists()


@pytest.mark.parametrize("n", ["0", "-5"])
def test_the_zoo_bridge_refuses_a_budget_below_one_instead_of_training_the_whole_yaml(n, tmp_path):
    pytest.importorskip("rl_zoo3")
    result = subprocess.run(
        [sys.executable, "-m", "sb3_kwta.zoo", "train", "--algo", "sarsa", "--env", "sb3_kwta/PuddleWorld-v0"]
        + ["-n", n, "-f", str(tmp_path / "logs")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode != 0 and "-n/--n-timesteps must be >= 1" in result.stderr
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").rglob("*.zip"))


def test_enjoy_on_a_gymnasium_task_without_pygame_runs_without_a_window(monkeypatch):
    pytest.importorskip("rl_zoo3")
    import importlib.util

    from sb3_kwta.zoo import zoo_arguments

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pygame" else real(name, *a))
    ns, _ = zoo_arguments("enjoy", ["--algo", "sarsa", "--env", "CartPole-v1", "-f", "logs"])
    assert ns.no_render


def test_train_takes_any_env_id_the_hyperparameter_files_have(tmp_path):
    result = sb3_kwta(
        "train", "--env", "CartPole-v1", "-n", "300", "--no-progress", "--out", tmp_path / "run", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    assert yaml.safe_load((tmp_path / "run" / "config.yml").read_text())["task"] == "CartPole-v1"
    evaluation = json.loads((tmp_path / "run" / "evaluation.json").read_text())
    assert evaluation["n_test_episodes"] == 10 and evaluation["test_steps"] >= 8  # CartPole lasts >= 8 steps
    line = one_line_error(sb3_kwta("train", "--env", "Pendulum-v1", "--out", tmp_path / "no", cwd=tmp_path))
    assert "unknown env 'Pendulum-v1'" in line and "CartPole-v1" in line and "Acrobot-v1" in line


def test_plot_train_on_a_headless_machine_saves_its_figure_and_says_where(tmp_path):
    pytest.importorskip("rl_zoo3")
    pytest.importorskip("seaborn")
    logs = tmp_path / "logs"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MPLBACKEND")}

    def zoo(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "sb3_kwta.zoo", *args],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )

    env_id = "sb3_kwta/PuddleWorld-v0"
    trained = zoo("train", "--algo", "sarsa", "--env", env_id, "-n", "3000", "-f", str(logs), "--eval-freq", "1000")
    assert trained.returncode == 0, trained.stderr
    plotted = zoo("plot_train", "-a", "sarsa", "-e", "sb3_kwta-PuddleWorld-v0", "-f", str(logs))
    assert plotted.returncode == 0, plotted.stderr
    assert "figures were saved" in plotted.stdout and (logs / "plot_train_1.png").stat().st_size > 0
    # one run: rl_zoo3's plot_from_file would stop on min() of an empty sequence
    summary = zoo("all_plots", "-a", "sarsa", "-e", "sb3_kwta-PuddleWorld-v0", "-f", str(logs), "-o", "res")
    assert summary.returncode == 0, summary.stderr
    single = zoo("plot_from_file", "-i", "res.pkl", "-l", "sarsa")
    lines = single.stderr.strip().splitlines()
    assert single.returncode != 0 and "needs at least 2 runs" in lines[-1] and "Traceback" not in single.stderr


def test_dqn_with_kwtapolicy_tunes_through_the_zoo_with_a_bare_policy_name(tmp_path):
    pytest.importorskip("rl_zoo3")
    pytest.importorskip("optuna")
    args = ["train", "--algo", "dqn", "--env", "sb3_kwta/PuddleWorld-v0", "-n", "600", "-f", str(tmp_path / "logs")]
    args += ["-optimize", "--n-trials", "1", "--n-startup-trials", "1"]
    args += ["-params", "policy:KWTAPolicy", "policy_kwargs:dict(net='kwta')", "learning_starts:100"]
    result = subprocess.run(
        [sys.executable, "-m", "sb3_kwta.zoo", *args], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "n_hidden:" in result.stdout and "k_ratio:" in result.stdout  # the best (only) trial's parameters
    assert "unexpected keyword" not in result.stderr and list((tmp_path / "logs" / "dqn").glob("report_*"))


def test_an_out_that_is_a_file_is_one_line_for_plot_and_demo(trained, tmp_path):
    (tmp_path / "file").write_text("mine")
    for args in (["plot", trained, "--out", tmp_path / "file"], ["demo", "--out", tmp_path / "file"]):
        line = one_line_error(sb3_kwta(*args, cwd=tmp_path))
        assert str(tmp_path / "file") in line
    assert (tmp_path / "file").read_text() == "mine"


def test_the_zoo_bridge_reports_a_bad_value_and_a_truncated_model_in_one_line(trained, tmp_path):
    pytest.importorskip("rl_zoo3")

    def zoo(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "sb3_kwta.zoo", *args], cwd=tmp_path, capture_output=True, text=True, timeout=600
        )

    train = ["train", "--algo", "sarsa", "--env", "sb3_kwta/PuddleWorld-v0", "-n", "100", "-f", str(tmp_path / "logs")]
    negative = zoo(*train, "-params", "learning_rate:-1")
    assert negative.returncode != 0 and "Traceback" not in negative.stderr
    assert "learning_rate must be a float > 0" in negative.stderr.strip().splitlines()[-1]
    content = (trained / "model.zip").read_bytes()
    (tmp_path / "cut.zip").write_bytes(content[: len(content) // 2])
    cut = zoo(*train, "-i", str(tmp_path / "cut.zip"))
    assert cut.returncode != 0 and "Traceback" not in cut.stderr
    assert "truncated" in cut.stderr.strip().splitlines()[-1]
