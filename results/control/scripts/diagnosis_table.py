"""The diagnosis runs' probes (diagnose_mountain_car.py) as one markdown table and a figure.

python results/control/scripts/diagnosis_table.py results/control/diagnosis
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

folder = Path(sys.argv[1])
frames = [pd.read_csv(p).assign(run=p.stem) for p in sorted(folder.glob("*.csv")) if "saved" not in p.stem]
df = pd.concat(frames)
cols = [
    "run",
    "episode",
    "timesteps",
    "epsilon",
    "alpha",
    "max_Q",
    "mean_maxQ",
    "frac_Q_above_0",
    "frac_forward",
    "eff_step_mean",
    "reach_mean",
    "train_steps_mean100",
    "train_success100",
]
if "arg_alpha_overwritten" in df:  # a run made before diagnose_mountain_car.py kept the probe's alpha
    df["alpha"] = df["alpha"].fillna(float("nan"))
rows = df[df["episode"].isin([200, 700, 1000, 1500])][cols]
fmt = {c: "{:.3g}" for c in cols[3:]}
lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
for r in rows.itertuples(index=False):
    lines.append("| " + " | ".join(fmt.get(c, "{}").format(v) for c, v in zip(cols, r)) + " |")
(folder / "summary.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
fig, axes = plt.subplots(1, 4, figsize=(17, 3.6), constrained_layout=True)
for run, sub in df.groupby("run"):
    for ax, col in zip(axes, ["max_Q", "frac_forward", "eff_step_mean", "train_steps_mean100"]):
        ax.plot(sub["episode"], sub[col], label=run)
        ax.set_xlabel("training episodes")
        ax.set_ylabel(col)
axes[0].axhline(0, color="k", lw=0.5)
axes[2].set_yscale("log")
axes[3].set_yscale("log")
axes[0].legend(fontsize=7)
fig.suptitle(
    "mountain car, seed 0: max over a 60x60 grid of max_a Q (true values <= 0), greedy 'forward' fraction, "
    "alpha ||grad q||^2, training steps"
)
fig.savefig(folder / "diagnosis.png", dpi=100)
