"""Do two puddle-world studies give the same results? (issue 12: the compiled engine's study
against the committed one of the Python loop).

Both engines compute the same floats (``tests/test_engine.py`` holds their runs bit-identical for
10,000 steps), so the same study run twice on the current code, once per engine, should give the
same result for every seed: the script counts, per agent, the seeds whose results (env steps,
episodes, success rate, MSE) are identical. Studies made by different code (the committed
``results/medium20`` predates the compiled engine and some fixes) differ seed by seed, and the
question is whether their final results could come from the same distribution: Welch's t-test
and the Mann-Whitney U test (scipy) on the greedy success rate and on the MSE from the optimal
return. Seeds identical in both studies push these tests toward p = 1; the count shows how many.

    python benchmarks/engine_equivalence.py results/medium20 results/medium20_compiled
    # both engines, current code (about 15 CPU minutes):
    sb3-kwta reproduce --budget medium --tasks puddle_world --agents sarsa-linear sarsa-regular sarsa-kwta \
        --seeds 20 --engine python --out /tmp/m20_python   # and --engine compiled --out /tmp/m20_compiled
    python benchmarks/engine_equivalence.py /tmp/m20_python /tmp/m20_compiled --out benchmarks/results/engine_equivalence_same_code.json

The same comparison serves a change of the arithmetic that is exact in real numbers but rounds
differently (issue 24's one sweep over W1): the rerun is then a second sample of the study, and
the question is whether its results move beyond their CIs. A study at a git commit is named
``REV:FOLDER``:

    python benchmarks/engine_equivalence.py e0ae44a:results/main results/main \\
        --metrics success_rate mse rmse mean_return env_steps final_epsilon \\
        --out benchmarks/results/fused_sweep_main.json
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
from pathlib import Path

import pandas as pd
from scipy import stats

from sb3_kwta.paper.stats import bootstrap_difference_ci, bootstrap_mean_ci
from sb3_kwta.paper.tables import markdown_table

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
METRICS = ("success_rate", "mse")


#: A seed's results that must agree for it to count as identical in both studies.
IDENTITY = ("env_steps", "episodes", "success_rate", "mse")


def read_study(spec: str) -> pd.DataFrame:
    """A study's ``results.csv``: from a folder, or ``REV:FOLDER`` for the folder at a git commit."""
    if ":" in spec and not Path(spec).exists():
        rev, folder = spec.split(":", 1)
        text = subprocess.run(
            ["git", "show", f"{rev}:{folder.rstrip('/')}/results.csv"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        return pd.read_csv(io.StringIO(text))
    return pd.read_csv(Path(spec) / "results.csv")


def identical_seeds(a: pd.DataFrame, b: pd.DataFrame) -> tuple[int, int]:
    """(seeds whose results are identical in both studies, seeds in both) of one agent."""
    joined = a.merge(b, on="seed", suffixes=("_a", "_b"))
    same = pd.Series(True, index=joined.index)
    for column in IDENTITY:
        x, y = joined[f"{column}_a"], joined[f"{column}_b"]
        same &= (x == y) | (x.isna() & y.isna())
    return int(same.sum()), len(joined)


def compare(a: pd.DataFrame, b: pd.DataFrame, metrics: tuple[str, ...] = METRICS) -> list[dict]:
    """Per agent and metric: means, medians, each mean's 95 % bootstrap CI, whether B's mean lies
    in A's CI, B - A with its bootstrap CI, Welch's t and Mann-Whitney's p, identical seeds."""
    rows = []
    for agent in sorted(set(a.agent) & set(b.agent)):
        n_same, n_paired = identical_seeds(a[a.agent == agent], b[b.agent == agent])
        for metric in metrics:
            x, y = a.loc[a.agent == agent, metric].dropna(), b.loc[b.agent == agent, metric].dropna()
            with_spread = x.std() + y.std() > 0
            welch = stats.ttest_ind(x, y, equal_var=False) if with_spread else None
            mwu = stats.mannwhitneyu(x, y, alternative="two-sided")
            ci_a, ci_b = bootstrap_mean_ci(x.to_numpy()), bootstrap_mean_ci(y.to_numpy())
            diff_ci = bootstrap_difference_ci(y.to_numpy(), x.to_numpy())
            rows.append(
                dict(
                    agent=agent,
                    metric=metric,
                    n_a=len(x),
                    n_b=len(y),
                    mean_a=x.mean(),
                    mean_b=y.mean(),
                    median_a=x.median(),
                    median_b=y.median(),
                    ci_a=list(ci_a),
                    ci_b=list(ci_b),
                    b_in_ci_a=bool(ci_a[0] <= y.mean() <= ci_a[1]),
                    difference=y.mean() - x.mean(),
                    difference_ci=list(diff_ci),
                    difference_ci_has_0=bool(diff_ci[0] <= 0.0 <= diff_ci[1]),
                    welch_t=welch.statistic if welch else 0.0,
                    welch_p=welch.pvalue if welch else 1.0,
                    mannwhitney_p=mwu.pvalue,
                    identical_seeds=n_same,
                    paired_seeds=n_paired,
                )
            )
    return rows


def markdown(rows: list[dict]) -> str:
    """The comparison as a markdown table."""

    def ci(bounds: list[float]) -> str:
        return f"({bounds[0]:.4g}, {bounds[1]:.4g})"

    table = pd.DataFrame(
        {
            "agent": r["agent"],
            "metric": r["metric"],
            "identical seeds": f"{r['identical_seeds']}/{r['paired_seeds']}",
            "mean A [CI]": f"{r['mean_a']:.4g} {ci(r['ci_a'])}",
            "mean B [CI]": f"{r['mean_b']:.4g} {ci(r['ci_b'])}",
            "B in A's CI": r["b_in_ci_a"],
            "B - A [CI]": f"{r['difference']:.4g} {ci(r['difference_ci'])}",
            "median A / B": f"{r['median_a']:.4g} / {r['median_b']:.4g}",
            "Welch p": r["welch_p"],
            "Mann-Whitney p": r["mannwhitney_p"],
        }
        for r in rows
    )
    return markdown_table(table, floatfmt=".3g")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study_a", help="a study folder with results.csv (or REV:FOLDER at a git commit)")
    parser.add_argument("study_b", help="another study folder (or REV:FOLDER)")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "engine_equivalence.json")
    parser.add_argument("--metrics", nargs="+", default=list(METRICS), help="results.csv columns to compare")
    args = parser.parse_args(argv)
    a, b = (read_study(spec) for spec in (args.study_a, args.study_b))
    a, b = (df[df.task == "puddle_world"] for df in (a, b))
    rows = compare(a, b, tuple(args.metrics))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(dict(study_a=args.study_a, study_b=args.study_b, tests=rows), indent=1, default=float) + "\n"
    )
    table = markdown(rows)
    command = " ".join(["python benchmarks/engine_equivalence.py", args.study_a, args.study_b])
    header = (
        f"# `{args.study_b}` (B) against `{args.study_a}` (A)\n\n`{command} ...`; 95 % bootstrap CIs over seeds.\n\n"
    )
    args.out.with_suffix(".md").write_text(header + table + "\n")
    print(table)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
