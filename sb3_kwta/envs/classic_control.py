"""Gymnasium's ``CartPole-v1``, ``MountainCar-v0`` and ``Acrobot-v1`` step functions, compiled.

Each function is the ``step()`` of the Gymnasium env class (``gymnasium.envs.classic_control``,
version 1.x) written out for numba: the same float64 expressions in the same order, so a
state stepped here is the state Gymnasium's env would reach, bit for bit (numba's ``cos`` and
``sin`` are the C library's, as numpy's are on x86-64 without AVX-512's vector math; the test
checks 1e5 steps of each against the real envs). The VecEnv's ``reset()`` is still the env's own;
the compiled SARSA engine, which resets envs inside a stretch, draws Gymnasium's start
distributions here (:func:`cartpole_start`, :func:`gym_mountain_car_start`, from the env's
``np_random``, as its ``reset()`` draws them: a test compares them; Acrobot-v1's first
observation takes numpy's float32 cosines of a float32 state, so it resets in Python).

The array VecEnvs of :mod:`sb3_kwta.envs.vec_env` step these; so does the compiled SARSA
engine. What the env reads from its attributes (masses, force, thresholds) is passed in, as
read off the env when the VecEnv takes it over, so a user's changed constants are kept.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ----------------------------------------------------------------------------- CartPole-v1
#: Columns of a CartPole VecEnv's ``params``.
CARTPOLE_PARAMS = (
    "gravity",
    "masspole",
    "total_mass",
    "length",
    "polemass_length",
    "force_mag",
    "tau",
    "x_threshold",
    "theta_threshold_radians",
)


@njit(cache=True)
def cartpole_step(state, action, params, euler, sutton_barto_reward):
    """``CartPoleEnv.step`` on ``state`` (float64 ``[x, x_dot, theta, theta_dot]``, in place):
    ``(reward, terminated)``. ``params`` in the order of :data:`CARTPOLE_PARAMS`."""
    gravity, masspole, total_mass, length, polemass_length = params[0], params[1], params[2], params[3], params[4]
    force_mag, tau, x_threshold, theta_threshold = params[5], params[6], params[7], params[8]
    x, x_dot, theta, theta_dot = state[0], state[1], state[2], state[3]
    force = force_mag if action == 1 else -force_mag
    costheta = np.cos(theta)
    sintheta = np.sin(theta)
    temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass
    thetaacc = (gravity * sintheta - costheta * temp) / (
        length * (4.0 / 3.0 - masspole * (costheta * costheta) / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    if euler:
        x = x + tau * x_dot
        x_dot = x_dot + tau * xacc
        theta = theta + tau * theta_dot
        theta_dot = theta_dot + tau * thetaacc
    else:  # semi-implicit Euler
        x_dot = x_dot + tau * xacc
        x = x + tau * x_dot
        theta_dot = theta_dot + tau * thetaacc
        theta = theta + tau * theta_dot
    state[0], state[1], state[2], state[3] = x, x_dot, theta, theta_dot
    terminated = x < -x_threshold or x > x_threshold or theta < -theta_threshold or theta > theta_threshold
    # the terminating step still pays 1 (Gymnasium's "pole just fell"); the episode ends there
    if sutton_barto_reward:
        return (-1.0 if terminated else 0.0), terminated
    return 1.0, terminated


# --------------------------------------------------------------------------- MountainCar-v0
#: Columns of a MountainCar VecEnv's ``params``.
MOUNTAIN_CAR_PARAMS = (
    "force",
    "gravity",
    "max_speed",
    "min_position",
    "max_position",
    "goal_position",
    "goal_velocity",
)


@njit(cache=True)
def gym_mountain_car_step(state, action, params):
    """``gymnasium``'s ``MountainCarEnv.step`` on ``state`` (float64 ``[position, velocity]``,
    in place): ``(reward, terminated)``. ``params`` in the order of :data:`MOUNTAIN_CAR_PARAMS`."""
    force, gravity, max_speed, min_position = params[0], params[1], params[2], params[3]
    max_position, goal_position, goal_velocity = params[4], params[5], params[6]
    position, velocity = state[0], state[1]
    velocity += (action - 1) * force + math.cos(3 * position) * (-gravity)
    velocity = min(max(velocity, -max_speed), max_speed)
    position += velocity
    position = min(max(position, min_position), max_position)
    if position == min_position and velocity < 0:
        velocity = 0.0
    state[0], state[1] = position, velocity
    return -1.0, position >= goal_position and velocity >= goal_velocity


# ------------------------------------------------------------------------------ Acrobot-v1
#: Columns of an Acrobot VecEnv's ``params``.
ACROBOT_PARAMS = (
    "dt",
    "LINK_LENGTH_1",
    "LINK_MASS_1",
    "LINK_MASS_2",
    "LINK_COM_POS_1",
    "LINK_COM_POS_2",
    "LINK_MOI",
    "MAX_VEL_1",
    "MAX_VEL_2",
)
#: Columns after the constants: the "book" dynamics switch, then the squares' exponent 2.0.
ACROBOT_BOOK, ACROBOT_EXPONENT = len(ACROBOT_PARAMS), len(ACROBOT_PARAMS) + 1


@njit(cache=True)
def _acrobot_dsdt(y, params, book):
    """``AcrobotEnv._dsdt`` of the augmented state ``y = [theta1, theta2, dtheta1, dtheta2, torque]``.

    Gymnasium squares with ``x**2`` on float64 scalars, which numpy hands to the C library's
    ``pow``; that differs from ``x * x`` in the last bit for about 1 value in 1,000, enough to
    part two acrobot trajectories. So squares here call ``math.pow`` too, with the exponent
    read at run time (``params[-1]``, 2.0): a literal 2.0 would let LLVM turn it into ``x * x``.
    """
    two = params[ACROBOT_EXPONENT]
    m1, m2 = params[2], params[3]
    l1, lc1, lc2 = params[1], params[4], params[5]
    I1 = I2 = params[6]
    g = 9.8
    a = y[4]
    theta1, theta2, dtheta1, dtheta2 = y[0], y[1], y[2], y[3]
    pi = np.pi
    d1 = (
        m1 * math.pow(lc1, two)
        + m2 * (math.pow(l1, two) + math.pow(lc2, two) + 2 * l1 * lc2 * np.cos(theta2))
        + I1
        + I2
    )
    d2 = m2 * (math.pow(lc2, two) + l1 * lc2 * np.cos(theta2)) + I2
    phi2 = m2 * lc2 * g * np.cos(theta1 + theta2 - pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * math.pow(dtheta2, two) * np.sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * np.sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * np.cos(theta1 - pi / 2)
        + phi2
    )
    denominator = m2 * math.pow(lc2, two) + I2 - math.pow(d2, two) / d1
    if book:
        ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * math.pow(dtheta1, two) * np.sin(theta2) - phi2) / denominator
    else:  # "nips"
        ddtheta2 = (a + d2 / d1 * phi1 - phi2) / denominator
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    out = np.empty(5)
    out[0], out[1], out[2], out[3], out[4] = dtheta1, dtheta2, ddtheta1, ddtheta2, 0.0
    return out


@njit(cache=True)
def _wrap(x, m, big_m):
    """Gymnasium's ``wrap``: subtract or add the period until ``m <= x <= big_m``."""
    diff = big_m - m
    while x > big_m:
        x = x - diff
    while x < m:
        x = x + diff
    return x


@njit(cache=True)
def gym_acrobot_step(state, action, params, book):
    """``gymnasium``'s ``AcrobotEnv.step`` (no torque noise) on ``state`` (float64 ``[theta1,
    theta2, dtheta1, dtheta2]``, in place): ``(reward, terminated)``. One classical Runge-Kutta
    step of ``dt`` (Gymnasium's ``rk4`` over ``[0, dt]``), angles wrapped, velocities bounded.
    ``params`` in the order of :data:`ACROBOT_PARAMS`."""
    y0 = np.empty(5)
    y0[:4] = state
    y0[4] = float(action) - 1.0  # AVAIL_TORQUE = [-1, 0, +1]
    dt = params[0] - 0.0
    dt2 = dt / 2.0
    k1 = _acrobot_dsdt(y0, params, book)
    k2 = _acrobot_dsdt(y0 + dt2 * k1, params, book)
    k3 = _acrobot_dsdt(y0 + dt2 * k2, params, book)
    k4 = _acrobot_dsdt(y0 + dt * k3, params, book)
    ns = y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    pi = np.pi
    state[0] = _wrap(ns[0], -pi, pi)
    state[1] = _wrap(ns[1], -pi, pi)
    state[2] = min(max(ns[2], -params[7]), params[7])
    state[3] = min(max(ns[3], -params[8]), params[8])
    terminated = -np.cos(state[0]) - np.cos(state[1] + state[0]) > 1.0
    return (0.0 if terminated else -1.0), terminated


@njit(cache=True)
def acrobot_observation(state, out):
    """``AcrobotEnv._get_ob``: ``[cos t1, sin t1, cos t2, sin t2, dt1, dt2]`` as float32 into ``out``."""
    out[0], out[1] = np.float32(np.cos(state[0])), np.float32(np.sin(state[0]))
    out[2], out[3] = np.float32(np.cos(state[1])), np.float32(np.sin(state[1]))
    out[4], out[5] = np.float32(state[2]), np.float32(state[3])


# ----------------------------------------------------------------------------- resets
# Gymnasium's reset() of each env without options, from its np_random (a numpy Generator whose
# state numba advances in place): the same draws, so the env's stream goes on as after its reset.
@njit(cache=True)
def cartpole_start(rng, state):
    """``CartPoleEnv.reset()``'s state into ``state``: every variable ~ U[-0.05, 0.05)."""
    state[:] = rng.uniform(-0.05, 0.05, 4)


@njit(cache=True)
def gym_mountain_car_start(rng, state):
    """``MountainCarEnv.reset()``'s state into ``state``: x ~ U[-0.6, -0.4), v = 0."""
    state[0], state[1] = rng.uniform(-0.6, -0.4), 0.0
