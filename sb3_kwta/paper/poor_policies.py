"""Puddle-world runs whose greedy policy is far below the optimum from some starts (issue 28).

A few seeds decide the mean MSE of a network: their frozen greedy policy reaches the goal from
every start but takes a long detour from some. This module finds them in a study folder from
what every run keeps (``evaluation_episodes.csv``: return and optimal return per start;
``result.json``: the MSE and the final epsilon):

- a start is *far below the optimum* when the greedy return is at least :data:`FAR_BELOW`
  reward points below the exact optimum's, or the goal is not reached within T;
- :func:`poor_runs`: per run, the number of such starts, the worst deviation, the MSE and the
  final epsilon; runs with the same MSE to 4 significant digits are flagged (several seeds
  falling into one policy);
- :func:`poor_policy_table`: per network, how many seeds have far-below starts, their median
  MSE against the others', and the final epsilon of both groups with a Mann-Whitney test (the
  frozen-epsilon story says the poor seeds stopped exploring: a lower final epsilon);
- :func:`poor_paths_figure`: for each network's worst seed, the greedy paths from its far-below
  starts beside the optimal paths, on the puddle map (needs that run's ``model.zip``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from sb3_kwta.paper.budgets import SARSA_AGENTS, seed_folders
from sb3_kwta.paper.stats import mann_whitney_p

#: Reward points below the optimal return from which a start counts as far below the optimum
#: (one start at 10 below adds 100 / 386 = 0.26 to the MSE; a detour around a puddle costs more).
FAR_BELOW = 10.0


def poor_runs(out: str | Path, agents: tuple[str, ...] = SARSA_AGENTS) -> pd.DataFrame:
    """One row per finished puddle-world run of ``agents``: ``agent``, ``seed``, ``mse``,
    ``far_below`` (starts at least :data:`FAR_BELOW` below the optimum or failed), ``worst``
    (largest ``optimal - greedy`` return over the successful starts), ``final_epsilon`` and
    ``shared_mse`` (another seed of the network ended with the same MSE to 4 digits)."""
    rows = []
    for agent in agents:
        for folder in seed_folders(Path(out, "runs", "puddle_world", agent)):
            if not (folder / "result.json").exists() or not (folder / "evaluation_episodes.csv").exists():
                continue
            result = json.loads((folder / "result.json").read_text())
            starts = pd.read_csv(folder / "evaluation_episodes.csv")
            below = starts["optimal_return"] - starts["return"]
            far = (~starts["success"]) | (below >= FAR_BELOW)
            rows.append(
                {
                    "agent": agent,
                    "seed": int(folder.name[4:]),
                    "mse": result.get("mse"),
                    "far_below": int(far.sum()),
                    "worst": float(below[starts["success"]].max()),
                    "final_epsilon": result.get("final_epsilon"),
                }
            )
    runs = pd.DataFrame(rows)
    if runs.empty:
        return runs
    rounded = runs["mse"].map(lambda v: float(f"{v:.4g}") if pd.notna(v) else np.nan)
    runs["shared_mse"] = rounded.groupby(runs["agent"]).transform(lambda s: s.duplicated(keep=False)).astype(bool)
    return runs


def poor_policy_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per network: seeds, seeds with far-below starts and their share, seeds sharing an MSE
    with another seed, the median MSE of the poor and of the other seeds, and the median final
    epsilon of both groups with the Mann-Whitney p between them."""
    rows = []
    for agent, group in runs.groupby("agent", sort=False):
        poor = group["far_below"] > 0
        eps = group["final_epsilon"].astype(float)
        rows.append(
            {
                "agent": agent,
                "seeds": len(group),
                "seeds with far-below starts": int(poor.sum()),
                "seeds sharing an MSE": int(group["shared_mse"].sum()),
                "median MSE, far-below seeds": float(group.loc[poor, "mse"].median()) if poor.any() else np.nan,
                "median MSE, other seeds": float(group.loc[~poor, "mse"].median()) if (~poor).any() else np.nan,
                "median final epsilon, far-below seeds": float(eps[poor].median()) if poor.any() else np.nan,
                "median final epsilon, other seeds": float(eps[~poor].median()) if (~poor).any() else np.nan,
                "final epsilon, Mann-Whitney p": mann_whitney_p(eps[poor], eps[~poor]),
            }
        )
    return pd.DataFrame(rows)


def greedy_path(model, env, start: tuple[int, int]) -> list[tuple[int, int]]:
    """The frozen greedy policy's cells from grid cell ``start`` until the goal or T steps."""
    from sb3_kwta.paper.evaluation import greedy_actions

    cells = [start]
    for _ in range(env.max_steps):
        action = int(greedy_actions(model, np.array([env.position_of(cells[-1])], dtype=np.float32))[0])
        cell, _, terminated = env.transition(cells[-1], action)
        cells.append(cell)
        if terminated:
            break
    return cells


def poor_paths_figure(out: str | Path, runs: pd.DataFrame, path: str | Path, max_starts: int = 6) -> Path | None:
    """Each network's worst seed with a model: greedy paths (solid) and optimal paths (dashed) from
    its ``max_starts`` starts farthest below the optimum. None if no such seed has a model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_kwta.envs.puddle_world import PuddleWorldEnv
    from sb3_kwta.paper.experiment import load_config, load_model
    from sb3_kwta.paper.figures import save_figure
    from sb3_kwta.paper.optimum import puddle_world_optimum

    chosen = []
    for agent, group in runs[runs["far_below"] > 0].groupby("agent", sort=False):
        for _, row in group.sort_values("mse", ascending=False).iterrows():
            folder = Path(out, "runs", "puddle_world", agent, f"seed{int(row['seed'])}")
            if (folder / "model.zip").exists():
                chosen.append((agent, int(row["seed"]), folder))
                break
    if not chosen:
        return None
    fig, axes = plt.subplots(1, len(chosen), figsize=(4.2 * len(chosen), 4.2), squeeze=False)
    for ax, (agent, seed, folder) in zip(axes[0], chosen):
        env_kwargs = dict(load_config(folder)["hyperparams"].get("env_kwargs") or {})
        env = PuddleWorldEnv(**env_kwargs)
        model = load_model(folder)
        optimum = puddle_world_optimum(env, gamma=float(model.gamma))
        starts = pd.read_csv(folder / "evaluation_episodes.csv")
        starts["below"] = starts["optimal_return"] - starts["return"]
        worst = starts.sort_values("below", ascending=False).head(max_starts)
        ax.imshow(env.puddle_map(101), origin="lower", extent=(0, 1, 0, 1), cmap="Blues_r", vmin=-40, vmax=0)
        for k, (_, start) in enumerate(worst.iterrows()):
            cell = env.cell_of(float(start["x"]), float(start["y"]))
            colour = f"C{k}"
            greedy = np.array([env.position_of(c) for c in greedy_path(model, env, cell)])
            best = np.array([env.position_of(c) for c in optimum.rollout(env.position_of(cell)).cells])
            ax.plot(
                greedy[:, 0],
                greedy[:, 1],
                "-",
                color=colour,
                lw=1.6,
                label=f"({start['x']:.2f}, {start['y']:.2f}): {start['return']:.0f} vs {start['optimal_return']:.0f}",
            )
            ax.plot(best[:, 0], best[:, 1], "--", color=colour, lw=1.0, alpha=0.7)
            ax.plot(*greedy[0], "o", color=colour, ms=4)
        row = runs[(runs["agent"] == agent) & (runs["seed"] == seed)].iloc[0]
        ax.set_title(f"{agent} seed {seed}: MSE {row['mse']:.3g}, {int(row['far_below'])} starts far below", fontsize=9)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.legend(fontsize=6, loc="lower left", title="start: greedy vs optimal return", title_fontsize=6)
    fig.suptitle(
        "greedy paths (solid) and optimal paths (dashed) from the starts farthest below the optimum", fontsize=10
    )
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
