"""One row per run of the greedy frozen-against-learning check (``frozen_vs_learning.py``'s JSON
files in a folder): does the frozen greedy policy reach the goal from the start, and does the
learner, continuing greedily from the same final weights, reach it in its next episode?

    python results/control/scripts/frozen_vs_learning_table.py results/control/diagnosis/greedy_frozen_vs_learning
"""

import argparse
import json
from pathlib import Path

import pandas as pd

from sb3_kwta.paper.study import markdown_table

p = argparse.ArgumentParser()
p.add_argument("folder")
a = p.parse_args()
rows = []
for path in sorted(Path(a.folder).glob("*.json")):
    r = json.loads(path.read_text())
    agent, seed = Path(r["run"]).parts[-2], Path(r["run"]).parts[-1]
    rows.append(
        {
            "agent": agent,
            "seed": seed,
            "last 100 training episodes at the goal": r["last_100_training_episodes_at_goal"],
            "frozen greedy: reaches the goal": r["frozen_greedy"]["success_rate"] == 1.0,
            "frozen greedy: steps": r["frozen_greedy"]["steps"][0],
            "learning greedy: reaches the goal": r["learning_greedy"]["success_rate"] == 1.0,
            "learning greedy: steps": r["learning_greedy"]["steps"][0],
        }
    )
table = pd.DataFrame(rows)
by_agent = table.groupby("agent", sort=False).agg(
    seeds=("seed", "size"),
    frozen_greedy_reaches_the_goal=("frozen greedy: reaches the goal", "sum"),
    learning_greedy_reaches_the_goal=("learning greedy: reaches the goal", "sum"),
)
table.to_csv(Path(a.folder) / "table.csv", index=False)
by_agent.to_csv(Path(a.folder) / "by_agent.csv")
print(markdown_table(table))
print()
print(markdown_table(by_agent.reset_index()))
