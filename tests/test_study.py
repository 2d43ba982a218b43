"""The study runner, its resumability, the summary and the Welch t-test helper."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from sb3_kwta.paper.budgets import BUDGETS, plan
from sb3_kwta.paper.runner import run_one, run_study
from sb3_kwta.paper.stats import mean_sem, welch_df, welch_ttest
from sb3_kwta.paper.study import collect, summarize, summary_table, ttest_table


def test_welch_ttest_matches_scipy_on_known_numbers():
    a = [27.5, 21.0, 19.0, 23.6, 17.0, 17.9, 16.9, 20.1, 21.9, 22.6, 23.1, 19.6, 19.0, 21.7, 21.4]
    b = [27.1, 22.0, 20.8, 23.4, 23.4, 23.5, 25.8, 22.0, 24.8, 20.2, 21.9, 22.1, 22.9, 20.5, 24.4]
    t = welch_ttest(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert t.t == pytest.approx(ref.statistic) and t.p == pytest.approx(ref.pvalue)
    assert t.t == pytest.approx(-2.46, abs=0.01)  # the textbook example (Welch 1947 data set 1)
    assert t.df == pytest.approx(24.99, abs=0.01)
    assert t.df_student == 28
    assert t.t_student == pytest.approx(stats.ttest_ind(a, b).statistic)


def test_welch_df_equals_pooled_df_for_equal_sizes_and_variances():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    assert welch_df(a, a + 10) == pytest.approx(6.0)


def test_mean_sem_ignores_nan():
    m, s = mean_sem([1.0, 3.0, np.nan])
    assert m == 2.0 and s == pytest.approx(1.0)


def test_quick_budget_is_the_papers_puddle_comparison():
    specs = plan(BUDGETS["quick"])
    assert {s.agent for s in specs} == {"sarsa-linear", "sarsa-regular", "sarsa-kwta"}
    assert {s.task for s in specs} == {"puddle_world"}


def test_tiny_study_writes_runs_skips_them_on_rerun_and_builds_the_report(tmp_path, capsys):
    out = tmp_path / "study"
    run_study(BUDGETS["tiny"], out, workers=2, progress=False)
    results = list(out.glob("runs/puddle_world/*/seed*/result.json"))
    assert len(results) == 4
    stamp = {p: p.stat().st_mtime_ns for p in results}
    result = json.loads(results[0].read_text())
    assert 0.0 <= result["success_rate"] <= 1.0 and result["episodes"] == 5

    capsys.readouterr()
    run_study(BUDGETS["tiny"], out, workers=2, progress=False)
    assert "0 to run" in capsys.readouterr().out
    assert all(p.stat().st_mtime_ns == stamp[p] for p in results)

    # a lost run is redone, the others are kept
    results[0].unlink()
    run_study(BUDGETS["tiny"], out, workers=1, progress=False)
    assert results[0].exists() and all(p.stat().st_mtime_ns == stamp[p] for p in results[1:])

    df = collect(out)
    table = summary_table(df, "puddle_world")
    assert list(table["agent"]) == ["sarsa-linear", "sarsa-kwta"] and (table["seeds"] == 2).all()
    assert not ttest_table(df, "puddle_world").empty
    report = summarize(out, command="python -m sb3_kwta reproduce --budget tiny")
    text = report.read_text()
    assert "93.3" in text and "success" in text
    assert (out / "summary_puddle_world.csv").exists()
    assert (out / "figures" / "puddle_world_3x3.png").exists()
    assert (out / "figures" / "puddle_world_mse.png").exists()


def test_a_run_finished_after_the_queue_was_made_is_not_trained_again(tmp_path):
    spec = plan(BUDGETS["tiny"])[0]
    result = run_one(spec, tmp_path)
    folder = spec.folder(tmp_path)
    stamps = {p: p.stat().st_mtime_ns for p in folder.iterdir()}
    assert run_one(spec, tmp_path) == json.loads((folder / "result.json").read_text()) == json.loads(json.dumps(result))
    assert {p: p.stat().st_mtime_ns for p in folder.iterdir()} == stamps  # nothing rewritten


def _sleep_forever() -> None:
    import time

    time.sleep(600)


def test_a_killed_study_takes_its_worker_processes_with_it():
    import multiprocessing
    import os
    import signal

    from sb3_kwta.paper.runner import workers_end_with_the_study

    before = signal.getsignal(signal.SIGTERM)
    worker = multiprocessing.get_context("spawn").Process(target=_sleep_forever)
    worker.start()
    try:
        with pytest.raises(SystemExit) as stopped, workers_end_with_the_study():
            os.kill(os.getpid(), signal.SIGTERM)  # what `kill <study pid>` sends
        worker.join(timeout=30)
        assert stopped.value.code == 128 + signal.SIGTERM and not worker.is_alive()
    finally:
        if worker.is_alive():
            worker.kill()
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is the study's only
