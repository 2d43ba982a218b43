"""Interference over training (issue 25): the probe rows beside the training success share."""

import numpy as np
import pandas as pd
import pytest

from sb3_kwta.paper.control_interference import MEASURES, kwta_vs_regular, lead_lag, probe_table, report


def _run(out, agent, seed, far, success, task="acrobot", probes=(100, 200, 300)):
    folder = out / "runs" / task / agent / f"seed{seed}"
    folder.mkdir(parents=True)
    pd.DataFrame({"episode": np.arange(1, len(success) + 1), "success": success}).to_csv(
        folder / "episodes.csv", index=False
    )
    rows = [
        {"episodes": e, "timesteps": 10 * e, **dict.fromkeys(MEASURES, 0.5), "interference_far": f}
        for e, f in zip(probes, far)
    ]
    pd.DataFrame(rows).to_csv(folder / "interference.csv", index=False)


def test_probe_rows_get_the_success_share_before_and_since_the_previous_probe(tmp_path):
    # 300 episodes: the first 150 all reach the goal, the rest none; probes after 100, 250, 300
    _run(
        tmp_path, "sarsa-regular", 0, far=[0.2, 0.5, 0.9], success=[True] * 150 + [False] * 150, probes=(100, 250, 300)
    )
    table = probe_table(tmp_path)
    assert table["episodes"].tolist() == [100, 250, 300]
    assert table["success_before"].tolist() == [1.0, 0.0, 0.0]  # episodes 1-100, 151-250, 201-300
    assert table["success_since"].tolist() == pytest.approx([1.0, 1 / 3, 0.0])  # 1-100, 101-250, 251-300
    assert table["interference_far"].tolist() == [0.2, 0.5, 0.9]
    assert len(probe_table(tmp_path, tmp_path / ".")) == 3  # one folder named twice counts once


def test_a_probe_beyond_the_episode_log_is_an_error(tmp_path):
    _run(tmp_path, "sarsa-kwta", 0, far=[0.2, 0.5, 0.9], success=[True] * 250)
    with pytest.raises(ValueError, match="a probe after 300 episodes, but .* has 250"):
        probe_table(tmp_path)


def test_kwta_against_regular_per_probe_point(tmp_path):
    for seed in range(3):
        _run(tmp_path, "sarsa-kwta", seed, far=[0.1 + 0.01 * seed] * 3, success=[True] * 300)
        _run(tmp_path, "sarsa-regular", seed, far=[0.9 - 0.01 * seed] * 3, success=[True] * 300)
    tests = kwta_vs_regular(probe_table(tmp_path))
    far = tests[tests["measure"] == "interference_far"]
    assert far["episodes"].tolist() == [100, 200, 300]
    assert (far["n_kwta"] == 3).all() and (far["n_regular"] == 3).all()
    assert far["kwta"].tolist() == pytest.approx([0.11] * 3) and far["regular"].tolist() == pytest.approx([0.89] * 3)
    assert (far["welch_p"] < 0.001).all() and far["mann_whitney_p"].tolist() == pytest.approx([0.1] * 3)


def test_lead_lag_is_negative_when_interference_rises_before_success_falls(tmp_path):
    # each seed: interference jumps at one probe, the success share falls in the interval after it
    probes = (100, 200, 300, 400)
    for seed, jump in enumerate((1, 2, 1, 2)):
        far = [0.1 + (0.8 if i >= jump else 0.0) + 0.01 * seed for i in range(4)]
        success = [True] * 100 * (jump + 1) + [False] * 100 * (3 - jump)
        _run(tmp_path, "sarsa-regular", seed, far=far, success=success, probes=probes)
    lags = lead_lag(probe_table(tmp_path))
    assert lags["pairs"].tolist() == [8]
    assert lags["spearman_rho"].iloc[0] < -0.5


def test_report_writes_its_tables_and_figure(tmp_path):
    for seed in range(2):
        _run(tmp_path, "sarsa-kwta", seed, far=[0.2, 0.3, 0.4], success=[True] * 300)
        _run(tmp_path, "sarsa-regular", seed, far=[0.6, 0.8, 0.9], success=[True] * 200 + [False] * 100)
    text, figures = report(tmp_path)
    assert "kWTA against Regular" in text
    for name in ("interference_training.csv", "interference_tests.csv", "interference_lead_lag.csv"):
        assert (tmp_path / name).stat().st_size > 0
    assert [p.name for p in figures] == ["interference_training.png"] and figures[0].exists()
    from sb3_kwta.paper.report_blocks import render

    with pytest.raises(ValueError, match="no probe rows for mountain_car"):
        render(f"interference-tests {tmp_path.name} mountain_car", tmp_path.parent)


def test_the_report_block_renders_kwta_against_regular_per_probe_point(tmp_path):
    from sb3_kwta.paper.report_blocks import render

    study = tmp_path / "results" / "study"
    for seed in range(2):
        _run(study, "sarsa-kwta", seed, far=[0.2, 0.3, 0.4], success=[True] * 300)
        _run(study, "sarsa-regular", seed, far=[0.6, 0.8, 0.9], success=[True] * 300)
    report(study)
    block = render("interference-tests results/study acrobot", tmp_path).splitlines()
    assert block[0].startswith("| episodes | seeds K / R | far interference K / R |")
    assert block[2].startswith("| 100 | 2 / 2 | 0.200 / 0.600 |") and len(block) == 5


def test_probed_runs_of_several_study_folders_are_read_together_and_never_mixed(tmp_path):
    _run(tmp_path / "a", "sarsa-kwta", 0, far=[0.2, 0.3, 0.4], success=[True] * 300)
    _run(tmp_path / "b", "sarsa-kwta", 0, far=[0.5, 0.5, 0.5], success=[True] * 300, task="mountain_car")
    table = probe_table(tmp_path / "a", tmp_path / "b")
    assert sorted(set(zip(table["study"], table["task"]))) == [
        (str(tmp_path / "a"), "acrobot"),
        (str(tmp_path / "b"), "mountain_car"),
    ]
    _run(tmp_path / "c", "sarsa-kwta", 0, far=[0.1, 0.1, 0.1], success=[True] * 300)
    with pytest.raises(ValueError, match="acrobot sarsa-kwta has probed runs in"):
        probe_table(tmp_path / "a", tmp_path / "c")
