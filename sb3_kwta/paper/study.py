"""The paper's studies' summaries: tables, t-tests, figures and ``REPORT.md`` of a study folder.

A study (:mod:`sb3_kwta.paper.budgets`: tasks x agents x seeds) is run by
:func:`sb3_kwta.paper.runner.run_study`; each run's folder ``<out>/runs/<task>/<agent>/seed<k>/``
gets ``result.json`` when it finishes. :func:`summarize` then writes per task
``summary_<task>.csv`` (mean and s.e.m. over seeds), ``ttests_<task>.csv`` (Welch's and
Student's t between networks), the figures, and ``REPORT.md`` beside the paper's published
numbers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_kwta.paper.budgets import AGENTS, SARSA_AGENTS, seed_folders
from sb3_kwta.paper.tables import markdown_table, mean_sem_cells

#: The paper's puddle-world numbers (NOTES.md; 20 runs per network).
PAPER_PUDDLE = {
    "success_rate": {"sarsa-linear": 0.933, "sarsa-regular": 0.990, "sarsa-kwta": 0.999},
    "ttests": {
        ("mse", "sarsa-regular", "sarsa-linear"): 4.692,
        ("mse", "sarsa-kwta", "sarsa-regular"): 6.663,
        ("success_rate", "sarsa-linear", "sarsa-regular"): 2.306,
        ("success_rate", "sarsa-regular", "sarsa-kwta"): 2.205,
    },
}

#: Pairs compared by t-tests (the paper's: Regular vs Linear, kWTA vs Regular).
PAIRS = [
    ("sarsa-regular", "sarsa-linear"),
    ("sarsa-kwta", "sarsa-regular"),
    ("sarsa-kwta", "sarsa-linear"),
    ("dqn-kwta", "dqn-mlp"),
]

METRICS = {
    "puddle_world": ["success_rate", "mse", "rmse", "mse_discounted", "episodes", "env_steps"],
    "mountain_car": [
        "test_steps",
        "test_success_rate",
        "test_td_error",
        "value_rmse",
        "value_corr",
        "episodes",
        "env_steps",
    ],
    "acrobot": ["test_steps", "test_success_rate", "test_td_error", "episodes", "env_steps"],
}
#: Columns of a run's ``result.json`` that differ between two runs of the same code and seed (its
#: timing) or say which code made it, not what it computed: ``results.csv`` and the report leave
#: them out (so a rerun regenerates them byte for byte), ``timing.csv`` keeps them.
RUN_INFO = ("wall_time_s", "code")
TEST_METRICS = {
    "puddle_world": ["mse", "success_rate"],
    "mountain_car": ["test_steps", "value_rmse"],
    "acrobot": ["test_steps"],
}


# ----------------------------------------------------------------------- summaries
def collect(out: str | Path) -> pd.DataFrame:
    """All finished runs' ``result.json`` as one DataFrame."""
    rows = []
    for path in sorted(Path(out).glob("runs/*/*/seed*/result.json")):
        with open(path) as f:
            rows.append(json.load(f))
    return pd.DataFrame(rows)


def summary_table(results: pd.DataFrame, task: str) -> pd.DataFrame:
    """Mean and s.e.m. over seeds of each metric, one row per agent (in AGENTS order)."""
    from sb3_kwta.paper.stats import mean_sem

    df = results[results["task"] == task]
    rows = []
    for agent in [a for a in AGENTS if a in set(df["agent"])]:
        sub = df[df["agent"] == agent]
        row: dict[str, Any] = {
            "agent": agent,
            "seeds": len(sub),
            "diverged": int((sub["status"] == "diverged").sum()) if "status" in sub else 0,
        }
        for metric in METRICS[task]:
            if metric in sub:
                values = sub[metric].astype(float)
                row[f"{metric}_mean"], row[f"{metric}_sem"] = mean_sem(values)
                row[f"{metric}_median"] = float(values.median())
        rows.append(row)
    return pd.DataFrame(rows)


def ttest_table(results: pd.DataFrame, task: str) -> pd.DataFrame:
    """Welch's (and Student's) t and the Mann-Whitney test between the network pairs of :data:`PAIRS`
    for the task's metrics."""
    from sb3_kwta.paper.stats import mann_whitney_p, p_text, welch_ttest

    df = results[results["task"] == task]
    rows = []
    for metric in TEST_METRICS[task]:
        if metric not in df:
            continue
        for a, b in PAIRS:
            xa, xb = df.loc[df["agent"] == a, metric].astype(float), df.loc[df["agent"] == b, metric].astype(float)
            if len(xa) == 0 or len(xb) == 0:
                continue
            t = welch_ttest(xa, xb)
            # the paper gives |t| for its two pairs, in either order
            paper = None
            if task == "puddle_world":
                paper = PAPER_PUDDLE["ttests"].get((metric, a, b), PAPER_PUDDLE["ttests"].get((metric, b, a)))
            p_mw = mann_whitney_p(xa, xb)
            rows.append(
                {
                    "metric": metric,
                    "a": a,
                    "b": b,
                    **t.as_dict(),
                    "p_mannwhitney": p_mw,
                    "median_a": float(xa.median()),
                    "median_b": float(xb.median()),
                    "paper_t38": paper,
                    "report": f"{t.paper_style()} [Mann-Whitney: p {p_text(p_mw)}]",
                }
            )
    return pd.DataFrame(rows)


def display_table(table: pd.DataFrame, task: str) -> pd.DataFrame:
    """The summary as ``mean ± s.e.m.`` strings, with the paper's numbers where published."""
    out = pd.DataFrame({"agent": table["agent"], "seeds": table["seeds"]})
    if task == "puddle_world":
        out["success % (ours)"] = mean_sem_cells(table, "success_rate", 100)
        out["success % (paper)"] = [
            f"{100 * PAPER_PUDDLE['success_rate'][a]:.1f}" if a in PAPER_PUDDLE["success_rate"] else "-"
            for a in table["agent"]
        ]
        out["MSE from optimal"] = mean_sem_cells(table, "mse")
        out["MSE median"] = [format(v, ".3g") for v in table["mse_median"]]
        out["RMSE"] = mean_sem_cells(table, "rmse")
        out["MSE (discounted)"] = mean_sem_cells(table, "mse_discounted")
    else:
        out["test steps"] = mean_sem_cells(table, "test_steps")
        out["test success %"] = mean_sem_cells(table, "test_success_rate", 100)
        out["test mean abs TD"] = mean_sem_cells(table, "test_td_error")
        if task == "mountain_car":
            out["RMSE max_a Q vs optimum"] = mean_sem_cells(table, "value_rmse")
            out["corr with optimum"] = mean_sem_cells(table, "value_corr")
    out["training episodes"] = mean_sem_cells(table, "episodes", fmt=".5g")
    out["env steps"] = mean_sem_cells(table, "env_steps", fmt=".4g")
    out["diverged"] = table["diverged"]
    return out


def representative_runs(out: Path, task: str, agents=SARSA_AGENTS) -> dict[str, Path]:
    """The lowest seed with a saved model for each agent (the figures' runs), keyed by net."""
    runs = {}
    for agent in agents:
        for folder in seed_folders(out / "runs" / task / agent):
            if (folder / "model.zip").exists() and (folder / "result.json").exists():
                runs[AGENTS[agent][1]] = folder
                break
    return runs


def make_figures(out: str | Path, results: pd.DataFrame) -> dict[str, list[Path]]:
    from sb3_kwta.paper import figures

    out = Path(out)
    fig_dir = out / "figures"
    made: dict[str, list[Path]] = {}
    for task in sorted(set(results["task"])):
        runs = representative_runs(out, task)
        paths: list[Path] = []
        if runs:
            if task == "puddle_world":
                paths.append(figures.puddle_world_figure(runs, fig_dir / "puddle_world_3x3.png"))
                rep_path, rep = figures.representation_figure(runs, fig_dir / "puddle_world_representation.png")
                rep.to_csv(out / "representation_puddle_world.csv", index=False, float_format="%.7g")
                paths.append(rep_path)
            elif task == "mountain_car":
                paths.append(figures.mountain_car_figure(runs, fig_dir / "mountain_car_3x3.png"))
            else:
                paths.append(figures.acrobot_figure(runs, fig_dir / "acrobot_2x3.png"))
        if task == "puddle_world":
            table = summary_table(results, task)
            paper = {a: 100 * v for a, v in PAPER_PUDDLE["success_rate"].items()}
            paths.append(figures.mse_bar_chart(table, fig_dir / "puddle_world_mse.png", paper=paper))
        made[task] = paths
    return made


def study_command(study: dict[str, Any]) -> str:
    """The command that runs the study of a ``study.json``, with only what changes its results (no
    ``--out``, ``--workers`` or progress options), so every copy of a study writes the same report."""
    parts = ["python -m sb3_kwta reproduce", f"--budget {study.get('budget', '?')}"]
    for key in ("seeds", "engine"):
        if study.get(key) is not None:
            parts.append(f"--{key} {study[key]}")
    for key in ("tasks", "agents"):
        if study.get(key):
            parts.append(f"--{key} " + " ".join(study[key]))
    return " ".join(parts)


def poor_policy_section(out: Path) -> list[str]:
    """The report's lines on the seeds whose greedy policy is far below the optimum from some starts
    (:mod:`sb3_kwta.paper.poor_policies`); writes ``poor_policies_puddle_world.csv`` and the figure."""
    from sb3_kwta.paper import poor_policies

    runs = poor_policies.poor_runs(out)
    if runs.empty:
        return []
    runs.to_csv(out / "poor_policies_puddle_world.csv", index=False, float_format="%.7g")
    lines = [
        f"Seeds whose frozen greedy policy is at least {poor_policies.FAR_BELOW:g} reward points below the "
        "optimum (or fails) from some start, and whether they are the seeds whose epsilon froze "
        "(per run: `poor_policies_puddle_world.csv`):",
        "",
        markdown_table(poor_policies.poor_policy_table(runs), floatfmt=".3g"),
        "",
    ]
    figure = poor_policies.poor_paths_figure(out, runs, out / "figures" / "puddle_world_poor_paths.png")
    if figure is not None:
        lines += [f"![{figure.stem}](figures/{figure.name})", ""]
    return lines


def summarize(out: str | Path, command: str | None = None) -> Path:
    """Write the summary tables, t-tests, figures and ``REPORT.md`` of a study folder (the report
    shows ``command``, by default :func:`study_command` of its ``study.json``)."""
    out = Path(out)
    results = collect(out)
    if results.empty:
        raise ValueError(f"no finished runs under {out}/runs")
    info = [c for c in RUN_INFO if c in results]
    results.drop(columns=info).to_csv(out / "results.csv", index=False)
    timing = results[["task", "agent", "seed"]].assign(
        wall_time_s=results.get("wall_time_s"), strict_arithmetic=results.get("strict_arithmetic")
    )
    code = results["code"] if "code" in results else pd.Series([None] * len(results))
    for key in ("version", "commit", "dirty"):  # runs made before result.json had "code": empty
        timing[key] = [c.get(key) if isinstance(c, dict) else None for c in code]
    timing.to_csv(out / "timing.csv", index=False)
    figs = make_figures(out, results)
    study = json.loads((out / "study.json").read_text()) if (out / "study.json").exists() else {}
    if command is None and study:
        command = study_command(study)
    lines = [f"# Study report: {study.get('budget', '?')}", ""]
    if command:
        lines += ["Command:", "", "```", command, "```", ""]
    if study.get("description"):
        lines += [f"Budget: {study['description']}.", ""]
    lines += [
        f"{len(results)} finished runs. Tables: mean ± s.e.m. over seeds, and the median where one policy "
        "can decide a mean. Each run's wall time and the code that made it: `timing.csv`.",
        "",
    ]
    for task in [t for t in METRICS if t in set(results["task"])]:
        table = summary_table(results, task)
        table.to_csv(out / f"summary_{task}.csv", index=False)
        tt = ttest_table(results, task)
        tt.to_csv(out / f"ttests_{task}.csv", index=False)
        lines += [f"## {task.replace('_', ' ').title()}", "", markdown_table(display_table(table, task)), ""]
        if task == "puddle_world":
            lines += [
                "Success: greedy episodes with frozen weights from all non-puddle grid starts that reach the "
                "goal within T. MSE: mean over successful starts of (G - G*)^2 with G the undiscounted return "
                "and G* the exact optimal agent's (value iteration); the paper's values are published only "
                "as a bar chart (kWTA: less than one reward point from optimal).",
                "",
            ]
        if not tt.empty:
            show = tt[["metric", "a", "b", "mean_a", "mean_b", "report", "paper_t38"]].copy()
            show["paper_t38"] = [
                ("-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3f}")
                for v in show["paper_t38"]
            ]
            lines += [
                "t-tests (a vs b; Student's t with the paper's df n_a + n_b - 2, Welch's t and df and the "
                "two-sided Mann-Whitney U test in brackets; ours is signed, positive when a has the larger "
                "mean; the paper gives magnitudes |t(38)|):",
                "",
                markdown_table(show),
                "",
            ]
        if task == "puddle_world":
            lines += poor_policy_section(out)
        for path in figs.get(task, []):
            lines += [f"![{path.stem}](figures/{path.name})", ""]
    report = out / "REPORT.md"
    report.write_text("\n".join(lines))
    return report
