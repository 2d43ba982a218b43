"""The control-task study's pieces: the authors' mountain-car range, their adaptive rates,
the fixed-start greedy test, and a staged run that pauses and resumes exactly."""

import json
import math
import pickle
import zipfile

import numpy as np
import pandas as pd
import pytest

from sb3_kwta import SARSA
from sb3_kwta.callbacks import MountainCarEpsilon, set_learning_rate
from sb3_kwta.envs import MountainCarEnv
from sb3_kwta.envs.mountain_car import mountain_car_step
from sb3_kwta.envs.vec_env import make_vec_env
from sb3_kwta.paper.callbacks import AuthorsAdaptiveRates, GreedyStartsTestCallback, mountain_car_test_starts
from sb3_kwta.paper.experiment import train_run
from sb3_kwta.paper.run_config import resolve_config

MC = "sb3_kwta/MountainCar-v0"
SMALL = "dict(n_hidden=40, n_bins=8)"


def test_the_authors_range_moves_the_wall_and_the_observation_space():
    env = MountainCarEnv(min_position=-1.5, max_position=0.6)
    assert env.observation_space.low[0] == np.float32(-1.5) and env.observation_space.high[0] == np.float32(0.6)
    env.reset(seed=0, options={"state": (-1.45, -0.07)})
    obs, *_ = env.step(0)
    assert tuple(env.state) == (-1.5, 0.0)  # inelastic wall at -1.5
    x, v, _ = mountain_car_step(-1.15, -0.07, 0, 0.001)  # the paper's wall at -1.2 by default
    assert (x, v) == (-1.2, 0.0)


def test_the_default_range_is_the_papers():
    env = MountainCarEnv()
    assert (env.min_position, env.max_position) == (-1.2, 0.5)
    np.testing.assert_array_equal(env.observation_space.low, np.float32([-1.2, -0.07]))


def test_grid_starts_are_points_of_the_input_grid_short_of_the_goal():
    env = MountainCarEnv(min_position=-1.5, max_position=0.6, start="grid", n_bins=60)
    xs, vs = np.linspace(-1.5, 0.6, 61), np.linspace(-0.07, 0.07, 61)
    for seed in range(200):
        obs, _ = env.reset(seed=seed)
        x, v = env.state
        assert x < 0.5 and np.min(np.abs(xs - x)) == 0.0 and np.min(np.abs(vs - v)) == 0.0


def test_authors_rates_follow_the_codes_rule():
    rates = AuthorsAdaptiveRates(warmup=2)

    class Model:  # what the callback touches
        exploration_rate = 0.0

    rates.model = Model()
    outcomes = [True, True, True, False, True]  # the first two are in the warm-up: failures
    for n, reached in enumerate(outcomes, start=1):
        rates.n_episodes = n
        rates._on_episode_end(0, 0.0, reached, 10)
    eps, alpha = 0.1, 1e-3
    for n, reached in enumerate(outcomes, start=1):
        ok = reached and n > 2
        eps = min(max(eps * (0.999 if ok else 1.01), 1e-4), 0.1)
        alpha = min(max(alpha * (0.99 if ok else 1.1), 2e-4), 1e-3)
    assert rates.epsilon == pytest.approx(eps) and rates.alpha == pytest.approx(alpha)
    assert rates.model.lr_schedule(1.0) == pytest.approx(alpha)
    assert rates.model.exploration_rate == pytest.approx(eps)


def test_acrobot_preset_has_the_acrobot_codes_bounds():
    rates = AuthorsAdaptiveRates.acrobot()
    assert rates.epsilon_bounds == (1e-4, 0.05) and rates.alpha_bounds == (1e-5, 1e-4)
    assert (rates.epsilon, rates.alpha) == (0.05, 1e-4)


def test_the_compiled_engine_runs_with_an_adaptive_learning_rate():
    env = make_vec_env(MC, n_envs=1, seed=0, env_kwargs=dict(max_steps=100))
    model = SARSA("KWTAPolicy", env, learning_rate=1e-3, seed=0, policy_kwargs=dict(net="kwta", n_hidden=40, n_bins=8))
    rates = AuthorsAdaptiveRates(warmup=0)
    model.learn(2000, callback=[rates])
    assert model.engine_used == "compiled"
    assert rates.n_episodes > 0 and model.lr_schedule(1.0) == pytest.approx(rates.alpha)
    set_learning_rate(model, 5e-4)
    assert model.lr_schedule(0.3) == 5e-4


def test_mountain_car_test_starts_are_fixed_and_start_at_the_valley():
    starts = mountain_car_test_starts()
    assert starts.shape == (51, 2) and tuple(starts[0]) == (-0.5, 0.0)
    np.testing.assert_array_equal(starts, mountain_car_test_starts())
    assert (starts[1:, 0] >= -1.2).all() and (starts[1:, 0] < 0.5).all() and (np.abs(starts[:, 1]) <= 0.07).all()


def _greedy_steps_by_predict(model, starts, max_steps):
    steps = []
    for start in starts:
        env = MountainCarEnv(max_steps=max_steps)
        obs, _ = env.reset(seed=0, options={"state": tuple(start)})
        for t in range(1, max_steps + 1):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(int(action))
            if terminated or truncated:
                break
        steps.append(t)
    return steps


def test_greedy_starts_test_plays_what_predict_plays():
    env = make_vec_env(MC, n_envs=1, seed=0, env_kwargs=dict(max_steps=150))
    model = SARSA(
        "KWTAPolicy", env, learning_rate=1e-3, seed=0, policy_kwargs=dict(net="regular", n_hidden=40, n_bins=8)
    )
    model.learn(3000)
    starts = mountain_car_test_starts(10)
    test = GreedyStartsTestCallback(
        lambda n: make_vec_env(MC, n_envs=n, seed=1, env_kwargs=dict(max_steps=150)), starts, grid_size=5
    )
    test.model = model
    row = test.run_test_phase()
    assert test.run_test_phase()["train_cpu_s"] == row["train_cpu_s"] == 0.0  # no training between or before
    assert test.start_steps[-1] == _greedy_steps_by_predict(model, starts, 150)
    assert row["test_steps"] == pytest.approx(np.mean(test.start_steps[-1]))
    assert 0.0 <= row["frac_forward"] <= 1.0 and math.isnan(row["policy_change"])


def test_the_test_does_not_change_training():
    def run(with_test):
        env = make_vec_env(MC, n_envs=1, seed=0, env_kwargs=dict(max_steps=100))
        model = SARSA(
            "KWTAPolicy", env, learning_rate=1e-3, seed=0, policy_kwargs=dict(net="kwta", n_hidden=40, n_bins=8)
        )
        cbs = [MountainCarEpsilon()]
        if with_test:
            cbs.append(
                GreedyStartsTestCallback(
                    lambda n: make_vec_env(MC, n_envs=n, seed=1, env_kwargs=dict(max_steps=100)),
                    mountain_car_test_starts(5),
                    eval_every_episodes=3,
                    grid_size=4,
                )
            )
        model.learn(3000, callback=cbs)
        return model.policy.head.weight.detach().numpy().copy(), cbs

    plain, _ = run(False)
    tested, cbs = run(True)
    np.testing.assert_array_equal(plain, tested)
    assert len(cbs[1].results) > 0


def small_tested_config(probe: dict | None = None) -> dict:
    """A 12-episode mountain-car kWTA run with fixed-start tests every 4 episodes (and a probe)."""
    c = resolve_config(
        "sarsa",
        "mountain_car",
        "kwta",
        seed=3,
        n_episodes=12,
        eval_every=4,
        hyperparams={"policy_kwargs": SMALL, "env_kwargs": "dict(max_steps=150)"},
    )
    c["test"] = {"starts": mountain_car_test_starts(4).tolist(), "grid_size": 4}
    if probe is not None:
        c["test"]["interference"] = probe
    return c


def test_a_paused_and_resumed_run_ends_where_the_uninterrupted_run_ends(tmp_path):
    config = small_tested_config

    whole = train_run(config(), tmp_path / "whole", checkpoint_every=500, resume=True)
    first = train_run(config(), tmp_path / "staged", checkpoint_every=500, resume=True, stop_at_episodes=5)
    assert first["status"] == "partial" and first["episodes"] == 5
    assert (tmp_path / "staged" / "checkpoint.zip").exists()
    second = train_run(config(), tmp_path / "staged", checkpoint_every=500, resume=True)
    assert whole["status"] == second["status"] == "ok"
    assert whole["env_steps"] == second["env_steps"] and second["episodes"] == 12
    for name in ("episodes.csv", "test.csv", "test_starts.csv"):
        a, b = pd.read_csv(tmp_path / "whole" / name), pd.read_csv(tmp_path / "staged" / name)
        # CPU time is measured, not replayed: the one column a resumed run cannot repeat
        pd.testing.assert_frame_equal(
            a.drop(columns="train_cpu_s", errors="ignore"), b.drop(columns="train_cpu_s", errors="ignore")
        )
    staged = pd.read_csv(tmp_path / "staged" / "test.csv")
    cpu = staged["train_cpu_s"]
    assert cpu.is_monotonic_increasing and cpu.iloc[-1] > 0
    # summed over both sessions: the first test after the resume continues from the paused run's
    paused_at = staged["episodes"] > 5
    assert cpu[paused_at].iloc[0] >= cpu[~paused_at].iloc[-1]
    assert not (tmp_path / "staged" / "checkpoint.zip").exists()  # a finished run keeps its model only
    from sb3_kwta.paper.experiment import load_model

    np.testing.assert_array_equal(
        load_model(tmp_path / "whole").policy.head.weight.detach().numpy(),
        load_model(tmp_path / "staged").policy.head.weight.detach().numpy(),
    )


def test_a_paused_run_resumed_without_checkpoints_is_refused_and_left_as_it_was(tmp_path):
    from sb3_kwta.errors import ConfigError
    from sb3_kwta.paper.run_config import RunConfig

    train_run(small_tested_config(), tmp_path / "run", checkpoint_every=500, resume=True, stop_at_episodes=5)
    checkpoint = (tmp_path / "run" / "checkpoint.zip").read_bytes()
    # resuming with no checkpoint_every would train from scratch over the paused run's files
    with pytest.raises(ConfigError, match="needs checkpoint_every >= 1"):
        train_run(RunConfig.of(small_tested_config()), tmp_path / "run", checkpoint_every=None, resume=True)
    assert (tmp_path / "run" / "checkpoint.zip").read_bytes() == checkpoint
    with pytest.raises(ConfigError, match="unknown key.*'n_episode'.*allowed: algo"):
        RunConfig.of({**small_tested_config(), "n_episode": 3})


def test_both_engines_step_the_authors_range_alike():
    """The compiled engine reads the range from the VecEnv's params (the one definition of the
    dynamics), so it gives the Python loop's run on [-1.5, 0.6] with grid starts too."""

    def run(engine):
        env = make_vec_env(
            MC, n_envs=2, seed=4, env_kwargs=dict(max_steps=200, min_position=-1.5, max_position=0.6, start="grid")
        )
        model = SARSA(
            "KWTAPolicy",
            env,
            learning_rate=1e-3,
            seed=4,
            engine=engine,
            carry_forward=True,
            policy_kwargs=dict(net="kwta", n_hidden=30, n_bins=8, bias=False),
        )
        model.learn(3000, callback=[AuthorsAdaptiveRates(warmup=1)])
        assert model.engine_used == engine
        return model.policy.head.weight.detach().numpy().copy(), env.state.copy()

    (w_python, s_python), (w_compiled, s_compiled) = run("python"), run("compiled")
    np.testing.assert_array_equal(w_python, w_compiled)
    np.testing.assert_array_equal(s_python, s_compiled)
    assert (s_compiled[:, 0] >= -1.5).all()


def test_dqn_runs_are_tested_every_n_steps(tmp_path):
    c = resolve_config(
        "dqn",
        "mountain_car",
        "mlp",
        seed=0,
        n_timesteps=1200,
        eval_every=100,
        hyperparams={
            "env_kwargs": "dict(max_steps=200)",
            "learning_starts": 100,
            "policy_kwargs": "dict(net_arch=[16])",
        },
    )
    c["test"] = {"starts": mountain_car_test_starts(3).tolist(), "grid_size": 4, "every_steps": 500}
    summary = train_run(c, tmp_path / "dqn")
    assert summary["status"] == "ok"
    test = pd.read_csv(tmp_path / "dqn" / "test.csv")
    assert test["timesteps"].tolist() == [500, 1000]
    assert {"test_steps", "value_rmse", "policy_change"} <= set(test.columns)


def test_the_authors_range_is_scored_against_its_own_optimum():
    from sb3_kwta.paper.experiment import fixed_starts_test
    from sb3_kwta.paper.mountain_car_optimum import mountain_car_optimum

    c = resolve_config(
        "sarsa",
        "mountain_car",
        "linear",
        seed=0,
        n_episodes=2,
        hyperparams={"env_kwargs": "dict(min_position=-1.5, max_position=0.6)"},
    )
    c["test"] = {"starts": mountain_car_test_starts(3).tolist(), "grid_size": 4}
    optimum = fixed_starts_test(c).optimum
    states = np.array([[-1.4, 0.0], [-0.5, 0.01], [0.55, 0.0]])
    expected = mountain_car_optimum(min_position=-1.5, max_position=0.6).value(states[:, 0], states[:, 1])
    np.testing.assert_allclose(optimum(states), expected)
    assert optimum(states)[2] == 0.0  # past the goal on the authors' wider range


def test_the_figures_bands_stay_in_the_values_range_and_cover_only_what_every_seed_reached():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_kwta.paper.control_figures import plot_band
    from sb3_kwta.paper.stats import bootstrap_mean_ci

    rates = np.array([0.0, 1.0, 1.0, 1.0, 0.0])
    low, high = bootstrap_mean_ci(rates)
    assert 0.0 <= low < rates.mean() < high <= 1.0  # a t-interval here would be [-0.08, 1.28]
    assert bootstrap_mean_ci(np.array([0.3])) == (0.3, 0.3)
    # seed 1 is tested only up to 300 episodes / 3000 steps: nothing is drawn past them
    df = pd.DataFrame(
        {
            "seed": [0, 0, 0, 0, 1, 1, 1],
            "episodes": [100, 200, 300, 400, 100, 200, 300],
            "timesteps": [1000, 2000, 3000, 4000, 1000, 2000, 3000],
            "test_success_rate": [0.0, 0.5, 1.0, 1.0, 0.2, 0.4, 0.6],
        }
    )
    fig, axes = plt.subplots(1, 2)
    plot_band(axes[0], df, "episodes", "test_success_rate", "a")
    plot_band(axes[1], df, "timesteps", "test_success_rate", "a")
    episodes, mean = axes[0].lines[0].get_data()
    assert list(episodes) == [100, 200, 300] and mean == pytest.approx([0.1, 0.45, 0.8])
    steps, _ = axes[1].lines[0].get_data()
    assert steps.min() >= 1000 and steps.max() <= 3000 + 1e-9
    plt.close(fig)


def test_dqn_runs_of_the_control_study_train_the_zoos_step_budget_not_an_episode_cap():
    from sb3_kwta.paper.budgets import CONTROL_BUDGET, plan

    expected = {
        ("mountain_car", "dqn-mlp"): 120_000,
        ("acrobot", "dqn-mlp"): 100_000,
        ("mountain_car", "dqn-kwta"): 120_000,
        ("mountain_car", "dqn-mlp-5e5"): 500_000,
    }
    seen = {}
    for spec in plan(CONTROL_BUDGET):
        if (spec.task, spec.agent) in expected and spec.seed == 0:
            config = resolve_config(
                spec.algo,
                spec.task,
                spec.net,
                seed=0,
                hyperparams=dict(spec.hyperparams),
                n_episodes=spec.n_episodes,
                n_timesteps=spec.n_timesteps,
            )
            seen[(spec.task, spec.agent)] = config["hyperparams"]["n_timesteps"]
            assert spec.checkpoint_every == 10_000  # resumable too: a session's end loses at most 10,000 steps
    assert seen == expected


def test_training_curves_are_binned_per_seed_and_keep_only_complete_bins(tmp_path):
    from sb3_kwta.paper.control_figures import episode_curves

    for seed, n in ((0, 250), (1, 120)):
        folder = tmp_path / "runs" / "mountain_car" / "sarsa-kwta" / f"seed{seed}"
        folder.mkdir(parents=True)
        pd.DataFrame(
            {
                "episode": np.arange(1, n + 1),
                "td_error": np.arange(n, dtype=float),
                "steps": np.full(n, 10 * (seed + 1)),
            }
        ).to_csv(folder / "episodes.csv", index=False)
    curves = episode_curves(tmp_path, "mountain_car", "sarsa-kwta", bin_size=100)
    assert curves.query("seed == 0")["episodes"].tolist() == [100, 200]  # episodes 201-250: no full bin
    assert curves.query("seed == 0")["td_error"].tolist() == [49.5, 149.5]
    assert curves.query("seed == 1")["steps"].tolist() == [20.0]


def test_the_paper_figure_of_a_study_folder_is_drawn_from_every_seed(tmp_path):
    from sb3_kwta.paper.control_figures import paper_figures

    for agent, net in (("sarsa-linear", "linear"), ("sarsa-kwta", "kwta")):
        for seed in (0, 1):
            c = resolve_config(
                "sarsa",
                "mountain_car",
                net,
                seed=seed,
                n_episodes=4,
                eval_every=2,
                hyperparams={"policy_kwargs": SMALL, "env_kwargs": "dict(max_steps=100)"},
            )
            c["test"] = {"starts": mountain_car_test_starts(3).tolist(), "grid_size": 4}
            train_run(c, tmp_path / "runs" / "mountain_car" / agent / f"seed{seed}")
    c = resolve_config(
        "sarsa",
        "acrobot",
        "linear",
        seed=0,
        n_episodes=2,
        eval_every=1,
        hyperparams={"policy_kwargs": "dict(n_bins=6)", "env_kwargs": "dict(max_steps=50)"},
    )
    c["test"] = {"starts": [[0.0, 0.0, 0.0, 0.0]]}
    train_run(c, tmp_path / "runs" / "acrobot" / "sarsa-linear" / "seed0")
    paths = paper_figures(tmp_path, resolution=11)
    assert [p.name for p in paths] == ["mountain_car_paper_figure.png", "acrobot_paper_figure.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_the_cost_table_sums_each_runs_last_measured_cpu_and_flags_wall_time_estimates(tmp_path):
    import json

    from sb3_kwta.paper.control import cost_table

    def run(agent, seed, cpu, steps=(100, 200)):
        folder = tmp_path / "runs" / "acrobot" / agent / f"seed{seed}"
        folder.mkdir(parents=True)
        df = pd.DataFrame({"episodes": [1, 2], "timesteps": list(steps), "test_steps": [50.0, 40.0]})
        if cpu is not None:
            df["train_cpu_s"] = cpu
        df.to_csv(folder / "test.csv", index=False)
        (folder / "summary.json").write_text(json.dumps({"status": "ok", "env_steps": steps[-1], "wall_time_s": 36.0}))

    run("dqn-mlp", 0, [1800.0, 3600.0])
    run("dqn-mlp", 1, [900.0, 1800.0])
    run("sarsa-kwta", 0, None, steps=(100, 400))  # no CPU measured: its wall time counts
    cost = cost_table(tmp_path).set_index("agent")
    assert cost.loc["dqn-mlp", "runs"] == 2
    assert cost.loc["dqn-mlp", "training CPU s per run"] == "1800-3600"
    assert cost.loc["dqn-mlp", "training CPU h, all runs"] == 1.5
    assert cost.loc["dqn-mlp", "CPU measured"] == "yes"
    assert cost.loc["sarsa-kwta", "training CPU h, all runs"] == 0.01  # 36 s of wall time
    assert cost.loc["sarsa-kwta", "CPU measured"] == "no (wall time)"
    assert cost.loc["all", "runs"] == 3 and cost.loc["all", "training CPU h, all runs"] == 1.51
    assert cost.loc["all", "CPU measured"] == "partly"


def test_kwta_against_an_agent_whose_seeds_all_score_the_same_is_tested_without_a_warning():
    import warnings

    from scipy import stats

    from sb3_kwta.paper.control import kwta_vs_p_text

    kwta, dqn = np.array([0.4, 0.6, 0.8, 0.6, 1.0]), np.ones(5)  # every DQN seed succeeds
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        text = kwta_vs_p_text(kwta, dqn)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        welch = stats.ttest_ind(kwta, dqn, equal_var=False).pvalue
    assert text == f"{welch:.2g} / {stats.mannwhitneyu(kwta, dqn).pvalue:.2g}"
    assert kwta_vs_p_text(np.ones(3), np.ones(3)) == "n/a"  # neither varies: no test is defined


def test_a_figure_title_says_partial_only_while_some_of_its_runs_are_unfinished():
    from sb3_kwta.paper.control import partial_runs_warning

    # two tests per run; a run's status is that of its summary.json (None while it trains)
    tests = pd.DataFrame(
        {
            "agent": ["sarsa-kwta"] * 4 + ["dqn-mlp"] * 2,
            "seed": [0, 0, 1, 1, 0, 0],
            "status": ["ok", "ok", "diverged", "diverged", None, None],
        }
    )
    assert partial_runs_warning(tests) == " -- PARTIAL: 1 of 3 runs unfinished"
    assert partial_runs_warning(tests[tests["agent"] == "sarsa-kwta"]) == ""
    assert partial_runs_warning(pd.DataFrame()) == ""


def test_dqn_seeds_tested_at_different_episode_counts_are_interpolated_onto_one_axis():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_kwta.paper.control_figures import plot_band

    # DQN tests every N steps: its seeds have done different numbers of episodes at each test
    df = pd.DataFrame(
        {
            "seed": [0, 0, 0, 1, 1, 1],
            "episodes": [10, 50, 90, 20, 60, 120],
            "test_steps": [3000.0, 1000.0, 200.0, 3000.0, 800.0, 150.0],
        }
    )
    fig, ax = plt.subplots()
    plot_band(ax, df, "episodes", "test_steps", "dqn")
    episodes, mean = ax.lines[0].get_data()
    assert episodes.min() >= 20 and episodes.max() <= 90  # where both seeds have data
    expected = (
        np.interp(episodes, [10, 50, 90], [3000, 1000, 200]) + np.interp(episodes, [20, 60, 120], [3000, 800, 150])
    ) / 2
    np.testing.assert_allclose(mean, expected)
    plt.close(fig)


def test_metrics_at_a_budget_average_each_seeds_last_tests_and_leave_out_seeds_not_there_yet(tmp_path):
    import json

    from sb3_kwta.paper.control import metrics_at

    def write(agent, seed, episodes, rmse):
        folder = tmp_path / "runs" / "mountain_car" / agent / f"seed{seed}"
        folder.mkdir(parents=True)
        pd.DataFrame(
            {
                "episodes": episodes,
                "timesteps": np.array(episodes) * 100,
                "test_steps": 100.0 + np.array(rmse),
                "test_success_rate": 0.5 + 0.01 * np.array(rmse),
                "value_rmse": rmse,
            }
        ).to_csv(folder / "test.csv", index=False)
        (folder / "summary.json").write_text(json.dumps({"status": "partial", "env_steps": 1, "wall_time_s": 1.0}))

    write("sarsa-kwta", 0, [400, 500, 600, 1000], [9.0, 1.0, 3.0, 5.0])  # tests in (500, 1000]: 3.0, 5.0
    write("sarsa-kwta", 1, [500, 1000], [2.0, 6.0])
    write("sarsa-kwta", 2, [500], [1.0])  # has not reached 1000 episodes: left out
    write("sarsa-regular", 0, [1000], [10.0])
    write("sarsa-regular", 1, [1000], [12.0])
    table = metrics_at(tmp_path, "mountain_car", 1000).set_index("agent")
    assert table.loc["sarsa-kwta", "seeds"] == 2 and table.loc["sarsa-regular", "seeds"] == 2
    assert table.loc["sarsa-kwta", "value_rmse"].startswith("5 [")  # mean of 4.0 and 6.0
    assert table.loc["sarsa-regular", "value_rmse"].startswith("11 [")
    assert "value_rmse: kWTA vs this, Welch p / MW p" in table.columns


def test_a_seed_learns_acrobot_when_most_of_its_last_five_tests_succeed(tmp_path):
    from scipy import stats

    from sb3_kwta.paper.control import finished_sarsa_tests, learning_by_rule, seeds_that_learn
    from sb3_kwta.paper.control_figures import learners_figure

    def write(agent, seed, successes, status="ok", training=0.5):
        folder = tmp_path / "runs" / "acrobot" / agent / f"seed{seed}"
        folder.mkdir(parents=True)
        reached = np.r_[np.zeros(300), np.arange(100) < 100 * training]  # the last 100: `training` at the goal
        pd.DataFrame({"episode": np.arange(400), "success": reached}).to_csv(folder / "episodes.csv", index=False)
        episodes = 100 * np.arange(1, len(successes) + 1)
        pd.DataFrame(
            {
                "episodes": episodes,
                "timesteps": episodes * 1000,
                "test_steps": 500.0,
                "test_success_rate": np.array(successes, dtype=float),
            }
        ).to_csv(folder / "test.csv", index=False)
        (folder / "summary.json").write_text(json.dumps({"status": status, "env_steps": 1, "wall_time_s": 1.0}))

    for seed in range(4):
        write("sarsa-kwta", seed, [0, 0, 1, 1, 1, 0, 1])  # 3 of its last 5 succeed: learns
    write("sarsa-kwta", 4, [1, 1, 1, 0, 0, 0, 0])  # succeeded early, then forgot: does not
    for seed in range(5):
        write("sarsa-regular", seed, [0, 0, 0, 1, 0, 1, 0], training=0.95 if seed < 2 else 0.3)  # 2 of 5: does not
    write("sarsa-regular", 5, [1, 1, 1, 1, 1], status="partial")  # unfinished: left out
    write("sarsa-linear", 0, [0, 1, 1, 1, 1])
    write("sarsa-linear", 1, [0, 0, 0], status="diverged")  # finished, and a failure
    write("dqn-mlp", 0, [1, 1, 1, 1, 1])  # tested every 1e4 steps: not comparable, left out
    table = seeds_that_learn(tmp_path, early=(300, 400)).set_index("agent")
    assert table.loc["sarsa-kwta", "learn"] == 4 and table.loc["sarsa-kwta", "seeds"] == 5
    assert table.loc["sarsa-regular", "learn"] == 0 and table.loc["sarsa-regular", "seeds"] == 5
    assert table.loc["sarsa-linear", "learn"] == 1 and table.loc["sarsa-linear", "seeds"] == 2
    assert "dqn-mlp" not in table.index
    # in training, two Regular seeds reach the goal in >= 90 % of their last 100 episodes
    assert table.loc["sarsa-regular", "learn in training (>= 90%)"] == 2
    assert (
        table.loc["sarsa-regular", "training: last 100 episodes at the goal (per seed)"] == "0.95 0.95 0.30 0.30 0.30"
    )
    assert table.loc["sarsa-regular", "training: episodes 301-400 at the goal (per seed)"] == "0.95 0.95 0.30 0.30 0.30"
    earlier = seeds_that_learn(tmp_path, early=(100, 300)).set_index("agent")
    assert (
        earlier.loc["sarsa-regular", "training: episodes 101-300 at the goal (per seed)"] == "0.00 0.00 0.00 0.00 0.00"
    )
    assert table.loc["sarsa-kwta", "first successful test (median episode, over seeds with one)"] == 300
    assert table.loc["sarsa-regular", "kWTA vs this, Fisher p"] == pytest.approx(0.0476, abs=1e-4)  # 4/5 vs 0/5
    # kWTA's training shares (0.5 in every seed) against Regular's (0.95 0.95 0.3 0.3 0.3)
    assert table.loc["sarsa-regular", "kWTA vs this, last 100 training episodes, Mann-Whitney p"] == pytest.approx(
        stats.mannwhitneyu([0.5] * 5, [0.95, 0.95, 0.3, 0.3, 0.3]).pvalue
    )
    # the same rule after every test: the seed that forgot learns from its 3rd test to its 5th
    over_training = learning_by_rule(finished_sarsa_tests(tmp_path, "acrobot"))
    forgot = over_training[(over_training["agent"] == "sarsa-kwta") & (over_training["seed"] == 4)]
    assert forgot["learns"].tolist() == [False, False, True, True, True, False, False]
    assert "sarsa-regular" in set(over_training["agent"]) and 5 not in set(
        over_training.loc[over_training["agent"] == "sarsa-regular", "seed"]
    )  # unfinished: left out
    assert learners_figure(tmp_path).exists()


def test_dqn_with_the_kwta_network_is_compared_with_dqn_mlp_at_the_end_of_its_budget(tmp_path):
    from scipy import stats

    from sb3_kwta.paper.control import dqn_metrics

    def write(agent, seed, rmse, status="ok"):
        folder = tmp_path / "runs" / "mountain_car" / agent / f"seed{seed}"
        folder.mkdir(parents=True)
        steps = 10_000 * np.arange(1, 13)
        values = np.r_[np.full(7, 50.0), np.full(5, rmse)]  # only the last 5 tests count
        pd.DataFrame(
            {
                "episodes": steps // 100,
                "timesteps": steps,
                "test_steps": 100.0,
                "test_success_rate": 1.0,
                "value_rmse": values,
                "max_q": values - 10,
            }
        ).to_csv(folder / "test.csv", index=False)
        (folder / "summary.json").write_text(json.dumps({"status": status, "env_steps": 120_000, "wall_time_s": 1.0}))

    for seed, rmse in enumerate([4.0, 4.2, 3.9]):
        write("dqn-mlp", seed, rmse)
    for seed, rmse in enumerate([3.5, 3.6, 3.4]):
        write("dqn-kwta", seed, rmse)
    write("dqn-kwta", 3, 0.1, status="partial")  # still running: left out
    write("sarsa-kwta", 0, 14.0)  # SARSA: not in this table
    table = dqn_metrics(tmp_path, "mountain_car").set_index("agent")
    assert list(table.index) == ["dqn-mlp", "dqn-kwta"]
    assert table.loc["dqn-kwta", "seeds"] == 3 and table.loc["dqn-kwta", "value_rmse"].startswith("3.5 ")
    assert table.loc["dqn-mlp", "max_q"].startswith("-5.97 ")  # the largest value on the grid, averaged alike
    expected = (
        f"{stats.ttest_ind([3.5, 3.6, 3.4], [4.0, 4.2, 3.9], equal_var=False).pvalue:.2g} / "
        f"{stats.mannwhitneyu([3.5, 3.6, 3.4], [4.0, 4.2, 3.9]).pvalue:.2g}"
    )
    assert table.loc["dqn-mlp", "value_rmse: kWTA vs this, Welch p / MW p"] == expected


def test_the_control_studys_report_reads_its_own_test_logs(tmp_path, capsys):
    from sb3_kwta.paper.cli import main

    c = resolve_config(
        "sarsa",
        "mountain_car",
        "kwta",
        seed=0,
        n_episodes=4,
        eval_every=2,
        hyperparams={"policy_kwargs": SMALL, "env_kwargs": "dict(max_steps=100)"},
    )
    c["test"] = {"starts": mountain_car_test_starts(3).tolist(), "grid_size": 4}
    train_run(c, tmp_path / "runs" / "mountain_car" / "sarsa-kwta" / "seed0")
    c = resolve_config(
        "dqn",
        "mountain_car",
        "mlp",
        seed=0,
        n_timesteps=600,
        eval_every=100,
        hyperparams={
            "env_kwargs": "dict(max_steps=200)",
            "learning_starts": 100,
            "policy_kwargs": "dict(net_arch=[16])",
        },
    )
    c["test"] = {"starts": mountain_car_test_starts(3).tolist(), "grid_size": 4, "every_steps": 300}
    train_run(c, tmp_path / "runs" / "mountain_car" / "dqn-mlp" / "seed0")
    main(["reproduce", "--budget", "control", "--out", str(tmp_path), "--report-only"])
    progress = pd.read_csv(tmp_path / "progress.csv")
    assert set(progress["agent"]) == {"sarsa-kwta", "dqn-mlp"}
    assert (tmp_path / "figures" / "mountain_car_progress.png").exists()
    assert "| mountain_car | dqn-mlp |" in capsys.readouterr().out
    assert list(pd.read_csv(tmp_path / "dqn_mountain_car.csv")["agent"]) == ["dqn-mlp"]


def test_a_dqn_run_killed_after_a_checkpoint_resumes_exactly(tmp_path, monkeypatch):
    """DQN runs of the study are checkpointed with their replay buffer between rollouts; a run
    that dies resumes from the last checkpoint and ends as the uninterrupted run ends."""
    from sb3_kwta.checkpoint import ResumableCheckpointCallback
    from sb3_kwta.paper.experiment import load_model

    def config():
        c = resolve_config(
            "dqn",
            "mountain_car",
            "mlp",
            seed=4,
            n_timesteps=1500,
            eval_every=100,
            hyperparams={
                "env_kwargs": "dict(max_steps=200)",
                "learning_starts": 100,
                "buffer_size": 800,
                "batch_size": 16,
                "train_freq": 8,
                "gradient_steps": 2,
                "target_update_interval": 50,
                "policy_kwargs": "dict(net_arch=[16])",
            },
        )
        c["test"] = {"starts": mountain_car_test_starts(3).tolist(), "grid_size": 4, "every_steps": 250}
        return c

    whole = train_run(config(), tmp_path / "whole", checkpoint_every=300, resume=True)

    class Killed(Exception):
        pass

    save = ResumableCheckpointCallback.save

    def save_then_die(self, pending_episodes=0):
        path = save(self, pending_episodes)
        if self.n_saves == 2:  # the process dies right after its second checkpoint
            raise Killed
        return path

    with monkeypatch.context() as patch:
        patch.setattr(ResumableCheckpointCallback, "save", save_then_die)
        with pytest.raises(Killed):
            train_run(config(), tmp_path / "run", checkpoint_every=300, resume=True)
    with zipfile.ZipFile(tmp_path / "run" / "checkpoint.zip") as archive:
        saved_at = json.loads(archive.read("data"))["num_timesteps"]
        saved_wall = pickle.loads(archive.read("sb3_kwta_resume.pkl"))["callbacks"][0]["state"]["wall_time_s"]
    assert 600 <= saved_at < 608 and saved_at % 8 == 0  # between rollouts of train_freq = 8 steps
    resumed = train_run(config(), tmp_path / "run", checkpoint_every=300, resume=True)
    assert resumed["wall_time_s"] > saved_wall > 0  # the killed session's training up to its checkpoint counts
    assert whole["status"] == resumed["status"] == "ok" and whole["env_steps"] == resumed["env_steps"] >= 1500
    assert whole["episodes"] == resumed["episodes"]
    for name in ("episodes.csv", "test.csv", "test_starts.csv"):
        a, b = pd.read_csv(tmp_path / "whole" / name), pd.read_csv(tmp_path / "run" / name)
        pd.testing.assert_frame_equal(
            a.drop(columns="train_cpu_s", errors="ignore"), b.drop(columns="train_cpu_s", errors="ignore")
        )
    assert not (tmp_path / "run" / "checkpoint.zip").exists()
    a, b = (load_model(tmp_path / d).policy.state_dict() for d in ("whole", "run"))
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)


def _fake_study(monkeypatch, behaviour):
    """``run_study`` on threads, with ``run_one`` replaced by ``behaviour(spec, stop)`` around
    the run folder's bookkeeping (summary + checkpoint at a pause, result.json at the end).
    Returns the log of ``("start"|"end", agent, seed, stop)`` and the list of overlaps seen."""
    import threading
    from concurrent.futures import ThreadPoolExecutor
    from pathlib import Path

    from sb3_kwta.paper import runner

    calls, overlaps, busy, lock = [], [], set(), threading.Lock()

    def run_one(spec, out, stop):
        with lock:
            if spec in busy:
                overlaps.append((spec.agent, spec.seed, stop))
            busy.add(spec)
            calls.append(("start", spec.agent, spec.seed, stop))
        behaviour(spec, stop)
        folder = spec.folder(Path(out))
        folder.mkdir(parents=True, exist_ok=True)
        if stop is not None:
            (folder / "summary.json").write_text(json.dumps({"episodes": stop}))
            (folder / "checkpoint.zip").write_bytes(b"")
        else:
            (folder / "result.json").write_text("{}")
        with lock:
            busy.discard(spec)
            calls.append(("end", spec.agent, spec.seed, stop))
        return {"status": "partial" if stop is not None else "ok", "episodes": stop}

    monkeypatch.setattr(runner, "run_one", run_one)
    monkeypatch.setattr(runner, "ProcessPoolExecutor", lambda max_workers, **_: ThreadPoolExecutor(max_workers))
    return calls, overlaps


def _budget(rounds, seeds=3):
    from sb3_kwta.paper.budgets import Budget, TaskBudget

    agents = ("sarsa-linear", "sarsa-kwta")
    return Budget("t", "t", {"mountain_car": TaskBudget(agents, seeds=seeds, n_episodes=300)}, rounds=rounds)


def test_a_worker_free_at_a_rounds_end_starts_the_next_round(tmp_path, monkeypatch):
    import threading

    from sb3_kwta.paper.runner import run_study

    next_round_started = threading.Event()

    def behaviour(spec, stop):
        if spec.agent == "sarsa-linear":
            next_round_started.set()
        elif spec.seed == 0:  # the round's long run: it ends only once the next round has begun
            next_round_started.wait(timeout=10)

    calls, overlaps = _fake_study(monkeypatch, behaviour)
    rounds = [("mountain_car", ("sarsa-kwta",), None), ("mountain_car", ("sarsa-linear",), None)]
    run_study(_budget(rounds), tmp_path, workers=2, seeds=3, progress=False)
    assert next_round_started.is_set()
    assert calls.index(("start", "sarsa-linear", 0, None)) < calls.index(("end", "sarsa-kwta", 0, None))
    started = [c[1:3] for c in calls if c[0] == "start"]
    assert {a for a, _ in started[:3]} == {"sarsa-kwta"}  # the first round's runs start first
    assert sorted(started) == sorted([(a, s) for a in ("sarsa-kwta", "sarsa-linear") for s in range(3)])
    assert overlaps == []


def test_a_runs_next_stage_waits_for_its_previous_one_while_other_runs_go_ahead(tmp_path, monkeypatch):
    import threading

    from sb3_kwta.paper.runner import run_study

    other_run_finished = threading.Event()

    def behaviour(spec, stop):
        if spec.seed == 0 and stop == 100:  # run 0's first stage lasts until run 1's second has begun
            other_run_finished.wait(timeout=10)
        elif spec.seed == 1 and stop is None:
            other_run_finished.set()

    calls, overlaps = _fake_study(monkeypatch, behaviour)
    budget = _budget([("mountain_car", ("sarsa-kwta",), 100), ("mountain_car", ("sarsa-kwta",), None)], seeds=2)
    run_study(budget, tmp_path, workers=3, seeds=2, progress=False)
    assert other_run_finished.is_set()
    assert overlaps == []
    # run 1 goes through both its stages while run 0's first goes on; run 0's second waits for it
    assert calls.index(("start", "sarsa-kwta", 1, None)) < calls.index(("end", "sarsa-kwta", 0, 100))
    assert calls.index(("end", "sarsa-kwta", 0, 100)) < calls.index(("start", "sarsa-kwta", 0, None))


def test_a_runs_stages_go_in_round_order_and_finished_runs_are_skipped(tmp_path, monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    from sb3_kwta.paper.runner import run_study

    calls, overlaps = _fake_study(monkeypatch, lambda spec, stop: None)
    budget = _budget(
        [("mountain_car", ("sarsa-linear", "sarsa-kwta"), 100), ("mountain_car", ("sarsa-linear", "sarsa-kwta"), None)],
        seeds=2,
    )
    done = tmp_path / "runs" / "mountain_car" / "sarsa-kwta" / "seed1"
    done.mkdir(parents=True)
    (done / "result.json").write_text("{}")
    with ThreadPoolExecutor(3) as executor:  # an executor of the caller's (as --backend ray passes one)
        results = run_study(budget, tmp_path, workers=3, seeds=2, progress=False, executor=executor)
    starts = [c[1:] for c in calls if c[0] == "start"]
    assert ("sarsa-kwta", 1, 100) not in starts and ("sarsa-kwta", 1, None) not in starts
    for agent, seed in [("sarsa-linear", 0), ("sarsa-linear", 1), ("sarsa-kwta", 0)]:
        assert [c[2] for c in starts if c[:2] == (agent, seed)] == [100, None]
    assert len(results) == 3  # the finished runs, not the pauses
    assert overlaps == []
    # rerun: everything is finished, nothing is trained again
    calls.clear()
    assert run_study(budget, tmp_path, workers=3, seeds=2, progress=False) == []
    assert calls == []


def test_a_stage_that_crashes_is_recorded_and_the_study_goes_on(tmp_path, monkeypatch):
    from sb3_kwta.paper.runner import run_study

    def behaviour(spec, stop):
        if spec.seed == 0 and stop == 100:
            raise RuntimeError("worker out of memory")

    calls, _ = _fake_study(monkeypatch, behaviour)
    budget = _budget([("mountain_car", ("sarsa-kwta",), 100), ("mountain_car", ("sarsa-kwta",), None)], seeds=2)
    results = run_study(budget, tmp_path, workers=2, seeds=2, progress=False)
    failed = tmp_path / "runs" / "mountain_car" / "sarsa-kwta" / "seed0" / "failed.txt"
    assert "worker out of memory" in failed.read_text()
    # the crashed run is tried again at its next stage (it resumes from its last checkpoint), the other is unaffected
    assert ("start", "sarsa-kwta", 0, None) in calls
    assert len(results) == 2


def test_the_interference_probe_changes_no_training_step_and_survives_a_pause(tmp_path):
    def config(probe):
        return small_tested_config({"episodes": [4, 12], "points": 5} if probe else None)

    train_run(config(False), tmp_path / "plain", checkpoint_every=500, resume=True)
    train_run(config(True), tmp_path / "probed", checkpoint_every=500, resume=True, stop_at_episodes=5)
    assert (tmp_path / "probed" / "interference.csv").exists()  # the paused run's probes so far
    train_run(config(True), tmp_path / "probed", checkpoint_every=500, resume=True)
    plain, probed = (pd.read_csv(tmp_path / d / "episodes.csv") for d in ("plain", "probed"))
    pd.testing.assert_frame_equal(plain, probed)
    rows = pd.read_csv(tmp_path / "probed" / "interference.csv")
    assert rows["episodes"].tolist() == [4, 12]  # the first probe was saved in the checkpoint
    assert (rows["probed"] == 25).all() and (rows["k"] == 4).all()
    assert (rows["interference_near"] > 0).all() and (rows["shared_near"] >= rows["shared_far"]).all()


def test_a_probe_grid_scales_each_variable_to_the_unit_cube():
    from sb3_kwta.paper.representation import probe_grid

    grid = probe_grid(np.array([-1.2, -0.07]), np.array([0.5, 0.07]), 3)
    assert grid.states.shape == (9, 2)
    np.testing.assert_allclose(grid.states[[0, -1]], [[-1.2, -0.07], [0.5, 0.07]], rtol=1e-6)
    assert grid.near == pytest.approx(0.5, rel=1e-2) and grid.far == pytest.approx(0.6)
    assert probe_grid(np.zeros(4), np.ones(4), 4).far == pytest.approx(0.6 * math.sqrt(2))


def test_dqn_seeds_whose_values_run_away_are_counted_by_the_written_rule(tmp_path):
    from scipy import stats

    from sb3_kwta.paper.control import dqn_divergence

    def write(agent, seed, rmse_late, rmse_early=500.0, status="ok"):
        folder = tmp_path / "runs" / "mountain_car" / agent / f"seed{seed}"
        folder.mkdir(parents=True)
        steps = 10_000 * np.arange(1, 51)
        rmse = np.where(steps < 100_000, rmse_early, 5.0)  # early tests (before 1e5 steps) do not count
        rmse[-3] = rmse_late  # a single runaway test after 1e5 steps counts
        pd.DataFrame({"episodes": steps // 100, "timesteps": steps, "value_rmse": rmse}).to_csv(
            folder / "test.csv", index=False
        )
        (folder / "summary.json").write_text(json.dumps({"status": status, "env_steps": 500_000, "wall_time_s": 1.0}))

    for seed, late in enumerate([4e4, 6.0, 2e3, 150.0, 9.0]):
        write("dqn-mlp-5e5", seed, late)
    for seed, late in enumerate([4.0, 7.0, 99.0]):
        write("dqn-kwta-5e5", seed, late)
    write("dqn-kwta-5e5", 3, 1e5, status="partial")  # still running: left out
    table = dqn_divergence(tmp_path).set_index("agent")
    column = "diverge (RMSE > 100 or not finite from 100,000 steps)"
    assert table.loc["dqn-mlp-5e5", column] == 3 and table.loc["dqn-kwta-5e5", column] == 0
    assert table.loc["dqn-kwta-5e5", "seeds"] == 3
    assert table.loc["dqn-mlp-5e5", "largest RMSE per seed"] == "4e+04 6 2e+03 150 9"
    assert table.loc["dqn-mlp-5e5", "kWTA vs this, Fisher p"] == pytest.approx(
        stats.fisher_exact([[0, 3], [3, 2]]).pvalue
    )
    assert table.loc["dqn-mlp-5e5", "fraction [95 % CI]"].startswith("0.6 [0.15, 0.95]")
    # values that are no longer numbers, and a run that ended diverged (even with bounded tests), diverge
    write("dqn-kwta-5e5", 4, float("nan"))
    write("dqn-kwta-5e5", 5, 6.0, status="diverged")
    table = dqn_divergence(tmp_path).set_index("agent")
    assert table.loc["dqn-kwta-5e5", "seeds"] == 5 and table.loc["dqn-kwta-5e5", column] == 2
    from sb3_kwta.paper.control_figures import divergence_figure

    assert divergence_figure(tmp_path) == tmp_path / "figures" / "mountain_car_dqn_divergence.png"
    assert (tmp_path / "figures" / "mountain_car_dqn_divergence.png").stat().st_size > 10_000
