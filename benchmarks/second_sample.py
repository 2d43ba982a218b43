"""Two runs of one study, before and after a change of the arithmetic: do the results move
beyond their confidence intervals?

A change that is exact in real arithmetic but rounds differently in float32 (issue 24's one sweep
over W1) sends every seed's trajectory elsewhere after a few thousand steps: the runs are then a
second sample of the same study, not a replay. This compares the two samples per agent and
metric: each mean with its 95 % bootstrap CI, whether the new mean lies in the old CI, the
difference (new - old) with its bootstrap CI, Welch's t and Mann-Whitney's p.

    python benchmarks/second_sample.py --before e0ae44a:results/main/results.csv \\
        --after results/main/results.csv --name fused_sweep_main

``--before``/``--after``: a ``results.csv`` path, or ``REV:PATH`` for the file at a git commit.
Writes ``benchmarks/results/<name>.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
from pathlib import Path

import pandas as pd

from sb3_kwta.paper.stats import bootstrap_difference_ci, bootstrap_mean_ci, mann_whitney_p, welch_ttest
from sb3_kwta.paper.tables import markdown_table

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
METRICS = ("success_rate", "mse", "rmse", "mean_return", "env_steps", "final_epsilon")


def read_results(spec: str) -> pd.DataFrame:
    """``results.csv`` from a path or from ``REV:PATH`` at a git commit."""
    if ":" in spec and not Path(spec).exists():
        text = subprocess.run(["git", "show", spec], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        return pd.read_csv(io.StringIO(text))
    return pd.read_csv(spec)


def compare(before: pd.DataFrame, after: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (task, agent), old_runs in before.groupby(["task", "agent"]):
        new_runs = after[(after.task == task) & (after.agent == agent)]
        for metric in METRICS:
            old = old_runs[metric].dropna().to_numpy(float)
            new = new_runs[metric].dropna().to_numpy(float)
            if len(old) < 2 or len(new) < 2:
                continue
            old_ci, new_ci = bootstrap_mean_ci(old), bootstrap_mean_ci(new)
            diff_low, diff_high = bootstrap_difference_ci(new, old)
            rows.append(
                dict(
                    task=task,
                    agent=agent,
                    metric=metric,
                    n_before=len(old),
                    n_after=len(new),
                    mean_before=old.mean(),
                    ci_before=f"({old_ci[0]:.4g}, {old_ci[1]:.4g})",
                    mean_after=new.mean(),
                    ci_after=f"({new_ci[0]:.4g}, {new_ci[1]:.4g})",
                    after_in_before_ci=bool(old_ci[0] <= new.mean() <= old_ci[1]),
                    difference=new.mean() - old.mean(),
                    difference_ci=f"({diff_low:.4g}, {diff_high:.4g})",
                    difference_ci_has_0=bool(diff_low <= 0.0 <= diff_high),
                    welch_p=welch_ttest(new, old).p,
                    mann_whitney_p=mann_whitney_p(new, old),
                )
            )
    return pd.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--before", required=True, help="results.csv, or REV:PATH")
    parser.add_argument("--after", required=True, help="results.csv, or REV:PATH")
    parser.add_argument("--name", required=True, help="output name under benchmarks/results/")
    args = parser.parse_args()
    table = compare(read_results(args.before), read_results(args.after))
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    record = dict(before=args.before, after=args.after, rows=table.to_dict(orient="records"))
    (out / f"{args.name}.json").write_text(json.dumps(record, indent=1, default=float) + "\n")
    header = (
        f"# Second sample: `{args.after}` against `{args.before}`\n\n"
        f"`python benchmarks/second_sample.py --before {args.before} --after {args.after} --name {args.name}`; "
        "means with 95 % bootstrap CIs over seeds, new minus old with its bootstrap CI, Welch and "
        "Mann-Whitney p.\n\n"
    )
    (out / f"{args.name}.md").write_text(header + markdown_table(table) + "\n")
    print(table.to_string(index=False))


if __name__ == "__main__":
    main()
