"""PuddleWorldEnv against the paper's rules at hand-computed positions."""

import math

import numpy as np
import pytest

from sb3_kwta.envs import PuddleWorldEnv

NORTH, SOUTH, EAST, WEST = 0, 1, 2, 3


def step_from(env, start, action):
    env.reset(seed=0, options={"start": start})
    return env.step(action)


@pytest.fixture
def env():
    return PuddleWorldEnv()


def test_actions_move_north_south_east_west_by_step_size(env):
    expected = {NORTH: (0.5, 0.25), SOUTH: (0.5, 0.15), EAST: (0.55, 0.2), WEST: (0.45, 0.2)}
    for action, position in expected.items():
        obs, reward, *_ = step_from(env, (0.5, 0.2), action)
        np.testing.assert_array_equal(obs, np.array(position, dtype=np.float32))
        assert reward == -1.0


def test_ordinary_step_costs_one(env):
    assert step_from(env, (0.1, 0.1), NORTH)[1] == -1.0


@pytest.mark.parametrize(
    ("start", "action"), [((0.0, 0.0), SOUTH), ((0.0, 0.0), WEST), ((1.0, 0.5), EAST), ((0.3, 1.0), NORTH)]
)
def test_move_out_of_the_square_costs_two_and_stays_put(env, start, action):
    obs, reward, terminated, truncated, info = step_from(env, start, action)
    np.testing.assert_array_equal(obs, np.array(start, dtype=np.float32))
    assert reward == -2.0 and info["hit_wall"] and not terminated


def test_reaching_the_corner_goal_pays_zero_and_terminates(env):
    obs, reward, terminated, truncated, info = step_from(env, (0.95, 1.0), EAST)
    assert (reward, terminated, truncated, info["is_success"]) == (0.0, True, False, True)


def test_rafati2015_goal_is_only_the_corner(env):
    goal = [c for c in env.grid_cells() if env.is_goal_cell(c)]
    assert goal == [(20, 20)]


def test_sutton1996_goal_region_is_the_six_cells_with_x_plus_y_at_least_1_9():
    env = PuddleWorldEnv(layout="sutton1996")
    goal = {c for c in env.grid_cells() if env.is_goal_cell(c)}
    assert goal == {(20, 20), (20, 19), (19, 20), (20, 18), (19, 19), (18, 20)}
    assert step_from(env, (0.85, 1.0), EAST)[1:3] == (0.0, True)


def test_puddle_edge_is_outside_the_puddle(env):
    # (0.35, 0.5) is exactly 0.1 from the vertical segment x = 0.45.
    assert not env.is_in_puddle(0.35, 0.5)
    assert step_from(env, (0.3, 0.5), EAST)[1] == -1.0


def test_inside_a_puddle_the_penalty_is_400_times_the_distance_to_the_edge(env):
    # (0.4, 0.5) is 0.05 from the vertical segment: d = 0.1 - 0.05.
    assert step_from(env, (0.35, 0.5), EAST)[1] == pytest.approx(-400 * 0.05)
    # (0.7, 0.75) is sqrt(2) * 0.05 from the horizontal segment's end (0.65, 0.7).
    assert step_from(env, (0.7, 0.8), SOUTH)[1] == pytest.approx(-400 * (0.1 - 0.05 * math.sqrt(2)))


def test_shallow_puddle_costs_at_least_one(env):
    # d = 0.001 would give -0.4; the reward is min(-400 d, -1).
    assert env.is_in_puddle(0.45, 0.301)
    assert env.reward_at(0.45, 0.301) == -1.0


def test_overlapping_puddles_take_the_deeper_penalty(env):
    # (0.45, 0.65): on the vertical axis (d = 0.1) and 0.05 from the horizontal one (d = 0.05).
    assert env.puddle_depth(0.45, 0.65) == pytest.approx(0.1)
    assert step_from(env, (0.45, 0.6), NORTH)[1] == pytest.approx(-40.0)


def test_puddle_penalty_is_checked_before_the_wall_penalty(env):
    assert env.reward_at(0.45, 0.7, hit_wall=True) == pytest.approx(-40.0)
    assert env.reward_at(0.1, 0.1, hit_wall=True) == -2.0


def test_goal_is_checked_before_everything(env):
    assert env.reward_at(1.0, 1.0, hit_wall=True) == 0.0


def test_position_stays_exactly_on_the_grid_after_many_steps(env):
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(5000):
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
        x, y = env.position
        i, j = env.cell_of(x, y)
        assert (x, y) == (i / 20, j / 20)
        np.testing.assert_array_equal(obs, np.array([i / 20, j / 20], dtype=np.float32))
        if terminated or truncated:
            env.reset()


def test_step_follows_transition_for_every_cell_and_action(env):
    for cell in env.grid_cells():
        if env.is_goal_cell(cell):
            continue
        for action in range(4):
            next_cell, reward, terminated = env.transition(cell, action)
            _, r, term, _, _ = step_from(env, env.position_of(cell), action)
            assert (env.cell_of(*env.position), r, term) == (next_cell, reward, terminated)


def test_grid_positions_are_the_441_points_of_the_21_by_21_grid(env):
    positions = env.grid_positions()
    assert positions.shape == (441, 2)
    np.testing.assert_array_equal(np.unique(positions[:, 0]), np.arange(21) / 20)  # 0.3, not 0.30000000000000004
    np.testing.assert_array_equal(positions[21 * 3 + 5], [0.15, 0.25])


def test_random_start_is_on_the_grid_and_never_the_goal(env):
    for seed in range(200):
        obs, _ = env.reset(seed=seed)
        cell = env.cell_of(*env.position)
        assert not env.is_goal_cell(cell)


def test_reset_rejects_a_start_off_the_grid_or_at_the_goal(env):
    with pytest.raises(ValueError, match="grid"):
        env.reset(options={"start": (0.51, 0.5)})
    with pytest.raises(ValueError, match="goal"):
        env.reset(options={"start": (1.0, 1.0)})


def test_step_size_sets_the_grid():
    env = PuddleWorldEnv(step_size=0.25)
    assert env.grid_size == 5
    assert step_from(env, (0.5, 0.5), EAST)[0].tolist() == [0.75, 0.5]


def test_noise_makes_positions_continuous_inside_the_square():
    env = PuddleWorldEnv(noise_std=0.01)
    env.reset(seed=0, options={"start": (0.0, 0.5)})
    positions = []
    for _ in range(20):
        obs, reward, *_ = env.step(WEST)
        positions.append(obs)
        assert reward == -2.0  # the noise-free move leaves the square every time
    positions = np.array(positions)
    assert positions.min() >= 0.0 and positions.max() <= 1.0
    assert len(np.unique(positions[:, 1])) == 20
    assert np.all(positions[:, 0] < 0.05)
