"""The paper's evaluation: puddle-world success and MSE, frozen tests, mountain-car optimum."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sb3_kwta import SARSA
from sb3_kwta.envs import MountainCarEnv, PuddleWorldEnv
from sb3_kwta.paper.evaluation import (
    TabularReference,
    authors_puddle_cells,
    authors_rollouts,
    authors_scoring,
    compare_mountain_car_values,
    evaluate_frozen,
    evaluate_puddle_world,
    optimal_puddle_agent,
    puddle_world_starts,
    tabular_sarsa_reference,
)
from sb3_kwta.paper.mountain_car_optimum import mountain_car_optimum, step_states
from sb3_kwta.paper.optimum import puddle_world_optimum


@pytest.fixture(scope="module")
def tiny_puddle_model():
    model = SARSA(
        "KWTAPolicy", gym.make("sb3_kwta/PuddleWorld-v0"), policy_kwargs=dict(net="kwta", n_hidden=20), seed=0
    )
    return model.learn(300)


def test_starts_are_the_grid_cells_outside_puddles_and_goal():
    env = PuddleWorldEnv()
    starts = puddle_world_starts(env)
    assert (20, 20) not in starts
    assert all(not env.is_in_puddle(*env.position_of(c)) for c in starts)
    assert 0 < len(starts) < 441


def test_the_exact_optimal_agent_succeeds_everywhere_with_zero_mse():
    optimum = puddle_world_optimum(gamma=0.99)
    result = evaluate_puddle_world(optimal_puddle_agent(optimum), optimum=optimum)
    assert result["success_rate"] == 1.0
    assert result["mse"] == 0.0 and result["mse_discounted"] == 0.0
    assert result["n_success"] == result["n_starts"]


def test_a_detour_costs_its_squared_extra_steps():
    optimum = puddle_world_optimum(gamma=0.99)
    best = optimal_puddle_agent(optimum)
    env = optimum.env
    # from the start (0, 1) the optimal path goes east; first try north (a wall, -2) once
    tried = set()

    def agent(obs):
        acts = best(obs)
        for k, (x, y) in enumerate(obs):
            if (round(x, 2), round(y, 2)) == (0.0, 1.0) and "done" not in tried:
                tried.add("done")
                acts[k] = 0
        return acts

    result = evaluate_puddle_world(agent, optimum=optimum)
    episodes = result["episodes"]
    row = episodes[(episodes.x == 0.0) & (episodes.y == 1.0)].iloc[0]
    assert row["return"] - row["optimal_return"] == -2.0  # the wall bump, then the same path
    assert result["mse"] == pytest.approx(4.0 / result["n_success"])
    assert env.max_steps == 80


def test_a_trained_model_gets_a_rate_in_unit_interval_and_nonnegative_mse(tiny_puddle_model):
    result = evaluate_puddle_world(tiny_puddle_model)
    assert 0.0 <= result["success_rate"] <= 1.0
    assert np.isnan(result["mse"]) or result["mse"] >= 0.0
    assert result["return_compared"] == "undiscounted"
    assert len(result["episodes"]) == result["n_starts"]


def test_frozen_evaluation_leaves_weights_unchanged(tiny_puddle_model):
    before = [p.detach().clone() for p in tiny_puddle_model.policy.parameters()]
    result = evaluate_frozen(tiny_puddle_model, lambda: gym.make("sb3_kwta/PuddleWorld-v0"), n_episodes=3)
    after = list(tiny_puddle_model.policy.parameters())
    assert all((b == a).all() for b, a in zip(before, after))
    assert 1 <= result["test_steps"] <= 80 and 0.0 <= result["test_success_rate"] <= 1.0
    assert result["test_td_error"] >= 0.0


def test_mountain_car_step_matches_the_environment():
    env = MountainCarEnv()
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, v, a = rng.uniform(-1.2, 0.49), rng.uniform(-0.07, 0.07), int(rng.integers(3))
        env.reset(options={"state": (x, v)})
        obs, _, terminated, _, _ = env.step(a)
        x2, v2, term = step_states(np.array(x), np.array(v), a)
        assert list(obs) == pytest.approx([float(x2), float(v2)], abs=1e-6) and bool(term) == terminated


def test_mountain_car_optimum_gives_the_steps_of_its_greedy_path():
    opt = mountain_car_optimum(n_x=121, n_v=121)
    assert opt.V.max() <= 0.0 and opt.V.min() > -100.0
    # from the valley floor at rest: follow the greedy policy, count steps, compare with V
    x, v, steps = np.array(-0.5), np.array(0.0), 0
    while steps < 400:
        q = []
        for a in range(3):
            x2, v2, t = step_states(x, v, a)
            q.append(-1.0 + (0.0 if t else opt.gamma * opt.value(x2, v2)))
        x, v, t = step_states(x, v, int(np.argmax(q)))
        steps += 1
        if t:
            break
    predicted = -(1 - opt.gamma ** (steps - 1)) / (1 - opt.gamma)
    assert steps < 130
    assert float(opt.value(np.array(-0.5), np.array(0.0))) == pytest.approx(predicted, abs=3.0)


def test_mountain_car_optimum_on_the_authors_range_covers_it_and_differs_from_the_papers():
    paper = mountain_car_optimum(n_x=81, n_v=81)
    authors = mountain_car_optimum(n_x=81, n_v=81, min_position=-1.5, max_position=0.6)
    assert authors.xs[0] == -1.5 and authors.xs[-1] == 0.6
    assert (authors.V[authors.xs >= 0.5] == 0.0).all()  # at or past the goal: terminal
    # the valley floor at rest is the same task on both ranges (the left wall is rarely reached)
    assert float(authors.value(np.array(-0.5), np.array(0.0))) == pytest.approx(
        float(paper.value(np.array(-0.5), np.array(0.0))), abs=2.0
    )
    # near the far-left wall the ranges differ: x = -1.4 exists only on the authors' range
    assert float(authors.value(np.array(-1.4), np.array(0.0))) > -100.0
    with pytest.raises(ValueError, match="max_position"):
        mountain_car_optimum(n_x=11, n_v=11, max_position=0.4)


def test_value_comparison_reports_errors_on_the_grid():
    model = SARSA(
        "KWTAPolicy", gym.make("sb3_kwta/MountainCar-v0"), policy_kwargs=dict(net="linear", n_bins=10), seed=0
    )
    opt = mountain_car_optimum(n_x=41, n_v=41)
    result = compare_mountain_car_values(model, opt)
    assert result["learned"].shape == opt.V.shape
    assert result["value_rmse"] > 10.0  # an untrained net is far from V* (values near 0)


# --- the authors' scoring (plotPath2Goal.m / Results_4_26_2015.m) ---------------------


def always(action: int):
    return lambda obs: np.full(len(obs), action)


def test_authors_puddle_cells_count_edges_as_puddle_73_cells():
    cells = authors_puddle_cells()
    assert cells.sum() == 73
    env = PuddleWorldEnv()
    # (0.3, 0.6) lies exactly on the horizontal capsule's edge: puddle to the code, not to the env
    assert cells[6, 12] and not env.is_in_puddle(0.3, 0.6)
    assert not cells[20, 20]


def test_authors_goal_test_misses_an_arrival_from_below_and_counts_the_next_move():
    out = authors_rollouts(always(0))  # North
    # from (1, 0.9): (1, 0.95) -1; (1, 1) from below: missed, -1; North at (1, 1): x stays 1, "reached", 0
    assert out["reached"][20, 18] and out["moves"][20, 18] == 3
    assert out["discounted_return"][20, 18] == pytest.approx(-1 - 0.99)
    correct = authors_rollouts(always(0), goal_test="correct")
    assert correct["moves"][20, 18] == 2
    assert correct["discounted_return"][20, 18] == pytest.approx(-1.0)


def test_authors_goal_test_sees_an_arrival_from_the_left():
    out = authors_rollouts(always(2))  # East, from (0.9, 1): (0.95, 1) -1, then (1, 1) with old y = 1
    assert out["reached"][18, 20] and out["moves"][18, 20] == 2
    assert out["discounted_return"][18, 20] == pytest.approx(-1.0)


def test_authors_episode_is_capped_at_83_moves_with_discounted_returns():
    out = authors_rollouts(always(0))  # North from (0, 0): 20 moves of -1, then 63 wall bumps of -2
    assert not out["reached"][0, 0] and out["moves"][0, 0] == 83
    g = 0.99
    expected = -(1 - g**20) / (1 - g) - 2 * g**20 * (1 - g**63) / (1 - g)
    assert out["discounted_return"][0, 0] == pytest.approx(expected)


def test_authors_mse_averages_over_all_441_cells_with_0_for_failed_and_puddle_starts():
    reference = TabularReference(
        Q=np.tile([0.0, 0.0, 1.0, 0.0], (441, 1)), episodes=0, converged=False, seed=0, epsilon=0.1
    )  # always East
    result = authors_scoring(always(0), reference=reference)  # agent: always North
    cells = result["authors_cells"]
    assert result["authors_n_starts"] == 368 and len(cells) == 441
    # always North reaches only from the column x = 1 (21 starts, the goal cell included)
    assert cells["reached"].sum() == 21 and result["authors_success_rate"] == pytest.approx(21 / 368)
    err = np.where(cells["reached"], cells["discounted_return"] - cells["reference_discounted_return"], 0.0)
    assert result["authors_mse"] == pytest.approx(np.sum(err**2) / 441)
    # at (1, 0.9): the agent scores -1.99 (test above); East bumps into the wall at x = 1 for 83 moves
    row = cells.set_index(["i", "j"]).loc[(20, 18)]
    assert row["discounted_return"] == pytest.approx(-1.99)
    assert row["reference_discounted_return"] == pytest.approx(-2 * (1 - 0.99**83) / (1 - 0.99))
    assert result["authors_mse"] > 0


def test_tabular_sarsa_reference_learns_a_policy_that_reaches_the_goal_from_every_start():
    reference = tabular_sarsa_reference(seed=0)
    out = authors_rollouts(reference.policy(PuddleWorldEnv()))
    assert out["reached"][out["start"]].all()
    assert reference.episodes == 44_099  # the code's `while ei < 100 * 441` cap (no convergence)


def test_authors_scoring_rejects_other_tasks_and_goal_tests():
    with pytest.raises(ValueError, match="layout"):
        authors_puddle_cells(PuddleWorldEnv(layout="sutton1996"))
    with pytest.raises(ValueError, match="goal_test"):
        authors_rollouts(always(0), goal_test="exact")
