"""How the hidden code's overlap changes from initialisation to the end of training.

    python results/scripts/code_drift.py            # writes results/code_drift.csv

For each network with a hidden layer: the fraction of the 22 most active units shared by
the nearest and by the farthest pairs of puddle-world grid states, at initialisation
(seeds 0-2, the paper's uniform +-0.05 weights) and after the main job's training
(results/main, 6000 episodes; it keeps every run's model), with the spread of the hidden biases and of the
state-independent part of the net input (the per-unit mean of W x over states).
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import torch as th

import sb3_kwta  # noqa: F401  (registers the environments)
from sb3_kwta import SARSA
from sb3_kwta.envs import PuddleWorldEnv
from sb3_kwta.paper.figures import code_overlap

HERE = Path(__file__).resolve().parents[1]
POSITIONS = PuddleWorldEnv().grid_positions().astype(np.float32)


def describe(model: SARSA, net: str, stage: str, seed: int) -> dict:
    extractor = model.policy.extractor
    with th.no_grad():
        x = extractor.encoder(th.as_tensor(POSITIONS))
        codes = extractor(th.as_tensor(POSITIONS)).numpy()
        input_part = (x @ extractor.hidden.weight.T).numpy()
    overlap = code_overlap(codes, POSITIONS.astype(np.float64))
    return {
        "net": net,
        "stage": stage,
        "seed": seed,
        "shared_top_k_nearest": overlap["shared_top_k"].iloc[0],
        "shared_top_k_farthest": overlap["shared_top_k"].iloc[-1],
        "hidden_bias_std": float(extractor.hidden.bias.detach().std()),
        "state_independent_input_std": float(input_part.mean(axis=0).std()),
        "state_dependent_input_std": float(input_part.std(axis=0).mean()),
    }


def main() -> pd.DataFrame:
    rows = []
    for net in ("regular", "kwta"):
        for seed in range(3):
            env = gym.make("sb3_kwta/PuddleWorld-v0")
            rows.append(describe(SARSA("KWTAPolicy", env, seed=seed, policy_kwargs=dict(net=net)), net, "init", seed))
            trained = HERE / f"main/runs/puddle_world/sarsa-{net}/seed{seed}/model.zip"
            rows.append(describe(SARSA.load(trained), net, "trained (6000 episodes)", seed))
    table = pd.DataFrame(rows)
    table.to_csv(HERE / "code_drift.csv", index=False, float_format="%.4g")
    print(table.groupby(["net", "stage"]).mean(numeric_only=True).drop(columns="seed").round(3).to_string())
    return table


if __name__ == "__main__":
    main()
