"""Learning benchmark: SARSA (Linear / Regular / kWTA) against SB3's DQN and PPO.

The question of an SB3 user: on Gymnasium's ``CartPole-v1``, ``MountainCar-v0`` and
``Acrobot-v1`` (and on the paper's three tasks), how does SARSA with a kWTA network compare
with the RL Zoo's tuned DQN, per env step and per CPU second, and is the difference real?
Measured the way the zoo does:

- every run is one seed of one (task, agent) at the zoo's DQN step budget, read from
  rl_zoo3's own ``dqn.yml`` (``CartPole-v1`` 5e4, ``MountainCar-v0`` 1.2e5, ``Acrobot-v1``
  1e5; the paper's tasks: ``hyperparams/dqn.yml``); PPO gets the same budget (the zoo
  trains its PPO 2-10x longer: an equal-steps comparison);
- SB3's ``EvalCallback``: deterministic, a separate eval env (own seed), 10 episodes, every
  5 % of the budget (20 evaluations); per evaluation we also keep the CPU seconds of
  training so far (``time.process_time()`` of the process, evaluations excluded);
- DQN and PPO hyperparameters are rl_zoo3's entries, preprocessed by rl_zoo3's own
  ``ExperimentManager`` helpers (schedules, ``normalize``); SARSA's are
  ``hyperparams/sarsa.yml`` (the paper's settings, untuned) or the best trial of an Optuna
  study run through the project's zoo bridge (``sarsa-kwta-tuned``, kept apart);
- aggregates over the three Gymnasium tasks (IQM, optimality gap, performance profiles) of
  scores normalised so that a uniform-random policy is 0 and the zoo's published DQN score
  is 1, with stratified-bootstrap 95 % CIs (runs resampled within each task; rliable's
  method, written here with numpy: rliable 1.2 does not import next to pandas 3).

Commands (see ``benchmarks/README.md``)::

    python benchmarks/learning.py run [--max-runs N] [--commit]   # resumable queue
    python benchmarks/learning.py report                          # tables, figures, README
    python benchmarks/learning.py queue                           # what is left, in order

Each finished run writes ``results/learning/runs/<task>/<agent>/seed<k>.json`` (atomic);
``run`` skips runs whose file exists, so a killed runner loses at most the run under way.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import types
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
OUT = HERE / "results" / "learning"
SARSA_YML = REPO / "hyperparams" / "sarsa.yml"
PROJECT_DQN_YML = REPO / "hyperparams" / "dqn.yml"

#: The zoo's published DQN scores (rl-baselines3-zoo, benchmark.md: one run each, mean return
#: of its evaluation) and, where the zoo publishes one, its PPO score; the thresholds of
#: "steps / CPU seconds to the zoo's DQN score".
ZOO_DQN_SCORE = {"CartPole-v1": 500.0, "MountainCar-v0": -100.8, "Acrobot-v1": -76.6}
ZOO_DQN_SCORE_STD = {"CartPole-v1": 0.0, "MountainCar-v0": 9.9, "Acrobot-v1": 11.8}
#: The zoo's published PPO scores (same table: mean, std, training steps), for the PPO rows.
ZOO_PPO_SCORE = {
    "CartPole-v1": (500.0, 0.0, "100k"),
    "MountainCar-v0": (-110.4, 19.5, "1M"),
    "Acrobot-v1": (-73.5, 18.2, "1M"),
}

GYM_TASKS = ("CartPole-v1", "MountainCar-v0", "Acrobot-v1")
PAPER_TASKS = ("sb3_kwta/PuddleWorld-v0", "sb3_kwta/MountainCar-v0", "sb3_kwta/Acrobot-v0")
TASKS = (*GYM_TASKS, *PAPER_TASKS)
#: The zoo entry whose DQN/PPO settings a paper task takes (as hyperparams/dqn.yml does).
ZOO_ENTRY_OF = {
    "sb3_kwta/PuddleWorld-v0": "Acrobot-v1",
    "sb3_kwta/MountainCar-v0": "MountainCar-v0",
    "sb3_kwta/Acrobot-v0": "Acrobot-v1",
}

#: agent -> (algorithm, SARSA network, seeds wanted)
AGENTS: dict[str, tuple[str, str | None, int]] = {
    "sarsa-kwta": ("sarsa", "kwta", 10),
    "dqn": ("dqn", None, 10),
    "ppo": ("ppo", None, 5),
    "sarsa-regular": ("sarsa", "regular", 5),
    "sarsa-linear": ("sarsa", "linear", 5),
    "sarsa-kwta-tuned": ("sarsa", "kwta", 10),
    "sarsa-tile-lambda": ("sarsa", "linear", 10),
    "sarsa-linear-lambda": ("sarsa", "linear", 10),
    "sarsa-regular-lambda": ("sarsa", "regular", 10),
    "sarsa-kwta-lambda": ("sarsa", "kwta", 10),
    "sarsa-kwta-frozen-lambda": ("sarsa", "kwta", 10),
}
#: Beyond the paper (issue 23), on Gymnasium's tasks only: the textbook's Sarsa(lambda)
#: (Sutton & Barto, ch. 10 and 12). Hand-set from single-seed probes, not tuned.
LAMBDA_AGENTS = (
    "sarsa-tile-lambda",
    "sarsa-linear-lambda",
    "sarsa-regular-lambda",
    "sarsa-kwta-lambda",
    "sarsa-kwta-frozen-lambda",
)
#: The moonshot's kWTA code (issue 23): ``kwta_locality.py``'s ``frozen-sparser``, the best of its 13
#: variants in a 3-seed pilot (IQM 0.93 over its 9 runs; chosen after seeing them, so exploratory):
#: the hidden layer frozen at its random initialisation, so the code stays local; 2000 units with
#: 20 winners (chance overlap 1 %); zeroed losers and no bias, so an update reaches only the
#: winners' head weights.
FROZEN_KWTA = dict(zero_losers=True, bias=False, hidden_lr_scale=0.0, n_hidden=2000, k_ratio=0.01)
AGENT_LABEL = {
    "sarsa-kwta": "SARSA kWTA (paper settings, untuned)",
    "sarsa-regular": "SARSA Regular (untuned)",
    "sarsa-linear": "SARSA Linear (untuned)",
    "sarsa-kwta-tuned": "SARSA kWTA (tuned, Optuna)",
    "dqn": "DQN (zoo, tuned)",
    "ppo": "PPO (zoo)",
    "sarsa-tile-lambda": "SARSA(lambda) Linear, tile code (hand-set)",
    "sarsa-linear-lambda": "SARSA(lambda) Linear, Gaussian code (hand-set)",
    "sarsa-regular-lambda": "SARSA(lambda) Regular (hand-set)",
    "sarsa-kwta-lambda": "SARSA(lambda) kWTA (hand-set)",
    "sarsa-kwta-frozen-lambda": "SARSA(lambda) kWTA, hidden layer frozen (hand-set from a pilot)",
}

N_EVALUATIONS = 20  # every 5 % of the budget
N_EVAL_EPISODES = 10
EVAL_SEED_OFFSET = 10_000
#: Tuning through the Optuna bridge: trials x the task's full budget, SARSA-kWTA only.
TUNE_TRIALS = 20
TUNE_SEED = 1000
TUNE_EVALUATIONS = 5
N_BOOT = 2000


# ------------------------------------------------------------------------ configuration
def zoo_hyperparams_file(algo: str) -> Path:
    """rl_zoo3's own ``<algo>.yml`` in site-packages."""
    import rl_zoo3

    return Path(rl_zoo3.__file__).resolve().parent / "hyperparams" / f"{algo}.yml"


def _load_yaml(path: Path) -> dict[str, Any]:
    with open(path) as f:
        return yaml.safe_load(f)


def budget_of(task: str) -> int:
    """The zoo's DQN budget: rl_zoo3's dqn.yml for Gymnasium tasks, hyperparams/dqn.yml otherwise."""
    if task in GYM_TASKS:
        return int(_load_yaml(zoo_hyperparams_file("dqn"))[task]["n_timesteps"])
    return int(_load_yaml(PROJECT_DQN_YML)[task]["n_timesteps"])


def _without_stopping(callbacks: list[Any] | None) -> list[Any]:
    # a fixed step budget: the paper's stopping rule would end some runs early
    out = []
    for item in callbacks or []:
        name = item if isinstance(item, str) else next(iter(item))
        if not name.endswith("StopOnConvergence"):
            out.append(item)
    return out


def tuned_file(task: str, out: Path = OUT) -> Path:
    return out / "tuning" / f"{task.replace('/', '-')}.json"


def lambda_settings(task: str, agent: str) -> dict[str, Any]:
    """The SARSA(lambda) agents' entry (zoo format) on a Gymnasium task.

    lambda 0.9 and a normalised step (``normalize_step``: alpha / ||grad q||^2, alpha 0.5 on
    the tile code as the textbook's 0.5 / n tilings, 0.1 for the networks). Under -1 rewards
    (MountainCar-v0, Acrobot-v1) the textbook's exploration: gamma 1, epsilon 0 and optimistic
    initial values (q_init 0); CartPole-v1 pays +1 a step, where 0 is not optimistic, so there it
    keeps SARSA's default epsilon schedule (0.1 to 0 over half the budget) and gamma 0.99. The
    tile code's defaults (8 tilings of 8 tiles per variable, hashed into 4096 features a tiling)
    except on Acrobot-v1's six variables: 4 tiles each, so that a tiling's 4^6 tiles need no
    hashing. Chosen from one seed each of a few settings (see the note of issue 23). The frozen kWTA
    agent adds :data:`FROZEN_KWTA` to the kWTA agent's entry."""
    from sb3_kwta.paper.run_config import kwargs_to_str

    optimistic = task != "CartPole-v1"
    entry: dict[str, Any] = {"policy": "KWTAPolicy", "trace_lambda": 0.9, "normalize_step": True}
    policy_kwargs: dict[str, Any] = {"net": AGENTS[agent][1], **_range_kwargs(task)}
    if optimistic:
        entry.update(gamma=1.0, exploration_initial_eps=0.0, exploration_final_eps=0.0)
        policy_kwargs["q_init"] = 0.0
    if agent == "sarsa-tile-lambda":
        entry.update(learning_rate=0.5, trace_type="replacing")
        policy_kwargs = {"net": "linear", "code": "tile", **({"q_init": 0.0, "bias": False} if optimistic else {})}
        if task == "Acrobot-v1":
            policy_kwargs["n_tiles"] = 4
    else:
        entry["learning_rate"] = 0.1
    if agent == "sarsa-kwta-frozen-lambda":
        policy_kwargs.update(FROZEN_KWTA)
    entry["policy_kwargs"] = kwargs_to_str(policy_kwargs)
    return entry


def agent_config(task: str, agent: str, out: Path = OUT) -> dict[str, Any]:
    """The run's settings as plain data: algorithm, entry (zoo format), where it came from."""
    from sb3_kwta.paper.run_config import eval_kwargs, kwargs_to_str

    algo, net, _ = AGENTS[agent]
    if agent in LAMBDA_AGENTS:
        entry = lambda_settings(task, agent)
        source = "benchmarks/learning.py lambda_settings (hand-set)"
    elif algo == "sarsa":
        entry = copy.deepcopy(_load_yaml(SARSA_YML)[task])
        source = f"hyperparams/sarsa.yml[{task}]"
        if agent == "sarsa-kwta-tuned":
            path = tuned_file(task, out)
            if not path.is_file():
                raise FileNotFoundError(f"{path} (run the tuning job first)")
            tuned = json.loads(path.read_text())
            entry = {k: v for k, v in entry.items() if k in ("policy", "n_envs", "env_kwargs")}
            entry.update(copy.deepcopy(tuned["hyperparams"]))  # SARSA's own linear epsilon schedule
            source = f"{path.name} (best of {tuned['n_trials']} Optuna trials)"
        else:
            entry["callback"] = _without_stopping(entry.get("callback"))
        entry.pop("env_wrapper", None)  # GoalInfo: _make_env wraps the eval env of Gymnasium's tasks itself
        policy_kwargs = eval_kwargs(entry.get("policy_kwargs"))
        policy_kwargs["net"] = net
        entry["policy_kwargs"] = kwargs_to_str(policy_kwargs)
    else:
        zoo_task = task if task in GYM_TASKS else ZOO_ENTRY_OF[task]
        entry = copy.deepcopy(_load_yaml(zoo_hyperparams_file(algo))[zoo_task])
        source = f"rl_zoo3 {algo}.yml[{zoo_task}]"
        if task in PAPER_TASKS:
            if algo == "dqn":  # the project's zoo-derived entry for this task
                entry = copy.deepcopy(_load_yaml(PROJECT_DQN_YML)[task])
                source = f"hyperparams/dqn.yml[{task}]"
            else:
                entry["env_kwargs"] = copy.deepcopy(_load_yaml(PROJECT_DQN_YML)[task].get("env_kwargs") or {})
    entry.pop("n_timesteps", None)
    return {
        "task": task,
        "agent": agent,
        "algo": algo,
        "net": net,
        "budget": budget_of(task),
        "hyperparams": entry,
        "source": source,
    }


# --------------------------------------------------------------------------- one run
def _make_env(task: str, n_envs: int, seed: int, env_kwargs: dict[str, Any]):
    """SB3's ``make_vec_env`` (DummyVecEnv, Monitor); Gymnasium tasks inside :class:`GoalInfo`."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_kwta.envs.wrappers import GOAL_END, GoalInfo

    env_id: Any = task
    if task in GYM_TASKS:

        def env_id(**kwargs):  # GoalInfo under the Monitor, so Monitor records is_success
            return GoalInfo(gym.make(task, **kwargs), GOAL_END[task])

    return make_vec_env(
        env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, monitor_kwargs={"info_keywords": ("is_success",)}
    )


def _timed_eval_callback_class():
    from stable_baselines3.common.callbacks import EvalCallback

    class TimedEvalCallback(EvalCallback):
        """SB3's EvalCallback that also records, per evaluation, the CPU seconds spent
        training so far (process CPU time since ``cpu_start``, evaluations excluded).

        It acts only every ``eval_freq`` calls and says so (``episode_level`` and
        ``steps_to_next_call``, SARSA's engine protocol), so SARSA on the paper's tasks keeps its
        compiled engine, as it does for a user by default; it evaluates at the same steps either
        way. DQN and PPO ignore both attributes."""

        cpu_start = 0.0
        wall_start = 0.0
        episode_level = True

        def steps_to_next_call(self) -> int:
            return self.eval_freq - self.n_calls % self.eval_freq

        def _init_callback(self) -> None:
            super()._init_callback()
            self.eval_cpu_s = 0.0
            self.records: list[dict[str, Any]] = []

        def _on_step(self) -> bool:
            if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
                return super()._on_step()
            t0, w0 = time.process_time(), time.perf_counter()
            train_cpu = t0 - self.cpu_start - self.eval_cpu_s
            result = super()._on_step()
            self.eval_cpu_s += time.process_time() - t0
            self.records.append(
                {
                    "timesteps": int(self.num_timesteps),
                    "mean_return": float(np.mean(self.evaluations_results[-1])),
                    "std_return": float(np.std(self.evaluations_results[-1])),
                    "returns": [float(r) for r in self.evaluations_results[-1]],
                    "lengths": [int(n) for n in self.evaluations_length[-1]],
                    "train_cpu_s": round(train_cpu, 3),
                    "wall_s": round(w0 - self.wall_start, 3),
                }
            )
            return result

    return TimedEvalCallback


def train_and_evaluate(
    config: dict[str, Any],
    seed: int,
    budget: int | None = None,
    n_evaluations: int = N_EVALUATIONS,
    n_eval_episodes: int = N_EVAL_EPISODES,
) -> dict[str, Any]:
    """One run: build env and model from ``config``, learn ``budget`` steps with the timed
    EvalCallback, return the run's record (plain data)."""
    import torch as th
    from rl_zoo3.exp_manager import ExperimentManager
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.vec_env import VecNormalize

    import sb3_kwta  # noqa: F401  (registers the paper's environments)
    from sb3_kwta import SARSA
    from sb3_kwta.paper.experiment import build_callbacks
    from sb3_kwta.paper.run_config import eval_kwargs

    th.set_num_threads(1)
    cpu_start, wall_start = time.process_time(), time.perf_counter()
    task, algo = config["task"], config["algo"]
    budget = int(budget or config["budget"])
    hp = copy.deepcopy(config["hyperparams"])
    n_envs = int(hp.pop("n_envs", 1))
    env_kwargs = dict(hp.pop("env_kwargs", None) or {})
    callbacks = []
    normalize = False
    if algo == "sarsa":
        callbacks = build_callbacks({"callback": hp.pop("callback", None) or []})
        hp["policy_kwargs"] = eval_kwargs(hp.get("policy_kwargs"))
        cls = SARSA
    else:
        # rl_zoo3's own preprocessing of its entries: schedules ("lin_0.001"), normalize
        hp = ExperimentManager._preprocess_schedules(hp)
        zoo = types.SimpleNamespace(normalize=False, normalize_kwargs={})
        hp = ExperimentManager._preprocess_normalization(zoo, hp)
        normalize, normalize_kwargs = zoo.normalize, dict(zoo.normalize_kwargs)
        if isinstance(hp.get("policy_kwargs"), str):
            hp["policy_kwargs"] = eval(hp["policy_kwargs"])  # as rl_zoo3 does
        if isinstance(hp.get("train_freq"), list):
            hp["train_freq"] = tuple(hp["train_freq"])
        hp.pop("callback", None)
        cls = {"dqn": DQN, "ppo": PPO}[algo]
    if algo == "sarsa" and n_envs == 1:
        # SARSA steps it with its array VecEnv, the compiled engine's, as it does for a user
        # (the same transitions as SB3's Monitor + DummyVecEnv; the training env's infos are not read)
        env = gym.make(task, **env_kwargs)
    else:
        env = _make_env(task, n_envs, seed, env_kwargs)
    # the paper's tasks: the evaluation's episodes run side by side, one per env (SB3's
    # evaluate_policy splits them over the envs), so a failing policy's 2000-3000-step episodes
    # cost one batched forward pass per step instead of ten; the Gymnasium tasks keep one env
    eval_env = _make_env(task, n_eval_episodes if task in PAPER_TASKS else 1, seed + EVAL_SEED_OFFSET, env_kwargs)
    if normalize:
        env = VecNormalize(env, **normalize_kwargs)
        eval_env = VecNormalize(eval_env, **{**normalize_kwargs, "training": False, "norm_reward": False})
    policy = hp.pop("policy")
    model = cls(policy, env, seed=seed, verbose=0, device="cpu", **hp)
    with tempfile.TemporaryDirectory() as tmp:
        evaluator = _timed_eval_callback_class()(
            eval_env,
            n_eval_episodes=n_eval_episodes,
            eval_freq=max(budget // n_evaluations // n_envs, 1),
            deterministic=True,
            log_path=tmp,
            verbose=0,
            warn=False,
        )
        evaluator.cpu_start, evaluator.wall_start = cpu_start, wall_start
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "eval env not of the same type" (SARSA's array VecEnv)
            model.learn(budget, callback=[*callbacks, evaluator])
    cpu_total = time.process_time() - cpu_start
    records = evaluator.records
    return {
        "task": task,
        "agent": config["agent"],
        "seed": int(seed),
        "budget": budget,
        "env_steps": int(model.num_timesteps),
        "n_envs": n_envs,
        "evaluations": records,
        "final_return": records[-1]["mean_return"] if records else None,
        "cpu_s_total": round(cpu_total, 3),
        "cpu_s_eval": round(evaluator.eval_cpu_s, 3),
        "cpu_s_train": round(cpu_total - evaluator.eval_cpu_s, 3),
        "wall_s": round(time.perf_counter() - wall_start, 3),
        "config": config,
        "eval_protocol": {
            "n_evaluations": n_evaluations,
            "n_eval_episodes": n_eval_episodes,
            "deterministic": True,
            "eval_env_seed": seed + EVAL_SEED_OFFSET,
            "eval_envs": eval_env.num_envs,
        },
        "engine": getattr(model, "engine_used", None),
        "machine": machine_info(),
    }


def machine_info() -> dict[str, Any]:
    import llvmlite.binding
    import stable_baselines3
    import torch as th

    return {
        "platform": platform.platform(),
        # the CPU numba compiles for: the default (fastmath) arithmetic's floats depend on its vector width
        "cpu": llvmlite.binding.get_host_cpu_name(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "torch": th.__version__,
        "torch_threads": th.get_num_threads(),
        "sb3": stable_baselines3.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


# ----------------------------------------------------------------------------- tuning
def tune(task: str, out: Path = OUT, n_trials: int = TUNE_TRIALS, budget: int | None = None) -> dict[str, Any]:
    """Tune SARSA-kWTA on ``task`` through the project's Optuna bridge (``python -m sb3_kwta.zoo
    train ... -optimize``) in a subprocess; resumable (the study lives in an SQLite file next
    to the result and rl_zoo3 stops at ``--max-total-trials``). Writes ``tuning/<task>.json``."""
    budget = int(budget or budget_of(task))
    folder = out / "tuning"
    folder.mkdir(parents=True, exist_ok=True)
    name = task.replace("/", "-")
    storage = f"sqlite:///{(folder / f'{name}.db').resolve()}"
    study_name = f"sarsa_{name}"
    with tempfile.TemporaryDirectory() as logs:
        args = [
            "train",
            "--algo",
            "sarsa",
            "--env",
            task,
            "-n",
            str(budget),
            "-optimize",
            "--n-trials",
            str(n_trials),
            "--max-total-trials",
            str(n_trials),
            "--n-jobs",
            "1",
            "--sampler",
            "tpe",
            "--pruner",
            "median",
            "--n-startup-trials",
            "5",
            "--n-evaluations",
            str(TUNE_EVALUATIONS),
            "--eval-episodes",
            str(N_EVAL_EPISODES),
            "--seed",
            str(TUNE_SEED),
            "-f",
            logs,
            "--storage",
            storage,
            "--study-name",
            study_name,
            "--conf-file",
            str(SARSA_YML),
        ]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "_zoo", task, *args], check=True, stdout=subprocess.DEVNULL
        )
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    import optuna

    from sb3_kwta.hyperparams_opt import convert_sarsa_params
    from sb3_kwta.paper.run_config import eval_kwargs, kwargs_to_str

    study = optuna.load_study(study_name=study_name, storage=storage)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    best = study.best_trial
    hp = convert_sarsa_params(best.params)
    policy_kwargs = {**_range_kwargs(task), **hp.pop("policy_kwargs")}
    hp["policy_kwargs"] = kwargs_to_str(policy_kwargs)
    assert eval_kwargs(hp["policy_kwargs"]) == policy_kwargs
    previous = (
        json.loads(tuned_file(task, out).read_text()).get("cpu_s", 0.0) if tuned_file(task, out).is_file() else 0.0
    )
    result = {
        "task": task,
        "agent": "sarsa-kwta-tuned",
        "n_trials": len(study.trials),
        "n_complete": len(complete),
        "steps_per_trial": budget,
        "n_evaluations_per_trial": TUNE_EVALUATIONS,
        "eval_episodes": N_EVAL_EPISODES,
        "sampler": "tpe (5 startup trials)",
        "pruner": "median",
        "seed": TUNE_SEED,
        "best_trial": best.number,
        "best_value": best.value,
        "hyperparams": hp,
        "cpu_s": round(previous + (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime), 1),
        "trials": [
            {"number": t.number, "state": t.state.name, "value": t.value, "params": t.params} for t in study.trials
        ],
        "command": "python -m sb3_kwta.zoo " + " ".join(_display(a, logs) for a in args),
    }
    _write_json(tuned_file(task, out), result)
    return result


def _display(arg: str, logs: str) -> str:
    # the command as a reader reruns it: repository-relative paths, the temporary log folder named
    return "<tmp>" if arg == logs else arg.replace(str(REPO) + "/", "")


def _range_kwargs(task: str) -> dict[str, Any]:
    from sb3_kwta.paper.run_config import eval_kwargs

    pk = eval_kwargs(_load_yaml(SARSA_YML)[task].get("policy_kwargs"))
    return {k: pk[k] for k in ("low", "high") if k in pk}


def _zoo_subprocess(task: str, args: list[str]) -> None:
    """The tuning subprocess: the bridge as it is on main, with one workaround: rl_zoo3
    replaces the entry's ``policy_kwargs`` by the sampled ones, which drops the Gaussian
    code's explicit ``low``/``high`` (CartPole-v1's velocities are unbounded), so the
    sampler is wrapped to keep them."""
    import torch as th
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

    import sb3_kwta.zoo as bridge
    from sb3_kwta.hyperparams_opt import sample_sarsa_params

    th.set_num_threads(1)
    ranges = _range_kwargs(task)

    def sampler(trial, n_actions, n_envs, additional_args):
        hp = sample_sarsa_params(trial, n_actions, n_envs, additional_args)
        hp["policy_kwargs"] = {**ranges, **hp["policy_kwargs"]}
        return hp

    HYPERPARAMS_SAMPLER["sarsa"] = sampler  # bridge.register() uses setdefault: this one stays
    bridge.main(args)


# ------------------------------------------------------------------------------ queue
def run_path(out: Path, task: str, agent: str, seed: int) -> Path:
    return out / "runs" / task.replace("/", "-") / agent / f"seed{seed}.json"


def queue(tasks=TASKS, agents=tuple(AGENTS), max_seed: int | None = None) -> list[tuple]:
    """All jobs, most informative first: seeds interleaved across agents and tasks (seed 0 of
    every Gymnasium cell, then seed 1, ...); the tuning jobs after seed 2 (so that every
    untuned cell has the 3 seeds of a first comparison before them); the paper's tasks
    three seeds behind the Gymnasium ones (their T = 2000-3000 evaluation episodes are the
    costliest)."""
    jobs = []
    for task in tasks:
        for agent in agents:
            n = AGENTS[agent][2] if max_seed is None else min(AGENTS[agent][2], max_seed)
            if (agent == "sarsa-kwta-tuned" or agent in LAMBDA_AGENTS) and task not in GYM_TASKS:
                continue
            for seed in range(n):
                rank = seed + (3 if task in PAPER_TASKS else 0) + (3 if agent == "sarsa-kwta-tuned" else 0)
                jobs.append((rank, TASKS.index(task), list(AGENTS).index(agent), ("run", task, agent, seed)))
        if task in GYM_TASKS and "sarsa-kwta-tuned" in agents:
            jobs.append((2.5, TASKS.index(task), 0, ("tune", task, "sarsa-kwta-tuned", None)))
    return [job for *_, job in sorted(jobs)]


def job_done(out: Path, job: tuple) -> bool:
    kind, task, agent, seed = job
    if kind == "tune":
        path = tuned_file(task, out)
        return path.is_file() and json.loads(path.read_text())["n_trials"] >= TUNE_TRIALS
    return run_path(out, task, agent, seed).is_file()


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)


def _git_commit(paths: list[Path], message: str) -> None:
    for attempt in range(5):  # another git process may hold the index lock
        add = subprocess.run(["git", "-C", str(REPO), "add", "--", *map(str, paths)], capture_output=True, text=True)
        if add.returncode == 0:
            done = subprocess.run(
                ["git", "-C", str(REPO), "commit", "-q", "-m", message, "--", *map(str, paths)],
                capture_output=True,
                text=True,
            )
            if done.returncode == 0 or "nothing to commit" in done.stdout + done.stderr:
                return
        time.sleep(2 + 3 * attempt)
    print(f"warning: could not commit {paths}", file=sys.stderr)


def run_queue(
    out: Path = OUT,
    tasks=TASKS,
    agents=tuple(AGENTS),
    max_runs: int | None = None,
    max_seed: int | None = None,
    budget: int | None = None,
    commit: bool = False,
    n_evaluations: int = N_EVALUATIONS,
    n_eval_episodes: int = N_EVAL_EPISODES,
    tune_trials: int = TUNE_TRIALS,
) -> list[tuple]:
    """Run the queue's unfinished jobs in order (skipping finished ones); returns the jobs run.
    A tuned run whose tuning has not finished is left for a later pass."""
    done_now = []
    for job in queue(tasks, agents, max_seed):
        if max_runs is not None and len(done_now) >= max_runs:
            break
        if (out / "STOP").exists():  # `touch results/learning/STOP`: stop after the run under way
            print(f"[{time.strftime('%H:%M:%S')}] {out / 'STOP'} exists: stopping", flush=True)
            break
        kind, task, agent, seed = job
        if kind == "tune":
            path = tuned_file(task, out)
            if path.is_file() and json.loads(path.read_text())["n_trials"] >= tune_trials:
                continue
            print(
                f"[{time.strftime('%H:%M:%S')}] tune {task}: {tune_trials} trials x {budget or budget_of(task)} steps",
                flush=True,
            )
            tune(task, out, tune_trials, budget)
            done_now.append(job)
            if commit:
                _git_commit([out / "tuning"], f"learning benchmark: SARSA-kWTA tuning on {task} ({tune_trials} trials)")
            continue
        path = run_path(out, task, agent, seed)
        if path.is_file():
            continue
        if agent == "sarsa-kwta-tuned" and not tuned_file(task, out).is_file():
            continue
        config = agent_config(task, agent, out)
        print(f"[{time.strftime('%H:%M:%S')}] run {task} {agent} seed {seed}", flush=True)
        try:
            record = train_and_evaluate(config, seed, budget, n_evaluations, n_eval_episodes)
        except Exception:  # an unattended queue goes on; the run stays unfinished and is retried next time
            import traceback

            traceback.print_exc()
            print(f"    FAILED: {task} {agent} seed {seed}", flush=True)
            continue
        record["command"] = "python benchmarks/learning.py run"
        _write_json(path, record)
        done_now.append(job)
        print(
            f"    final {record['final_return']:.1f}, cpu {record['cpu_s_total']:.0f} s "
            f"(train {record['cpu_s_train']:.0f}), wall {record['wall_s']:.0f} s",
            flush=True,
        )
        if commit:
            _git_commit(
                [path], f"learning benchmark: {task} {agent} seed {seed} (final return {record['final_return']:.1f})"
            )
    return done_now


# ---------------------------------------------------------------------------- analysis
def load_runs(out: Path = OUT) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*/*/seed*.json"))]


def random_scores(out: Path = OUT, n_episodes: int = 100) -> dict[str, float]:
    """Mean return of a uniform-random policy per Gymnasium task (the normalisation's 0)."""
    path = out / "random_scores.json"
    if path.is_file():
        return json.loads(path.read_text())["scores"]
    scores = {}
    for task in GYM_TASKS:
        env = gym.make(task)
        env.action_space.seed(0)
        returns = []
        for ep in range(n_episodes):
            env.reset(seed=ep)
            total, done = 0.0, False
            while not done:
                _, r, term, trunc, _ = env.step(env.action_space.sample())
                total, done = total + r, term or trunc
            returns.append(total)
        scores[task] = float(np.mean(returns))
    _write_json(path, {"scores": scores, "n_episodes": n_episodes, "note": "uniform random actions, env seeds 0..n-1"})
    return scores


def normalized(task: str, value: float, rand: dict[str, float]) -> float:
    """0 = uniform-random policy, 1 = the zoo's published DQN score."""
    return (value - rand[task]) / (ZOO_DQN_SCORE[task] - rand[task])


def iqm(x: np.ndarray) -> float:
    """Interquartile mean (rliable's ``aggregate_iqm``: scipy's 25 % trimmed mean of all scores)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(x, dtype=float).ravel(), 0.25))


def optimality_gap(x: np.ndarray, gamma: float = 1.0) -> float:
    """rliable's ``aggregate_optimality_gap``: mean shortfall below ``gamma``."""
    return float(gamma - np.mean(np.minimum(np.asarray(x, dtype=float).ravel(), gamma)))


def stratified_bootstrap_ci(
    scores: list[np.ndarray], statistic, n_boot: int = N_BOOT, seed: int = 0, level: float = 0.95
) -> tuple[float, float, float]:
    """Point estimate and percentile CI of ``statistic(concatenated scores)`` when each task's
    runs (``scores[i]``, one array per task) are resampled with replacement independently
    (rliable's StratifiedBootstrap)."""
    rng = np.random.default_rng(seed)
    point = statistic(np.concatenate(scores))
    boots = np.empty(n_boot)
    for b in range(n_boot):
        boots[b] = statistic(np.concatenate([s[rng.integers(len(s), size=len(s))] for s in scores]))
    lo, hi = np.percentile(boots, [100 * (1 - level) / 2, 100 * (1 + level) / 2])
    return float(point), float(lo), float(hi)


def difference_ci(a: np.ndarray, b: np.ndarray, n_boot: int = N_BOOT, seed: int = 6) -> dict[str, Any]:
    """mean(a) - mean(b) with a percentile bootstrap CI (each sample resampled on its own) and Welch's p."""
    from scipy.stats import ttest_ind

    rng = np.random.default_rng(seed)
    boots = [
        a[rng.integers(len(a), size=len(a))].mean() - b[rng.integers(len(b), size=len(b))].mean() for _ in range(n_boot)
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy: near-identical samples (e.g. all 500)
        p = (
            float(ttest_ind(a, b, equal_var=False).pvalue)
            if len(a) > 1 and len(b) > 1 and (a.std() > 0 or b.std() > 0)
            else float("nan")
        )
    return {
        "difference": float(a.mean() - b.mean()),
        "ci": [float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))],
        "welch_p": p,
    }


def first_reach(run: dict[str, Any], threshold: float) -> tuple[int | None, float | None]:
    for ev in run["evaluations"]:
        if ev["mean_return"] >= threshold - 1e-9:
            return ev["timesteps"], ev["train_cpu_s"]
    return None, None


def summarize(runs: list[dict[str, Any]], rand: dict[str, float]) -> dict[str, Any]:
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        cells.setdefault((run["task"], run["agent"]), []).append(run)
    rows = []
    for task in TASKS:
        for agent in AGENTS:
            group = sorted(cells.get((task, agent), []), key=lambda r: r["seed"])
            if not group:
                continue
            final = np.array([r["final_return"] for r in group])
            mean, lo, hi = stratified_bootstrap_ci([final], np.mean, seed=1)
            row = {
                "task": task,
                "agent": agent,
                "n": len(group),
                "seeds": [r["seed"] for r in group],
                "final_mean": mean,
                "final_ci": [lo, hi],
                "final_iqm": iqm(final),
                "final_std": float(np.std(final, ddof=1)) if len(final) > 1 else float("nan"),
                "budget": group[0]["budget"],
                "cpu_s_train_median": float(np.median([r["cpu_s_train"] for r in group])),
                "cpu_s_total_median": float(np.median([r["cpu_s_total"] for r in group])),
                "train_steps_per_cpu_s": float(np.median([r["env_steps"] / r["cpu_s_train"] for r in group])),
            }
            if task in ZOO_DQN_SCORE:
                reach = [first_reach(r, ZOO_DQN_SCORE[task]) for r in group]
                hit = [(s, c) for s, c in reach if s is not None]
                row.update(
                    n_reached=len(hit),
                    steps_to_score_median=float(np.median([s for s, _ in hit])) if hit else None,
                    cpu_s_to_score_median=float(np.median([c for _, c in hit])) if hit else None,
                    final_normalized=[normalized(task, v, rand) for v in final],
                )
            rows.append(row)
    # aggregates over the Gymnasium tasks, for agents with runs on all three
    aggregates = []
    for agent in AGENTS:
        per_task = [
            np.array([normalized(t, r["final_return"], rand) for r in cells.get((t, agent), [])]) for t in GYM_TASKS
        ]
        if any(len(s) == 0 for s in per_task):
            continue
        aggregates.append(
            {
                "agent": agent,
                "n_per_task": [len(s) for s in per_task],
                "iqm": stratified_bootstrap_ci(per_task, iqm, seed=2),
                "mean": stratified_bootstrap_ci(per_task, lambda x: float(np.mean(x)), seed=3),
                "optimality_gap": stratified_bootstrap_ci(per_task, optimality_gap, seed=4),
            }
        )
    return {
        "cells": rows,
        "aggregates": aggregates,
        "random_scores": rand,
        "zoo_dqn_score": ZOO_DQN_SCORE,
        "n_boot": N_BOOT,
    }


def performance_profile(per_task: list[np.ndarray], taus: np.ndarray, n_boot: int = N_BOOT, seed: int = 5):
    """Fraction of runs with normalised score > tau (rliable's run-score distribution), with a
    stratified-bootstrap 95 % band."""

    def prof(x):
        return np.array([(x > t).mean() for t in taus])

    rng = np.random.default_rng(seed)
    point = prof(np.concatenate(per_task))
    boots = np.stack(
        [prof(np.concatenate([s[rng.integers(len(s), size=len(s))] for s in per_task])) for _ in range(n_boot)]
    )
    return point, np.percentile(boots, 2.5, axis=0), np.percentile(boots, 97.5, axis=0)


# ----------------------------------------------------------------------------- figures
COLORS = {
    "sarsa-kwta": "tab:red",
    "sarsa-kwta-tuned": "tab:purple",
    "sarsa-regular": "tab:orange",
    "sarsa-linear": "tab:olive",
    "dqn": "tab:blue",
    "ppo": "tab:green",
    "sarsa-tile-lambda": "tab:cyan",
    "sarsa-linear-lambda": "tab:gray",
    "sarsa-regular-lambda": "tab:brown",
    "sarsa-kwta-lambda": "tab:pink",
    "sarsa-kwta-frozen-lambda": "black",
}


def _curve(group: list[dict[str, Any]], x_key: str):
    n = min(len(r["evaluations"]) for r in group)
    y = np.array([[e["mean_return"] for e in r["evaluations"][:n]] for r in group])
    x = np.array([[e[x_key] for e in r["evaluations"][:n]] for r in group])
    return x, y


def _band(y: np.ndarray, seed: int = 0, n_boot: int = 1000):
    rng = np.random.default_rng(seed)
    idx = rng.integers(len(y), size=(n_boot, len(y)))
    means = y[idx].mean(axis=1)
    return y.mean(axis=0), np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def make_figures(runs: list[dict[str, Any]], summary: dict[str, Any], out: Path = OUT) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        cells.setdefault((run["task"], run["agent"]), []).append(run)
    paths = []
    for group_name, tasks in (("gymnasium", GYM_TASKS), ("paper_tasks", PAPER_TASKS)):
        present = [t for t in tasks if any((t, a) in cells for a in AGENTS)]
        if not present:
            continue
        fig, axes = plt.subplots(
            2, len(present), figsize=(5.2 * len(present), 7.5), squeeze=False, layout="constrained"
        )
        for j, task in enumerate(present):
            for i, (x_key, x_label) in enumerate(
                (("timesteps", "env steps"), ("train_cpu_s", "CPU seconds of training (log)"))
            ):
                ax = axes[i, j]
                for agent in AGENTS:
                    group = cells.get((task, agent))
                    if not group:
                        continue
                    x, y = _curve(group, x_key)
                    mean, lo, hi = _band(y)
                    xm = np.median(x, axis=0)
                    ax.plot(xm, mean, color=COLORS[agent], label=f"{agent} (n={len(group)})")
                    ax.fill_between(xm, lo, hi, color=COLORS[agent], alpha=0.2, linewidth=0)
                if task in ZOO_DQN_SCORE:
                    ax.axhline(ZOO_DQN_SCORE[task], color="k", ls="--", lw=0.8, label="zoo's DQN score")
                if x_key == "train_cpu_s":
                    ax.set_xscale("log")
                ax.set_xlabel(x_label)
                ax.set_ylabel("eval return (10 episodes, greedy)")
                ax.set_title(task)
                ax.grid(alpha=0.3)
            axes[0, j].legend(fontsize=7, loc="best", framealpha=0.5)
        fig.suptitle("Mean over seeds with 95 % bootstrap band; x of the CPU row: median over seeds")
        path = figdir / f"curves_{group_name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    aggs = summary["aggregates"]
    if aggs:
        fig, axes = plt.subplots(1, 3, figsize=(15, 0.6 * len(aggs) + 2.2), layout="constrained")
        labels = [f"{a['agent']} (n={'/'.join(map(str, a['n_per_task']))})" for a in aggs]
        for ax, key, title in zip(
            axes[:2], ("iqm", "optimality_gap"), ("IQM (higher is better)", "Optimality gap (lower is better)")
        ):
            for k, a in enumerate(aggs):
                point, lo, hi = a[key]
                ax.barh(k, hi - lo, left=lo, color=COLORS[a["agent"]], alpha=0.6, height=0.6)
                ax.plot([point, point], [k - 0.3, k + 0.3], color="k")
            ends = [v for a in aggs for v in a[key]]
            ax.set_xlim(min(-0.05, min(ends) - 0.05), max(1.1, max(ends) + 0.05))
            ax.axvline(1.0 if key == "iqm" else 0.0, color="k", ls=":", lw=0.8)
            ax.set_yticks(range(len(aggs)), labels if key == "iqm" else [""] * len(aggs))
            ax.set_title(title)
            ax.set_xlabel("normalised final return (0 random, 1 zoo DQN score)")
            ax.grid(axis="x", alpha=0.3)
        taus = np.linspace(-0.1, 1.3, 141)
        ax = axes[2]
        rand = summary["random_scores"]
        for a in aggs:
            per_task = [
                np.array([normalized(t, r["final_return"], rand) for r in cells[(t, a["agent"])]]) for t in GYM_TASKS
            ]
            point, lo, hi = performance_profile(per_task, taus)
            ax.plot(taus, point, color=COLORS[a["agent"]], label=a["agent"])
            ax.fill_between(taus, lo, hi, color=COLORS[a["agent"]], alpha=0.2, linewidth=0)
        ax.set_xlabel("normalised score tau")
        ax.set_ylabel("fraction of runs with score > tau")
        ax.set_title("Performance profile (3 Gymnasium tasks)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.suptitle("Aggregates over CartPole-v1, MountainCar-v0, Acrobot-v1; stratified-bootstrap 95 % CIs")
        path = figdir / "aggregate.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# ------------------------------------------------------------------------------ tables
def _fmt(v, digits=1):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:,.{digits}f}"


def direction(ci_low: float, ci_high: float, welch_p: float) -> tuple[str, str]:
    """How SARSA's final return compares with DQN's, and a note: a direction only where the
    bootstrap CI of the difference and Welch's test agree (with 3 seeds a bootstrap CI is too
    narrow to trust alone)."""
    if ci_low <= 0 <= ci_high:
        return "not distinguishable from", ""
    if not welch_p < 0.05:
        return "not clearly different from", f"; the CI excludes 0 but Welch p = {welch_p:.2f}"
    return ("higher than" if ci_low > 0 else "lower than"), ""


def _engine_counts(runs: list[dict[str, Any]]) -> dict[str, int]:
    """How many SARSA runs trained on each engine."""
    from collections import Counter

    return dict(Counter(str(run.get("engine")) for run in runs if run["config"]["algo"] == "sarsa"))


def report_markdown(summary: dict[str, Any], runs: list[dict[str, Any]], out: Path = OUT) -> str:
    cells = summary["cells"]
    total_wanted = sum(1 for job in queue() if job[0] == "run")
    m = runs[0]["machine"] if runs else machine_info()
    lines = [
        "## Learning benchmark: SARSA-kWTA against SB3's DQN and PPO",
        "",
        "Generated by `python benchmarks/learning.py report` from `results/learning/runs/`; do not edit by hand.",
        "",
        "```bash",
        "./run --help                                                  # once: .venv with the package and its zoo extra",
        "nohup nice -n 10 .venv/bin/python benchmarks/learning.py run --commit > /tmp/learning_runner.log 2>&1 &",
        ".venv/bin/python benchmarks/learning.py queue                  # the jobs left, in the order they run",
        ".venv/bin/python benchmarks/learning.py report                 # this section, results/learning/{REPORT.md,summary.json,figures/}",
        "```",
        "",
        "`run` is resumable: it skips every run whose `results/learning/runs/<task>/<agent>/seed<k>.json` exists "
        "(a killed runner loses only the run under way) and, with `--commit`, commits each file as it is written. "
        "The queue interleaves seeds across agents and tasks (seed 0 of every Gymnasium cell, then seed 1, ...), "
        "tunes SARSA-kWTA after seed 2, and runs the paper's tasks three seeds behind. "
        "`touch benchmarks/results/learning/STOP` stops the runner after the run under way (delete the file to continue). Needs the `zoo` extra "
        "(rl_zoo3, optuna), which `./run` installs; nothing else.",
        "",
        f"**Complete**: all {total_wanted} planned runs are finished."
        if len(runs) >= total_wanted
        else f"**Partial**: {len(runs)} of {total_wanted} planned runs are finished (n per cell below); "
        "`python benchmarks/learning.py run` continues the queue.",
        "",
        "Protocol: each run trains one seed for the zoo's DQN step budget (from rl_zoo3's `dqn.yml`: "
        "CartPole-v1 5e4, MountainCar-v0 1.2e5, Acrobot-v1 1e5; PPO gets the same budget, the zoo trains "
        "its PPO 2-10x longer); SB3's `EvalCallback` (deterministic, separate eval env, 10 episodes, every "
        "5 % of the budget). *Final* = the last evaluation's mean return, mean over seeds with a 95 % "
        "bootstrap CI. *Steps / CPU s to the zoo's DQN score* = the first evaluation whose mean return reaches "
        "the zoo's published DQN score (MountainCar-v0 -100.8, Acrobot-v1 -76.6, CartPole-v1 500), median "
        "over the seeds that reached it; CPU seconds are `time.process_time()` of the run's process, "
        "training only (evaluations excluded), torch with 1 thread. SARSA settings: the paper's (untuned) "
        "unless marked tuned. DQN/PPO: rl_zoo3's tuned entries, read from its own YAML files. SARSA trains on "
        "its compiled engine, the default a user gets (the evaluator acts only every 5 % of the budget and "
        "says so; every run's JSON records its engine: "
        + ", ".join(f"{n} on the {e} engine" for e, n in sorted(_engine_counts(runs).items()))
        + "); on the paper's tasks the 10 evaluation episodes run side by side in 10 envs, on Gymnasium's "
        "one eval env.",
        "",
        f"Machine: {m['platform']}, {m['cpu_count']} CPUs shared with other jobs (runs under `nice -n 10`), "
        f"torch {m['torch']}, SB3 {m['sb3']}, Gymnasium {m['gymnasium']}.",
        "",
        "| task | agent | n | final return (95 % CI) | zoo's published, one run | reached zoo DQN score | median steps to it | median CPU s to it | median CPU s per run: train / total | train steps / CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in cells:
        zoo = ZOO_DQN_SCORE.get(row["task"])
        zoo_txt = (
            f"DQN {zoo:g} ± {ZOO_DQN_SCORE_STD[row['task']]:g} (its {row['budget'] // 1000}k steps)"
            if zoo is not None
            else "–"
        )
        if zoo is not None and row["agent"] == "ppo":
            mean, std, steps = ZOO_PPO_SCORE[row["task"]]
            zoo_txt = f"PPO {mean:g} ± {std:g} (its {steps} steps)"
        reached = f"{row['n_reached']}/{row['n']}" if "n_reached" in row else "–"
        lines.append(
            f"| {row['task']} | {row['agent']} | {row['n']} | {_fmt(row['final_mean'])} "
            f"({_fmt(row['final_ci'][0])}, {_fmt(row['final_ci'][1])}) | {zoo_txt} | {reached} "
            f"| {_fmt(row.get('steps_to_score_median'), 0)} | {_fmt(row.get('cpu_s_to_score_median'))} "
            f"| {_fmt(row['cpu_s_train_median'])} / {_fmt(row['cpu_s_total_median'])} | {_fmt(row['train_steps_per_cpu_s'], 0)} |"
        )
    lines += [
        "",
        "SARSA-kWTA against DQN per task (final return, difference of means with a 95 % bootstrap CI, runs "
        "resampled within each agent; Welch's t-test p; CPU = median training CPU seconds per run):",
        "",
        "| task | SARSA agent | n SARSA / DQN | SARSA − DQN final return (95 % CI) | Welch p | CPU s per run SARSA / DQN |",
        "|---|---|---|---|---|---|",
    ]
    by_cell = {(r["task"], r["agent"]): r for r in cells}
    finals: dict[tuple[str, str], np.ndarray] = {}
    for run in runs:
        finals.setdefault((run["task"], run["agent"]), []).append(run["final_return"])
    for task in TASKS:
        for agent in ("sarsa-kwta", "sarsa-kwta-tuned"):
            if (task, agent) not in by_cell or (task, "dqn") not in by_cell:
                continue
            d = difference_ci(np.array(finals[(task, agent)]), np.array(finals[(task, "dqn")]))
            lines.append(
                f"| {task} | {agent} | {by_cell[(task, agent)]['n']} / {by_cell[(task, 'dqn')]['n']} "
                f"| {_fmt(d['difference'])} ({_fmt(d['ci'][0])}, {_fmt(d['ci'][1])}) | {_fmt(d['welch_p'], 3)} "
                f"| {_fmt(by_cell[(task, agent)]['cpu_s_train_median'])} / {_fmt(by_cell[(task, 'dqn')]['cpu_s_train_median'])} |"
            )
    verdicts = []
    for task in TASKS:
        for agent in ("sarsa-kwta", "sarsa-kwta-tuned"):
            if (task, agent) not in by_cell or (task, "dqn") not in by_cell:
                continue
            a, b = np.array(finals[(task, agent)]), np.array(finals[(task, "dqn")])
            d = difference_ci(a, b)
            lo, hi = d["ci"]
            word, note = direction(lo, hi, d["welch_p"])
            if min(len(a), len(b)) < 3:
                word = "too few seeds to compare with"
            cpu = by_cell[(task, agent)]["cpu_s_train_median"] / by_cell[(task, "dqn")]["cpu_s_train_median"]
            verdicts.append(
                f"- {task}, {agent} (n = {len(a)} vs {len(b)}): final return {a.mean():.1f} vs DQN's {b.mean():.1f}, "
                f"{word} DQN's (difference {d['difference']:+.1f}, 95 % CI {lo:+.1f} to {hi:+.1f}{note}), "
                f"at {cpu:.2g}x DQN's training CPU seconds per run."
            )
    if verdicts:
        caveat = "" if len(runs) >= total_wanted else "; with n < 10 per cell these are provisional"
        lines += ["", f"In words (generated from the table above{caveat}):", "", *verdicts]
    lines += lambda_section(by_cell, finals, summary.get("aggregates", []))
    lines += [
        "",
        "SARSA's untuned settings (from `hyperparams/sarsa.yml`; CartPole-v1 has no counterpart in the paper):",
        "",
    ]
    sarsa_yml = _load_yaml(SARSA_YML)
    for task in GYM_TASKS:
        entry = sarsa_yml[task]
        rules = ", ".join(
            next(iter(c)).rsplit(".", 1)[-1] + str(dict(next(iter(c.values())))) for c in entry.get("callback") or []
        )
        lines.append(
            f"- {task}: `{entry['policy_kwargs']}`, alpha {entry['learning_rate']}, gamma {entry['gamma']}, epsilon {rules}"
        )
    lines += [
        "",
        "Aggregates over the three Gymnasium tasks (final return normalised per task: 0 = uniform-random "
        "policy, "
        + ", ".join(f"{t} {v:.1f}" for t, v in summary["random_scores"].items())
        + "; 1 = the zoo's published DQN score). Stratified bootstrap (runs resampled within each task, "
        f"{summary['n_boot']} resamples, percentile 95 % CI), the estimators of rliable (IQM = 25 % trimmed "
        "mean, optimality gap = mean shortfall below 1) written with numpy/scipy, because rliable 1.2 does not "
        "import with pandas 3 (its pin arch<8 breaks there, and arch 9 breaks its bootstrap).",
        "",
    ]
    if summary["aggregates"]:
        lines += [
            "| agent | n per task (CartPole / MountainCar / Acrobot) | IQM (95 % CI) | mean (95 % CI) | optimality gap (95 % CI) |",
            "|---|---|---|---|---|",
        ]
        for a in summary["aggregates"]:

            def ci(t):
                return f"{t[0]:.2f} ({t[1]:.2f}, {t[2]:.2f})"

            lines.append(
                f"| {a['agent']} | {' / '.join(map(str, a['n_per_task']))} | {ci(a['iqm'])} | {ci(a['mean'])} | {ci(a['optimality_gap'])} |"
            )
    else:
        lines.append("(no agent has runs on all three Gymnasium tasks yet)")
    tuning = sorted((out / "tuning").glob("*.json"))
    lines += [
        "",
        "Tuning (`sarsa-kwta-tuned`, kept apart from the paper's settings): the project's Optuna bridge "
        f"(`python -m sb3_kwta.zoo train --algo sarsa -optimize`, TPE, median pruner), {TUNE_TRIALS} trials x the "
        f"task's full budget, SARSA-kWTA only, each trial scored by the mean of its {TUNE_EVALUATIONS} evaluations "
        "(so partial progress counts; the running mean is what the pruner sees after each), over alpha or the "
        "normalised step, gamma, lambda, optimism, epsilon or none and its schedule, the hidden layer learned or "
        "frozen, its size, k, q and the code's bins (`sb3_kwta/hyperparams_opt.py`); DQN and PPO keep the zoo's "
        "tuned values (the zoo does not state its tuning budget).",
    ]
    for path in tuning:
        t = json.loads(path.read_text())
        lines.append(
            f"- {t['task']}: {t['n_trials']} trials ({t['n_complete']} complete) x {t['steps_per_trial']} steps, "
            f"{t['cpu_s']:.0f} CPU s; best trial {t['best_trial']} (value {t['best_value']:.1f}): `{t['hyperparams']}`"
        )
    if not tuning:
        lines.append("- no tuning study has finished yet (queued after seed 2).")
    figs = sorted((out / "figures").glob("*.png"))
    lines += [""] + [f"![{p.stem}](results/learning/figures/{p.name})" for p in figs]
    return "\n".join(lines) + "\n"


BEGIN, END = "<!-- learning-benchmark:begin -->", "<!-- learning-benchmark:end -->"


def lambda_section(
    by_cell: dict[tuple[str, str], dict[str, Any]],
    finals: dict[tuple[str, str], list],
    aggregates: list[dict[str, Any]] | None = None,
) -> list[str]:
    """The SARSA(lambda) agents (issue 23): each network with lambda 0.9, the normalised step and
    optimism against the same network with the paper's settings, kWTA's gain against Regular's,
    the tile-coded agent against issue 23's target (the zoo's DQN score within a quarter of
    its budget, at no more than 0.01x DQN's training CPU) and the kWTA agents against its
    moonshot (the zoo's DQN score within the budget at no more than 0.1x DQN's CPU, IQM >= 0.9)."""
    if not any(agent in LAMBDA_AGENTS for _, agent in by_cell):
        return []
    lines = [
        "",
        "SARSA(lambda) (lambda 0.9, `normalize_step`, optimism and epsilon 0 under -1 rewards, KWTAPolicy's "
        "default sizes: 220 hidden units, 20 bins; hand-set, see `lambda_settings`) against the same network "
        "with the paper's settings (`hyperparams/sarsa.yml`: its sizes, alpha and epsilon rules), so a "
        "difference is that of the whole setting, not of the traces alone (final return, difference of means "
        "with a 95 % bootstrap CI, Welch p):",
        "",
        "| task | network | n lambda / paper | lambda − paper (95 % CI) | Welch p |",
        "|---|---|---|---|---|",
    ]
    gains: dict[tuple[str, str], np.ndarray] = {}
    for task in GYM_TASKS:
        for net in ("linear", "regular", "kwta"):
            new, old = (task, f"sarsa-{net}-lambda"), (task, f"sarsa-{net}")
            if new not in by_cell or old not in by_cell:
                continue
            a, b = np.array(finals[new]), np.array(finals[old])
            d = difference_ci(a, b)
            gains[(task, net)] = (a, b)
            lines.append(
                f"| {task} | {net} | {len(a)} / {len(b)} | {_fmt(d['difference'])} ({_fmt(d['ci'][0])}, "
                f"{_fmt(d['ci'][1])}) | {_fmt(d['welch_p'], 3)} |"
            )
    rng = np.random.default_rng(7)
    words = []
    for task in GYM_TASKS:
        if (task, "kwta") not in gains or (task, "regular") not in gains:
            continue
        groups = [*gains[(task, "kwta")], *gains[(task, "regular")]]

        def gap(k_new, k_old, r_new, r_old):
            return (k_new.mean() - k_old.mean()) - (r_new.mean() - r_old.mean())

        boots = [gap(*(g[rng.integers(len(g), size=len(g))] for g in groups)) for _ in range(N_BOOT)]
        lo, hi = np.percentile(boots, [2.5, 97.5])
        words.append(
            f"- {task}: kWTA's gain from lambda and optimism minus Regular's: {gap(*groups):+.1f} "
            f"(95 % bootstrap CI {lo:+.1f} to {hi:+.1f})."
        )
    if words:
        lines += ["", "Does kWTA gain more from them than Regular?", "", *words]
    target = []
    for task in GYM_TASKS:
        tile, dqn = by_cell.get((task, "sarsa-tile-lambda")), by_cell.get((task, "dqn"))
        if tile is None or dqn is None:
            continue
        steps, cpu = tile.get("steps_to_score_median"), tile.get("cpu_s_to_score_median")
        within = steps is not None and steps <= tile["budget"] / 4 and cpu is not None
        within = within and cpu <= 0.01 * dqn["cpu_s_train_median"]
        target.append(
            f"- {task}: {tile['n_reached']} of {tile['n']} seeds reach the zoo's DQN score ({ZOO_DQN_SCORE[task]:g}) "
            f"in an evaluation; median {_fmt(steps, 0)} steps (a quarter of the budget: {tile['budget'] // 4}) and "
            f"{_fmt(cpu, 2)} training CPU s (0.01x DQN's: {0.01 * dqn['cpu_s_train_median']:.2f}): "
            f"{'met' if within else 'not met'}."
        )
    if target:
        lines += ["", "Issue 23's target for the tile-coded SARSA(lambda):", "", *target]
    iqm_of = {a["agent"]: a["iqm"] for a in aggregates or []}
    moon = []
    for task in GYM_TASKS:
        frozen, learned = (task, "sarsa-kwta-frozen-lambda"), (task, "sarsa-kwta-lambda")
        if frozen in by_cell and learned in by_cell:
            d = difference_ci(np.array(finals[frozen]), np.array(finals[learned]))
            moon.append(
                f"- {task}: the frozen kWTA code minus the learned one (both SARSA(lambda)), final return: "
                f"{_fmt(d['difference'])} (95 % bootstrap CI {_fmt(d['ci'][0])} to {_fmt(d['ci'][1])}, Welch p "
                f"{_fmt(d['welch_p'], 3)}; n {len(finals[frozen])} / {len(finals[learned])})."
            )
    for agent in ("sarsa-kwta-lambda", "sarsa-kwta-frozen-lambda"):
        verdicts = []
        for task in GYM_TASKS:
            cell, dqn = by_cell.get((task, agent)), by_cell.get((task, "dqn"))
            if cell is None or dqn is None:
                continue
            cpu = cell.get("cpu_s_to_score_median")
            met = 2 * cell["n_reached"] >= cell["n"] and cpu is not None and cpu <= 0.1 * dqn["cpu_s_train_median"]
            verdicts.append(met)
            moon.append(
                f"- {agent}, {task}: {cell['n_reached']} of {cell['n']} seeds reach the zoo's DQN score in an "
                f"evaluation; median {_fmt(cell.get('steps_to_score_median'), 0)} steps and {_fmt(cpu, 2)} training "
                f"CPU s over those (0.1x DQN's: {0.1 * dqn['cpu_s_train_median']:.1f}): {'met' if met else 'not met'}."
            )
        if agent in iqm_of:
            i = iqm_of[agent]
            reach = "every task" if verdicts and all(verdicts) else f"{sum(verdicts)} of {len(verdicts)} tasks"
            moon.append(
                f"- {agent}: IQM {i[0]:.2f} (95 % CI {i[1]:.2f}, {i[2]:.2f}), {'at or above' if i[0] >= 0.9 else 'below'} "
                f"the moonshot's 0.9; its per-task rule met in {reach}."
            )
    if moon:
        lines += [
            "",
            "Issue 23's moonshot for a kWTA network (a task is met when at least half the seeds reach the zoo's "
            "DQN score in an evaluation within the budget, at a median training CPU no more than 0.1x DQN's; and "
            "IQM >= 0.9):",
            "",
            *moon,
        ]
    return lines


def write_readme_section(text: str, readme: Path) -> None:
    """Replace (or append) the marked section at the end of ``benchmarks/README.md``."""
    old = readme.read_text() if readme.is_file() else ""
    block = f"{BEGIN}\n{text}{END}\n"
    if BEGIN in old and END in old:
        new = old[: old.index(BEGIN)] + block + old[old.index(END) + len(END) :].lstrip("\n")
    else:
        new = old.rstrip("\n") + "\n\n" + block
    readme.write_text(new)


def report(out: Path = OUT, readme: Path | None = HERE / "README.md") -> dict[str, Any]:
    runs = load_runs(out)
    rand = random_scores(out)
    summary = summarize(runs, rand)
    _write_json(out / "summary.json", summary)
    make_figures(runs, summary, out)
    text = report_markdown(summary, runs, out)
    (out / "REPORT.md").write_text(text)
    if readme is not None:
        write_readme_section(text, readme)
    return summary


# --------------------------------------------------------------------------------- CLI
def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "_zoo":  # internal: the tuning subprocess
        _zoo_subprocess(argv[1], argv[2:])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "queue"):
        p = sub.add_parser(name)
        p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
        p.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(AGENTS))
        p.add_argument("--max-seed", type=int, default=None, help="only seeds below this")
        p.add_argument("--out", type=Path, default=OUT)
    run_p = sub.choices["run"]
    run_p.add_argument("--max-runs", type=int, default=None, help="stop after this many jobs")
    run_p.add_argument("--commit", action="store_true", help="git-commit each finished run's file")
    run_p.add_argument("--budget", type=int, default=None, help="override every budget (tests, smoke runs)")
    run_p.add_argument("--n-evaluations", type=int, default=N_EVALUATIONS)
    run_p.add_argument("--n-eval-episodes", type=int, default=N_EVAL_EPISODES)
    run_p.add_argument("--tune-trials", type=int, default=TUNE_TRIALS)
    rep = sub.add_parser("report")
    rep.add_argument("--out", type=Path, default=OUT)
    rep.add_argument("--readme", type=Path, default=HERE / "README.md")
    args = parser.parse_args(argv)
    if args.command == "run":
        run_queue(
            args.out,
            args.tasks,
            args.agents,
            args.max_runs,
            args.max_seed,
            args.budget,
            args.commit,
            args.n_evaluations,
            args.n_eval_episodes,
            args.tune_trials,
        )
    elif args.command == "queue":
        left = [job for job in queue(args.tasks, args.agents, args.max_seed) if not job_done(args.out, job)]
        cost: dict[tuple[str, str], list[float]] = {}
        for run in load_runs(args.out):
            cost.setdefault((run["task"], run["agent"]), []).append(run["cpu_s_total"])
        known = 0.0
        for job in left:
            c = cost.get((job[1], job[2]))
            known += float(np.median(c)) if (job[0] == "run" and c) else 0.0
            print(*[x for x in job if x is not None], f"(~{np.median(c):.0f} CPU s)" if job[0] == "run" and c else "")
        print(f"{len(left)} jobs left; ~{known / 3600:.1f} CPU hours for those whose cell has a finished run")
    else:
        report(args.out, args.readme)
        print(f"wrote {args.out / 'REPORT.md'}, {args.out / 'summary.json'}, figures and {args.readme}")


if __name__ == "__main__":
    main()
