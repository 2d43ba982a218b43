"""Why can a run reach the goal in training and fail its frozen greedy test? (acrobot diagnosis)

From a finished run's final weights, plays one episode from the task's start under four
conditions, each from a fresh copy of those weights:

- frozen, greedy: the study's test (deterministic: one episode);
- frozen, epsilon-greedy at the run's last training epsilon (``--episodes`` seeds);
- learning, greedy: SARSA keeps updating at its training alpha, epsilon = 0 (one episode);
- learning, epsilon-greedy at the last epsilon: the next training episode (``--episodes`` seeds).

Frozen against learning separates the in-episode updates from the random actions. With
``--episodes 0`` only the two deterministic (greedy) conditions are played.

    python results/control/scripts/frozen_vs_learning.py results/control/study/runs/acrobot/sarsa-kwta/seed3 \
        --out results/control/diagnosis/frozen_vs_learning_kwta_seed3.json
    for run in results/control/study/runs/acrobot/sarsa-*/seed*; do
        python results/control/scripts/frozen_vs_learning.py $run --episodes 0 \
            --out results/control/diagnosis/greedy_frozen_vs_learning/$(basename $(dirname $run))_$(basename $run).json
    done
    python results/control/scripts/frozen_vs_learning_table.py results/control/diagnosis/greedy_frozen_vs_learning
"""

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from stable_baselines3.common.utils import ConstantSchedule

from sb3_kwta.paper.experiment import EpisodeLogCallback, load_config, make_env
from sb3_kwta.sarsa import SARSA

p = argparse.ArgumentParser()
p.add_argument("run", help="a finished run folder (model.zip, config.yml, episodes.csv)")
p.add_argument("--out", required=True)
p.add_argument("--episodes", type=int, default=20, help="seeds of the epsilon-greedy conditions")
a = p.parse_args()
run = Path(a.run)
config = load_config(run)
episodes = pd.read_csv(run / "episodes.csv", usecols=["epsilon", "success"])
epsilon = float(episodes["epsilon"].iloc[-1])
max_steps = int(make_env(config, n_envs=1).get_attr("max_steps")[0])


frozen_model = SARSA.load(run / "model.zip", device="cpu")  # never updated: one copy serves every frozen episode


def frozen(eps: float, seed: int) -> tuple[bool, int]:
    model = frozen_model
    env = make_env(config, n_envs=1, seed=seed)
    rng = np.random.default_rng(seed)
    obs = env.reset()
    for step in range(1, max_steps + 1):
        action, _ = model.predict(obs, deterministic=True)
        if rng.random() < eps:
            action = rng.integers(env.action_space.n, size=1)
        obs, _, dones, infos = env.step(action)
        if dones[0]:
            return bool(infos[0].get("is_success", False)), step
    return False, max_steps


def learning(eps: float, seed: int) -> tuple[bool, int]:
    env = make_env(config, n_envs=1, seed=seed)
    model = SARSA.load(run / "model.zip", env=env, device="cpu")
    model.exploration_schedule = ConstantSchedule(eps)
    model.exploration_rate = eps
    model._rng = np.random.default_rng(seed)
    log = EpisodeLogCallback()
    model.learn(max_steps, callback=log, reset_num_timesteps=True)
    first = log.rows[0]
    return first["success"], first["steps"]


def summary(results: list[tuple[bool, int]]) -> dict:
    success = np.array([r[0] for r in results])
    steps = np.array([r[1] for r in results])
    return {
        "episodes": len(results),
        "success_rate": float(success.mean()),
        "mean_steps": float(steps.mean()),
        "steps": steps.tolist(),
    }


seeds = range(a.episodes)
report = {
    "run": str(run),
    "last_training_epsilon": epsilon,
    "max_steps": max_steps,
    "last_100_training_episodes_at_goal": float(episodes["success"].tail(100).mean()),
    "frozen_greedy": summary([frozen(0.0, 0)]),
    "learning_greedy": summary([learning(0.0, 0)]),
}
if a.episodes > 0:
    report["frozen_epsilon_greedy"] = summary([frozen(epsilon, s) for s in seeds])
    report["learning_epsilon_greedy"] = summary([learning(epsilon, s) for s in seeds])
Path(a.out).parent.mkdir(parents=True, exist_ok=True)
Path(a.out).write_text(json.dumps(report, indent=1))
print(
    json.dumps(
        {
            k: (v if not isinstance(v, dict) else {kk: vv for kk, vv in v.items() if kk != "steps"})
            for k, v in report.items()
        },
        indent=1,
    )
)
