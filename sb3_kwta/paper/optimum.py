"""Exact optimal values and policy of the noise-free puddle world.

With deterministic moves on the grid, puddle world is a finite MDP (441 states on
the paper's 21 x 21 grid), so its optimal action values are computed exactly by
value iteration,

    Q(s, a) = r(s, a) + gamma * V(s'(s, a))      (V = 0 at the goal, which is absorbing)
    V(s)    = max_a Q(s, a),

with the environment's own :meth:`PuddleWorldEnv.transition` (the same reward function
:meth:`PuddleWorldEnv.step` uses). The paper's evaluation compares each successful
greedy episode's return with "an optimal agent's"; :meth:`PuddleOptimum.rollout` gives
that return.

The episode cap T (``max_steps``, 80 in the paper) is not part of value iteration: V
and Q are the infinite-horizon values. The cap enters only :meth:`PuddleOptimum.rollout`,
which follows the greedy optimal policy from a start cell and stops, as the environment
does, after ``max_steps`` steps. For the paper's layouts every start's optimal path is
far shorter than 80 steps, so the cap never binds and the discounted return of a
rollout equals V at its start.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_kwta.envs.puddle_world import Cell, PuddleWorldEnv


@dataclass(frozen=True)
class OptimalRollout:
    """One episode of the greedy optimal policy."""

    cells: list[Cell]  #: visited cells, start first
    rewards: list[float]
    gamma: float
    reached_goal: bool

    @property
    def length(self) -> int:
        return len(self.rewards)

    @property
    def episode_return(self) -> float:
        """Undiscounted sum of rewards (what the paper's evaluation compares)."""
        return float(sum(self.rewards))

    @property
    def discounted_return(self) -> float:
        return float(sum(r * self.gamma**t for t, r in enumerate(self.rewards)))


@dataclass
class PuddleOptimum:
    """Optimal values of a noise-free puddle world, indexed by grid cell ``[i, j]``
    (x = i * step_size, y = j * step_size) as in :meth:`PuddleWorldEnv.position_of`."""

    V: np.ndarray  #: (G, G) optimal state values; 0 at goal cells
    Q: np.ndarray  #: (G, G, 4) optimal action values; 0 at goal cells
    policy: np.ndarray  #: (G, G) greedy action (lowest index among ties); -1 at goal cells
    gamma: float
    iterations: int  #: value-iteration sweeps until convergence
    env: PuddleWorldEnv = field(repr=False)

    @property
    def max_steps(self) -> int:
        return self.env.max_steps

    def value(self, start: tuple[float, float]) -> float:
        """V at the grid position ``start = (x, y)``."""
        return float(self.V[self.env.cell_of(*start)])

    def rollout(self, start: tuple[float, float], max_steps: int | None = None) -> OptimalRollout:
        """Follow the greedy optimal policy from position ``start = (x, y)`` until the
        goal or ``max_steps`` steps (default: the environment's cap T)."""
        cap = self.env.max_steps if max_steps is None else int(max_steps)
        cell = self.env.cell_of(*start)
        cells, rewards = [cell], []
        terminated = self.env.is_goal_cell(cell)
        while not terminated and len(rewards) < cap:
            cell, reward, terminated = self.env.transition(cell, int(self.policy[cell]))
            cells.append(cell)
            rewards.append(reward)
        return OptimalRollout(cells=cells, rewards=rewards, gamma=self.gamma, reached_goal=terminated)

    def optimal_return(self, start: tuple[float, float]) -> float:
        """Undiscounted return of the optimal agent from ``start`` within the cap T."""
        return self.rollout(start).episode_return

    def optimal_returns(self) -> np.ndarray:
        """(G, G) undiscounted optimal returns within the cap T from every start; NaN at goal cells."""
        out = np.full(self.V.shape, np.nan)
        for cell in self.env.grid_cells():
            if not self.env.is_goal_cell(cell):
                out[cell] = self.rollout(self.env.position_of(cell)).episode_return
        return out


def transition_tables(env: PuddleWorldEnv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The noise-free MDP as arrays over flat cell indices ``k = i * G + j``:
    ``next_state (N, 4)``, ``reward (N, 4)``, ``terminated (N, 4)``."""
    cells = env.grid_cells()
    g = env.grid_size
    next_state = np.zeros((len(cells), 4), dtype=np.int64)
    reward = np.zeros((len(cells), 4))
    terminated = np.zeros((len(cells), 4), dtype=bool)
    for k, cell in enumerate(cells):
        for a in range(4):
            (i, j), reward[k, a], terminated[k, a] = env.transition(cell, a)
            next_state[k, a] = i * g + j
    return next_state, reward, terminated


def value_iteration(
    backup: Callable[[np.ndarray], np.ndarray], terminal: np.ndarray, tol: float, max_iterations: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Iterate ``V <- max_a Q`` with ``Q = backup(V)`` (shape ``(n_states, n_actions)``) until no
    value changes by more than ``tol``; ``V = Q = 0`` at the ``terminal`` states.

    :return: ``V``, ``Q`` and the number of sweeps; RuntimeError after ``max_iterations`` sweeps
    """
    v = np.zeros(len(terminal))
    for iteration in range(1, max_iterations + 1):
        q = backup(v)
        q[terminal] = 0.0
        v_new = q.max(axis=1)
        change = np.max(np.abs(v_new - v))
        v = v_new
        if change <= tol:
            break
    else:
        raise RuntimeError(f"value iteration did not converge in {max_iterations} sweeps")
    q = backup(v)
    q[terminal] = 0.0
    return v, q, iteration


def puddle_world_optimum(
    env_or_kwargs: PuddleWorldEnv | Mapping[str, Any] | None = None,
    gamma: float = 0.99,
    tol: float = 1e-10,
    max_iterations: int = 100_000,
) -> PuddleOptimum:
    """Optimal V, Q and greedy policy of a noise-free puddle world by value iteration.

    :param env_or_kwargs: a :class:`PuddleWorldEnv` (wrappers are removed), or the
        keyword arguments to build one (``None``: the defaults, the paper's task).
    :param gamma: discount factor in (0, 1]; gamma = 1 is well defined because every
        reward before the goal is <= -1 and the goal is reachable from every cell.
    :param tol: stop when no value changes by more than ``tol`` in a sweep.
    :param max_iterations: give up (RuntimeError) after this many sweeps.
    """
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
    if env_or_kwargs is None or isinstance(env_or_kwargs, Mapping):
        env = PuddleWorldEnv(**dict(env_or_kwargs or {}))
    else:
        env = env_or_kwargs.unwrapped
    if not isinstance(env, PuddleWorldEnv):
        raise ValueError(f"env_or_kwargs must be a PuddleWorldEnv or its kwargs, got {type(env).__name__}")
    if env.noise_std != 0.0:
        raise ValueError(f"the exact optimum needs noise_std == 0, got noise_std={env.noise_std}")

    next_state, reward, terminated = transition_tables(env)
    goal = np.array([env.is_goal_cell(c) for c in env.grid_cells()])
    continuation = np.where(terminated, 0.0, gamma)

    v, q, iteration = value_iteration(lambda v: reward + continuation * v[next_state], goal, tol, max_iterations)
    policy = np.argmax(q, axis=1)
    policy[goal] = -1
    g = env.grid_size
    return PuddleOptimum(
        V=v.reshape(g, g),
        Q=q.reshape(g, g, 4),
        policy=policy.reshape(g, g),
        gamma=float(gamma),
        iterations=iteration,
        env=env,
    )
