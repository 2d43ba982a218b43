"""Summary of nenvs.py: per (n_envs, alpha), over seeds, env steps needed for the first 100/200/300
training episodes (fewer = shorter episodes = faster learning per env step) and the last test.

    python results/control/scripts/nenvs_summary.py results/control/nenvs
"""
import sys
from pathlib import Path

import numpy as np
import pandas as pd

df = pd.concat([pd.read_csv(p) for p in sorted(Path(sys.argv[1]).glob("*.csv"))])
rows = []
for (n, alpha), g in df.groupby(["n_envs", "alpha"]):
    row = {"n_envs": n, "alpha": alpha, "seeds": g["seed"].nunique()}
    for e in (100, 200, 300):
        steps = g[g["episodes"] == e].groupby("seed")["timesteps"].first()
        row[f"steps to {e} episodes"] = (f"{steps.mean():.0f} ± {steps.std(ddof=1) / np.sqrt(len(steps)):.0f} (n={len(steps)})"
                                        if len(steps) > 1 else (f"{steps.mean():.0f} (n=1)" if len(steps) else "not reached"))
    last = g.sort_values("timesteps").groupby("seed").tail(1)
    row["last test: success"] = f"{last['test_success_rate'].mean():.2f}"
    row["last test: forward %"] = f"{100 * last['frac_forward'].mean():.0f}"
    row["CPU s per run"] = f"{g.groupby('seed')['run_cpu_s'].first().mean():.0f}"
    rows.append(row)
t = pd.DataFrame(rows)
cols = list(t.columns)
print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
for r in t.itertuples(index=False):
    print("| " + " | ".join(str(v) for v in r) + " |")
