"""MountainCarEnv against the paper's equations and against Gymnasium's MountainCar."""

import math

import numpy as np
import pytest
from gymnasium.envs.classic_control.mountain_car import MountainCarEnv as GymnasiumMountainCar

from sb3_kwta.envs import MountainCarEnv

BACKWARD, NEUTRAL, FORWARD = 0, 1, 2


def step_from(env, state, action):
    env.reset(seed=0, options={"state": state})
    obs, reward, terminated, truncated, info = env.step(action)
    return env.state, reward, terminated, info


def test_step_follows_the_paper_equations_at_a_hand_computed_state():
    # v' = 0.01 + 0.001 * (+1) - 0.0025 cos(3 * -0.5);  x' = -0.5 + v'
    state, reward, terminated, _ = step_from(MountainCarEnv(), (-0.5, 0.01), FORWARD)
    v = 0.01 + 0.001 - 0.0025 * math.cos(-1.5)
    assert state[1] == pytest.approx(v, abs=1e-15)
    assert state[0] == pytest.approx(-0.5 + v, abs=1e-15)
    assert (reward, terminated) == (-1.0, False)


def test_backward_and_neutral_throttle_are_minus_one_and_zero():
    env = MountainCarEnv()
    for action, a in [(BACKWARD, -1), (NEUTRAL, 0)]:
        state, *_ = step_from(env, (0.2, -0.03), action)
        assert state[1] == pytest.approx(-0.03 + 0.001 * a - 0.0025 * math.cos(0.6), abs=1e-15)


def test_force_argument_scales_the_throttle():
    state, *_ = step_from(MountainCarEnv(force=0.0001), (-math.pi / 6, 0.0), FORWARD)
    assert state[1] == pytest.approx(0.0001, abs=1e-12)  # cos(3 x) = 0 at the valley floor


def test_velocity_is_bounded_to_0_07():
    state, *_ = step_from(MountainCarEnv(), (-math.pi / 6, 0.0695), FORWARD)
    assert state[1] == 0.07
    state, *_ = step_from(MountainCarEnv(), (-math.pi / 6, -0.0695), BACKWARD)
    assert state[1] == -0.07


def test_hitting_the_left_wall_stops_the_car_without_extra_penalty():
    state, reward, terminated, _ = step_from(MountainCarEnv(), (-1.19, -0.05), BACKWARD)
    assert state.tolist() == [-1.2, 0.0]
    assert (reward, terminated) == (-1.0, False)


def test_at_the_left_wall_a_positive_velocity_is_kept():
    # From rest at the wall gravity pushes right: v' = -0.0025 cos(-3.6) > 0.
    state, *_ = step_from(MountainCarEnv(), (-1.2, 0.0), NEUTRAL)
    v = -0.0025 * math.cos(-3.6)
    assert v > 0 and state[1] == pytest.approx(v, abs=1e-15)


def test_reaching_x_0_5_terminates_with_reward_zero_and_position_bounded():
    state, reward, terminated, info = step_from(MountainCarEnv(), (0.49, 0.03), FORWARD)
    assert state[0] == 0.5
    assert (reward, terminated, info["is_success"]) == (0.0, True, True)


def test_matches_gymnasium_mountain_car_inside_the_shared_bounds():
    ours, theirs = MountainCarEnv(), GymnasiumMountainCar()
    theirs.reset(seed=0)
    rng = np.random.default_rng(0)
    compared = 0
    for _ in range(300):
        x, v = rng.uniform(-1.2, 0.45), rng.uniform(-0.07, 0.07)
        for action in range(3):
            theirs.state = np.array([x, v])
            their_obs, their_reward, their_terminated, *_ = theirs.step(action)
            if theirs.state[0] >= 0.5:
                continue  # outside the shared bounds (Gymnasium's position goes up to 0.6)
            step_from(ours, (x, v), action)
            np.testing.assert_array_equal(ours.state, np.asarray(theirs.state, dtype=np.float64))
            compared += 1
    assert compared > 800


def test_pushing_along_the_velocity_from_the_valley_floor_reaches_the_goal_in_119_steps():
    # NOTES.md: with force 0.001 this takes 119 steps; the paper's printed 0.0001 never gets there.
    for force, expected in [(0.001, 119), (0.0001, None)]:
        env = MountainCarEnv(force=force, max_steps=5000)
        env.reset(options={"state": (-math.pi / 6, 0.0)})
        for t in range(1, 5001):
            _, _, terminated, truncated, _ = env.step(FORWARD if env.state[1] >= 0 else BACKWARD)
            if terminated or truncated:
                break
        assert (t if terminated else None) == expected


def test_uniform_start_covers_the_whole_state_box():
    env = MountainCarEnv()
    starts = np.array([env.reset(seed=s)[0] for s in range(500)])
    assert starts[:, 0].min() < -1.1 and starts[:, 0].max() > 0.4 and starts[:, 0].max() < 0.5
    assert starts[:, 1].min() < -0.06 and starts[:, 1].max() > 0.06


def test_gymnasium_start_is_at_rest_between_minus_0_6_and_minus_0_4():
    env = MountainCarEnv(start="gymnasium")
    starts = np.array([env.reset(seed=s)[0] for s in range(100)])
    assert np.all(starts[:, 1] == 0.0)
    assert starts[:, 0].min() >= np.float32(-0.6) and starts[:, 0].max() <= np.float32(-0.4)


def test_reset_rejects_a_state_outside_the_box_or_at_the_goal():
    env = MountainCarEnv()
    with pytest.raises(ValueError, match="state"):
        env.reset(options={"state": (0.5, 0.0)})
    with pytest.raises(ValueError, match="state"):
        env.reset(options={"state": (0.0, 0.08)})
