"""The Puddle-world task of Rafati & Noelle, section "The Puddle-world task"."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numba import njit

from sb3_kwta.envs._numba import python as _python
from sb3_kwta.envs._render import check_render_mode, figure_to_rgb, new_figure

#: A grid cell: (column index i, row index j), position (x, y) = (i, j) * step_size.
Cell = tuple[int, int]

# Positions within this distance count as equal (goal line, puddle edge, grid snapping).
_TOL = 1e-9


@njit(cache=True)
def start_index(rng, n_starts):
    """Which of the ``n_starts`` start cells an episode starts in, drawn from ``rng`` (the env's
    ``np_random``): :meth:`PuddleWorldEnv.reset`'s draw, and the compiled SARSA engine's at the
    resets inside a stretch (:func:`sb3_kwta.envs.array_vec_env.reset_env`)."""
    return rng.integers(0, n_starts)


@dataclass(frozen=True)
class Puddle:
    """A capsule-shaped puddle: every point closer than ``radius`` to the segment
    from ``start`` to ``end``."""

    start: tuple[float, float]
    end: tuple[float, float]
    radius: float = 0.1

    def distance_to_axis(self, x: float, y: float) -> float:
        """Euclidean distance from (x, y) to the puddle's central segment."""
        (x0, y0), (x1, y1) = self.start, self.end
        dx, dy = x1 - x0, y1 - y0
        length2 = dx * dx + dy * dy
        t = 0.0 if length2 == 0.0 else ((x - x0) * dx + (y - y0) * dy) / length2
        t = min(max(t, 0.0), 1.0)
        return math.hypot(x - (x0 + t * dx), y - (y0 + t * dy))

    def depth(self, x: float, y: float) -> float:
        """Distance from (x, y) to the puddle's edge: positive inside, negative outside."""
        return self.radius - self.distance_to_axis(x, y)


@dataclass(frozen=True)
class PuddleLayout:
    """Where the puddles and the goal are. The goal region is ``x + y >= goal_sum``."""

    puddles: tuple[Puddle, ...]
    goal_sum: float
    description: str


#: The layouts selectable with ``PuddleWorldEnv(layout=...)``.
PUDDLE_LAYOUTS: dict[str, PuddleLayout] = {
    # The authors' 2015 Matlab code, which produced the published results.
    "rafati2015": PuddleLayout(
        puddles=(
            Puddle(start=(0.3, 0.7), end=(0.65, 0.7), radius=0.1),
            Puddle(start=(0.45, 0.4), end=(0.45, 0.8), radius=0.1),
        ),
        goal_sum=2.0,
        description="Rafati & Noelle's code: goal is the single corner (1, 1)",
    ),
    # Sutton (1996), the layout most other implementations use.
    "sutton1996": PuddleLayout(
        puddles=(
            Puddle(start=(0.1, 0.75), end=(0.45, 0.75), radius=0.1),
            Puddle(start=(0.45, 0.4), end=(0.45, 0.8), radius=0.1),
        ),
        goal_sum=1.9,
        description="Sutton (1996): goal is the triangle x + y >= 1.9",
    ),
}


class PuddleWorldEnv(gym.Env):
    """
    ## Description

    The Puddle-world task of Rafati & Noelle (*Learning sparse representations in
    reinforcement learning*, section "The Puddle-world task"), after Sutton (1996).
    An agent in the unit square moves North, South, East or West by 0.05 per step
    and must reach the goal in the north-east corner while avoiding two
    capsule-shaped "puddles" that punish it in proportion to how deep inside it is.

    Positions live on the paper's 21 x 21 grid (0, 0.05, ..., 1 on each axis). The
    environment holds the integer grid indices of the agent, so positions stay exact
    however many steps are taken. The moves are deterministic, which makes the task a
    finite MDP of 441 states; :meth:`transition` gives its transition and reward
    function and `sb3_kwta.paper.optimum` solves it exactly.

    ## Action Space

    `Discrete(4)`:

    | Num | Action | Move          |
    |-----|--------|---------------|
    | 0   | North  | y + step_size |
    | 1   | South  | y - step_size |
    | 2   | East   | x + step_size |
    | 3   | West   | x - step_size |

    ## Observation Space

    `Box(low=[0, 0], high=[1, 1], dtype=float32)`: the agent's position (x, y).

    ## Rewards

    After the move, checked in this order (the authors' code, see NOTES.md):

    1. `0` if the agent reached the goal (the episode terminates);
    2. `min(-400 * d, -1)` if the agent is inside a puddle, where `d` is its distance
       to the puddle's edge (radius minus distance to the puddle's segment); where the
       two puddles overlap the deeper one (larger `d`) counts. A point exactly on the
       edge is outside;
    3. `-2` if the move would have left the square; the agent then stays put;
    4. `-1` otherwise.

    ## Starting State

    Uniformly random over the grid positions outside the goal (puddle positions
    included: the paper places the agent "in a random state"). A fixed start can be
    given with `reset(options={"start": (x, y)})`; it must lie on the grid (when
    `noise_std == 0`) and outside the goal.

    ## Episode End

    1. Termination: the agent reaches the goal.
    2. Truncation: `max_steps` (the paper's T = 80) steps have been taken.

    `info["is_success"]` is True on the step that reaches the goal and False on every
    other step; `info["hit_wall"]` tells whether the move would have left the square.

    ## Arguments

    - `layout="rafati2015"`: the puddles and goal (`PUDDLE_LAYOUTS`):
      - `"rafati2015"` (default; the authors' code, which produced the published
        results): puddles of radius 0.1 around the segments (0.3, 0.7)-(0.65, 0.7) and
        (0.45, 0.4)-(0.45, 0.8); the goal is the single corner (1, 1).
      - `"sutton1996"`: puddles of radius 0.1 around (0.1, 0.75)-(0.45, 0.75) and
        (0.45, 0.4)-(0.45, 0.8); the goal is the region x + y >= 1.9, which on the
        21 x 21 grid is the six cells with i + j >= 38: (1, 1), (1, 0.95), (0.95, 1),
        (1, 0.9), (0.95, 0.95), (0.9, 1).
    - `step_size=0.05`: length of a move; 1 / step_size must be a whole number (the
      grid then has 1 / step_size + 1 positions per axis).
    - `max_steps=80`: the episode cap T (truncation).
    - `noise_std=0.0`: standard deviation of Gaussian noise added to each coordinate
      of every move (Sutton 1996 uses 0.01). With noise the position is continuous:
      the noisy move is clipped to the square, and the -2 is given whenever the
      noise-free move would have left the square. With the corner goal of
      `"rafati2015"` a noisy agent reaches the goal only when clipping puts it exactly
      at (1, 1); `"sutton1996"` is the usual noisy task. :meth:`transition` and the
      exact optimum describe only the noise-free task.
    - `render_mode=None` or `"rgb_array"`: the puddle map, the goal, the episode's
      trajectory and the agent.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    GOAL_REWARD = 0.0
    STEP_REWARD = -1.0
    WALL_REWARD = -2.0
    PUDDLE_PENALTY = 400.0  #: reward -PUDDLE_PENALTY * d inside a puddle

    ACTION_NAMES = ("North", "South", "East", "West")
    #: Grid displacement (di, dj) of each action.
    MOVES: tuple[Cell, ...] = ((0, 1), (0, -1), (1, 0), (-1, 0))

    # set in __init__; declared here for the type checker
    layout_name: str
    layout: PuddleLayout
    puddles: tuple[Puddle, ...]
    _n: int
    step_size: float
    grid_size: int
    max_steps: int
    noise_std: float
    _elapsed_steps: int
    _start_cells: list[Cell]

    def __init__(
        self,
        render_mode: str | None = None,
        layout: str = "rafati2015",
        step_size: float = 0.05,
        max_steps: int = 80,
        noise_std: float = 0.0,
    ) -> None:
        if layout not in PUDDLE_LAYOUTS:
            raise ValueError(f"layout must be one of {list(PUDDLE_LAYOUTS)}, got {layout!r}")
        if not (isinstance(step_size, numbers.Real) and 0.0 < step_size <= 1.0):
            raise ValueError(f"step_size must be a number in (0, 1], got {step_size!r}")
        n_moves = round(1.0 / step_size)
        if abs(n_moves * step_size - 1.0) > _TOL:
            raise ValueError(f"step_size must divide 1 into a whole number of moves, got {step_size!r}")
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        if not (isinstance(noise_std, numbers.Real) and math.isfinite(noise_std) and noise_std >= 0.0):
            raise ValueError(f"noise_std must be a finite number >= 0, got {noise_std!r}")

        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.layout_name = layout
        self.layout = PUDDLE_LAYOUTS[layout]
        self.puddles = self.layout.puddles
        self._n = n_moves  # moves per side: positions are i / n, i = 0..n
        self.step_size = 1.0 / n_moves
        self.grid_size = n_moves + 1
        self.max_steps = int(max_steps)
        self.noise_std = float(noise_std)

        self.action_space = spaces.Discrete(4)
        self.observation_space = spaces.Box(low=0.0, high=1.0, shape=(2,), dtype=np.float32)

        self._cell: Cell | None = None  # exact grid state (noise_std == 0)
        self._xy: np.ndarray | None = None  # continuous state (noise_std > 0)
        self._elapsed_steps = 0
        self._trajectory: list[tuple[float, float]] = []
        self._start_cells = [c for c in self.grid_cells() if not self.is_goal_cell(c)]

    # ----------------------------------------------------------------- the grid
    def grid_cells(self) -> list[Cell]:
        """Every grid cell (i, j), in the order of :meth:`grid_positions`."""
        return [(i, j) for i in range(self.grid_size) for j in range(self.grid_size)]

    def grid_positions(self) -> np.ndarray:
        """Coordinates of every grid cell, shape ``(grid_size**2, 2)``, float64.

        Row ``k = i * grid_size + j`` is cell (i, j) at (x, y) = (i, j) * step_size.
        """
        return np.array([self.position_of(c) for c in self.grid_cells()], dtype=np.float64)

    def position_of(self, cell: Cell) -> tuple[float, float]:
        """The (x, y) coordinates of a grid cell."""
        i, j = cell
        return (i / self._n, j / self._n)

    def cell_of(self, x: float, y: float) -> Cell:
        """The grid cell at (x, y); raises ValueError if (x, y) is not a grid position."""
        i, j = round(x * self._n), round(y * self._n)
        if (
            not (0 <= i < self.grid_size and 0 <= j < self.grid_size)
            or max(abs(x * self._n - i), abs(y * self._n - j)) > 1e-6
        ):
            raise ValueError(f"({x}, {y}) is not a grid position (step_size={self.step_size})")
        return (i, j)

    # --------------------------------------------------------- rewards and goal
    def is_goal(self, x: float, y: float) -> bool:
        """Whether (x, y) lies in the goal region ``x + y >= layout.goal_sum``."""
        return bool(x + y >= self.layout.goal_sum - _TOL)

    def is_goal_cell(self, cell: Cell) -> bool:
        return self.is_goal(*self.position_of(cell))

    def puddle_depth(self, x: float, y: float) -> float:
        """Distance d from (x, y) to the edge of the deepest puddle containing it, else 0."""
        depth = max(p.depth(x, y) for p in self.puddles)
        return depth if depth > _TOL else 0.0

    def is_in_puddle(self, x: float, y: float) -> bool:
        return self.puddle_depth(x, y) > 0.0

    def reward_at(self, x: float, y: float, hit_wall: bool = False) -> float:
        """Reward for arriving at (x, y); ``hit_wall`` if the move tried to leave the square.

        The one reward function, shared by :meth:`step`, :meth:`transition` and the
        exact optimum. Checked in order: goal, puddle, wall, ordinary step.
        """
        if self.is_goal(x, y):
            return self.GOAL_REWARD
        depth = self.puddle_depth(x, y)
        if depth > 0.0:
            return min(-self.PUDDLE_PENALTY * depth, self.STEP_REWARD)
        if hit_wall:
            return self.WALL_REWARD
        return self.STEP_REWARD

    def transition(self, cell: Cell, action: int) -> tuple[Cell, float, bool]:
        """The noise-free move from ``cell``: ``(next_cell, reward, terminated)``.

        A move that would leave the square leaves the agent in ``cell``.
        """
        di, dj = self.MOVES[int(action)]
        i, j = cell[0] + di, cell[1] + dj
        hit_wall = not (0 <= i < self.grid_size and 0 <= j < self.grid_size)
        next_cell: Cell = tuple(cell) if hit_wall else (i, j)  # type: ignore[assignment]  # a cell is a pair
        x, y = self.position_of(next_cell)
        return next_cell, self.reward_at(x, y, hit_wall), self.is_goal(x, y)

    # --------------------------------------------------------------- gym API
    @property
    def position(self) -> tuple[float, float]:
        """The agent's current (x, y)."""
        if self._cell is not None:
            return self.position_of(self._cell)
        if self._xy is None:
            raise RuntimeError("Call reset() before using the environment")
        return (float(self._xy[0]), float(self._xy[1]))

    def _obs(self) -> np.ndarray:
        return np.array(self.position, dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        start = (options or {}).get("start")
        if start is None:
            cell = self._start_cells[_python(start_index)(self.np_random, len(self._start_cells))]
            xy = self.position_of(cell)
        else:
            xy = (float(start[0]), float(start[1]))
            if not (0.0 <= xy[0] <= 1.0 and 0.0 <= xy[1] <= 1.0):
                raise ValueError(f"start must lie in [0, 1]^2, got {start!r}")
            if self.is_goal(*xy):
                raise ValueError(f"start must lie outside the goal, got {start!r}")
            cell = self.cell_of(*xy) if self.noise_std == 0.0 else None  # type: ignore[assignment]  # None only with noise, where the cell is not used
        if self.noise_std == 0.0:
            self._cell, self._xy = cell, None
        else:
            self._cell, self._xy = None, np.array(xy, dtype=np.float64)
        self._elapsed_steps = 0
        self._trajectory = [self.position]
        return self._obs(), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in {{0, 1, 2, 3}}, got {action!r}")
        if self._cell is None and self._xy is None:
            raise RuntimeError("Call reset() before step()")
        action = int(action)
        if self.noise_std == 0.0:
            old = self._cell
            self._cell, reward, terminated = self.transition(old, action)
            hit_wall = self._cell == old
        else:
            move = np.array(self.MOVES[action], dtype=np.float64) * self.step_size
            target = self._xy + move
            hit_wall = bool(np.any(target < -_TOL) or np.any(target > 1.0 + _TOL))
            noisy = target + self.noise_std * self.np_random.normal(size=2)
            self._xy = np.clip(noisy, 0.0, 1.0)
            x, y = self.position
            reward, terminated = self.reward_at(x, y, hit_wall), self.is_goal(x, y)
        self._elapsed_steps += 1
        truncated = not terminated and self._elapsed_steps >= self.max_steps
        self._trajectory.append(self.position)
        info = {"is_success": bool(terminated), "hit_wall": bool(hit_wall)}
        return self._obs(), float(reward), bool(terminated), bool(truncated), info

    # ------------------------------------------------------------- rendering
    def puddle_map(self, resolution: int = 201) -> np.ndarray:
        """Reward of an ordinary arrival (no wall) on a ``resolution``^2 lattice of the
        square, indexed ``[row = y, column = x]`` with y increasing with the row."""
        axis = np.linspace(0.0, 1.0, resolution)
        return np.array([[self.reward_at(x, y) for x in axis] for y in axis])

    def draw(self, ax: Any, trajectory: list[tuple[float, float]] | None = None) -> None:
        """Draw the puddle map, the goal and a trajectory on a matplotlib ``ax``."""
        if not hasattr(self, "_map_cache"):
            self._map_cache = self.puddle_map()
        ax.imshow(self._map_cache, origin="lower", extent=(0, 1, 0, 1), cmap="Blues_r", vmin=-40, vmax=0)
        goal = [(c, self.position_of(c)) for c in self.grid_cells() if self.is_goal_cell(c)]
        ax.scatter(
            [p[0] for _, p in goal],
            [p[1] for _, p in goal],
            marker="*",
            s=220,
            c="gold",
            edgecolors="k",
            zorder=3,
            label="goal",
        )
        if trajectory:
            xs, ys = zip(*trajectory)
            ax.plot(xs, ys, "-", color="tab:red", lw=1.5, zorder=4)
            ax.scatter(xs[:1], ys[:1], marker="s", s=50, c="tab:green", edgecolors="k", zorder=5, label="start")
            ax.scatter(xs[-1:], ys[-1:], marker="o", s=70, c="tab:red", edgecolors="k", zorder=5, label="agent")
        ax.set_xlim(-0.03, 1.03)
        ax.set_ylim(-0.03, 1.03)
        ax.set_aspect("equal")
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_title(f"Puddle world ({self.layout_name})")

    def render(self):
        if self.render_mode is None:
            gym.logger.warn('render() called without render_mode; use render_mode="rgb_array"')
            return None
        fig = new_figure()
        ax = fig.add_axes((0.12, 0.1, 0.85, 0.82))
        self.draw(ax, self._trajectory if (self._cell is not None or self._xy is not None) else None)
        return figure_to_rgb(fig)
