"""RL Baselines3 Zoo runs SARSA: ``python -m sb3_kwta.zoo <rl_zoo3 script> ...``.

The end-to-end tests run rl_zoo3's real scripts in subprocesses, as a zoo user would.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rl_zoo3")
optuna = pytest.importorskip("optuna")

from sb3_kwta import SARSA  # noqa: E402
from sb3_kwta.hyperparams_opt import convert_sarsa_params  # noqa: E402
from sb3_kwta.paper.run_config import eval_kwargs  # noqa: E402
from sb3_kwta.zoo import HYPERPARAMS_DIR, main, register, zoo_arguments  # noqa: E402

ENV = "sb3_kwta/PuddleWorld-v0"
RUN = "sb3_kwta-PuddleWorld-v0"  # the zoo's folder name for ENV ("/" -> "-")
REPO = Path(__file__).resolve().parent.parent


def run_zoo(
    *args: str, cwd: Path, python: str = sys.executable, check: bool = True, environ: dict | None = None
) -> subprocess.CompletedProcess:
    env = {**(os.environ if environ is None else environ), "MPLBACKEND": "Agg"}
    result = subprocess.run(
        [python, "-m", "sb3_kwta.zoo", *args], cwd=cwd, capture_output=True, text=True, timeout=600, env=env
    )
    if check:
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def latest_run(folder: Path) -> Path:
    return max(folder.glob(f"{RUN}_*"), key=lambda p: int(p.name.rsplit("_", 1)[1]))


def parsed(*args: str, command: str = "train"):
    return zoo_arguments(command, list(args))[0]


# --- the bridge's tables and defaults (rl_zoo3's own parsers) ----------------------------


def test_register_adds_sarsa_to_the_zoo_tables():
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    register()
    assert ALGOS["sarsa"] is SARSA
    assert "sarsa" in HYPERPARAMS_SAMPLER and "sarsa" in HYPERPARAMS_CONVERTER
    assert ALGOS["dqn"].__name__ == "DQN"  # the zoo's own entries stay


def test_train_reads_the_package_sarsa_yml_unless_a_file_is_given():
    assert parsed("--algo", "sarsa", "--env", ENV).conf_file == str(HYPERPARAMS_DIR / "sarsa.yml")
    assert parsed("--algo", "sarsa", "--env", ENV, "-conf", "mine.yml").conf_file == "mine.yml"
    # argparse's abbreviation of --conf-file is the user's file too
    assert parsed("--algo", "sarsa", "--env", ENV, "--conf", "mine.yml").conf_file == "mine.yml"


def test_dqn_falls_back_to_the_zoos_own_file_for_envs_the_package_does_not_list():
    assert parsed("--algo", "dqn", "--env", ENV).conf_file == str(HYPERPARAMS_DIR / "dqn.yml")
    assert "MountainCar-v0" not in yaml.safe_load((HYPERPARAMS_DIR / "dqn.yml").read_text())
    assert parsed("--algo", "dqn", "--env", "MountainCar-v0").conf_file is None  # rl_zoo3's dqn.yml


@pytest.mark.parametrize("optimize", ["-optimize", "--optimize-hyperparameters", "--optimize"])
def test_optimize_in_any_spelling_gets_a_shared_study_without_the_epsilon_callbacks(tmp_path, optimize):
    ns = parsed("--algo", "sarsa", "--env", ENV, f"-f{tmp_path}", optimize, "-n", "5000")
    assert ns.storage == f"sqlite:///{tmp_path / 'sarsa' / 'optuna.db'}"
    assert ns.study_name == "sarsa_sb3_kwta-PuddleWorld-v0_5000steps"
    assert ns.hyperparams["callback"] is None


def test_study_name_separates_budgets(tmp_path):
    names = {parsed("--algo", "sarsa", "--env", ENV, "-f", str(tmp_path), "-optimize", *n).study_name
             for n in ([], ["-n", "400"], ["-n", "800"])}  # fmt: skip
    assert names == {f"sarsa_{RUN}_3528000steps", f"sarsa_{RUN}_400steps", f"sarsa_{RUN}_800steps"}


def test_study_name_says_when_no_budget_is_known(tmp_path):
    conf = tmp_path / "no_budget.yml"
    conf.write_text(yaml.safe_dump({ENV: {"policy": "KWTAPolicy"}}))  # no n_timesteps, and no -n
    ns = parsed("--algo", "sarsa", "--env", ENV, "-f", str(tmp_path), "-optimize", "-conf", str(conf))
    assert ns.study_name == f"sarsa_{RUN}_default-budget"


@pytest.mark.parametrize("flag", ["-params", "--hyperparams", "--hyper"])
def test_users_hyperparams_survive_next_to_the_bridges_own(tmp_path, flag):
    ns = parsed("--algo", "sarsa", "--env", ENV, "-f", str(tmp_path), "-optimize", flag, "gamma:0.9", "n_envs:2")
    assert ns.hyperparams["gamma"] == 0.9 and ns.hyperparams["n_envs"] == 2 and ns.hyperparams["callback"] is None
    given = parsed("--algo", "sarsa", "--env", ENV, "-f", str(tmp_path), "-optimize", flag, "callback:[]")
    assert given.hyperparams["callback"] == []  # a callback the user asks for stays
    assert parsed("--algo", "sarsa", "--env", ENV, "-optimize", "--storage", "x.log").storage == "x.log"


def test_replaying_a_trial_of_a_study_that_is_not_there_says_which_studies_are(tmp_path):
    storage = f"sqlite:///{tmp_path / 'sarsa' / 'optuna.db'}"
    (tmp_path / "sarsa").mkdir()
    optuna.create_study(study_name="another", storage=storage)
    with pytest.raises(
        SystemExit, match=rf"no study 'sarsa_{RUN}_400steps' in sqlite:///.*studies there: \['another'\]"
    ):
        parsed("--algo", "sarsa", "--env", ENV, "-f", str(tmp_path), "-n", "400", "--trial-id", "0")


def test_joined_short_options_are_read_as_rl_zoo3_reads_them(tmp_path):
    ns = parsed("--algo", "sarsa", "--env", ENV, f"-f{tmp_path / 'logs2'}", "-optimize", "-n400")
    assert ns.log_folder == str(tmp_path / "logs2") and ns.n_timesteps == 400
    assert ns.storage == f"sqlite:///{tmp_path / 'logs2' / 'sarsa' / 'optuna.db'}"


def test_one_torch_thread_by_default_and_the_users_choice_otherwise():
    assert parsed("--algo", "sarsa", "--env", ENV).num_threads == 1
    assert parsed("--algo", "sarsa", "--env", ENV, "--num-threads", "2").num_threads == 2
    assert parsed("--algo", "sarsa", "--env", ENV, "-f", "x", command="enjoy").num_threads == 1


def test_our_envs_log_success_in_the_monitor_files():
    assert (
        parsed("--algo", "sarsa", "--env", ENV).hyperparams["monitor_kwargs"] == "dict(info_keywords=('is_success',))"
    )
    assert parsed("--algo", "dqn", "--env", "CartPole-v1").hyperparams is None


@pytest.mark.parametrize("command", ["enjoy", "record_video"])
def test_replays_on_our_envs_do_not_open_a_window(command, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: object() if name == "pygame" else real(name, *a))
    assert parsed("--algo", "sarsa", "--env", ENV, command=command).no_render
    # Gymnasium's own tasks keep their window where pygame is installed
    assert not parsed("--algo", "dqn", "--env", "CartPole-v1", command=command).no_render


@pytest.mark.parametrize("argv", [["--help"], ["-h"]])
def test_help_prints_the_usage_and_exits_with_status_0(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 0
    assert "usage: python -m sb3_kwta.zoo {train,enjoy," in capsys.readouterr().out


@pytest.mark.parametrize(("argv", "given"), [([], "a command is needed"), (["fly"], "unknown command 'fly'")])
def test_a_missing_or_unknown_command_is_one_line_naming_the_commands(argv, given, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2  # as argparse's usage errors
    assert capsys.readouterr().err == (
        f"sb3_kwta.zoo: error: {given}; allowed: train, enjoy, record_video, record_training, plot_train, "
        "plot_from_file, all_plots (python -m sb3_kwta.zoo --help)\n"
    )


def assert_one_line_exit(capsys, pattern: str) -> None:
    """The bridge's own errors: one line on stderr, status 2."""
    err = capsys.readouterr().err.strip()
    assert re.search(pattern, err) and len(err.splitlines()) == 1, err


def test_plots_without_seaborn_name_the_extra_that_installs_it(monkeypatch, capsys):
    for name in [m for m in sys.modules if m.startswith("rl_zoo3.plots")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "seaborn", None)  # import seaborn -> ImportError
    with pytest.raises(SystemExit) as exit_info:
        main(["plot_train", "-a", "sarsa", "-e", ENV, "-f", "logs"])
    assert exit_info.value.code == 2
    assert_one_line_exit(capsys, r"seaborn.*pip install 'sb3-kwta\[zoo\]'")


@pytest.mark.parametrize("command", ["record_video", "record_training"])
def test_record_scripts_without_rl_zoo3_name_the_extra_that_installs_it(monkeypatch, command, capsys):
    for name in [m for m in sys.modules if m == "rl_zoo3" or m.startswith("rl_zoo3.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rl_zoo3", None)  # import rl_zoo3 -> ImportError
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--algo", "sarsa", "--env", ENV, "-f", "logs"])
    assert exit_info.value.code == 2
    assert_one_line_exit(capsys, r"rl_zoo3.*pip install 'sb3-kwta\[zoo\]'")


def test_record_training_without_ffmpeg_says_what_is_missing(monkeypatch, capsys):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(SystemExit) as exit_info:
        main(["record_training", "--algo", "sarsa", "--env", ENV, "-f", "logs"])
    assert exit_info.value.code == 2
    assert_one_line_exit(capsys, "ffmpeg program, which is not on PATH")


# --- train, enjoy, videos, plots: rl_zoo3's real scripts -----------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A zoo run folder: 1000 steps of SARSA on puddle world, evaluations and two checkpoints."""
    cwd = tmp_path_factory.mktemp("zoo")
    out = run_zoo(
        "train", "--algo", "sarsa", "--env", ENV, "-n", "1000", "-f", "logs", "--seed", "3",
        "--eval-freq", "500", "--eval-episodes", "1", "--save-freq", "500", "--verbose", "0", cwd=cwd,
    ).stdout  # fmt: skip
    assert "Loading hyperparameters from: " + str(HYPERPARAMS_DIR / "sarsa.yml") in out
    return cwd


def test_zoo_trains_sarsa_into_its_usual_folder(trained):
    run = trained / "logs" / "sarsa" / f"{RUN}_1"
    for name in (f"{RUN}.zip", "best_model.zip", "evaluations.npz", "0.monitor.csv", "rl_model_500_steps.zip"):
        assert (run / name).is_file(), name
    for name in ("config.yml", "args.yml", "command.txt"):
        assert (run / RUN / name).is_file(), name
    model = SARSA.load(run / f"{RUN}.zip")
    assert model.num_timesteps == 1000
    assert model.policy.n_hidden == 220 and model.policy.n_bins == 20  # from hyperparams/sarsa.yml
    assert model.lr_schedule(1.0) == 0.005


def test_training_continues_from_a_trained_agent(trained, tmp_path):
    start = trained / "logs" / "sarsa" / f"{RUN}_1" / f"{RUN}.zip"
    out = run_zoo("train", "--algo", "sarsa", "--env", ENV, "-n", "80", "-f", str(tmp_path), "-i", str(start),
                  "--eval-freq", "-1", "--verbose", "0", cwd=trained).stdout  # fmt: skip
    assert "Loading pretrained agent" in out
    before, after = SARSA.load(start), SARSA.load(latest_run(tmp_path / "sarsa") / f"{RUN}.zip")
    assert after.num_timesteps == 80 and after._n_updates == before._n_updates + 80


def test_enjoy_replays_a_trained_sarsa(trained):
    replay = run_zoo("enjoy", "--algo", "sarsa", "--env", ENV, "-f", "logs", "-n", "160", cwd=trained)
    assert "Mean reward:" in replay.stdout


def test_monitor_files_have_success_and_plot_train_plots_it(trained):
    monitor = (trained / "logs" / "sarsa" / f"{RUN}_1" / "0.monitor.csv").read_text().splitlines()
    assert monitor[1].split(",") == ["r", "l", "t", "is_success"]
    out = run_zoo("plot_train", "-a", "sarsa", "-e", RUN, "-f", "logs", "-y", "success", "-w", "1", cwd=trained)
    assert "No data available" not in out.stdout


def test_record_video_of_a_trained_sarsa(trained, tmp_path):
    run_zoo("record_video", "--algo", "sarsa", "--env", ENV, "-f", "logs", "-n", "20", "-o", str(tmp_path), cwd=trained)
    videos = list(tmp_path.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


@pytest.mark.slow
def test_record_training_joins_the_videos_of_every_checkpoint(trained, tmp_path):
    ffmpeg = shutil.which("ffmpeg")
    env_path = os.environ["PATH"]
    if ffmpeg is None:  # the ffmpeg that moviepy ships, under the name record_training calls
        imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
        (tmp_path / "bin").mkdir()
        (tmp_path / "bin" / "ffmpeg").symlink_to(imageio_ffmpeg.get_ffmpeg_exe())
        env_path = f"{tmp_path / 'bin'}{os.pathsep}{env_path}"
    result = subprocess.run(
        [sys.executable, "-m", "sb3_kwta.zoo", "record_training", "--algo", "sarsa", "--env", ENV,
         "-f", "logs", "-n", "10", "-o", str(tmp_path / "videos")],
        cwd=trained, capture_output=True, text=True, timeout=600, env={**os.environ, "PATH": env_path},
    )  # fmt: skip
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert (tmp_path / "videos" / "training.mp4").stat().st_size > 0


def test_dqn_on_a_gymnasium_env_uses_the_zoos_tuned_entry(tmp_path):
    out = run_zoo(
        "train", "--algo", "dqn", "--env", "MountainCar-v0", "-n", "200", "-f", "logs",
        "--eval-freq", "-1", "--verbose", "0", cwd=tmp_path,
    ).stdout  # fmt: skip
    assert "rl_zoo3/hyperparams/dqn.yml" in out.split("Loading hyperparameters from: ")[1].splitlines()[0]


@pytest.mark.parametrize("env_id", ["MountainCar-v0", "Acrobot-v1", "CartPole-v1"])
def test_the_gymnasium_entries_tell_the_callbacks_when_the_goal_is_reached(env_id):
    """The shipped sarsa.yml wraps Gymnasium's tasks (through rl_zoo3's own env_wrapper reader) so that
    info["is_success"] marks the goal: AcrobotEpsilon decays only on it."""
    import gymnasium as gym
    from rl_zoo3.utils import get_wrapper_class

    from sb3_kwta.envs.wrappers import GOAL_END

    entry = yaml.safe_load((HYPERPARAMS_DIR / "sarsa.yml").read_text())[env_id]
    assert entry["env_wrapper"] == [{"sb3_kwta.envs.wrappers.GoalInfo": {"goal_end": GOAL_END[env_id]}}]
    env = get_wrapper_class(entry)(gym.make(env_id, max_episode_steps=5))
    env.reset(seed=0)
    if env_id == "CartPole-v1":  # lasting to the time limit is the goal
        infos = [env.step(i % 2)[4] for i in range(5)]
        assert [i.get("is_success") for i in infos] == [None] * 4 + [True]
        return
    env.step(0)  # an episode that only times out is no success
    infos = [env.step(0)[4] for _ in range(4)]
    assert infos[-1]["is_success"] is False
    env.reset(seed=0)
    if env_id == "Acrobot-v1":
        env.unwrapped.state = np.array([np.pi, 0.0, 0.0, 0.0])  # both links up: the next step ends there
    else:
        env.unwrapped.state = np.array([0.55, 0.05])  # just left of the flag, moving right
    _, _, terminated, _, info = env.step(2 if env_id == "MountainCar-v0" else 1)
    assert terminated and info["is_success"] is True


@pytest.mark.parametrize("env_id", ["CartPole-v1", "MountainCar-v0", "Acrobot-v1"])
def test_zoo_trains_sarsa_on_a_gymnasium_task_with_the_shipped_entry(tmp_path, env_id):
    run_zoo("train", "--algo", "sarsa", "--env", env_id, "-n", "300", "-f", "logs", "--eval-freq", "-1",
            "--verbose", "0", cwd=tmp_path)  # fmt: skip
    run = max((tmp_path / "logs" / "sarsa").glob(f"{env_id}_*"))
    model = SARSA.load(run / f"{env_id}.zip")
    kwargs = eval_kwargs(yaml.safe_load((HYPERPARAMS_DIR / "sarsa.yml").read_text())[env_id]["policy_kwargs"])
    assert model.num_timesteps == 300
    assert model.policy.n_hidden == kwargs["n_hidden"] and model.policy.low == kwargs["low"]


# --- tuning and replaying a trial ----------------------------------------------------------


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> tuple[Path, str, str]:
    """A two-trial SARSA study in the bridge's default storage and study name. The option is
    abbreviated as argparse allows (rl_zoo3's --optimize-hyperparameters): the bridge must still
    see it, or the study would not be in the default storage that the tests below open."""
    cwd = tmp_path_factory.mktemp("study")
    run_zoo(
        "train", "--algo", "sarsa", "--env", ENV, "-n", "400", "-f", "logs", "--optimize-hyper",
        "--n-trials", "2", "--n-evaluations", "1", "--eval-episodes", "1", "--no-optim-plots", "--seed", "0", cwd=cwd,
    )  # fmt: skip
    return cwd, f"sqlite:///{cwd / 'logs' / 'sarsa' / 'optuna.db'}", f"sarsa_{RUN}_400steps"


@pytest.mark.parametrize("trial_id", [0, 1])  # 0: rl_zoo3 reads a trial id of 0 as "none" unless the bridge helps
def test_replaying_a_trial_trains_with_its_parameters_and_exploration_schedule(study, trial_id):
    cwd, storage, name = study
    trial = optuna.load_study(study_name=name, storage=storage).trials[trial_id]
    run_zoo("train", "--algo", "sarsa", "--env", ENV, "-n", "400", "-f", "logs", "--trial-id", str(trial_id),
            "--eval-freq", "-1", "--verbose", "0", cwd=cwd)  # fmt: skip
    run = latest_run(cwd / "logs" / "sarsa")
    model = SARSA.load(run / f"{RUN}.zip")
    assert model.policy.n_hidden == trial.params["n_hidden"] and model.policy.q == trial.params["q"]
    assert model.exploration_initial_eps == trial.params["exploration_initial_eps"]
    assert model.exploration_final_eps == trial.params["exploration_final_eps"]
    # the tuned linear schedule ran, not the YAML's PuddleWorldEpsilon (which holds 0.1)
    assert (
        model.exploration_rate == pytest.approx(model.exploration_schedule(model._current_progress_remaining))
        and model.exploration_rate != 0.1
    )
    config = yaml.unsafe_load((run / RUN / "config.yml").read_text())
    assert dict(config)["callback"] is None


NAN_ENV = """
import gymnasium as gym
import numpy as np


class NanRewardEnv(gym.Env):
    observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), float("nan"), False, False, {}


gym.register("NanReward-v0", entry_point=NanRewardEnv, max_episode_steps=20)
"""


def test_a_diverging_trial_is_pruned_and_reported_and_the_study_goes_on(tmp_path):
    # a NaN reward makes the first TD error NaN: SARSA raises DivergenceError at once
    (tmp_path / "nan_env.py").write_text(NAN_ENV)
    conf = tmp_path / "nan.yml"
    conf.write_text(yaml.safe_dump({"NanReward-v0": {"n_timesteps": 100, "policy": "KWTAPolicy"}}))
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.create_study(study_name="nan", storage=storage, direction="maximize")
    study.tell(study.ask(), 0.0)  # a finished trial, so the zoo's final report has a best trial
    result = run_zoo(
        "train", "--algo", "sarsa", "--env", "NanReward-v0", "--gym-packages", "nan_env", "-conf", str(conf),
        "-n", "100", "-f", "logs", "-optimize", "--n-trials", "2", "--n-evaluations", "1", "--eval-episodes", "1",
        "--no-optim-plots", "--storage", storage, "--study-name", "nan", "--seed", "0", cwd=tmp_path,
    )  # fmt: skip
    assert "SARSA diverged at timestep 1" in result.stdout  # rl_zoo3 prints the error and the sampled values
    assert "Sampled hyperparams:" in result.stdout
    trials = optuna.load_study(study_name="nan", storage=storage).trials
    # both new trials diverge: each is pruned, and the second still runs after the first
    assert [t.state for t in trials] == [optuna.trial.TrialState.COMPLETE] + [optuna.trial.TrialState.PRUNED] * 2


def test_a_study_whose_every_trial_diverges_ends_with_a_message_not_a_traceback(tmp_path):
    (tmp_path / "nan_env.py").write_text(NAN_ENV)
    conf = tmp_path / "nan.yml"
    conf.write_text(yaml.safe_dump({"NanReward-v0": {"n_timesteps": 100, "policy": "KWTAPolicy"}}))
    result = run_zoo(
        "train", "--algo", "sarsa", "--env", "NanReward-v0", "--gym-packages", "nan_env", "-conf", str(conf),
        "-n", "100", "-f", "logs", "-optimize", "--n-trials", "1", "--n-evaluations", "1", "--eval-episodes", "1",
        "--no-optim-plots", "--seed", "0", cwd=tmp_path, check=False,
    )  # fmt: skip
    assert result.returncode != 0
    assert "no trial of the study completed" in result.stderr
    assert "Traceback" not in result.stderr


def test_tuning_keeps_the_entrys_policy_kwargs_low_high_and_net(tmp_path):
    # CartPole's observation space is unbounded: the Gaussian code needs low/high from the entry
    conf = tmp_path / "cartpole.yml"
    conf.write_text(yaml.safe_dump({"CartPole-v1": {
        "n_timesteps": 300, "policy": "KWTAPolicy",
        "policy_kwargs": "dict(net='regular', low=[-2.4, -3.0, -0.21, -3.5], high=[2.4, 3.0, 0.21, 3.5])",
    }}))  # fmt: skip
    run_zoo("train", "--algo", "sarsa", "--env", "CartPole-v1", "-conf", str(conf), "-n", "300", "-f", "logs",
            "-optimize", "--n-trials", "1", "--n-evaluations", "1", "--eval-episodes", "1", "--no-optim-plots",
            "--seed", "0", cwd=tmp_path)  # fmt: skip
    study = optuna.load_study(
        study_name="sarsa_CartPole-v1_300steps", storage=f"sqlite:///{tmp_path / 'logs/sarsa/optuna.db'}"
    )
    trial = study.trials[0]
    assert trial.state == optuna.trial.TrialState.COMPLETE
    assert "k_ratio" not in trial.params and "n_hidden" in trial.params  # the Regular network's arguments
    rebuilt = convert_sarsa_params(trial.params, {"net": "regular", "low": [-2.4], "high": [2.4]})
    assert rebuilt["policy_kwargs"]["low"] == [-2.4] and rebuilt["policy_kwargs"]["net"] == "regular"


# --- a real (non-editable) install -----------------------------------------------------------


@pytest.mark.slow
def test_an_installed_wheel_finds_its_hyperparameter_files(tmp_path):
    pytest.importorskip("setuptools")  # the wheel is built offline, with this environment's setuptools
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation", "-w", str(wheels), "-q"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    # A fresh venv that sees this environment's packages (torch, SB3, rl_zoo3) through a .pth
    # line, but not its editable install of sb3_kwta (a .pth line adds a folder without
    # running the .pth files inside it).
    target = tmp_path / "venv"
    venv.create(target, with_pip=False)
    site = next(target.glob("lib/python*/site-packages"))
    here = next(p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir())
    (site / "outer.pth").write_text(here + "\n")
    python = str(target / "bin" / "python")
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--ignore-installed", "-q",
         str(next(wheels.glob("sb3_kwta-*.whl")))],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert install.returncode == 0, install.stderr[-3000:]
    work = tmp_path / "work"
    work.mkdir()
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # nothing but the installed copy
    where = subprocess.run([python, "-c", "import sb3_kwta, sys; print(sb3_kwta.__file__)"], cwd=work,
                           capture_output=True, text=True, env=clean)  # fmt: skip
    assert where.stdout.strip().startswith(str(site)), where.stdout + where.stderr

    out = run_zoo("train", "--algo", "sarsa", "--env", ENV, "-n", "200", "-f", "logs", "--eval-freq", "-1",
                  "--verbose", "0", cwd=work, python=python, environ=clean).stdout  # fmt: skip
    assert f"Loading hyperparameters from: {site / 'sb3_kwta' / 'hyperparams' / 'sarsa.yml'}" in out
    cli = subprocess.run(
        [str(target / "bin" / "sb3-kwta"), "train", "--algo", "sarsa", "--env", "puddle_world", "--net", "linear",
         "--n-episodes", "2", "--out", "run"],
        cwd=work, capture_output=True, text=True, timeout=600, env=clean,
    )  # fmt: skip
    assert cli.returncode == 0, cli.stdout[-3000:] + cli.stderr[-3000:]
    assert (work / "run" / "model.zip").is_file()


@pytest.mark.parametrize(("net", "tuned"), [("linear", {"n_bins"}), ("regular", {"n_hidden", "n_bins"}),
                                            ("kwta", {"n_hidden", "k_ratio", "q", "n_bins"})])  # fmt: skip
def test_sampler_tunes_the_entrys_network_and_keeps_its_other_policy_kwargs(net, tuned):
    from sb3_kwta.hyperparams_opt import sample_sarsa_params

    base = {"net": net, "low": [0.0, 0.0], "high": [1.0, 1.0], "shunt": 2.0, "k": 5}
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    kwargs = sample_sarsa_params(trial, 0, 1, {}, policy_kwargs=base)
    network_args = set(trial.params) & {"n_hidden", "k_ratio", "q", "n_bins"}
    assert network_args == tuned
    policy_kwargs = kwargs["policy_kwargs"]
    assert policy_kwargs["net"] == net and policy_kwargs["low"] == [0.0, 0.0] and policy_kwargs["shunt"] == 2.0
    assert ("k" in policy_kwargs) == (net != "kwta")  # a fixed k would override the tuned k_ratio
    assert convert_sarsa_params(trial.params, base) == kwargs


# --- issue 27, found by trying every case as a user ----------------------------------------


@pytest.mark.parametrize("option", ["-params", "--env-kwargs", "--eval-env-kwargs"])
def test_options_rl_zoo3_evaluates_are_parsed_first_and_run_no_code(tmp_path, option):
    marker = tmp_path / "MARKER"
    gadget = f"__import__('os').system('touch {marker}')"
    result = run_zoo(
        "train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-f", str(tmp_path / "logs"), option, f"x:{gadget}",
        cwd=tmp_path, check=False,
    )  # fmt: skip
    assert result.returncode == 2 and not marker.exists()
    assert result.stderr.strip().splitlines() == [
        f"sb3_kwta.zoo: error: {option} x: calling __import__('os').system is not allowed in \"{gadget}\"; "
        + result.stderr.split("; ", 1)[1].strip()
    ]
    assert "Traceback" not in result.stderr


def test_dqn_with_the_bare_kwta_policy_name_drops_the_entrys_net_arch(tmp_path):
    result = run_zoo(
        "train", "--algo", "dqn", "--env", ENV, "-n", "100", "-f", str(tmp_path / "logs"), "-params",
        "policy:KWTAPolicy", cwd=tmp_path,
    )  # fmt: skip
    assert "KWTAPolicy takes no net_arch; dropped net_arch=[256, 256]" in result.stdout
    assert list((tmp_path / "logs" / "dqn").glob(f"{RUN}_*/{ENV.replace('/', '-')}.zip")) or list(
        (tmp_path / "logs" / "dqn").rglob("*.zip")
    )


def test_the_bridges_one_line_errors_exit_with_status_2(tmp_path):
    result = run_zoo("train", "--algo", "sarsa", "--env", ENV, "-n", "0", cwd=tmp_path, check=False)
    assert result.returncode == 2
    assert result.stderr.strip().startswith("sb3_kwta.zoo: error:") and len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-f", "afile"],
            "afile is a file where a folder is needed (for afile/sarsa)",
        ),
        (["plot_from_file", "-i", "nothere.pkl"], "No such file or directory: nothere.pkl"),
        (["enjoy", "--algo", "sarsa", "--env", ENV, "-f", "empty"], "The empty/sarsa folder was not found"),
        (["train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-i", "no.zip"], "trained_agent must be a valid path"),
        (
            ["train", "--algo", "dqn", "--env", ENV, "-n", "50", "-params", "learning_rat:0.1"],
            "unknown key(s) learning_rat",
        ),
        (
            ["train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-params", "learning_rate:fast"],
            "the name fast is not",
        ),
    ],
)
def test_path_and_value_mistakes_through_the_bridge_are_one_line(tmp_path, args, message):
    (tmp_path / "afile").touch()
    (tmp_path / "empty").mkdir()
    result = run_zoo(*args, cwd=tmp_path, check=False)
    assert result.returncode == 2, result.stderr[-2000:]
    err = result.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sb3_kwta.zoo: error:") and message in err[0], err


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"learning_rate": "fast"}, "learning_rate of the sb3_kwta/PuddleWorld-v0 entry of conf.yml must be a number"),
        (
            {"gamma": [0.9, 0.8]},
            "gamma of the sb3_kwta/PuddleWorld-v0 entry of conf.yml must be a number, got [0.9, 0.8]",
        ),
        ({"n_envs": "two"}, "n_envs of the sb3_kwta/PuddleWorld-v0 entry of conf.yml must be an integer >= 1"),
        ({"env_kwargs": 5}, "env_kwargs of the sb3_kwta/PuddleWorld-v0 entry of conf.yml must be a dict, got 5"),
        ({"policy_kwargs": "[1, 2]"}, "policy_kwargs of the sb3_kwta/PuddleWorld-v0 entry of conf.yml must be a dict"),
    ],
)
def test_a_wrong_type_in_a_conf_file_is_one_line_before_anything_runs(tmp_path, change, message):
    entry = {**yaml.safe_load((HYPERPARAMS_DIR / "sarsa.yml").read_text())[ENV], **change}
    (tmp_path / "conf.yml").write_text(yaml.safe_dump({ENV: entry}))
    result = run_zoo(
        "train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-f", "logs", "--conf-file", "conf.yml",
        cwd=tmp_path, check=False,
    )  # fmt: skip
    assert result.returncode == 2
    err = result.stderr.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "logs").exists()


# --- issue 27: one line naming the parameter, nothing written --------------------------------


def one_line_zoo_error(result: subprocess.CompletedProcess) -> str:
    """The bridge's error: exactly one line on stderr, status 2, no traceback."""
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-3000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sb3_kwta.zoo: error: "), result.stderr[-3000:]
    return lines[0]


@pytest.mark.parametrize("where", ["conf", "params"])
def test_a_misspelt_policy_kwargs_key_is_named_with_the_allowed_ones(tmp_path, where):
    train = ["train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-f", "logs"]
    if where == "conf":
        entry = {
            **yaml.safe_load((HYPERPARAMS_DIR / "sarsa.yml").read_text())[ENV],
            "policy_kwargs": "dict(n_hiden=10)",
        }
        (tmp_path / "conf.yml").write_text(yaml.safe_dump({ENV: entry}))
        train += ["--conf-file", "conf.yml"]
    else:
        train += ["-params", "policy_kwargs:dict(n_hiden=10)"]
    line = one_line_zoo_error(run_zoo(*train, cwd=tmp_path, check=False))
    source = "-params" if where == "params" else f"the {ENV} entry of conf.yml"
    assert line.startswith(f"sb3_kwta.zoo: error: policy_kwargs of {source}: unknown key(s) n_hiden for KWTAPolicy; ")
    assert "allowed: bias, code, hidden_lr_scale, high, " in line and " n_hidden, " in line
    assert not (tmp_path / "logs").exists()


@pytest.mark.skipif(importlib.util.find_spec("pygame") is not None, reason="pygame is installed here")
def test_record_video_of_a_gymnasium_task_without_pygame_says_pygame_is_needed(tmp_path):
    line = one_line_zoo_error(
        run_zoo("record_video", "--algo", "dqn", "--env", "CartPole-v1", "-f", "logs", "-n", "10", cwd=tmp_path,
                check=False)
    )  # fmt: skip
    assert line == (
        "sb3_kwta.zoo: error: record_video draws the frames of CartPole-v1 with pygame, which is not installed: "
        "pip install pygame (or replay it without frames: enjoy --no-render)"
    )


def test_a_run_the_algorithm_refuses_leaves_no_log_folder(tmp_path):
    (tmp_path / "kept").mkdir()
    for folder in ("logs", "kept"):
        result = run_zoo(
            "train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-f", folder, "-params", "learning_rate:-1",
            cwd=tmp_path, check=False,
        )  # fmt: skip
        assert one_line_zoo_error(result).endswith("learning_rate must be a float > 0 or a schedule, got -1")
    assert not (tmp_path / "logs").exists()  # rl_zoo3 had made logs/sarsa/<run>_1/0.monitor.csv
    assert list((tmp_path / "kept").iterdir()) == []  # the folder the user had stays


def test_a_trained_agent_of_another_algorithm_is_refused_in_one_line(tmp_path):
    from stable_baselines3 import DQN

    SARSA("KWTAPolicy", ENV, policy_kwargs={"n_hidden": 20}).save(tmp_path / "sarsa.zip")
    DQN("MlpPolicy", ENV, buffer_size=100).save(tmp_path / "dqn.zip")
    for algo, other in (("sarsa", "dqn"), ("dqn", "sarsa")):
        result = run_zoo(
            "train", "--algo", algo, "--env", ENV, "-n", "50", "-f", "logs", "-i", f"{other}.zip",
            cwd=tmp_path, check=False,
        )  # fmt: skip
        held = "dqn or qrdqn" if other == "dqn" else "sarsa"
        assert one_line_zoo_error(result) == (
            f"sb3_kwta.zoo: error: -i/--trained-agent {other}.zip holds a model of --algo {held}, not {algo}: "
            f"give that --algo, or a model trained with --algo {algo}"
        )
    assert not (tmp_path / "logs").exists()


def test_replaying_a_trial_from_a_storage_file_that_does_not_exist_creates_none(tmp_path):
    for storage in ([], ["--storage", "sqlite:///nothere.db"], ["--storage", "nothere.log"]):
        result = run_zoo(
            "train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-f", "logs", "--trial-id", "0", *storage,
            cwd=tmp_path, check=False,
        )  # fmt: skip
        database = storage[1].partition("sqlite:///")[2] or storage[1] if storage else "logs/sarsa/optuna.db"
        assert one_line_zoo_error(result).startswith(
            f"sb3_kwta.zoo: error: --trial-id 0: no study database {database} (--storage "
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no empty database, no folder


TRAIN = ["train", "--algo", "sarsa", "--env", ENV, "-n", "50", "-f", "logs"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["train", "--algo", "nope", "--env", ENV],
            "python -m sb3_kwta.zoo train: error: argument --algo: invalid choice: 'nope' (choose from 'a2c', ",
        ),
        (["train", "--algo", "sarsa", "--env", "CartPol-v1"], "--env CartPol-v1: no such environment in Gymnasium's"),
        (
            ["train", "--algo", "sarsa", "--env", "Pendulum-v1"],
            f"--env Pendulum-v1: no entry in {HYPERPARAMS_DIR / 'sarsa.yml'}; it has entries for sb3_kwta/PuddleWorld-v0",
        ),
        ([*TRAIN, "--conf-file", "broken.yml"], "broken.yml is not valid YAML: while parsing a flow sequence: "),
        ([*TRAIN, "--env-kwargs", "max_steps:0"], f"bad env_kwargs for {ENV}: max_steps must be an integer >= 1"),
        ([*TRAIN, "-optimize", "--n-trials", "0"], "--n-trials must be >= 1, got 0"),
        ([*TRAIN, "--n-eval-envs", "0"], "--n-eval-envs must be >= 1, got 0"),
        ([*TRAIN, "--algo", "dqn", "-params", "buffer_size:-1"], "buffer_size of -params must be >= 1, got -1"),
        ([*TRAIN, "--algo", "dqn", "-params", "learning_rate:-1"], "sb3_kwta.zoo: error: Invalid learning rate: -1.0"),
        (["enjoy", "--algo", "sarsa", "--env", ENV, "-f", "logs", "-n", "0"], "-n/--n-timesteps must be >= 1, got 0"),
        (["record_video", "--algo", "sarsa", "--env", ENV, "-n", "-1"], "-n/--n-timesteps must be >= 1, got -1"),
    ],
)
def test_usage_env_and_count_mistakes_through_the_bridge_are_one_line(tmp_path, args, message):
    (tmp_path / "broken.yml").write_text(f"{ENV}:\n  gamma: [0.9\n")
    result = run_zoo(*args, cwd=tmp_path, check=False)
    assert result.returncode == 2, result.stderr[-3000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.yml"]  # no log folder, no study
