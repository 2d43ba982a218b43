"""The Acrobot task of Rafati & Noelle, section "The Acrobot task"."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numba import njit

from sb3_kwta.envs._numba import python as _python
from sb3_kwta.envs._render import check_render_mode, figure_to_rgb, new_figure

_TWO_PI = 2.0 * math.pi

# The paper's constants (module level, so the compiled functions below read them as constants)
LINK_LENGTH_1 = 1.0  # l1 [m]
LINK_LENGTH_2 = 1.0  # l2 [m]
LINK_MASS_1 = 1.0  # m1 [kg]
LINK_MASS_2 = 1.0  # m2 [kg]
LINK_COM_POS_1 = 0.5  # lc1 [m]
LINK_COM_POS_2 = 0.5  # lc2 [m]
LINK_MOI_1 = 1.0  # I1 [kg m^2]
LINK_MOI_2 = 1.0  # I2 [kg m^2]
GRAVITY = 9.8  # g [m/s^2]
MAX_VEL_1 = 4 * math.pi
MAX_VEL_2 = 9 * math.pi
DT = 0.05  #: integration time step [s]
SUBSTEPS = 4  #: integration steps per action (actions at 5 Hz)
GOAL_HEIGHT = 1.0  #: the tip must rise above the bar by more than this
TORQUES = (-1.0, 0.0, 1.0)  #: torque of each action; ``TORQUES[a] == a - 1``
STEP_REWARD = -1.0
GOAL_REWARD = 0.0


@njit(cache=True)
def wrap_angle(theta: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (theta + math.pi) % _TWO_PI - math.pi


@njit(cache=True)
def equations_of_motion(th1, th2, dth1, dth2, torque, book=False):
    """The paper's (corrected) equations: ``(theta1'', theta2'')`` (see :class:`AcrobotEnv`).

    ``book=True`` adds the Sutton & Barto book's ``- m2 l1 lc2 theta1'^2 sin(theta2)`` term.
    """
    m1, m2 = LINK_MASS_1, LINK_MASS_2
    l1, lc1, lc2 = LINK_LENGTH_1, LINK_COM_POS_1, LINK_COM_POS_2
    I1, I2, g = LINK_MOI_1, LINK_MOI_2, GRAVITY

    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * math.cos(th2)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * math.cos(th2)) + I2
    phi2 = m2 * lc2 * g * math.cos(th1 + th2 - math.pi / 2)
    phi1 = (
        -m2 * l1 * lc2 * dth2**2 * math.sin(th2)
        - 2 * m2 * l1 * lc2 * dth2 * dth1 * math.sin(th2)
        + (m1 * lc1 + m2 * l1) * g * math.cos(th1 - math.pi / 2)
        + phi2
    )
    numerator = torque + d2 / d1 * phi1 - phi2
    if book:
        numerator = numerator - m2 * l1 * lc2 * dth1**2 * math.sin(th2)
    ddth2 = numerator / (m2 * lc2**2 + I2 - d2**2 / d1)
    ddth1 = -(d2 * ddth2 + phi1) / d1
    return ddth1, ddth2


@njit(cache=True)
def _bound_and_wrap(th1, th2, dth1, dth2):
    return (
        wrap_angle(th1),
        wrap_angle(th2),
        min(max(dth1, -MAX_VEL_1), MAX_VEL_1),
        min(max(dth2, -MAX_VEL_2), MAX_VEL_2),
    )


@njit(cache=True)
def integrate(state, torque, book=False, rk4=False):
    """The state one action (``SUBSTEPS`` x ``DT``) after ``state`` under ``torque``, a new array.

    Euler (the authors' code): accelerations at the sub-step's start, velocities updated and
    bounded first, angles advanced with the new velocities. ``rk4``: one classical Runge-Kutta
    step per sub-step. After every sub-step velocities are bounded and angles wrapped. The one
    definition of the dynamics: the env, the array VecEnv and the compiled SARSA engine call it.
    """
    th1, th2, dth1, dth2 = state[0], state[1], state[2], state[3]
    dt = DT
    for _ in range(SUBSTEPS):
        if not rk4:
            ddth1, ddth2 = equations_of_motion(th1, th2, dth1, dth2, torque, book)
            dth1 = min(max(dth1 + dt * ddth1, -MAX_VEL_1), MAX_VEL_1)
            dth2 = min(max(dth2 + dt * ddth2, -MAX_VEL_2), MAX_VEL_2)
            th1, th2 = th1 + dt * dth1, th2 + dt * dth2
        else:
            a1, a2 = equations_of_motion(th1, th2, dth1, dth2, torque, book)
            k1 = (dth1, dth2, a1, a2)
            s2 = (th1 + dt / 2 * k1[0], th2 + dt / 2 * k1[1], dth1 + dt / 2 * k1[2], dth2 + dt / 2 * k1[3])
            a1, a2 = equations_of_motion(s2[0], s2[1], s2[2], s2[3], torque, book)
            k2 = (s2[2], s2[3], a1, a2)
            s3 = (th1 + dt / 2 * k2[0], th2 + dt / 2 * k2[1], dth1 + dt / 2 * k2[2], dth2 + dt / 2 * k2[3])
            a1, a2 = equations_of_motion(s3[0], s3[1], s3[2], s3[3], torque, book)
            k3 = (s3[2], s3[3], a1, a2)
            s4 = (th1 + dt * k3[0], th2 + dt * k3[1], dth1 + dt * k3[2], dth2 + dt * k3[3])
            a1, a2 = equations_of_motion(s4[0], s4[1], s4[2], s4[3], torque, book)
            k4 = (s4[2], s4[3], a1, a2)
            th1 = th1 + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            th2 = th2 + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            dth1 = dth1 + dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            dth2 = dth2 + dt / 6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        th1, th2, dth1, dth2 = _bound_and_wrap(th1, th2, dth1, dth2)
    return np.array([th1, th2, dth1, dth2])


@njit(cache=True)
def tip_height(th1, th2):
    """Height of the tip above the bar: -l1 cos(theta1) - l2 cos(theta1 + theta2)."""
    return -LINK_LENGTH_1 * math.cos(th1) - LINK_LENGTH_2 * math.cos(th1 + th2)


#: Start distributions of :func:`start_state`, in ``AcrobotEnv.START_DISTRIBUTIONS``'s order.
START_REST, START_GYMNASIUM = range(2)


@njit(cache=True)
def start_state(rng, start):
    """A start state drawn from ``rng`` (the env's ``np_random``), for :meth:`AcrobotEnv.reset`
    and the compiled SARSA engine's resets: :data:`START_REST` (the paper: hanging at rest, all
    zero) or :data:`START_GYMNASIUM` (every variable ~ U[-0.1, 0.1))."""
    if start == START_REST:
        return np.zeros(4)
    return rng.uniform(-0.1, 0.1, 4)


class AcrobotEnv(gym.Env):
    """
    ## Description

    The Acrobot task of Rafati & Noelle (*Learning sparse representations in
    reinforcement learning*, section "The Acrobot task"), after Sutton (1996): a
    two-link pendulum hanging from a bar, with torque only at the joint between the
    links, must swing its tip above the bar by one link length.

    ## Action Space

    `Discrete(3)`, the torque tau on the second joint:

    | Num | tau  |
    |-----|------|
    | 0   | -1   |
    | 1   | 0    |
    | 2   | +1   |

    ## Observation Space

    `Box(float32)` of the state itself, s = (theta1, theta2, theta1', theta2'):

    | Num | Observation                    | Min    | Max   |
    |-----|--------------------------------|--------|-------|
    | 0   | theta1 (link 1 from vertical)  | -pi    | pi    |
    | 1   | theta2 (link 2 from link 1)    | -pi    | pi    |
    | 2   | theta1' (rad/s)                | -4 pi  | 4 pi  |
    | 3   | theta2' (rad/s)                | -9 pi  | 9 pi  |

    theta1 = 0 is hanging straight down; angles are wrapped to [-pi, pi) (the input
    code needs a range, NOTES.md). The state is held in float64.

    ## Transition Dynamics

    The paper's equations of motion with m1 = m2 = 1, l1 = l2 = 1, lc1 = lc2 = 0.5,
    I1 = I2 = 1, g = 9.8:

        theta1'' = -(d2 theta2'' + phi1) / d1
        theta2'' = (tau + d2 / d1 phi1 - phi2) / (m2 lc2^2 + I2 - d2^2 / d1)
        d1   = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos theta2) + I1 + I2
        d2   = m2 (lc2^2 + l1 lc2 cos theta2) + I2
        phi1 = -m2 l1 lc2 theta2'^2 sin theta2 - 2 m2 l1 lc2 theta2' theta1' sin theta2
               + (m1 lc1 + m2 l1) g cos(theta1 - pi/2) + phi2
        phi2 = m2 lc2 g cos(theta1 + theta2 - pi/2)

    This is the printed system corrected as NOTES.md says, i.e. Sutton's (1996) form
    (`dynamics="sutton1996"`, Gymnasium's `book_or_nips="nips"`): the printed d1 lacks
    terms and the printed theta2'' carries a spurious leading minus. The printed phi1
    also reads theta1'^2 in its first term; Sutton (1996), the book, Gymnasium and the
    authors' code all have theta2'^2 (the Coriolis term of joint 1), which is used here.
    `dynamics="book"` adds `- m2 l1 lc2 theta1'^2 sin theta2` to the numerator of
    theta2'' as in Sutton & Barto's book, Gymnasium's default and the authors' code.

    One action lasts 0.2 s (5 Hz) and is integrated in 4 sub-steps of dt = 0.05 s.
    After every sub-step the velocities are bounded to [-4 pi, 4 pi] and
    [-9 pi, 9 pi] and the angles wrapped.

    - `integrator="euler"` (default; the authors' code): semi-implicit Euler, the
      accelerations evaluated at the sub-step's start, the velocities updated and
      bounded first, then the angles advanced with the new velocities.
    - `integrator="rk4"`: one classical Runge-Kutta step per sub-step.

    ## Rewards

    `-1` per step, `0` on the step that reaches the goal.

    ## Starting State

    - `start="rest"` (default, the paper): hanging straight down at rest, (0, 0, 0, 0).
    - `start="gymnasium"`: every variable ~ U[-0.1, 0.1), as Gymnasium's Acrobot-v1.

    `reset(options={"state": (theta1, theta2, theta1', theta2')})` starts elsewhere.

    ## Episode End

    1. Termination: the tip is above the bar by one link length,
       `-cos(theta1) - cos(theta1 + theta2) > 1`.
    2. Truncation: `max_steps` (the paper's T = 2000) steps have been taken.

    `info["is_success"]` is True on the step that reaches the goal, False otherwise.

    ## Arguments

    - `max_steps=2000`: the episode cap T.
    - `dynamics="sutton1996"` or `"book"` (see above).
    - `integrator="euler"` or `"rk4"` (see above).
    - `start="rest"` or `"gymnasium"` (see above).
    - `render_mode=None` or `"rgb_array"`: the two links, the bar and the goal line.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    LINK_LENGTH_1, LINK_LENGTH_2 = LINK_LENGTH_1, LINK_LENGTH_2
    LINK_MASS_1, LINK_MASS_2 = LINK_MASS_1, LINK_MASS_2
    LINK_COM_POS_1, LINK_COM_POS_2 = LINK_COM_POS_1, LINK_COM_POS_2
    LINK_MOI_1, LINK_MOI_2 = LINK_MOI_1, LINK_MOI_2
    GRAVITY = GRAVITY
    MAX_VEL_1, MAX_VEL_2 = MAX_VEL_1, MAX_VEL_2
    TORQUES = TORQUES
    DT, SUBSTEPS, GOAL_HEIGHT = DT, SUBSTEPS, GOAL_HEIGHT

    STEP_REWARD, GOAL_REWARD = STEP_REWARD, GOAL_REWARD

    DYNAMICS = ("sutton1996", "book")
    INTEGRATORS = ("euler", "rk4")
    START_DISTRIBUTIONS = ("rest", "gymnasium")

    def __init__(
        self,
        render_mode: str | None = None,
        max_steps: int = 2000,
        dynamics: str = "sutton1996",
        integrator: str = "euler",
        start: str = "rest",
    ) -> None:
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        if dynamics not in self.DYNAMICS:
            raise ValueError(f"dynamics must be one of {list(self.DYNAMICS)}, got {dynamics!r}")
        if integrator not in self.INTEGRATORS:
            raise ValueError(f"integrator must be one of {list(self.INTEGRATORS)}, got {integrator!r}")
        if start not in self.START_DISTRIBUTIONS:
            raise ValueError(f"start must be one of {list(self.START_DISTRIBUTIONS)}, got {start!r}")
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.max_steps = int(max_steps)
        self.dynamics = dynamics
        self.integrator = integrator
        self.start = start

        high = np.array([math.pi, math.pi, self.MAX_VEL_1, self.MAX_VEL_2], dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)

        self.state: np.ndarray | None = None  # (theta1, theta2, theta1', theta2'), float64
        self._elapsed_steps = 0

    # ---------------------------------------------------------------- physics
    def accelerations(self, state: Sequence[float] | np.ndarray, torque: float) -> tuple[float, float]:
        """(theta1'', theta2'') at ``state`` under ``torque`` on the second joint."""
        th1, th2, dth1, dth2 = (float(v) for v in state)
        return equations_of_motion(th1, th2, dth1, dth2, float(torque), self.dynamics == "book")

    def integrate(self, state: Sequence[float] | np.ndarray, torque: float) -> np.ndarray:
        """The state one action (``SUBSTEPS`` x ``DT``) after ``state`` under ``torque``."""
        s = np.asarray(state, dtype=np.float64)
        return integrate(s, float(torque), self.dynamics == "book", self.integrator == "rk4")

    @classmethod
    def tip_height(cls, state: Sequence[float] | np.ndarray) -> float:
        """Height of the tip above the bar: -l1 cos(theta1) - l2 cos(theta1 + theta2)."""
        return tip_height(float(state[0]), float(state[1]))

    @classmethod
    def is_goal(cls, state: Sequence[float] | np.ndarray) -> bool:
        return bool(cls.tip_height(state) > cls.GOAL_HEIGHT)

    # --------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        state = (options or {}).get("state")
        if state is not None:
            s = np.array(_bound_and_wrap(*(float(v) for v in np.reshape(state, 4))))
            if self.is_goal(s):
                raise ValueError(f"state must not be a goal state, got {state!r}")
        else:
            s = _python(start_state)(self.np_random, self.START_DISTRIBUTIONS.index(self.start))
        self.state = s
        self._elapsed_steps = 0
        return self.state.astype(np.float32), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in {{0, 1, 2}}, got {action!r}")
        if self.state is None:
            raise RuntimeError("Call reset() before step()")
        self.state = self.integrate(self.state, self.TORQUES[int(action)])
        terminated = self.is_goal(self.state)
        reward = self.GOAL_REWARD if terminated else self.STEP_REWARD
        self._elapsed_steps += 1
        truncated = not terminated and self._elapsed_steps >= self.max_steps
        return self.state.astype(np.float32), reward, terminated, bool(truncated), {"is_success": terminated}

    # ------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn('render() called without render_mode; use render_mode="rgb_array"')
            return None
        fig = new_figure()
        ax = fig.add_axes((0.02, 0.02, 0.96, 0.9))
        reach = self.LINK_LENGTH_1 + self.LINK_LENGTH_2 + 0.2
        ax.axhline(self.GOAL_HEIGHT, color="tab:green", ls="--", lw=1)
        ax.plot([-reach, reach], [0, 0], color="0.6", lw=1)
        if self.state is not None:
            th1, th2 = float(self.state[0]), float(self.state[1])
            elbow = (self.LINK_LENGTH_1 * math.sin(th1), -self.LINK_LENGTH_1 * math.cos(th1))
            tip = (
                elbow[0] + self.LINK_LENGTH_2 * math.sin(th1 + th2),
                elbow[1] - self.LINK_LENGTH_2 * math.cos(th1 + th2),
            )
            ax.plot([0, elbow[0], tip[0]], [0, elbow[1], tip[1]], "-", color="tab:blue", lw=6, solid_capstyle="round")
            ax.scatter([0, elbow[0]], [0, elbow[1]], s=60, c="gold", edgecolors="k", zorder=3)
            ax.set_title(f"Acrobot  tip height = {self.tip_height(self.state):+.2f}", fontsize=9)
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.set_axis_off()
        return figure_to_rgb(fig)
