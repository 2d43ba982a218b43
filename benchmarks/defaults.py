"""What ``SARSA("KWTAPolicy", env)`` learns with no tuning, beyond the paper's tasks.

For each env and setting, train ``--seeds`` seeds for the env's budget, then score the greedy
policy with SB3's ``evaluate_policy`` (``--eval-episodes`` episodes on a fresh, seeded copy of the
env). The settings: SARSA's defaults (on a one-hot code that is tabular SARSA, the discrete tasks'
baseline) and two variants of it on a one-hot code (alpha 0.5, optimistic ``q_init=0``), the kWTA
and Regular networks on the same code, a kWTA code frozen at its random
initialisation (``kwta-frozen``, from ``kwta_locality.py``), the textbook's tile-coded
Sarsa(lambda) on a Box, and SB3's ``DQN("MlpPolicy")`` with SB3's own defaults (the zoo tunes no
DQN for these tasks; SB3 feeds it a Discrete observation one-hot), each at the same budget.
Writes ``benchmarks/results/defaults.json`` after every run (a rerun skips the runs it holds;
``--fresh`` starts over) and ``defaults.md``, a Markdown table: the mean of the seeds' scores with
a 95 % bootstrap CI and their range, the difference from the default's mean with a 95 % bootstrap
CI (the two settings' seeds resampled independently), the env's reward threshold where Gymnasium
gives one, CPU seconds per run.

    python benchmarks/defaults.py                      # every env x setting below, 10 seeds
    python benchmarks/defaults.py --envs FrozenLake-v1 --settings default kwta-zero-losers
    # the rows *-net and *-net-alpha-0.3 (2026-12-24, 5 seeds):
    python benchmarks/defaults.py --envs Identity-4 FrozenLake-v1 CliffWalking-v1 Taxi-v4 \
        --settings kwta-net regular-net kwta-net-alpha-0.3 regular-net-alpha-0.3 --seeds 5
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.envs import IdentityEnv
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_kwta import SARSA, DivergenceError

#: env -> training steps
BUDGETS = {
    "Identity-4": 4_000,
    "FrozenLake-v1": 50_000,
    "CliffWalking-v1": 20_000,
    "Taxi-v4": 200_000,
    "CartPole-v1": 50_000,
}
#: SB3's identity test (tests/test_identity.py): IdentityEnv(4), gamma 0.4 for every algorithm there;
#: CliffWalking-v1 has no time limit of its own, so a greedy policy that loops would never end.
MAKE = {
    "Identity-4": lambda: IdentityEnv(4),
    "CliffWalking-v1": lambda: gym.make("CliffWalking-v1", max_episode_steps=200),
}
ENV_SARSA_KWARGS = {"Identity-4": dict(gamma=0.4)}
THRESHOLDS = {"Identity-4": 90.0}

#: setting -> (SARSA keyword arguments on top of the env, which observation spaces it applies to:
#: "any", "box" or "discrete")
SETTINGS: dict[str, tuple[dict, str]] = {
    "default": ({}, "any"),
    # the tabular default's alternatives on a one-hot code: a larger alpha, optimistic values
    "default-alpha-0.5": (dict(learning_rate=0.5), "discrete"),
    "default-q0": (dict(policy_kwargs=dict(q_init=0.0)), "discrete"),
    # the best kWTA setting of a first probe on the discrete tasks (zero_losers keeps the code sparse)
    "kwta-zero-losers": (dict(learning_rate=0.1, policy_kwargs=dict(net="kwta", zero_losers=True)), "any"),
    # the Regular network (220 sigmoid units) on the same code; at kWTA's alpha 0.1 it diverges
    # (alpha |h|^2 is about 5 with 220 active units), so with the step scaled to the code:
    # normalize_step removes 0.3 of each TD error at (s, a), as the tabular default's alpha does
    "regular": (dict(learning_rate=0.3, normalize_step=True, policy_kwargs=dict(net="regular")), "any"),
    # a kWTA code that stays local (benchmarks/kwta_locality.py): the hidden layer frozen at its
    # random initialisation, 1000 units, 20 winners, zeroed losers, no bias; only the head learns
    "kwta-frozen": (
        dict(
            learning_rate=0.1,
            policy_kwargs=dict(
                net="kwta", zero_losers=True, bias=False, hidden_lr_scale=0.0, n_hidden=1000, k_ratio=0.02
            ),
        ),
        "any",
    ),
    # the textbook's tile-coded linear Sarsa(lambda) (Sutton & Barto, ch. 10 and 12)
    "tile-sarsa-lambda": (
        dict(learning_rate=0.5, normalize_step=True, trace_lambda=0.9, policy_kwargs=dict(net="linear", code="tile")),
        "box",
    ),
    # SB3's DQN with its defaults (gamma as the env's SARSA runs use)
    "dqn": ({}, "any"),
    # a hidden layer on the one-hot code, only the network named: the default alpha for it (0.005,
    # sarsa_checks.DEFAULT_LEARNING_RATES), and the tabular 0.3 it took before 2026-12-24
    "kwta-net": (dict(policy_kwargs=dict(net="kwta")), "discrete"),
    "regular-net": (dict(policy_kwargs=dict(net="regular")), "discrete"),
    "kwta-net-alpha-0.3": (dict(learning_rate=0.3, policy_kwargs=dict(net="kwta")), "discrete"),
    "regular-net-alpha-0.3": (dict(learning_rate=0.3, policy_kwargs=dict(net="regular")), "discrete"),
}


def make_env(env_id: str) -> gym.Env:
    return MAKE[env_id]() if env_id in MAKE else gym.make(env_id)


def applies(env_id: str, setting: str) -> bool:
    kind, is_box = SETTINGS[setting][1], isinstance(make_env(env_id).observation_space, gym.spaces.Box)
    return kind == "any" or (kind == "box") == is_box


def run(env_id: str, setting: str, seed: int, eval_episodes: int) -> dict:
    start = time.process_time()
    kwargs = {**ENV_SARSA_KWARGS.get(env_id, {}), **SETTINGS[setting][0]}
    if setting == "dqn":
        model = DQN("MlpPolicy", make_env(env_id), seed=seed, device="cpu", **kwargs)
    else:
        model = SARSA("KWTAPolicy", make_env(env_id), seed=seed, **kwargs)
    try:
        model.learn(BUDGETS[env_id])
    except DivergenceError as exc:  # a result too: recorded, not scored
        return dict(env=env_id, setting=setting, seed=seed, steps=BUDGETS[env_id], score=None, diverged=str(exc))
    train_cpu = time.process_time() - start
    eval_env = make_env(env_id)
    eval_env.reset(seed=10_000 + seed)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=eval_episodes, deterministic=True)
    return dict(
        env=env_id,
        setting=setting,
        seed=seed,
        steps=BUDGETS[env_id],
        score=float(mean),
        score_std=float(std),
        train_cpu_s=round(train_cpu, 2),
        engine=getattr(model, "engine_used", "torch"),
    )


def _scores(rows: list[dict], env_id: str, setting: str) -> list[float]:
    return [r["score"] for r in rows if (r["env"], r["setting"]) == (env_id, setting) and r["score"] is not None]


def table(rows: list[dict]) -> str:
    from sb3_kwta.paper.stats import bootstrap_difference_ci, bootstrap_mean_ci

    lines = [
        "| env | setting | n | score: mean (95 % CI) [min, max] | − default (95 % CI) | threshold | CPU s / run |",
        "|---|---|---|---|---|---|---|",
    ]
    keys = sorted({(r["env"], r["setting"]) for r in rows}, key=lambda k: (k[0], list(SETTINGS).index(k[1])))
    for env_id, setting in keys:
        cell = [r for r in rows if (r["env"], r["setting"]) == (env_id, setting)]
        scores = _scores(rows, env_id, setting)
        diverged = len(cell) - len(scores)
        if not scores:
            lines.append(f"| {env_id} | {setting} | {len(cell)} | diverged in all {diverged} seeds | | | |")
            continue
        cpu = np.mean([r["train_cpu_s"] for r in cell if r["score"] is not None])
        threshold = THRESHOLDS[env_id] if env_id in THRESHOLDS else gym.spec(env_id).reward_threshold
        lo, hi = bootstrap_mean_ci(np.array(scores))
        base = _scores(rows, env_id, "default")
        diff = ""
        if setting != "default" and len(base) > 1 and len(scores) > 1:
            d_lo, d_hi = bootstrap_difference_ci(scores, base)
            diff = f"{np.mean(scores) - np.mean(base):+.2f} ({d_lo:+.2f}, {d_hi:+.2f})"
        lines.append(
            f"| {env_id} | {setting} | {len(cell)} | {np.mean(scores):.2f} ({lo:.2f}, {hi:.2f}) "
            f"[{min(scores):.2f}, {max(scores):.2f}]{f'; {diverged} diverged' if diverged else ''} | {diff} | "
            f"{'' if threshold is None else threshold} | {cpu:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=list(BUDGETS), choices=list(BUDGETS))
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--fresh", action="store_true", help="drop the runs the output file holds")
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "defaults.json")
    args = parser.parse_args()
    # one torch thread (DQN): with torch's default of one per core, DQN ran 6x slower on this busy 2-core machine
    th.set_num_threads(1)
    rows = [] if args.fresh or not args.out.is_file() else json.loads(args.out.read_text())["rows"]
    done = {(r["env"], r["setting"], r["seed"]) for r in rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for seed in range(args.seeds):  # seed by seed, so a stopped run leaves every cell with as many seeds
        for env_id in args.envs:
            for setting in [s for s in args.settings if applies(env_id, s)]:
                if (env_id, setting, seed) in done:
                    continue
                rows.append(run(env_id, setting, seed, args.eval_episodes))
                print(json.dumps(rows[-1]), flush=True)
                tmp = args.out.with_suffix(".tmp")
                tmp.write_text(json.dumps({"command": "python benchmarks/defaults.py", "rows": rows}, indent=1) + "\n")
                tmp.replace(args.out)
    args.out.with_suffix(".md").write_text(table(rows) + "\n")
    print(table(rows))


if __name__ == "__main__":
    main()
