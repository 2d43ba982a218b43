"""The Mountain-car task of Rafati & Noelle, section "The Mountain-car task"."""

from __future__ import annotations

import math
import numbers
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numba import njit

from sb3_kwta.envs._numba import python as _python
from sb3_kwta.envs._render import check_render_mode, figure_to_rgb, new_figure

MIN_POSITION = -1.2
MAX_POSITION = 0.5
MAX_SPEED = 0.07
GOAL_POSITION = 0.5
GRAVITY = 0.0025
HILL_FREQUENCY = 3.0  #: the hill is sin(3 x); its slope enters as cos(3 x)
STEP_REWARD = -1.0
GOAL_REWARD = 0.0


@njit(cache=True)
def mountain_car_step(
    x: float,
    v: float,
    action: int,
    force: float,
    min_position: float = MIN_POSITION,
    max_position: float = MAX_POSITION,
) -> tuple[float, float, bool]:
    """The paper's equations for one action ``a = action - 1`` from ``(x, v)``: ``(x', v', at goal)``.

    The one definition of the dynamics: :meth:`MountainCarEnv.step`, the array VecEnv and the
    compiled SARSA engine all call it. ``min_position`` (the inelastic wall) and
    ``max_position`` are the paper's -1.2 and 0.5 by default; the authors' code uses -1.5
    and 0.6 (the goal stays at 0.5).
    """
    acceleration = force * (action - 1) - GRAVITY * math.cos(HILL_FREQUENCY * x)
    v = min(max(v + acceleration, -MAX_SPEED), MAX_SPEED)
    x = min(max(x + v, min_position), max_position)
    if x == min_position and v < 0.0:
        v = 0.0  # inelastic left wall
    return x, v, x >= GOAL_POSITION


#: Start distributions of :func:`start_state`, in ``MountainCarEnv.START_DISTRIBUTIONS``'s order.
START_UNIFORM, START_GYMNASIUM, START_GRID = range(3)


@njit(cache=True)
def start_state(rng, start, min_position, max_position, n_bins):
    """A start ``(x, v)`` drawn from ``rng`` (the env's ``np_random``): the one definition of the
    start distributions, for :meth:`MountainCarEnv.reset` and for the compiled SARSA engine's
    resets inside a stretch (:func:`sb3_kwta.envs.array_vec_env.reset_env`).

    ``start``: :data:`START_UNIFORM` (the paper: x ~ U[min_position, 0.5), v ~ U[-0.07, 0.07)),
    :data:`START_GYMNASIUM` (x ~ U[-0.6, -0.4), v = 0) or :data:`START_GRID` (a random point of
    the code's grid of ``n_bins + 1`` centres per variable, x below the goal).
    """
    if start == START_UNIFORM:
        x = rng.uniform(min_position, min(max_position, GOAL_POSITION))
        return x, rng.uniform(-MAX_SPEED, MAX_SPEED)
    if start == START_GRID:
        xs = np.linspace(min_position, max_position, n_bins + 1)
        vs = np.linspace(-MAX_SPEED, MAX_SPEED, n_bins + 1)
        xs = xs[xs < GOAL_POSITION]
        x = xs[rng.integers(0, xs.shape[0])]
        return x, vs[rng.integers(0, vs.shape[0])]
    return rng.uniform(-0.6, -0.4), 0.0


class MountainCarEnv(gym.Env):
    """
    ## Description

    The Mountain-car task of Rafati & Noelle (*Learning sparse representations in
    reinforcement learning*, section "The Mountain-car task"), after Moore (1990) and
    Sutton (1996): an underpowered car in a valley must first back up the left slope
    and then use gravity and its engine to climb to the goal on the right hill.

    ## Action Space

    `Discrete(3)`; the throttle is `a = action - 1`:

    | Num | Action   | a  |
    |-----|----------|----|
    | 0   | backward | -1 |
    | 1   | neutral  | 0  |
    | 2   | forward  | +1 |

    ## Observation Space

    `Box(low=[-1.2, -0.07], high=[0.5, 0.07], dtype=float32)`:

    | Num | Observation  | Min   | Max  |
    |-----|--------------|-------|------|
    | 0   | position x   | -1.2  | 0.5  |
    | 1   | velocity x'  | -0.07 | 0.07 |

    The state is held in float64; only the observation is float32.

    ## Transition Dynamics

    The paper's equations, with `bound` clipping to the limits above:

        v_{t+1} = bound(v_t + force * a_t - gravity * cos(3 x_t))
        x_{t+1} = bound(x_t + v_{t+1})

    with `force = 0.001` and `gravity = 0.0025`. The paper prints 0.0001 for the force;
    that is a typo (the authors' code, Sutton & Barto and Gymnasium use 0.001, and with
    0.0001 the car cannot leave the valley: see NOTES.md), so `force` is an argument.
    The left wall is inelastic: if `x_{t+1} == -1.2` after bounding and
    `v_{t+1} < 0`, then `v_{t+1} = 0` (Gymnasium's rule; the authors' code zeroes the
    velocity whenever `x_{t+1} <= -1.2`, which gives the same states). Inside
    x < 0.5 these are exactly the dynamics of Gymnasium's `MountainCar-v0`, whose
    position bound is 0.6 instead of 0.5.

    ## Rewards

    `-1` per step, `0` on the step that reaches the goal. No extra penalty for the wall.

    ## Starting State

    - `start="uniform"` (default, the paper): x ~ U[-1.2, 0.5), v ~ U[-0.07, 0.07),
      uniformly over the whole state box (never at the goal).
    - `start="gymnasium"`: x ~ U[-0.6, -0.4), v = 0, as Gymnasium's `MountainCar-v0`.
    - `start="grid"`: a random point of the input code's grid (`n_bins + 1` centres per
      variable over the position and velocity ranges) with x < 0.5, as the authors' code
      (`initializeState.m`; their grid points at or beyond the goal give empty episodes, which
      are skipped here).

    `reset(options={"state": (x, v)})` starts from a given state inside the box with
    x < 0.5.

    ## Episode End

    1. Termination: x >= 0.5 (the goal).
    2. Truncation: `max_steps` (the paper's T = 3000) steps have been taken.

    `info["is_success"]` is True on the step that reaches the goal, False otherwise.

    ## Arguments

    - `max_steps=3000`: the episode cap T.
    - `force=0.001`: engine force (see above for the paper's typo).
    - `start="uniform"`: the start distribution (see above).
    - `min_position=-1.2`, `max_position=0.5`: the position range, the left wall at
      `min_position`, and the observation space (hence the input code's range). The
      authors' code (commit a70aebe, `main_MountainCar.m`) uses `-1.5` and `0.6`; the goal
      stays at 0.5 either way.
    - `n_bins=60`: only for `start="grid"`, the grid's bins per variable.
    - `render_mode=None` or `"rgb_array"`: the hill, the goal flag and the car.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    MIN_POSITION = MIN_POSITION
    MAX_POSITION = MAX_POSITION
    MAX_SPEED = MAX_SPEED
    GOAL_POSITION = GOAL_POSITION
    GRAVITY = GRAVITY
    HILL_FREQUENCY = HILL_FREQUENCY

    STEP_REWARD = STEP_REWARD
    GOAL_REWARD = GOAL_REWARD

    START_DISTRIBUTIONS = ("uniform", "gymnasium", "grid")

    # set in __init__; declared here for the type checker
    min_position: float
    max_position: float
    n_bins: int
    max_steps: int
    force: float
    start: str
    _elapsed_steps: int

    def __init__(
        self,
        render_mode: str | None = None,
        max_steps: int = 3000,
        force: float = 0.001,
        start: str = "uniform",
        min_position: float = MIN_POSITION,
        max_position: float = MAX_POSITION,
        n_bins: int = 60,
    ) -> None:
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        if not (isinstance(force, numbers.Real) and math.isfinite(force) and force > 0.0):
            raise ValueError(f"force must be a finite number > 0, got {force!r}")
        if start not in self.START_DISTRIBUTIONS:
            raise ValueError(f"start must be one of {list(self.START_DISTRIBUTIONS)}, got {start!r}")
        if not (
            isinstance(min_position, numbers.Real)
            and isinstance(max_position, numbers.Real)
            and min_position < -0.5 < self.GOAL_POSITION <= max_position
        ):
            raise ValueError(
                f"need min_position < -0.5 < goal {self.GOAL_POSITION} <= max_position, got {min_position!r}, {max_position!r}"
            )
        if isinstance(n_bins, bool) or not isinstance(n_bins, (int, np.integer)) or n_bins < 1:
            raise ValueError(f"n_bins must be an integer >= 1, got {n_bins!r}")
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.min_position = float(min_position)
        self.max_position = float(max_position)
        self.n_bins = int(n_bins)
        self.max_steps = int(max_steps)
        self.force = float(force)
        self.start = start

        self.low = np.array([self.min_position, -self.MAX_SPEED], dtype=np.float32)
        self.high = np.array([self.max_position, self.MAX_SPEED], dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Box(self.low, self.high, dtype=np.float32)

        self.state: np.ndarray | None = None  # (x, v), float64
        self._elapsed_steps = 0
        self._trajectory: list[tuple[float, float]] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        state = (options or {}).get("state")
        if state is not None:
            x, v = float(state[0]), float(state[1])
            if not (self.min_position <= x < self.GOAL_POSITION and abs(v) <= self.MAX_SPEED):
                raise ValueError(f"state must satisfy {self.min_position} <= x < 0.5 and |v| <= 0.07, got {state!r}")
        else:
            x, v = _python(start_state)(
                self.np_random,
                self.START_DISTRIBUTIONS.index(self.start),
                self.min_position,
                self.max_position,
                self.n_bins,
            )
        self.state = np.array([x, v], dtype=np.float64)
        self._elapsed_steps = 0
        self._trajectory = [(float(x), float(v))]
        return self.state.astype(np.float32), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in {{0, 1, 2}}, got {action!r}")
        if self.state is None:
            raise RuntimeError("Call reset() before step()")
        x, v, terminated = mountain_car_step(
            float(self.state[0]), float(self.state[1]), int(action), self.force, self.min_position, self.max_position
        )
        reward = self.GOAL_REWARD if terminated else self.STEP_REWARD
        self.state = np.array([x, v], dtype=np.float64)
        self._elapsed_steps += 1
        truncated = not terminated and self._elapsed_steps >= self.max_steps
        self._trajectory.append((x, v))
        return self.state.astype(np.float32), reward, terminated, bool(truncated), {"is_success": terminated}

    # ------------------------------------------------------------- rendering
    @classmethod
    def height(cls, x):
        """Height of the hill at x (the potential whose slope is cos(3 x))."""
        return np.sin(cls.HILL_FREQUENCY * np.asarray(x))

    def render(self):
        if self.render_mode is None:
            gym.logger.warn('render() called without render_mode; use render_mode="rgb_array"')
            return None
        fig = new_figure((480, 320))
        ax = fig.add_axes((0.02, 0.02, 0.96, 0.9))
        xs = np.linspace(self.MIN_POSITION, self.MAX_POSITION, 200)
        ax.fill_between(xs, self.height(xs), -1.2, color="0.85")
        ax.plot(xs, self.height(xs), "k-", lw=1.5)
        goal_y = float(self.height(self.GOAL_POSITION))
        ax.plot([self.GOAL_POSITION] * 2, [goal_y, goal_y + 0.35], "k-", lw=1)
        ax.fill(
            [self.GOAL_POSITION, self.GOAL_POSITION, self.GOAL_POSITION - 0.12],
            [goal_y + 0.35, goal_y + 0.22, goal_y + 0.285],
            color="gold",
        )
        if self.state is not None:
            x = float(self.state[0])
            ax.scatter([x], [float(self.height(x)) + 0.06], s=160, c="tab:red", edgecolors="k", zorder=3)
            ax.set_title(f"Mountain car  x = {x:+.3f}  v = {float(self.state[1]):+.4f}", fontsize=9)
        ax.set_xlim(self.MIN_POSITION - 0.05, self.MAX_POSITION + 0.15)
        ax.set_ylim(-1.2, 1.5)
        ax.set_axis_off()
        return figure_to_rgb(fig)
