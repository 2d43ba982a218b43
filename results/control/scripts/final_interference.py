"""Interference and shared winners of the control study's finished SARSA runs, from their final weights.

    python results/control/scripts/final_interference.py     # writes results/control/study/interference_final.csv

Issue 25: the acrobot seeds trained before the probe existed (0-4) and every mountain-car seed have
only their final model, so interference over training cannot be measured for them; this measures it
at the end, with the probe the new runs use during training
(:func:`sb3_kwta.paper.representation.interference_probe` on :data:`PROBE_POINTS` per variable over
the observation box, distances in the box scaled to the unit cube), and prints Welch and
Mann-Whitney p of kWTA against Regular per task.
"""

from pathlib import Path

import pandas as pd

from sb3_kwta.paper.experiment import load_model
from sb3_kwta.paper.representation import PROBE_POINTS, interference_probe, probe_grid
from sb3_kwta.paper.stats import mann_whitney_p, welch_ttest
from sb3_kwta.paper.study import seed_folders

STUDY = Path(__file__).resolve().parents[1] / "study"
AGENTS = ("sarsa-linear", "sarsa-regular", "sarsa-kwta")


def main() -> None:
    rows = []
    for task, points in PROBE_POINTS.items():
        for agent in AGENTS:
            for folder in seed_folders(STUDY / "runs" / task / agent):
                if not (folder / "model.zip").exists():
                    continue
                model = load_model(folder)
                space = model.observation_space
                grid = probe_grid(space.low, space.high, points)
                rows.append(
                    {
                        "task": task,
                        "agent": agent,
                        "seed": int(folder.name[4:]),
                        "episodes": int(pd.read_csv(folder / "test.csv")["episodes"].max()),
                        **interference_probe(model, grid),
                    }
                )
                print(rows[-1], flush=True)
    table = pd.DataFrame(rows)
    table.to_csv(STUDY / "interference_final.csv", index=False, float_format="%.5g")
    for task, group in table.groupby("task"):
        k, r = (group[group["agent"] == a] for a in ("sarsa-kwta", "sarsa-regular"))
        for column in ("interference_far", "interference_near", "shared_far"):
            t = welch_ttest(k[column], r[column])
            print(
                f"{task} {column}: "
                + ", ".join(f"{a} {g[column].mean():.3f}" for a, g in group.groupby("agent"))
                + f"; kWTA vs Regular Welch p = {t.p:.3g}, Mann-Whitney p = {mann_whitney_p(k[column], r[column]):.3g}"
            )


if __name__ == "__main__":
    main()
