"""The learning benchmark's machinery (benchmarks/learning.py) on a tiny budget."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rl_zoo3")

REPO = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("learning_benchmark", REPO / "benchmarks" / "learning.py")
learning = importlib.util.module_from_spec(_spec)
sys.modules["learning_benchmark"] = learning
_spec.loader.exec_module(learning)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("learning")
    jobs = learning.run_queue(
        out,
        tasks=["CartPole-v1"],
        agents=["sarsa-kwta", "dqn"],
        max_seed=1,
        budget=1000,
        n_evaluations=2,
        n_eval_episodes=2,
    )
    return out, jobs


def test_a_run_writes_one_json_per_seed_with_the_eval_curve(tiny):
    out, jobs = tiny
    assert jobs == [("run", "CartPole-v1", "sarsa-kwta", 0), ("run", "CartPole-v1", "dqn", 0)]
    record = json.loads((out / "runs" / "CartPole-v1" / "sarsa-kwta" / "seed0.json").read_text())
    assert record["env_steps"] == 1000 and record["budget"] == 1000
    assert [e["timesteps"] for e in record["evaluations"]] == [500, 1000]
    for ev in record["evaluations"]:
        assert len(ev["returns"]) == 2 and ev["mean_return"] == pytest.approx(np.mean(ev["returns"]))
    assert record["final_return"] == record["evaluations"][-1]["mean_return"]
    assert record["evaluations"][0]["train_cpu_s"] <= record["evaluations"][1]["train_cpu_s"] <= record["cpu_s_train"]
    assert record["cpu_s_total"] == pytest.approx(record["cpu_s_train"] + record["cpu_s_eval"], abs=0.01)
    assert record["config"]["source"] == "hyperparams/sarsa.yml[CartPole-v1]"


def test_dqn_takes_rl_zoo3s_own_entry(tiny):
    out, _ = tiny
    record = json.loads((out / "runs" / "CartPole-v1" / "dqn" / "seed0.json").read_text())
    zoo = learning._load_yaml(learning.zoo_hyperparams_file("dqn"))["CartPole-v1"]
    assert record["config"]["hyperparams"] == {k: v for k, v in zoo.items() if k != "n_timesteps"}
    assert learning.budget_of("CartPole-v1") == int(zoo["n_timesteps"])


def test_a_second_pass_skips_finished_runs(tiny):
    out, _ = tiny
    path = out / "runs" / "CartPole-v1" / "dqn" / "seed0.json"
    before = path.stat().st_mtime_ns
    again = learning.run_queue(
        out,
        tasks=["CartPole-v1"],
        agents=["sarsa-kwta", "dqn"],
        max_seed=1,
        budget=1000,
        n_evaluations=2,
        n_eval_episodes=2,
    )
    assert again == [] and path.stat().st_mtime_ns == before


def test_report_writes_tables_figures_and_one_readme_section(tiny, tmp_path):
    out, _ = tiny
    (out / "random_scores.json").write_text(
        json.dumps({"scores": {"CartPole-v1": 20.0, "MountainCar-v0": -200.0, "Acrobot-v1": -500.0}})
    )
    readme = tmp_path / "README.md"
    readme.write_text("# Benchmarks\n\nthroughput table\n")
    for _ in range(2):
        summary = learning.report(out, readme)
    text = readme.read_text()
    assert text.startswith("# Benchmarks\n\nthroughput table\n")
    assert text.count(learning.BEGIN) == 1 and text.count(learning.END) == 1
    assert "| CartPole-v1 | sarsa-kwta | 1 |" in text and "**Partial**: 2 of" in text
    assert {(c["task"], c["agent"], c["n"]) for c in summary["cells"]} == {
        ("CartPole-v1", "sarsa-kwta", 1),
        ("CartPole-v1", "dqn", 1),
    }
    assert summary["aggregates"] == []  # no agent has all three Gymnasium tasks
    assert (out / "figures" / "curves_gymnasium.png").is_file()


def test_the_queue_interleaves_seeds_across_agents_and_tasks():
    jobs = learning.queue()
    untuned = [a for a in learning.AGENTS if a != "sarsa-kwta-tuned"]
    first = jobs[: 3 * len(untuned)]  # seed 0 of every untuned agent on the three Gymnasium tasks
    assert {j[3] for j in first} == {0} and {j[1] for j in first} == set(learning.GYM_TASKS)
    assert jobs.index(("tune", "CartPole-v1", "sarsa-kwta-tuned", None)) < jobs.index(
        ("run", "CartPole-v1", "sarsa-kwta", 3)
    )
    assert jobs.index(("run", "Acrobot-v1", "sarsa-linear", 2)) < jobs.index(
        ("tune", "CartPole-v1", "sarsa-kwta-tuned", None)
    )
    assert jobs.index(("run", "CartPole-v1", "sarsa-kwta", 3)) < jobs.index(
        ("run", "sb3_kwta/PuddleWorld-v0", "sarsa-kwta", 0)
    )
    runs = [j for j in jobs if j[0] == "run"]
    assert len(runs) == len(set(runs))
    assert sum(1 for j in runs if j[1] == "Acrobot-v1" and j[2] == "sarsa-kwta") == 10


def test_stratified_bootstrap_resamples_within_tasks():
    a, b = np.zeros(5), np.ones(5)
    point, lo, hi = learning.stratified_bootstrap_ci([a, b], np.mean, n_boot=200)
    assert point == lo == hi == 0.5  # each task keeps its 5 runs, so the mean cannot move
    assert learning.iqm(np.array([0, 1, 2, 3, 100, 4, 5, 6])) == pytest.approx(3.5)
    assert learning.optimality_gap(np.array([0.5, 1.5])) == pytest.approx(0.25)


def test_a_direction_is_stated_only_where_the_bootstrap_ci_and_welchs_test_agree():
    assert learning.direction(1.0, 5.0, 0.01)[0] == "higher than"
    assert learning.direction(-5.0, -1.0, 0.001)[0] == "lower than"
    assert learning.direction(-1.0, 5.0, 0.01)[0] == "not distinguishable from"
    word, note = learning.direction(0.1, 58.0, 0.36)  # 3 seeds: a narrow bootstrap CI, a large p
    assert word == "not clearly different from" and "p = 0.36" in note


def test_the_benchmark_wraps_gymnasium_tasks_itself_and_keeps_the_entrys_settings():
    """The entry's env_wrapper (GoalInfo, for the zoo) is applied by the benchmark under the Monitor,
    so the recorded settings of every seed stay those of the first seeds."""
    config = learning.agent_config("Acrobot-v1", "sarsa-kwta")
    assert "env_wrapper" not in config["hyperparams"]
    env = learning._make_env("CartPole-v1", 1, 0, {"max_episode_steps": 3})
    env.reset()
    infos = [env.step(np.array([i % 2]))[3][0] for i in range(3)]
    assert infos[-1]["is_success"] is True and "episode" in infos[-1]


def test_the_tuned_agent_takes_the_studys_best_trial_and_no_epsilon_callback(tmp_path):
    with pytest.raises(FileNotFoundError):
        learning.agent_config("CartPole-v1", "sarsa-kwta-tuned", tmp_path)
    best = {
        "learning_rate": 0.01,
        "gamma": 0.98,
        "exploration_initial_eps": 0.2,
        "exploration_final_eps": 0.001,
        "exploration_fraction": 0.5,
        "policy_kwargs": "dict(low=[-2.4, -3.0, -0.2095, -3.5], high=[2.4, 3.0, 0.2095, 3.5], "
        "net='kwta', n_hidden=64, k_ratio=0.1, q=0.3, n_bins=10)",
    }
    learning._write_json(learning.tuned_file("CartPole-v1", tmp_path), {"n_trials": 20, "hyperparams": best})
    config = learning.agent_config("CartPole-v1", "sarsa-kwta-tuned", tmp_path)
    assert config["hyperparams"] == {"policy": "KWTAPolicy", "n_envs": 1, **best}
    untuned = learning.agent_config("MountainCar-v0", "sarsa-regular")
    assert "net='regular'" in untuned["hyperparams"]["policy_kwargs"]
    assert [next(iter(c)) for c in untuned["hyperparams"]["callback"]] == ["sb3_kwta.callbacks.MountainCarEpsilon"]


def test_sarsa_on_a_paper_task_keeps_the_compiled_engine_and_evaluates_at_the_same_steps():
    config = learning.agent_config("sb3_kwta/PuddleWorld-v0", "sarsa-kwta")
    config["hyperparams"]["policy_kwargs"] = "dict(net='kwta', n_hidden=20, n_bins=6)"
    records = {}
    for engine in ("compiled", "python"):
        config["hyperparams"]["engine"] = engine
        records[engine] = learning.train_and_evaluate(config, seed=0, budget=600, n_evaluations=3, n_eval_episodes=3)
    compiled, python = records["compiled"], records["python"]
    assert compiled["engine"] == "compiled" and python["engine"] == "python"
    assert compiled["eval_protocol"]["eval_envs"] == 3  # the paper's tasks: one eval episode per env
    assert (
        [e["timesteps"] for e in compiled["evaluations"]]
        == [e["timesteps"] for e in python["evaluations"]]
        == [200, 400, 600]
    )
    # the same seed, the same learning: the evaluations see the same policies
    assert [e["returns"] for e in compiled["evaluations"]] == [e["returns"] for e in python["evaluations"]]
