"""What keeps kWTA's learned code local enough for optimism to work (issue 23's moonshot).

The learning benchmark's SARSA(lambda) kWTA (``learning.py``'s hand-set ``sarsa-kwta-lambda``:
lambda 0.9, ``normalize_step`` alpha 0.1, optimistic ``q_init=0`` and epsilon 0 under -1 rewards)
scores IQM 0.05 where the same Sarsa(lambda) on a tile code scores 0.94. The probe of the issue
saw why: after training, far-apart states share most of their winners, so every update lowers Q
everywhere and the optimism that drives exploration is gone. This script trains that agent and
variants of it that each remove one source of non-local updates, and measures per run:

- ``final``: the greedy policy's mean return over 10 episodes of a separately seeded env, and its
  normalised score (0 = uniform random, 1 = the zoo's published DQN score, as in ``learning.py``);
- ``shared_far``: the mean fraction of the top-k units that two far-apart states of a fixed probe
  grid share (chance: k / n_hidden), ``interference_far``: how much one update at s moves
  ``V(s') = max_a Q(s', a)`` at far states relative to ``V(s)`` (``paper.representation``'s
  ``interference_probe`` on a grid over the code's box);
- ``optimistic_share``: the fraction of the probe grid whose ``max_a Q`` is still above -1 (under
  -1 rewards and ``q_init=0``: states the agent still expects to be worth trying).

The variants (on top of ``sarsa-kwta-lambda``):

- ``zero-losers``: losers' activity and gradient are 0 (the authors' code variant), so the head
  update touches the k winners only, not every unit's small sigmoid tail;
- ``no-bias``: no bias in the hidden layer or the head (the head's bias is shared by every state:
  one update moves Q everywhere by alpha delta); ``q_init=0`` starts level through a zeroed head;
- ``local``: both; ``local-wide``: both, with the hidden weights drawn 10x wider (``init_range``
  0.5; ``local-wider``: 2.0, so the fixed random projection dominates the learned drift of the
  winners); ``local-k5``:
  both with k = 5 % of the units; ``local-slow``: both at alpha 0.03;
- ``slow-hidden``: ``local`` with the hidden layer's step 0.1 of the head's (``hidden_lr_scale``);
  ``frozen``: ``local`` with the hidden layer frozen at its random initialisation (scale 0: the
  fixed sparse code of a random projection, only the head learns); ``frozen-sparse``: frozen with
  1000 units and k = 2 % (20 winners, chance overlap 0.02); ``frozen-sparser``: 2000 units, k = 1 %
  (20 winners); ``frozen-sparse-fast``: frozen-sparse at alpha 0.3.

    python benchmarks/kwta_locality.py                 # 3 tasks x 13 variants x 3 seeds (about 10 CPU min)
    python benchmarks/kwta_locality.py --seeds 10 --variants base local
    python benchmarks/kwta_locality.py --report        # the table from results/kwta_locality.json

Writes ``results/kwta_locality.json`` (every run, appended; rerunning a finished run skips it) and
``results/kwta_locality.md`` (per task x variant: mean and 95 % bootstrap CI over seeds).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import learning  # noqa: E402  (the learning benchmark's settings, budgets and normalisation)

OUT = HERE / "results" / "kwta_locality.json"
TABLE = HERE / "results" / "kwta_locality.md"

_LOCAL = {"zero_losers": True, "bias": False}
#: variant -> (changes to the SARSA entry, changes to its policy_kwargs)
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "base": ({}, {}),
    "zero-losers": ({}, {"zero_losers": True}),
    "no-bias": ({}, {"bias": False}),
    "local": ({}, _LOCAL),
    "local-wide": ({}, {**_LOCAL, "init_range": 0.5}),
    "local-wider": ({}, {**_LOCAL, "init_range": 2.0}),
    "local-k5": ({}, {**_LOCAL, "k_ratio": 0.05}),
    "local-slow": ({"learning_rate": 0.03}, _LOCAL),
    "slow-hidden": ({}, {**_LOCAL, "hidden_lr_scale": 0.1}),
    "frozen": ({}, {**_LOCAL, "hidden_lr_scale": 0.0}),
    "frozen-sparse": ({}, {**_LOCAL, "hidden_lr_scale": 0.0, "n_hidden": 1000, "k_ratio": 0.02}),
    "frozen-sparser": ({}, {**_LOCAL, "hidden_lr_scale": 0.0, "n_hidden": 2000, "k_ratio": 0.01}),
    "frozen-sparse-fast": (
        {"learning_rate": 0.3},
        {**_LOCAL, "hidden_lr_scale": 0.0, "n_hidden": 1000, "k_ratio": 0.02},
    ),
}
#: probe grid points per state variable (CartPole 4^4, MountainCar 21^2, Acrobot 3^6 states)
PROBE_POINTS = {"CartPole-v1": 4, "MountainCar-v0": 21, "Acrobot-v1": 3}
N_EVAL_EPISODES = 10


def entry_of(task: str, variant: str) -> dict[str, Any]:
    from sb3_kwta.paper.run_config import eval_kwargs

    entry = learning.lambda_settings(task, "sarsa-kwta-lambda")
    changes, policy_changes = VARIANTS[variant]
    entry.update(changes)
    entry["policy_kwargs"] = {**eval_kwargs(entry["policy_kwargs"]), **policy_changes}
    return entry


def probe_box(model: Any) -> tuple[np.ndarray, np.ndarray]:
    encoder = model.policy.extractor.encoder
    return np.asarray(encoder.low, dtype=np.float64), np.asarray(encoder.high, dtype=np.float64)


def one_run(task: str, variant: str, seed: int) -> dict[str, Any]:
    import torch as th
    from stable_baselines3.common.evaluation import evaluate_policy

    from sb3_kwta import SARSA
    from sb3_kwta.paper.representation import interference_probe, probe_grid

    th.set_num_threads(1)
    entry = entry_of(task, variant)
    entry.pop("policy")
    t0 = time.process_time()
    model = SARSA("KWTAPolicy", gym.make(task), seed=seed, **entry)
    model.learn(learning.budget_of(task))
    train_cpu = time.process_time() - t0
    eval_env = gym.make(task)
    eval_env.reset(seed=seed + learning.EVAL_SEED_OFFSET)
    returns, _ = evaluate_policy(model, eval_env, N_EVAL_EPISODES, deterministic=True, return_episode_rewards=True)
    low, high = probe_box(model)
    grid = probe_grid(low, high, PROBE_POINTS[task])
    probe = interference_probe(model, grid)
    v = model.policy.q_net(th.as_tensor(grid.states)).detach().numpy().max(axis=1)
    final = float(np.mean(returns))
    return {
        "task": task,
        "variant": variant,
        "seed": seed,
        "final": final,
        "score": learning.normalized(task, final, learning.random_scores()),
        "train_cpu_s": round(train_cpu, 2),
        "engine": model.engine_used,
        "optimistic_share": float(np.mean(v > -1.0)),
        **probe,
        "entry": {**entry, "policy_kwargs": repr(entry["policy_kwargs"])},
    }


def load(path: Path = OUT) -> list[dict[str, Any]]:
    return json.loads(path.read_text())["runs"] if path.is_file() else []


def save(runs: list[dict[str, Any]], path: Path = OUT) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"command": "python benchmarks/kwta_locality.py", "runs": runs}, indent=1) + "\n")
    tmp.replace(path)


def report(runs: list[dict[str, Any]]) -> str:
    import pandas as pd

    from sb3_kwta.paper.stats import bootstrap_mean_ci

    df = pd.DataFrame(runs)
    cols = ["final", "score", "shared_far", "interference_far", "optimistic_share", "train_cpu_s"]
    lines = [
        "## kWTA's locality and optimism (issue 23)",
        "",
        "Generated by `python benchmarks/kwta_locality.py --report` from `results/kwta_locality.json`; "
        "mean over seeds with a 95 % bootstrap CI of the mean. Chance `shared_far` is k / n_hidden "
        "(0.1; 0.05 for local-k5, 0.02 for frozen-sparse and frozen-sparse-fast, 0.01 for frozen-sparser). "
        "`train_cpu_s` includes the compilation of a kernel signature the process had not run before "
        "(e.g. CartPole slow-hidden seed 0, 18.5 s against 0.7 s for its other seeds).",
        "",
        "| task | variant | n | " + " | ".join(cols) + " |",
        "|---|---|---|" + "---|" * len(cols),
    ]
    order = {v: i for i, v in enumerate(VARIANTS)}
    for (task, variant), g in sorted(df.groupby(["task", "variant"]), key=lambda kv: (kv[0][0], order[kv[0][1]])):
        cells = []
        for c in cols:
            x = g[c].to_numpy(dtype=float)
            if len(x) > 1 and c != "train_cpu_s":
                lo, hi = bootstrap_mean_ci(x)
                cells.append(f"{x.mean():.3g} ({lo:.3g}, {hi:.3g})")
            else:
                cells.append(f"{x.mean():.3g}")
        lines.append(f"| {task} | {variant} | {len(g)} | " + " | ".join(cells) + " |")
    iqm_rows = ["", "Aggregate over the three tasks (IQM of the normalised final scores, all seeds):", ""]
    for variant in VARIANTS:
        s = df.loc[df.variant == variant, "score"].to_numpy(dtype=float)
        if len(s):
            iqm_rows.append(f"- {variant}: IQM {learning.iqm(s):.2f} over {len(s)} runs")
    return "\n".join(lines + iqm_rows) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(learning.GYM_TASKS))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--report", action="store_true", help="only write the table from the JSON")
    args = parser.parse_args(argv)
    runs = load()
    if not args.report:
        done = {(r["task"], r["variant"], r["seed"]) for r in runs}
        for seed in range(args.seeds):
            for task in args.tasks:
                for variant in args.variants:
                    if (task, variant, seed) in done:
                        continue
                    run = one_run(task, variant, seed)
                    print(
                        f"{task} {variant} seed {seed}: final {run['final']:.1f} shared_far {run['shared_far']:.2f} "
                        f"optimistic {run['optimistic_share']:.2f} ({run['train_cpu_s']} CPU s)",
                        flush=True,
                    )
                    runs.append(run)
                    save(runs)
    TABLE.write_text(report(runs))
    print(TABLE.read_text())


if __name__ == "__main__":
    main()
