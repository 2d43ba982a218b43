"""Summary of nenvs.py: per (n_envs, alpha), per seed, the training episodes completed within the
run's env steps (more = shorter episodes = faster learning per env step; for runs made before
nenvs.py recorded the total, the last test's count, a lower bound within 100) and the last test.

    python results/control/scripts/nenvs_summary.py results/control/nenvs
"""

import sys
from pathlib import Path

import pandas as pd

rows = []
for p in sorted(Path(sys.argv[1]).glob("*.csv")):
    d = pd.read_csv(p)
    last = d.sort_values("timesteps").iloc[-1]
    total = d["total_episodes"].iloc[0] if "total_episodes" in d else None
    rows.append(
        {
            "n_envs": int(last["n_envs"]),
            "alpha": last["alpha"],
            "seed": int(last["seed"]),
            "episodes in 1e5 env steps": f"{int(total)}"
            if total is not None and total == total
            else f">= {int(d['episodes'].max())}",
            "last test: success": f"{last['test_success_rate']:.2f}",
            "last test: mean steps": f"{last['test_steps']:.0f}",
            "last test: forward %": f"{100 * last['frac_forward']:.0f}",
            "CPU s": f"{last['run_cpu_s']:.0f}",
        }
    )
t = pd.DataFrame(rows).sort_values(["n_envs", "alpha", "seed"], ascending=[True, False, True])
cols = list(t.columns)
print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
for r in t.itertuples(index=False):
    print("| " + " | ".join(str(v) for v in r) + " |")
