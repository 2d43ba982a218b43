"""AcrobotEnv against the paper's (corrected) equations of motion, written here independently."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sb3_kwta.envs import AcrobotEnv

M1 = M2 = 1.0
L1 = 1.0
LC1 = LC2 = 0.5
I1 = I2 = 1.0
G = 9.8
V1, V2 = 4 * math.pi, 9 * math.pi


def accelerations(s, tau, book=False):
    """Lagrangian form M(q) q'' + h(q, q') + g(q) = (0, tau), solved for q''.

    Sutton (1996)'s form leaves out the centrifugal term of joint 2 (h2); the book keeps it.
    """
    th1, th2, w1, w2 = s
    c2, s2 = math.cos(th2), math.sin(th2)
    mass = np.array(
        [
            [M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2) + I1 + I2, M2 * (LC2**2 + L1 * LC2 * c2) + I2],
            [M2 * (LC2**2 + L1 * LC2 * c2) + I2, M2 * LC2**2 + I2],
        ]
    )
    h1 = -M2 * L1 * LC2 * s2 * (w2**2 + 2 * w1 * w2)
    h2 = M2 * L1 * LC2 * s2 * w1**2 if book else 0.0
    g1 = (M1 * LC1 + M2 * L1) * G * math.sin(th1) + M2 * LC2 * G * math.sin(th1 + th2)
    g2 = M2 * LC2 * G * math.sin(th1 + th2)
    return np.linalg.solve(mass, [-h1 - g1, tau - h2 - g2])


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def euler_action(s, tau, book=False):
    """4 sub-steps of 0.05 s: velocities first (bounded), then angles with the new velocities."""
    th1, th2, w1, w2 = s
    for _ in range(4):
        a1, a2 = accelerations((th1, th2, w1, w2), tau, book)
        w1 = min(max(w1 + 0.05 * a1, -V1), V1)
        w2 = min(max(w2 + 0.05 * a2, -V2), V2)
        th1, th2 = wrap(th1 + 0.05 * w1), wrap(th2 + 0.05 * w2)
    return np.array([th1, th2, w1, w2])


def step_from(env, state, action):
    env.reset(options={"state": state})
    return env.step(action)


def random_states(n, seed=0, speed=1.0):
    """n random non-goal states, angular speeds up to ``speed`` times their bounds."""
    rng = np.random.default_rng(seed)
    states = []
    while len(states) < n:
        th1, th2 = rng.uniform(-math.pi, math.pi, size=2)
        if -math.cos(th1) - math.cos(th1 + th2) <= 1.0:
            states.append((th1, th2, speed * rng.uniform(-V1, V1), speed * rng.uniform(-V2, V2)))
    return states


@pytest.mark.parametrize("dynamics", ["sutton1996", "book"])
def test_accelerations_match_the_equations_of_motion(dynamics):
    env = AcrobotEnv(dynamics=dynamics)
    for state in random_states(50):
        for tau in (-1.0, 0.0, 1.0):
            np.testing.assert_allclose(
                env.accelerations(state, tau),
                accelerations(state, tau, book=dynamics == "book"),
                rtol=1e-10,
                atol=1e-10,
            )


@pytest.mark.parametrize("dynamics", ["sutton1996", "book"])
def test_euler_step_matches_four_direct_euler_substeps(dynamics):
    env = AcrobotEnv(dynamics=dynamics)
    for state in random_states(50, seed=1, speed=0.5):
        for action, tau in enumerate((-1.0, 0.0, 1.0)):
            step_from(env, state, action)
            expected = euler_action(state, tau, book=dynamics == "book")
            np.testing.assert_allclose(env.state, expected, rtol=1e-10, atol=1e-10)


def test_hanging_at_rest_without_torque_stays_at_rest():
    env = AcrobotEnv()
    env.reset()
    for _ in range(10):
        obs, reward, terminated, *_ = env.step(1)
    np.testing.assert_allclose(env.state, np.zeros(4), atol=1e-12)
    assert (reward, terminated) == (-1.0, False)


def test_positive_torque_from_rest_bends_the_second_joint_positively():
    env = AcrobotEnv()
    env.reset()
    env.step(2)
    assert env.state[3] > 0 and env.state[1] > 0


def test_rk4_matches_a_high_accuracy_solution_of_the_equations():
    env = AcrobotEnv(integrator="rk4")
    for state in random_states(10, seed=2, speed=0.2):
        step_from(env, state, 2)
        ref = solve_ivp(lambda t, s: [s[2], s[3], *accelerations(s, 1.0)], (0, 0.2), state, rtol=1e-11, atol=1e-11).y[
            :, -1
        ]
        ref[:2] = [wrap(a) for a in ref[:2]]
        np.testing.assert_allclose(env.state, ref, atol=1e-4)


def test_velocities_are_bounded_and_angles_wrapped():
    env = AcrobotEnv()
    states = []
    for state in random_states(200, seed=3):
        for action in range(3):
            step_from(env, state, action)
            states.append(env.state)
    states = np.array(states)
    assert np.all(np.abs(states[:, :2]) <= math.pi)
    assert np.all(np.abs(states[:, 2]) <= V1) and np.all(np.abs(states[:, 3]) <= V2)
    assert np.any(np.abs(states[:, 3]) == V2)  # the bound is actually reached


@pytest.mark.parametrize(("height", "goal"), [(0.999, False), (1.001, True), (2.0, True), (-2.0, False)])
def test_goal_is_the_tip_more_than_one_link_above_the_bar(height, goal):
    th1 = math.acos(-height / 2)  # straight arm (theta2 = 0): tip height = -2 cos(theta1)
    assert AcrobotEnv.tip_height((th1, 0.0, 0.0, 0.0)) == pytest.approx(height)
    assert AcrobotEnv.is_goal((th1, 0.0, 0.0, 0.0)) is goal


def test_goal_test_uses_the_relative_second_angle():
    # Link 1 horizontal (elbow at the bar's height), link 2 turned a further pi/2: straight up, tip at 1.
    assert AcrobotEnv.tip_height((math.pi / 2, math.pi / 2, 0, 0)) == pytest.approx(1.0)
    assert AcrobotEnv.is_goal((math.pi, 0.3, 0, 0))  # 1 + cos(0.3) > 1


def test_swinging_into_the_goal_terminates_with_reward_zero():
    env = AcrobotEnv()
    th1 = math.acos(-0.99 / 2)
    obs, reward, terminated, truncated, info = step_from(env, (th1, 0.0, 2.0, 0.0), 1)
    assert AcrobotEnv.tip_height(env.state) > 1
    assert (reward, terminated, truncated, info["is_success"]) == (0.0, True, False, True)


def test_observation_is_the_state_as_float32():
    env = AcrobotEnv()
    obs, *_ = step_from(env, (0.3, -0.2, 1.0, -2.0), 0)
    np.testing.assert_array_equal(obs, env.state.astype(np.float32))
    assert env.observation_space.contains(obs)


def test_reset_rejects_a_goal_state():
    with pytest.raises(ValueError, match="goal"):
        AcrobotEnv().reset(options={"state": (math.pi, 0.0, 0.0, 0.0)})
