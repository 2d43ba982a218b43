"""The committed main job is what today's code computes (issue 28).

``results/main`` is the README's main job (``./run``: the paper's puddle-world protocol, 20 seeds x
Linear / Regular / kWTA x 6000 episodes). One seed of each network is trained again here and must
give exactly the committed result, every number; the report must regenerate byte for byte from the
committed runs. When a change of the code changes the arithmetic, these fail and say what to rerun.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from sb3_kwta.paper.budgets import BUDGETS, SARSA_AGENTS, plan
from sb3_kwta.paper.runner import run_one
from sb3_kwta.paper.study import RUN_INFO, summarize

MAIN = Path(__file__).resolve().parents[1] / "results" / "main"
REGENERATE = (
    "the code's arithmetic changed: regenerate the main job with `./run` "
    "(python -m sb3_kwta reproduce --budget main --out results/main), commit results/main, "
    "and restate the numbers quoted from it in README.md and results/REPORT.md"
)


@pytest.mark.parametrize("agent", SARSA_AGENTS)
def test_seed_0_of_each_network_gives_the_committed_result(agent, tmp_path):
    committed = json.loads((MAIN / "runs" / "puddle_world" / agent / "seed0" / "result.json").read_text())
    spec = next(s for s in plan(BUDGETS["main"], agents=[agent]) if s.seed == 0)
    result = json.loads(json.dumps(run_one(spec, tmp_path)))  # as result.json stores it
    differ = {
        k: (committed.get(k), result.get(k))
        for k in set(committed) | set(result)
        if k not in RUN_INFO and committed.get(k) != result.get(k)
    }
    assert not differ, f"{agent} seed 0, (committed, today): {differ}; {REGENERATE}"


def test_the_report_and_tables_regenerate_from_the_committed_runs(tmp_path):
    copy = tmp_path / "main"
    shutil.copytree(MAIN, copy, ignore=shutil.ignore_patterns("figures"))
    summarize(copy)
    for name in ("REPORT.md", "results.csv", "summary_puddle_world.csv", "ttests_puddle_world.csv"):
        assert (copy / name).read_text() == (MAIN / name).read_text(), (
            f"results/main/{name} is not what `python -m sb3_kwta reproduce --budget main --report-only "
            f"--out results/main` writes from the committed runs"
        )
    runs = pd.read_csv(MAIN / "results.csv")
    assert sorted(runs.groupby("agent")["seed"].nunique().items()) == [(a, 20) for a in sorted(SARSA_AGENTS)]
