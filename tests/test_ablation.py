"""The ablation study's plan, statistics and run-selection analysis (sb3_kwta.paper.ablation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from sb3_kwta.paper import ablation, ablation_report
from sb3_kwta.paper.differences import difference_hyperparams
from sb3_kwta.paper.experiment import ConfigError
from sb3_kwta.paper.run_config import resolve_config
from sb3_kwta.paper.stats import bootstrap_difference_ci


def test_a_difference_that_does_not_change_regular_reuses_its_default_runs():
    assert ablation.run_of("q_code", "regular", 0, 6000) == ablation.run_of("default", "regular", 0, 6000)
    assert ablation.run_of("q_code", "kwta", 0, 6000) != ablation.run_of("default", "kwta", 0, 6000)
    assert ablation.run_of("authors2015+zero_losers", "regular", 3, 10) == ablation.run_of(
        "authors2015", "regular", 3, 10
    )


def test_stage_1_has_13_settings_and_22_distinct_cells():
    assert len(ablation.SETTINGS) == 13
    runs = ablation.plan_stage(1, Path("unused"), seeds=2)
    # kWTA: 13 distinct sets of differences; Regular: 9 (q_code, zero_losers never change it)
    assert len({(r.differences, r.net) for r in runs}) == 22 and len(runs) == 44


def test_stage_3_adds_10_kwta_seeds_of_the_preset_after_the_first_20():
    runs = ablation.plan_stage(3, Path("unused"), seeds=20)
    assert [r.seed for r in runs] == list(range(20, 30))
    assert {r.net for r in runs} == {"kwta"} and {r.n_episodes for r in runs} == {44_100}


def test_preset_switches_on_the_codes_choices_and_keeps_the_paper_values_otherwise():
    overrides = difference_hyperparams(("epsilon_authors", "q_code", "carry_forward"), "kwta")
    config = resolve_config("sarsa", "puddle_world", "kwta", hyperparams=overrides, n_episodes=7)
    entry = config["hyperparams"]
    assert "q=0.75" in entry["policy_kwargs"] and "zero_losers" not in entry["policy_kwargs"]
    assert entry["carry_forward"] is True
    assert list(entry["callback"][0]) == ["sb3_kwta.paper.callbacks.AuthorsPuddleWorldEpsilon"]
    assert entry["callback"][1]["sb3_kwta.callbacks.StopOnConvergence"]["max_episodes"] == 7
    # q only changes kWTA
    assert (
        "q="
        not in resolve_config(
            "sarsa", "puddle_world", "regular", hyperparams=difference_hyperparams(("q_code",), "regular")
        )["hyperparams"]["policy_kwargs"]
    )


def test_the_two_epsilon_rules_cannot_be_combined():
    with pytest.raises(ConfigError, match="epsilon_authors"):
        resolve_config("sarsa", "puddle_world", "kwta", differences=["epsilon_authors", "epsilon_floor"])


def test_unknown_settings_and_differences_are_named():
    with pytest.raises(ConfigError, match="allowed"):
        ablation.run_of("authors2016", "kwta", 0, 10)
    with pytest.raises(ConfigError, match="bias_free"):
        resolve_config("sarsa", "puddle_world", "kwta", differences=["bias_free"])


def test_epsilon_summary_finds_the_first_episode_at_the_floor_and_the_decay_onset():
    episodes = pd.DataFrame({"episode": [1, 2, 3, 4, 5], "epsilon": [0.1, 0.1, 0.0999, 0.001, 0.00099]})
    summary = ablation.epsilon_summary(episodes)
    assert summary == {"first_episode_eps_floor": 4.0, "decay_onset_episode": 3.0, "final_epsilon": 0.00099}
    never = ablation.epsilon_summary(pd.DataFrame({"episode": [1, 2], "epsilon": [0.1, 0.1]}))
    assert np.isnan(never["first_episode_eps_floor"]) and np.isnan(never["decay_onset_episode"])


def test_bootstrap_interval_covers_the_difference_of_means_and_shrinks_with_spread():
    rng = np.random.default_rng(1)
    a, b = rng.normal(1.0, 0.1, 20), rng.normal(0.0, 0.1, 20)
    low, high = bootstrap_difference_ci(a, b)
    assert low < a.mean() - b.mean() < high
    assert 0.05 < high - low < 0.2  # about 2 x 1.96 x sqrt(0.01/20 + 0.01/20) = 0.12
    assert np.isnan(bootstrap_difference_ci([1.0], b)[0])


def test_vectorised_student_t_is_scipys():
    rng = np.random.default_rng(2)
    samples, b = rng.normal(0, 1, (3, 20)), rng.normal(0.5, 2, 17)
    expected = [stats.ttest_ind(row, b).statistic for row in samples]
    assert ablation_report.student_t(samples, b) == pytest.approx(expected)


def test_run_selection_drops_the_authors_ten_runs_by_their_1_based_numbers():
    kwta = pd.DataFrame({"seed": np.arange(30), "mse": np.arange(30, dtype=float)})
    regular = pd.DataFrame({"seed": np.arange(20), "mse": np.linspace(10.0, 20.0, 20)})
    out = ablation_report.run_selection(kwta, regular, n_random=200)
    table = out["table"].set_index("selection")
    kept = [s for s in range(30) if s + 1 not in (2, 5, 8, 9, 10, 11, 13, 22, 24, 29)]
    assert kept[:5] == [0, 2, 3, 5, 6]
    assert table.loc["authors' list", "mean_kwta"] == pytest.approx(np.mean(kept))
    assert table.loc["first 20", "mean_kwta"] == pytest.approx(9.5)
    assert table.loc["best 20", "mean_kwta"] == pytest.approx(9.5)  # the 20 lowest are seeds 0-19 here
    assert table.loc["all", "t_student"] == pytest.approx(
        stats.ttest_ind(np.arange(30.0), np.linspace(10.0, 20.0, 20)).statistic
    )
    assert len(out["random_t"]) == 200 and table.loc["all", "df_student"] == 48


def test_one_run_keeps_its_model_and_both_scorings_and_the_report_builds(tmp_path):
    from sb3_kwta.paper.experiment import load_config
    from sb3_kwta.paper.runner import run_one
    from sb3_kwta.paper.scoring import evaluate_run

    ablation.ensure_reference(tmp_path)
    run = ablation.run_of("epsilon_authors", "kwta", 0, 3)
    result = run_one(run, tmp_path)
    folder = run.folder(tmp_path)
    assert folder == tmp_path / "runs" / "e3" / "epsilon_authors" / "kwta" / "seed0"
    assert (folder / "model.zip").exists() and (folder / "authors_cells.csv").exists()
    for key in (
        "success_rate",
        "mse",
        "authors_success_rate",
        "authors_mse",
        "authors_mse_optimum",
        "interference_far",
        "shared_far",
        "majority_units",
        "first_episode_eps_floor",
    ):
        assert key in result
    assert result["authors_n_starts"] == 368 and result["episodes"] == 3
    # a saved run can be re-scored by the authors' scoring alone
    rescored = evaluate_run(folder, load_config(folder), scoring="authors")
    assert rescored["authors_success_rate"] == pytest.approx(result["authors_success_rate"])
    assert "mse" not in rescored
    report = ablation_report.summarize(tmp_path).read_text()
    assert "epsilon_authors" in report and (tmp_path / "cells_e3.csv").exists()


def test_evaluate_run_rejects_an_unknown_scoring(tmp_path):
    from sb3_kwta.paper.scoring import evaluate_run

    with pytest.raises(ValueError, match="scoring"):
        evaluate_run(tmp_path, {}, scoring="matlab")


def test_the_report_has_the_claims_and_the_run_selection_of_a_finished_study(tmp_path):
    import json

    rng = np.random.default_rng(0)

    def write(setting, net, seed, n_episodes, mse):
        run = ablation.run_of(setting, net, seed, n_episodes)
        folder = run.folder(tmp_path)
        folder.mkdir(parents=True)
        result = {
            "differences": list(run.differences),
            "combo": ablation.combo_name(run.differences),
            "net": net,
            "seed": seed,
            "n_episodes": n_episodes,
            "status": "ok",
            "wall_time_s": 1.0,
            "success_rate": 1.0,
            "authors_success_rate": 1.0,
            "mse": mse,
            "authors_mse": mse / 2,
            "authors_mse_optimum": mse / 3,
            "first_episode_eps_floor": 3000.0 if net == "kwta" else float("nan"),
            "decay_onset_episode": 700.0 if net == "kwta" else 3800.0,
            "interference_near": 0.8,
            "interference_far": 0.2,
            "shared_near": 0.9,
            "shared_far": 0.5,
            "majority_units": 18,
        }
        (folder / "result.json").write_text(json.dumps(result))

    for setting in ("default", "authors2015"):
        for seed in range(20):
            write(setting, "regular", seed, 44_100, 1.0 + rng.normal(0, 0.1))
        for seed in range(30 if setting == "authors2015" else 20):
            write(setting, "kwta", seed, 44_100, 1.0 + seed / 30 + rng.normal(0, 0.1))
    text = ablation_report.summarize(tmp_path).read_text()
    assert "## Claims at 44100 episodes" in text and "## Run selection" in text
    selection = pd.read_csv(tmp_path / "run_selection.csv")
    assert set(selection["selection"]) == {"all", "first 20", "authors' list", "best 20"}
    cells = pd.read_csv(tmp_path / "cells_e44100.csv").set_index("setting")
    assert cells.loc["default", "frozen_kwta"] == 1.0 and cells.loc["default", "early_decay_regular"] == 0.0
    assert cells.loc["default", "mse_frozen_kwta"] == pytest.approx(cells.loc["default", "mse_kwta"])  # all frozen
    assert np.isnan(cells.loc["default", "mse_unfrozen_kwta"]) and cells.loc["default", "failed_regular"] == 0
    # the cells compare the seeds run for both networks; the 10 extra kWTA seeds are for run selection only
    assert cells.loc["authors2015", "n_kwta"] == 20
    first20 = pd.read_csv(tmp_path / "results.csv").query("combo != 'default' and net == 'kwta' and seed < 20")
    assert cells.loc["authors2015", "mse_kwta"] == pytest.approx(first20["mse"].mean())
    assert selection.query("selection == 'all' and metric == 'mse'")["n_kwta"].item() == 30
    assert (tmp_path / "figures" / "run_selection_mse.png").exists()


def test_compare_gives_medians_and_a_rank_test_that_one_outlier_cannot_decide():
    regular = pd.Series([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 200.0])  # one run far off
    kwta = pd.Series([1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0])
    out = ablation_report.compare(kwta, regular)
    assert out["diff"] < 0  # the mean says kWTA is closer to optimal ...
    assert out["median_regular"] == pytest.approx(0.55) and out["median_kwta"] == pytest.approx(1.55)
    assert out["p_mannwhitney"] < 0.01  # ... the ranks say Regular is, in 9 runs of 10
    assert out["p_mannwhitney"] == pytest.approx(stats.mannwhitneyu(kwta, regular).pvalue)
