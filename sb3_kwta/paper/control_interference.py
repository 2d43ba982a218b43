"""Interference over training on the control tasks (issue 25), from the runs' ``interference.csv``.

The SARSA runs that probe during training (acrobot's seeds from 5 on, mountain car's retrained
runs; :data:`~sb3_kwta.paper.budgets.PROBE_EPISODES`) write one row per probe point: how much one
update at a state moves ``V`` at its grid neighbours and at far states relative to its change at
the state (``interference_near`` / ``_far``), and how many of the top-k units two such states share
(``shared_near`` / ``_far``), on a fixed grid over the observation box
(:func:`~sb3_kwta.paper.representation.interference_probe`). This module puts them beside the
share of training episodes that reached the goal, tests kWTA against Regular at each probe point
(Welch and Mann-Whitney over seeds), asks whether a rise in interference comes before a fall of
the success share (Spearman's rho over consecutive probe intervals; chosen after the first seeds
were seen, so exploratory) and draws the curves with bootstrap bands.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from scipy import stats

from sb3_kwta.paper.budgets import SARSA_AGENTS, seed_folders
from sb3_kwta.paper.control import success_shares
from sb3_kwta.paper.stats import mann_whitney_p, welch_ttest

TASKS = ("mountain_car", "acrobot")
#: the probe's measures this module reports
MEASURES = ("interference_near", "interference_far", "shared_near", "shared_far", "majority_units")


def probe_table(*outs: str | Path, tasks: tuple[str, ...] = TASKS) -> pd.DataFrame:
    """Every probe row of the SARSA runs that have one in the study folders ``outs``, with the
    run's training success share in the 100 episodes up to the probe (``success_before``) and
    between this probe and the previous one (``success_since``; from episode 0 for the first).
    Columns ``study`` (the folder), ``task``, ``agent``, ``seed``, ``episodes``, ``timesteps``, the
    :data:`MEASURES`, ``success_before``, ``success_since``. A (task, agent) probed in more than one
    folder is an error: the seeds would collide."""
    rows = []
    seen: dict[tuple[str, str], str] = {}
    folders: dict[Path, Path] = {}  # a folder named twice (or spelled two ways) counts once
    for o in outs:
        folders.setdefault(Path(o).resolve(), Path(o))
    for out, task in ((o, t) for o in folders.values() for t in tasks):
        for agent in SARSA_AGENTS:
            for folder in seed_folders(Path(out, "runs", task, agent)):
                path = folder / "interference.csv"
                log = folder / "episodes.csv"
                if not path.exists() or not log.exists() or log.stat().st_size <= 1:
                    continue
                if seen.setdefault((task, agent), str(out)) != str(out):
                    raise ValueError(f"{task} {agent} has probed runs in {seen[(task, agent)]} and {out}")
                probes = pd.read_csv(path)
                success = pd.read_csv(log, usecols=["success"])["success"].astype(float)
                previous = 0
                for _, probe in probes.iterrows():
                    e = int(probe["episodes"])
                    if e > len(success):
                        raise ValueError(f"{path}: a probe after {e} episodes, but {log} has {len(success)}")
                    before, since = success_shares(success, [(max(e - 100, 0), e), (previous, e)])
                    rows.append(
                        {
                            "study": str(out),
                            "task": task,
                            "agent": agent,
                            "seed": int(folder.name[4:]),
                            "episodes": e,
                            "timesteps": int(probe["timesteps"]),
                            **{m: float(probe[m]) for m in MEASURES},
                            "success_before": before,
                            "success_since": since,
                        }
                    )
                    previous = e
    columns = ["study", "task", "agent", "seed", "episodes", "timesteps", *MEASURES, "success_before", "success_since"]
    return pd.DataFrame(rows, columns=columns)


def kwta_vs_regular(
    table: pd.DataFrame, measures: tuple[str, ...] = ("interference_far", "shared_far")
) -> pd.DataFrame:
    """Per task, probe point and measure: kWTA's and Regular's mean over seeds, Welch's and
    Mann-Whitney's two-sided p (NaN below 2 seeds a side)."""
    rows = []
    for (task, episodes), g in table.groupby(["task", "episodes"]):
        k, r = g[g["agent"] == "sarsa-kwta"], g[g["agent"] == "sarsa-regular"]
        for m in measures:
            test = welch_ttest(k[m], r[m])
            rows.append(
                {
                    "task": task,
                    "episodes": int(episodes),
                    "measure": m,
                    "n_kwta": len(k),
                    "n_regular": len(r),
                    "kwta": test.mean_a,
                    "regular": test.mean_b,
                    "welch_p": test.p,
                    "mann_whitney_p": mann_whitney_p(k[m], r[m]),
                }
            )
    return pd.DataFrame(rows)


def lead_lag(table: pd.DataFrame, measure: str = "interference_far") -> pd.DataFrame:
    """Does a rise in ``measure`` come before a fall of the success share? For every run and
    consecutive probe points ``p_(i-1) < p_i < p_(i+1)``: the change of ``measure`` from
    ``p_(i-1)`` to ``p_i`` and the change of the success share from the interval before ``p_i`` to
    the one after it (``success_since``). Per task and agent: Spearman's rho of the two over all
    runs' intervals, its p, and the number of pairs (exploratory)."""
    pairs = []
    for (task, agent, _seed), g in table.sort_values("episodes").groupby(["task", "agent", "seed"]):
        x, s = g[measure].to_numpy(), g["success_since"].to_numpy()
        for i in range(1, len(g) - 1):
            pairs.append((task, agent, x[i] - x[i - 1], s[i + 1] - s[i]))
    df = pd.DataFrame(pairs, columns=["task", "agent", "rise", "success_change"])
    rows = []
    for (task, agent), g in df.groupby(["task", "agent"]):
        ok = g.dropna()
        if len(ok) >= 3 and ok["rise"].nunique() > 1 and ok["success_change"].nunique() > 1:
            rho, p = stats.spearmanr(ok["rise"], ok["success_change"])
        else:
            rho, p = float("nan"), float("nan")
        rows.append({"task": task, "agent": agent, "pairs": len(ok), "spearman_rho": float(rho), "p": float(p)})
    return pd.DataFrame(rows, columns=["task", "agent", "pairs", "spearman_rho", "p"])


def interference_figure(out: str | Path, table: pd.DataFrame) -> Path | None:
    """Per task: far-state interference, far states' shared winners and the training success share
    per 100 episodes, per network, mean over seeds with a 95 % bootstrap band
    (``figures/interference_training.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_kwta.paper.control_figures import agent_color, episode_curves, plot_band
    from sb3_kwta.paper.figures import save_figure

    tasks = [t for t in TASKS if t in set(table["task"])]
    if not tasks:
        return None
    fig, axes = plt.subplots(len(tasks), 3, figsize=(14, 3.6 * len(tasks)), squeeze=False)
    for row, task in zip(axes, tasks):
        probed = table[table["task"] == task]
        for agent in SARSA_AGENTS:
            runs = probed[probed["agent"] == agent]
            if runs.empty:
                continue
            color = agent_color(agent)
            plot_band(row[0], runs, "episodes", "interference_far", agent, color)
            plot_band(row[1], runs, "episodes", "shared_far", agent, color)
            curves = episode_curves(runs["study"].iloc[0], task, agent)
            curves = curves[curves["seed"].isin(set(runs["seed"]))] if not curves.empty else curves
            if not curves.empty:
                plot_band(row[2], curves, "episodes", "success", agent, color)
        row[0].set_ylabel(f"{task}\n|dV(far)| / |dV(s)|")
        row[1].set_ylabel("far states' shared top-k units")
        row[2].set_ylabel("training episodes at the goal")
        for ax in row:
            ax.set_xlabel("training episodes")
            ax.legend(fontsize=7)
    axes[0][0].set_title("interference at far states")
    axes[0][1].set_title("shared winners at far states")
    axes[0][2].set_title("success share (per 100 episodes, probed seeds)")
    return save_figure(fig, Path(out) / "figures" / "interference_training.png")


def report(out: str | Path, *more: str | Path) -> tuple[str, list[Path]]:
    """Write ``interference_training.csv``, ``interference_tests.csv``, ``interference_lead_lag.csv``
    and the figure into the study folder ``out``, from the probed runs of ``out`` and of the
    folders ``more``; return their tables (markdown) and the figure."""
    from sb3_kwta.paper.tables import markdown_table

    out = Path(out)
    table = probe_table(out, *more)
    if table.empty:
        return "", []
    table.to_csv(out / "interference_training.csv", index=False, float_format="%.5g")
    tests = kwta_vs_regular(table)
    tests.to_csv(out / "interference_tests.csv", index=False, float_format="%.4g")
    lags = lead_lag(table)
    lags.to_csv(out / "interference_lead_lag.csv", index=False, float_format="%.4g")
    figure = interference_figure(out, table)
    text = (
        "interference over training, kWTA against Regular per probe point:\n\n"
        f"{markdown_table(tests)}\n\n"
        "a rise in far interference before a fall of the training success share (Spearman, exploratory):\n\n"
        f"{markdown_table(lags)}"
    )
    return text, [figure] if figure else []


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m sb3_kwta.paper.control_interference",
        description="interference over training of the probed SARSA runs of one or more control study folders",
    )
    parser.add_argument("out", help="the study folder the tables and the figure go to (its probed runs included)")
    parser.add_argument("more", nargs="*", help="further study folders whose probed runs to include")
    args = parser.parse_args(argv)
    text, figures = report(args.out, *args.more)
    print(text or "no probed runs")
    print("\n".join(str(p) for p in figures))


if __name__ == "__main__":
    main()
