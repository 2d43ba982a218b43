"""Do two puddle-world studies give the same results? (issue 12: the compiled engine's study
against the committed one of the Python loop).

Both engines compute the same floats (``tests/test_engine.py`` holds their runs bit-identical), so
running the same study twice on the current code only repeats numbers. What can differ is the
arithmetic of the compiled kernels against the numpy/BLAS code the committed ``results/medium20``
was made with (summation order, a sigmoid within 2 ulp): tiny rounding differences that change
which exact trajectories a seed produces. This script tests, per agent, whether the two studies'
final results could come from the same distribution: Welch's t-test and the Mann-Whitney U test
(scipy) on the greedy success rate and on the MSE from the optimal return.

    python benchmarks/engine_equivalence.py results/medium20 results/medium20_compiled
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd
from scipy import stats

HERE = Path(__file__).resolve().parent
METRICS = ("success_rate", "mse")


def compare(a: pd.DataFrame, b: pd.DataFrame) -> list[dict]:
    rows = []
    for agent in sorted(set(a.agent) & set(b.agent)):
        for metric in METRICS:
            x, y = a.loc[a.agent == agent, metric].dropna(), b.loc[b.agent == agent, metric].dropna()
            welch = stats.ttest_ind(x, y, equal_var=False)
            mwu = stats.mannwhitneyu(x, y, alternative="two-sided")
            rows.append(dict(
                agent=agent, metric=metric, n_a=len(x), n_b=len(y), mean_a=x.mean(), mean_b=y.mean(),
                median_a=x.median(), median_b=y.median(), welch_t=welch.statistic, welch_p=welch.pvalue,
                mannwhitney_p=mwu.pvalue,
            ))
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study_a", type=Path, help="a study folder with results.csv (e.g. the committed one)")
    parser.add_argument("study_b", type=Path, help="another study folder (e.g. the compiled engine's)")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "engine_equivalence.json")
    args = parser.parse_args(argv)
    a, b = (pd.read_csv(p / "results.csv") for p in (args.study_a, args.study_b))
    a, b = (df[df.task == "puddle_world"] for df in (a, b))
    rows = compare(a, b)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(study_a=str(args.study_a), study_b=str(args.study_b), tests=rows), indent=1) + "\n")
    print("| agent | metric | n | mean A | mean B | median A | median B | Welch t | p | Mann-Whitney p |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['agent']} | {r['metric']} | {r['n_a']}/{r['n_b']} | {r['mean_a']:.4g} | {r['mean_b']:.4g} "
              f"| {r['median_a']:.4g} | {r['median_b']:.4g} | {r['welch_t']:.2f} | {r['welch_p']:.3f} "
              f"| {r['mannwhitney_p']:.3f} |")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
