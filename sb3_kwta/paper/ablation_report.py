"""The ablation study's analysis: its cells, tests, run-selection analysis, figures and REPORT.md.

The runs are :mod:`sb3_kwta.paper.ablation`'s (one folder per setting, network and seed, each
with its ``result.json``); :func:`summarize` reads them and writes ``cells_e<episodes>.csv``, the
claims table, the figures and ``REPORT.md``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_kwta.paper.ablation import (
    AUTHORS_EXCLUDED_RUNS,
    EARLY_DECAY_EPISODE,
    FROZEN_BY_EPISODE,
    FROZEN_EPSILON,
    NETS,
    PAPER_EPISODES,
    SETTINGS,
    SHORT_EPISODES,
    SINGLE_SETTINGS,
    combo_name,
    run_of,
)
from sb3_kwta.paper.differences import DIFFERENCES, effective_differences
from sb3_kwta.paper.experiment import ConfigError
from sb3_kwta.paper.tables import markdown_table, number_text, p_value_text


def collect(out: str | Path) -> pd.DataFrame:
    """Every finished run's ``result.json`` (curves left out) as one DataFrame."""
    rows = []
    for path in sorted(Path(out).glob("runs/e*/*/*/seed*/result.json")):
        data = json.loads(path.read_text())
        data.pop("interference_curve", None)
        data.pop("locality_curve", None)
        data["differences"] = tuple(data.get("differences", ()))
        rows.append(data)
    return pd.DataFrame(rows)


def cell_runs(results: pd.DataFrame, setting: str, net: str, n_episodes: int) -> pd.DataFrame:
    """The runs of one (setting, network, budget) cell."""
    if results.empty:
        return results
    combo = combo_name(effective_differences(SETTINGS[setting], net))
    mask = (results["combo"] == combo) & (results["net"] == net) & (results["n_episodes"] == n_episodes)
    return results[mask].sort_values("seed")


def compare(kwta: pd.Series, regular: pd.Series) -> dict[str, float]:
    """kWTA minus Regular: difference of means, Welch's t, df and p, the 95 % bootstrap CI; the
    two medians and the Mann-Whitney U test's two-sided p (NaN with fewer than 2 runs a side)."""
    from sb3_kwta.paper.stats import bootstrap_difference_ci, mann_whitney_p, welch_ttest

    t = welch_ttest(kwta, regular)
    low, high = bootstrap_difference_ci(kwta, regular)
    k, r = (np.asarray(x, dtype=float) for x in (kwta, regular))
    k, r = k[np.isfinite(k)], r[np.isfinite(r)]
    # rank-based, so one outlying run cannot decide it (a mean difference can be one run's)
    p_mw = mann_whitney_p(k, r)
    return {
        "diff": t.mean_a - t.mean_b,
        "t": t.t,
        "df": t.df,
        "p": t.p,
        "ci_low": low,
        "ci_high": high,
        "n_kwta": t.n_a,
        "n_regular": t.n_b,
        "median_kwta": float(np.median(k)) if k.size else float("nan"),
        "median_regular": float(np.median(r)) if r.size else float("nan"),
        "p_mannwhitney": p_mw,
    }


#: (column of result.json, label) of the per-cell metrics in the tables
METRICS = (
    ("success_rate", "success (paper's scoring)"),
    ("authors_success_rate", "success (authors' scoring)"),
    ("mse", "MSE (paper's text: undiscounted, exact optimum, successful starts)"),
    ("authors_mse", "MSE (authors' code: discounted, tabular-SARSA reference, 441 cells)"),
    ("authors_mse_optimum", "MSE (authors' code, exact optimum as reference)"),
)
DIFF_METRICS = ("mse", "authors_mse", "authors_mse_optimum")
REPRESENTATION = ("interference_near", "interference_far", "shared_near", "shared_far", "majority_units")


def cell_table(
    results: pd.DataFrame, settings: list[str] | tuple[str, ...], n_episodes: int, frozen_by: int = FROZEN_BY_EPISODE
) -> pd.DataFrame:
    """One row per setting: per network the mean of each metric, the frozen fraction and the
    representation measures; the kWTA-minus-Regular comparison of each MSE.

    Where both networks have runs, only the seeds run for both count (the balanced design:
    stage 3's extra kWTA seeds enter the run-selection analysis alone)."""
    rows = []
    for setting in settings:
        row: dict[str, Any] = {"setting": setting, "episodes": n_episodes}
        cells = {net: cell_runs(results, setting, net, n_episodes) for net in NETS}
        if all(len(df) for df in cells.values()):
            common = set.intersection(*(set(df["seed"]) for df in cells.values()))
            cells = {net: df[df["seed"].isin(common)] for net, df in cells.items()}
        for net, df in cells.items():
            row[f"n_{net}"] = len(df)
            for metric, _ in METRICS:
                row[f"{metric}_{net}"] = float(df[metric].mean()) if len(df) and metric in df else float("nan")
            row[f"failed_{net}"] = int((df["success_rate"] == 0).sum()) if len(df) and "success_rate" in df else 0
            if len(df) and "first_episode_eps_floor" in df:
                first = df["first_episode_eps_floor"].astype(float)
                row[f"frozen_{net}"] = float((first <= frozen_by).mean())
                # does freezing cost? the MSE of the frozen and of the other runs
                frozen = (first <= frozen_by).to_numpy()
                mse = df["mse"].to_numpy(dtype=float) if "mse" in df else np.full(len(df), np.nan)
                row[f"mse_frozen_{net}"] = (
                    float(np.nanmean(mse[frozen])) if np.isfinite(mse[frozen]).any() else float("nan")
                )
                row[f"mse_unfrozen_{net}"] = (
                    float(np.nanmean(mse[~frozen])) if np.isfinite(mse[~frozen]).any() else float("nan")
                )
                onset = df["decay_onset_episode"].astype(float)
                row[f"decay_onset_{net}"] = float(np.nanmedian(onset)) if onset.notna().any() else float("nan")
                row[f"early_decay_{net}"] = float((onset < EARLY_DECAY_EPISODE).mean())
            else:
                row[f"frozen_{net}"] = row[f"decay_onset_{net}"] = row[f"early_decay_{net}"] = float("nan")
                row[f"mse_frozen_{net}"] = row[f"mse_unfrozen_{net}"] = float("nan")
            for metric in REPRESENTATION:
                row[f"{metric}_{net}"] = float(df[metric].mean()) if len(df) and metric in df else float("nan")
        for metric in DIFF_METRICS:
            if all(len(cells[n]) and metric in cells[n] for n in NETS):
                for key, value in compare(cells["kwta"][metric], cells["regular"][metric]).items():
                    row[f"{metric}_{key}"] = value
        rows.append(row)
    return pd.DataFrame(rows)


def best_single_change(out: str | Path, n_episodes: int = SHORT_EPISODES) -> str:
    """The single difference of stage 1 with the most negative kWTA-minus-Regular MSE
    (paper's scoring), i.e. the one that moves the result furthest toward the paper's."""
    table = cell_table(collect(out), SINGLE_SETTINGS, n_episodes)
    if "mse_diff" not in table or table["mse_diff"].isna().all():
        raise ConfigError(f"stage 2 needs stage 1's results in {out} (or give --best-single)")
    return str(table.loc[table["mse_diff"].idxmin(), "setting"])


def student_t(samples: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Student's two-sample t of each row of ``samples`` against ``b`` (pooled variance, the
    paper's form), vectorised over rows."""
    samples = np.atleast_2d(np.asarray(samples, dtype=float))
    b = np.asarray(b, dtype=float)
    n1, n2 = samples.shape[1], b.size
    pooled = ((n1 - 1) * samples.var(axis=1, ddof=1) + (n2 - 1) * b.var(ddof=1)) / (n1 + n2 - 2)
    return (samples.mean(axis=1) - b.mean()) / np.sqrt(pooled * (1 / n1 + 1 / n2))


def run_selection(
    kwta: pd.DataFrame, regular: pd.DataFrame, metric: str = "mse", n_random: int = 10_000, seed: int = 0
) -> dict[str, Any]:
    """What choosing 20 of 30 kWTA runs does to the kWTA-vs-Regular t-test (an analysis of the
    published method, not a result of ours).

    :param kwta: the kWTA runs (``seed``, ``metric``), seeds 0-29 = the authors' runs 1-30
    :param regular: the Regular runs it is compared with
    :return: Student's t (the paper's form) and Welch's t, p for: all kWTA runs; the first 20
        (the honest 20-seed test); the 20 the authors' fixed list keeps; the 20 with the lowest
        ``metric`` (the most favourable choice); and the distribution of Student's t over
        ``n_random`` random choices of 20 (its 2.5, 50, 97.5 percentiles)
    """
    from sb3_kwta.paper.stats import welch_ttest

    kwta = kwta.sort_values("seed")
    values = kwta[metric].to_numpy(dtype=float)
    seeds = kwta["seed"].to_numpy()
    reg = regular[metric].to_numpy(dtype=float)
    kept = ~np.isin(seeds + 1, AUTHORS_EXCLUDED_RUNS)
    choices = {
        "all": np.ones(len(values), dtype=bool),
        "first 20": seeds < 20,
        "authors' list": kept,
        "best 20": np.isin(np.arange(len(values)), np.argsort(values, kind="stable")[:20]),
    }
    rows = []
    for name, mask in choices.items():
        t = welch_ttest(values[mask], reg)
        rows.append(
            {
                "selection": name,
                "n_kwta": int(mask.sum()),
                "n_regular": len(reg),
                "mean_kwta": t.mean_a,
                "mean_regular": t.mean_b,
                "t_student": t.t_student,
                "df_student": t.df_student,
                "p_student": t.p_student,
                "t_welch": t.t,
                "p_welch": t.p,
            }
        )
    rng = np.random.default_rng(seed)
    ts = np.array([])
    if len(values) > 20:
        picks = np.argsort(rng.random((n_random, len(values))), axis=1)[:, :20]
        ts = student_t(values[picks], reg)
    return {
        "table": pd.DataFrame(rows),
        "random_t": ts,
        "random_t_percentiles": [float(v) for v in np.percentile(ts, [2.5, 50, 97.5])] if ts.size else [],
    }


# ------------------------------------------------------------------------- figures
def ablation_figure(table: pd.DataFrame, path: Path, metrics=("mse", "authors_mse")) -> Path:
    """The kWTA-minus-Regular MSE difference with its 95 % bootstrap CI, one row per setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(metrics), figsize=(6 * len(metrics), 0.45 * len(table) + 1.5), constrained_layout=True, squeeze=False
    )
    y = np.arange(len(table))[::-1]
    for ax, metric in zip(axes[0], metrics):
        if f"{metric}_diff" not in table:
            continue
        d, lo, hi = table[f"{metric}_diff"], table[f"{metric}_ci_low"], table[f"{metric}_ci_high"]
        ax.errorbar(d, y, xerr=[d - lo, hi - d], fmt="o", capsize=3)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_yticks(y, table["setting"])
        ax.set_xlabel(f"kWTA - Regular, {metric} (95 % bootstrap CI)")
        ax.set_title({"mse": "paper's scoring", "authors_mse": "authors' scoring"}.get(metric, metric))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def curves_figure(out: Path, settings: list[str], n_episodes: int, path: Path) -> Path:
    """Interference (|dV(s')|/|dV(s)|) and shared top-k units against |s - s'|, mean over seeds,
    per network and setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_i, ax_l) = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    for setting in settings:
        for net, style in (("regular", "--"), ("kwta", "-")):
            run0 = run_of(setting, net, 0, n_episodes)
            curves_i, curves_l = [], []
            for path_json in sorted(run0.folder(out).parent.glob("seed*/result.json")):
                data = json.loads(path_json.read_text())
                if "interference_curve" in data:
                    curves_i.append(data["interference_curve"])
                    curves_l.append(data["locality_curve"])
            if not curves_i:
                continue
            dist = np.mean([c["distance"] for c in curves_i], axis=0)
            ax_i.plot(
                dist,
                np.mean([c["ratio"] for c in curves_i], axis=0),
                style,
                marker="o",
                ms=3,
                label=f"{net}, {setting} ({len(curves_i)})",
            )
            dist = np.mean([c["distance"] for c in curves_l], axis=0)
            ax_l.plot(
                dist,
                np.mean([c["shared_top_k"] for c in curves_l], axis=0),
                style,
                marker="o",
                ms=3,
                label=f"{net}, {setting}",
            )
    ax_i.set_xlabel("|s - s'|")
    ax_i.set_ylabel("mean |dV(s')| / |dV(s)| after one update at s")
    ax_i.set_yscale("log")
    ax_i.set_title(f"interference, {n_episodes} episodes")
    ax_l.set_xlabel("|s - s'|")
    ax_l.set_ylabel("fraction of shared top-k units")
    ax_l.set_ylim(-0.05, 1.05)
    ax_l.set_title("locality of the hidden code")
    for ax in (ax_i, ax_l):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def selection_figure(selection: dict[str, Any], path: Path, paper_t: float = 6.663) -> Path:
    """Distribution of Student's t over random choices of 20 of 30 kWTA runs, with the
    authors' list, the first 20, all 30 and the paper's |t(38)| marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    if len(selection["random_t"]):
        ax.hist(selection["random_t"], bins=60, color="0.75", label="random 20 of 30")
    for (_, row), color in zip(selection["table"].iterrows(), ("C0", "C1", "C3", "C2")):
        ax.axvline(row["t_student"], color=color, label=f"{row['selection']}: t = {row['t_student']:.2f}")
    ax.axvline(-paper_t, color="k", ls=":", label=f"paper: kWTA lower, |t(38)| = {paper_t}")
    ax.set_xlabel("Student's t, MSE kWTA - Regular")
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# -------------------------------------------------------------------------- report
def regular_kwta_cells(table: pd.DataFrame, metric: str, fmt: str = ".3g", scale: float | None = None) -> list[str]:
    """One "Regular / kWTA" column: ``metric``'s two per-network columns side by side (counts stay integers
    unless a ``scale`` is given)."""

    def cell(v: Any) -> str:
        return number_text(v if scale is None else scale * v, fmt)

    return [f"{cell(r)} / {cell(k)}" for r, k in zip(table[f"{metric}_regular"], table[f"{metric}_kwta"])]


def markdown_cells(table: pd.DataFrame) -> list[str]:

    if table.empty:
        return ["(no finished runs)", ""]
    main = pd.DataFrame(
        {
            "setting": table["setting"],
            "seeds R/K": [f"{a}/{b}" for a, b in zip(table["n_regular"], table["n_kwta"])],
            "success % R/K (paper's)": regular_kwta_cells(table, "success_rate", ".1f", scale=100),
            "success % R/K (authors')": regular_kwta_cells(table, "authors_success_rate", ".1f", scale=100),
            "MSE R/K (paper's)": regular_kwta_cells(table, "mse"),
            "MSE R/K (authors')": regular_kwta_cells(table, "authors_mse"),
            "runs never reaching the goal R/K": regular_kwta_cells(table, "failed"),
            "frozen R/K": regular_kwta_cells(table, "frozen", ".2f"),
            "kWTA MSE frozen / other runs": [
                f"{number_text(a)} / {number_text(b)}"
                for a, b in zip(table["mse_frozen_kwta"], table["mse_unfrozen_kwta"])
            ],
            "median decay onset (episode) R/K": regular_kwta_cells(table, "decay_onset", ".0f"),
            f"decay before ep. {EARLY_DECAY_EPISODE} R/K": regular_kwta_cells(table, "early_decay", ".2f"),
        }
    )
    diffs = pd.DataFrame({"setting": table["setting"]})
    for metric, label in (("mse", "paper's"), ("authors_mse", "authors'")):
        if f"{metric}_diff" in table:
            diffs[f"K-R MSE ({label}) [95 % CI]"] = [
                f"{number_text(d)} [{number_text(lo)}, {number_text(hi)}]"
                for d, lo, hi in zip(table[f"{metric}_diff"], table[f"{metric}_ci_low"], table[f"{metric}_ci_high"])
            ]
            diffs[f"Welch t (df), p ({label})"] = [
                f"{number_text(t, '.2f')} ({number_text(df, '.1f')}), {p_value_text(p)}"
                for t, df, p in zip(table[f"{metric}_t"], table[f"{metric}_df"], table[f"{metric}_p"])
            ]
            diffs[f"median R/K, Mann-Whitney p ({label})"] = [
                f"{pair}, {p_value_text(p)}"
                for pair, p in zip(regular_kwta_cells(table, f"{metric}_median"), table[f"{metric}_p_mannwhitney"])
            ]
    rep = pd.DataFrame(
        {
            "setting": table["setting"],
            "interference near R/K": regular_kwta_cells(table, "interference_near"),
            "interference far R/K": regular_kwta_cells(table, "interference_far"),
            "shared top-k near R/K": regular_kwta_cells(table, "shared_near", ".2f"),
            "shared top-k far R/K": regular_kwta_cells(table, "shared_far", ".2f"),
            "units in top-k at > half the states R/K": regular_kwta_cells(table, "majority_units", ".1f"),
        }
    )
    return [markdown_table(main), "", markdown_table(diffs), "", markdown_table(rep), ""]


def claims_table(results: pd.DataFrame, n_episodes: int) -> pd.DataFrame:
    """The paper's puddle-world claims, the paper's number, ours under the paper's text (default),
    ours under the authors' code (preset, authors' scoring), at one budget."""
    t = cell_table(results, ["default", "authors2015"], n_episodes)
    if t.empty:
        return pd.DataFrame()
    d, a = t.iloc[0], t.iloc[1]

    def pct(v: float) -> str:
        return number_text(100 * v, ".1f")

    rows = [
        (
            "success rate Regular / kWTA",
            "99.0 / 99.9 %",
            f"{pct(d['success_rate_regular'])} / {pct(d['success_rate_kwta'])} %",
            f"{pct(a['authors_success_rate_regular'])} / {pct(a['authors_success_rate_kwta'])} %",
        ),
        (
            "MSE kWTA vs Regular",
            "kWTA lower, t(38) = 6.663",
            f"K - R = {number_text(d.get('mse_diff', np.nan))}, Welch t = {number_text(d.get('mse_t', np.nan), '.2f')}, p {p_value_text(d.get('mse_p', np.nan))}",
            f"K - R = {number_text(a.get('authors_mse_diff', np.nan))}, Welch t = {number_text(a.get('authors_mse_t', np.nan), '.2f')}, "
            f"p {p_value_text(a.get('authors_mse_p', np.nan))}",
        ),
        (
            "kWTA less than one reward point from optimal",
            "yes (bar chart)",
            f"RMSE {number_text(np.sqrt(d['mse_kwta']))}",
            f"RMSE {number_text(np.sqrt(a['authors_mse_kwta']))} (vs the tabular run)",
        ),
        (
            "sparse local codes (kWTA)",
            "shown as code maps",
            f"shared top-k near/far {number_text(d['shared_near_kwta'], '.2f')}/{number_text(d['shared_far_kwta'], '.2f')}, "
            f"{number_text(d['majority_units_kwta'], '.1f')} units win at > half the states",
            f"{number_text(a['shared_near_kwta'], '.2f')}/{number_text(a['shared_far_kwta'], '.2f')}, "
            f"{number_text(a['majority_units_kwta'], '.1f')} units",
        ),
        (
            "less interference (kWTA vs Regular)",
            "argued, not measured",
            f"far-state ratio K/R {number_text(d['interference_far_kwta'])}/{number_text(d['interference_far_regular'])}",
            f"{number_text(a['interference_far_kwta'])}/{number_text(a['interference_far_regular'])}",
        ),
    ]
    return pd.DataFrame(
        rows,
        columns=[
            "claim",
            "paper",
            f"ours, paper's text ({n_episodes} ep.)",
            f"ours, authors' code + scoring ({n_episodes} ep.)",
        ],
    )


def summarize(out: str | Path, command: str | None = None) -> Path:
    """Write ``cells_<episodes>.csv``, ``run_selection.csv``, the figures and ``REPORT.md``."""

    out = Path(out)
    results = collect(out)
    if results.empty:
        raise ValueError(f"no finished runs under {out}/runs")
    results.drop(columns=["differences"]).to_csv(out / "results.csv", index=False)
    lines = ["# Ablation study: the authors' code's choices, puddle world (issue 11)", ""]
    if command:
        lines += ["Command:", "", "```", command, "```", ""]
    wall = results["wall_time_s"].sum() / 3600 if "wall_time_s" in results else float("nan")
    stages_path = out / "stages.json"
    if stages_path.exists():
        log = json.loads(stages_path.read_text())
        per_stage = {}
        for item in log:
            per_stage[item["stage"]] = per_stage.get(item["stage"], 0.0) + item["wall_time_s"]
        lines += [
            "Wall time of the study (elapsed, as run): "
            + ", ".join(f"stage {k} {v / 3600:.2f} h" for k, v in sorted(per_stage.items()))
            + f"; {sum(per_stage.values()) / 3600:.2f} h in all.",
            "",
        ]
    lines += [
        f"Generated {time.strftime('%Y-%m-%d %H:%M')}; {len(results)} finished runs, "
        f"{number_text(wall, '.2f')} h of training in all (sum over runs). R = Regular, K = kWTA; means over seeds. "
        f"Frozen: epsilon reached {FROZEN_EPSILON:g} within {FROZEN_BY_EPISODE} episodes (reaching it before "
        f"episode 2000 is impossible: at most one x0.999 per episode gives 0.1 x 0.999^2000 = 0.0135). "
        f"Decay onset: the first episode with epsilon below its start. The cells use the seeds run for both "
        f"networks; stage 3's extra kWTA seeds enter only the run-selection section. A run that never reaches "
        f"the goal has no MSE under the paper's scoring (it is left out of that mean) and MSE 0, a perfect "
        f"score, under the authors' (their script puts 0 in every failed cell). Means can be decided by one "
        f"outlying run: the medians and the rank-based Mann-Whitney p are given next to Welch's t.",
        "",
    ]
    lines += ["Settings:", ""]
    for name, diffs in SETTINGS.items():
        lines.append(f"- `{name}`: " + (", ".join(f"`{d}`" for d in diffs) if diffs else "the paper's text"))
    lines += ["", "Differences:", ""] + [f"- `{n}`: {d.description}" for n, d in DIFFERENCES.items()] + [""]
    budgets = sorted(set(results["n_episodes"]))
    for n_episodes in budgets:
        # every setting changes kWTA; a setting without kWTA runs is not part of this budget
        settings = [s for s in SETTINGS if len(cell_runs(results, s, "kwta", n_episodes))]
        table = cell_table(results, settings, n_episodes)
        table.to_csv(out / f"cells_e{n_episodes}.csv", index=False)
        claims = claims_table(results, n_episodes)
        if not claims.empty:
            lines += [f"## Claims at {n_episodes} episodes", "", markdown_table(claims), ""]
        lines += [f"## Cells at {n_episodes} episodes", ""] + markdown_cells(table)
        fig = ablation_figure(table, out / "figures" / f"ablation_e{n_episodes}.png")
        lines += [f"![ablation](figures/{fig.name})", ""]
        fig = curves_figure(
            out,
            [s for s in ("default", "authors2015") if s in settings],
            n_episodes,
            out / "figures" / f"interference_e{n_episodes}.png",
        )
        lines += [f"![interference](figures/{fig.name})", ""]
    if PAPER_EPISODES in budgets:
        kwta = cell_runs(results, "authors2015", "kwta", PAPER_EPISODES)
        regular = cell_runs(results, "authors2015", "regular", PAPER_EPISODES)
        if len(kwta) > 20 and len(regular) >= 2:
            lines += [
                "## Run selection (an analysis of the published method, not our result)",
                "",
                f"`authors2015` at {PAPER_EPISODES} episodes: {len(kwta)} kWTA runs against {len(regular)} "
                "Regular runs. The authors' results script keeps 20 of 30 kWTA runs by a fixed list "
                f"(drops runs {', '.join(map(str, AUTHORS_EXCLUDED_RUNS))}, i.e. our seeds n - 1).",
                "",
            ]
            frames = []
            for metric in ("mse", "authors_mse"):
                sel = run_selection(kwta, regular, metric)
                sel["table"].insert(0, "metric", metric)
                frames.append(sel["table"])
                pct = sel["random_t_percentiles"]
                lines += [
                    markdown_table(sel["table"]),
                    "",
                    f"Random 20 of {len(kwta)} ({metric}): Student's t 2.5 / 50 / 97.5 percentiles "
                    + " / ".join(number_text(v, ".2f") for v in pct),
                    "",
                ]
                fig = selection_figure(sel, out / "figures" / f"run_selection_{metric}.png")
                lines += [f"![selection](figures/{fig.name})", ""]
            pd.concat(frames).to_csv(out / "run_selection.csv", index=False)
    report = out / "REPORT.md"
    report.write_text("\n".join(lines))
    return report
