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
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd
from scipy import stats

HERE = Path(__file__).resolve().parent
METRICS = ("success_rate", "mse")


#: A seed's results that must agree for it to count as identical in both studies.
IDENTITY = ("env_steps", "episodes", "success_rate", "mse")


def identical_seeds(a: pd.DataFrame, b: pd.DataFrame) -> tuple[int, int]:
    """(seeds whose results are identical in both studies, seeds in both) of one agent."""
    joined = a.merge(b, on="seed", suffixes=("_a", "_b"))
    same = pd.Series(True, index=joined.index)
    for column in IDENTITY:
        x, y = joined[f"{column}_a"], joined[f"{column}_b"]
        same &= (x == y) | (x.isna() & y.isna())
    return int(same.sum()), len(joined)


def compare(a: pd.DataFrame, b: pd.DataFrame) -> list[dict]:
    rows = []
    for agent in sorted(set(a.agent) & set(b.agent)):
        n_same, n_paired = identical_seeds(a[a.agent == agent], b[b.agent == agent])
        for metric in METRICS:
            x, y = a.loc[a.agent == agent, metric].dropna(), b.loc[b.agent == agent, metric].dropna()
            welch = stats.ttest_ind(x, y, equal_var=False)
            mwu = stats.mannwhitneyu(x, y, alternative="two-sided")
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
                    welch_t=welch.statistic,
                    welch_p=welch.pvalue,
                    mannwhitney_p=mwu.pvalue,
                    identical_seeds=n_same,
                    paired_seeds=n_paired,
                )
            )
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
    args.out.write_text(
        json.dumps(dict(study_a=str(args.study_a), study_b=str(args.study_b), tests=rows), indent=1) + "\n"
    )
    print(
        "| agent | metric | n | identical seeds | mean A | mean B | median A | median B | Welch t | p | Mann-Whitney p |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['agent']} | {r['metric']} | {r['n_a']}/{r['n_b']} | {r['identical_seeds']}/{r['paired_seeds']} "
            f"| {r['mean_a']:.4g} | {r['mean_b']:.4g} | {r['median_a']:.4g} | {r['median_b']:.4g} "
            f"| {r['welch_t']:.2f} | {r['welch_p']:.3f} | {r['mannwhitney_p']:.3f} |"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
