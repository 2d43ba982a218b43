"""Tables of ``results/REPORT.md`` written from the committed results, not typed (issue 28).

A generated table sits between two comments that say where it comes from::

    <!-- generated: study-table results/main puddle_world -->
    | agent | seeds | ... |
    <!-- end generated -->

``python -m sb3_kwta.paper.report_blocks results/REPORT.md`` rewrites every such block from the
folders it names (paths relative to the repository root, the report's parent's parent);
``--check`` changes nothing and exits with status 1, naming the blocks, if any differs (the test
suite runs it). Kinds of block:

- ``study-table <study folder> <task>``: the study's summary table (mean ± s.e.m., medians), as
  the study's own ``REPORT.md`` shows it;
- ``study-ttests <study folder> <task>``: its t-tests (Student's t(df), Welch's, Mann-Whitney)
  beside the paper's;
- ``poor-policies <study folder>``: the puddle-world seeds far below the optimum from some starts;
- ``interference-tests <control study folder> <task>``: kWTA against Regular at each probe point
  of the interference over training (:mod:`sb3_kwta.paper.control_interference`'s
  ``interference_tests.csv``);
- ``learners <control study folder>``: acrobot's seeds that learn by the rule fixed in advance,
  per network, with their training shares and kWTA's Fisher and Mann-Whitney tests
  (:func:`sb3_kwta.paper.control.seeds_that_learn`);
- ``control-progress <control study folder>``: every agent's last 5 tests, mean ± s.e.m. over its
  seeds (:func:`sb3_kwta.paper.control.progress_table`, the folder's ``progress.csv``);
- ``control-dqn <control study folder> <task>``: DQN's networks at the end of their budgets, with
  the kWTA network against the MLP (:func:`sb3_kwta.paper.control.dqn_metrics`, ``dqn_<task>.csv``);
- ``control-cost <control study folder>``: training CPU per agent
  (:func:`sb3_kwta.paper.control.cost_table`, ``cost.csv``);
- ``dqn-divergence <control study folder> [<task>]``: DQN's seeds whose values run away, per
  network, with Fisher's test (:func:`sb3_kwta.paper.control.dqn_divergence`).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

BLOCK = re.compile(r"(<!-- generated: (?P<spec>[^>]*?) -->\n)(?P<body>.*?)(<!-- end generated -->)", re.S)


def _study_table(root: Path, folder: str, task: str) -> str:
    from sb3_kwta.paper.study import collect, display_table, summary_table
    from sb3_kwta.paper.tables import markdown_table

    return markdown_table(display_table(summary_table(collect(root / folder), task), task))


def _study_ttests(root: Path, folder: str, task: str) -> str:
    from sb3_kwta.paper.study import collect, ttest_table
    from sb3_kwta.paper.tables import markdown_table

    tests = ttest_table(collect(root / folder), task)
    show = tests[["metric", "a", "b", "report", "paper_t38"]].copy()
    show["paper_t38"] = ["-" if v is None or not np.isfinite(v) else f"{v:.3f}" for v in show["paper_t38"]]
    return markdown_table(show)


def _poor_policies(root: Path, folder: str) -> str:
    from sb3_kwta.paper.poor_policies import poor_policy_table, poor_runs
    from sb3_kwta.paper.tables import markdown_table

    return markdown_table(poor_policy_table(poor_runs(root / folder)), floatfmt=".3g")


def _interference_tests(root: Path, folder: str, task: str) -> str:
    """kWTA against Regular at each probe point of ``task``, as the interference command tested
    them on the unrounded measures (``interference_tests.csv`` of a control study folder; a test
    redone on the rounded ``interference_training.csv`` would see ties that are not there): per network the
    mean over seeds of far interference and of far states' shared winners, Welch's and
    Mann-Whitney's p of each."""
    import pandas as pd

    from sb3_kwta.paper.tables import markdown_table

    tests = pd.read_csv(root / folder / "interference_tests.csv")
    tests = tests[tests["task"] == task]
    if tests.empty:
        raise ValueError(f"no probe rows for {task} in {folder}/interference_tests.csv")
    rows = []
    for episodes, g in tests.groupby("episodes"):
        row: dict[str, object] = {
            "episodes": int(episodes),
            "seeds K / R": f"{g['n_kwta'].iloc[0]} / {g['n_regular'].iloc[0]}",
        }
        for _, t in g.iterrows():
            name = "far interference" if t["measure"] == "interference_far" else "far shared winners"
            row[f"{name} K / R"] = f"{t['kwta']:.3f} / {t['regular']:.3f}"
            row[f"{name} p Welch / MW"] = f"{t['welch_p']:.2g} / {t['mann_whitney_p']:.2g}"
        rows.append(row)
    return markdown_table(pd.DataFrame(rows))


def _learners(root: Path, folder: str) -> str:
    from sb3_kwta.paper.control import seeds_that_learn
    from sb3_kwta.paper.tables import markdown_table

    learners = seeds_that_learn(root / folder)
    if learners.empty:
        raise ValueError(f"no finished acrobot SARSA runs in {folder}")
    return markdown_table(learners)


def _control_table(name: str) -> Callable[..., str]:
    """A block kind that renders one of :mod:`sb3_kwta.paper.control`'s tables of a study folder
    (as its ``report`` writes them to CSV), failing on an empty one (a wrong folder or task)."""

    def render_table(root: Path, folder: str, *args: str) -> str:
        from sb3_kwta.paper import control
        from sb3_kwta.paper.tables import markdown_table

        table = getattr(control, name)(root / folder, *args)
        if table.empty:
            raise ValueError(f"{name}: no runs for {' '.join(args) or 'any task'} in {folder}")
        return markdown_table(table)

    return render_table


KINDS: dict[str, Callable[..., str]] = {
    "study-table": _study_table,
    "study-ttests": _study_ttests,
    "poor-policies": _poor_policies,
    "interference-tests": _interference_tests,
    "learners": _learners,
    "control-progress": _control_table("progress_table"),
    "control-dqn": _control_table("dqn_metrics"),
    "control-cost": _control_table("cost_table"),
    "dqn-divergence": _control_table("dqn_divergence"),
}


def render(spec: str, root: Path) -> str:
    """The text of one block: ``spec`` is ``<kind> <arguments...>``."""
    kind, *args = spec.split()
    if kind not in KINDS:
        raise ValueError(f"unknown generated block {kind!r}; kinds: {', '.join(KINDS)}")
    return KINDS[kind](root, *args).rstrip("\n") + "\n"


def regenerate(report: str | Path, check: bool = False) -> list[str]:
    """Rewrite (or with ``check`` only compare) every generated block of ``report``.

    :return: the specs of the blocks whose text differed
    """
    report = Path(report)
    root = report.resolve().parent.parent
    text = report.read_text()
    changed: list[str] = []

    def fill(match: re.Match) -> str:
        body = render(match["spec"], root)
        if body != match["body"]:
            changed.append(match["spec"])
        return match.group(1) + body + match.group(4)

    new = BLOCK.sub(fill, text)
    if not check and new != text:
        report.write_text(new)
    return changed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_kwta.paper.report_blocks",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("report", nargs="?", default="results/REPORT.md")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block differs")
    args = parser.parse_args(argv)
    changed = regenerate(args.report, check=args.check)
    for spec in changed:
        print(f"{'differs' if args.check else 'rewritten'}: {spec}")
    if args.check and changed:
        sys.exit(1)


if __name__ == "__main__":
    main()
