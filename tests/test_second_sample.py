"""benchmarks/second_sample.py: two runs of one study compared per agent and metric."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("second_sample", REPO / "benchmarks" / "second_sample.py")
second_sample = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(second_sample)


def study(shift: float, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = [
        dict(
            task="puddle_world", agent=agent, seed=s, **{m: rng.normal(1.0, 0.1) + shift for m in second_sample.METRICS}
        )
        for agent in ("sarsa-regular", "sarsa-kwta")
        for s in range(20)
    ]
    return pd.DataFrame(rows)


def test_a_second_sample_of_the_same_study_stays_within_its_cis():
    table = second_sample.compare(study(0.0, 0), study(0.0, 1))
    assert len(table) == 2 * len(second_sample.METRICS)
    assert table.difference_ci_has_0.mean() > 0.75  # 95 % CIs: a few may miss by chance
    assert (table.welch_p > 0.001).all()


def test_a_shifted_study_is_found_to_differ():
    table = second_sample.compare(study(0.0, 0), study(0.5, 1))
    assert not table.difference_ci_has_0.any() and not table.after_in_before_ci.any()
    assert (table.mann_whitney_p < 1e-4).all()
    np.testing.assert_allclose(table.difference, 0.5, atol=0.1)


def test_reads_a_results_csv_at_a_git_commit():
    frame = second_sample.read_results("HEAD:results/main/results.csv")
    assert {"task", "agent", "seed", "mse"} <= set(frame.columns) and len(frame) == 60
