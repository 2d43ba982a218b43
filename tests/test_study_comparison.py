"""benchmarks/engine_equivalence.py: two runs of one study compared per agent and metric."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("engine_equivalence", REPO / "benchmarks" / "engine_equivalence.py")
equivalence = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(equivalence)
METRICS = ("success_rate", "mse", "env_steps")


def study(shift: float, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = [
        dict(
            task="puddle_world", agent=agent, seed=s, episodes=100, **{m: rng.normal(1.0, 0.1) + shift for m in METRICS}
        )
        for agent in ("sarsa-regular", "sarsa-kwta")
        for s in range(20)
    ]
    return pd.DataFrame(rows)


def test_second_samples_of_the_same_study_stay_within_their_cis():
    rows = pd.concat(
        pd.DataFrame(equivalence.compare(study(0.0, 2 * i), study(0.0, 2 * i + 1), METRICS)) for i in range(8)
    )
    assert len(rows) == 8 * 2 * len(METRICS) and (rows.identical_seeds == 0).all()
    assert 0.85 <= rows.difference_ci_has_0.mean() < 1.0  # 95 % CIs: about 1 in 20 misses
    # B's mean in A's 95 % CI: about 83 % of the time (both means vary: P(|Z| < 1.96 / sqrt 2))
    assert 0.7 <= rows.b_in_ci_a.mean() and (rows.welch_p < 0.05).mean() < 0.15


def test_a_shifted_study_is_found_to_differ_and_a_rerun_to_be_identical():
    rows = pd.DataFrame(equivalence.compare(study(0.0, 0), study(0.5, 1), METRICS))
    assert not rows.difference_ci_has_0.any() and not rows.b_in_ci_a.any()
    assert (rows.mannwhitney_p < 1e-4).all()
    np.testing.assert_allclose(rows.difference, 0.5, atol=0.1)
    same = pd.DataFrame(equivalence.compare(study(0.0, 0), study(0.0, 0), METRICS))
    assert (same.identical_seeds == 20).all() and (same.difference == 0).all() and (same.welch_p == 1).all()


def test_reads_a_study_at_a_git_commit():
    frame = equivalence.read_study("HEAD:results/main")
    assert {"task", "agent", "seed", "mse"} <= set(frame.columns) and len(frame) == 60
    assert "sarsa-kwta | mse" in equivalence.markdown(equivalence.compare(frame, frame))
