"""A high-resolution tabular optimum of the mountain car, by value iteration.

The paper compares the learned ``max_a Q`` with "optimal Q-table results". Mountain
car has a continuous state, so the reference here is value iteration on a fine grid
over (x, v) with bilinear (barycentric on each rectangle) interpolation of V at the
successor state (the "interpolated MDP" of Munos & Moore; its values converge to the
true ones as the grid is refined):

    Q(s, a) = r(s, a) + gamma * (1 - terminated(s, a)) * sum_k w_k(s') V(g_k(s'))
    V(s)    = max_a Q(s, a)

with the environment's deterministic step (force 0.001, gravity 0.0025, bounds, the
inelastic left wall), reward -1 per step and 0 on reaching the goal x >= 0.5, which
ends the episode. The weights w_k are non-negative and sum to 1, so each sweep is a
gamma-contraction. Everything is vectorised with numpy: a 201 x 201 grid converges in
about a second.

The episode cap T is ignored (infinite-horizon values): optimal paths take at most
about 120 steps, far below T = 3000.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_kwta.analysis.optimum import value_iteration
from sb3_kwta.envs.mountain_car import MountainCarEnv


@dataclass
class MountainCarOptimum:
    """Optimal values on the grid ``xs x vs`` (``V[i, j]`` at ``(xs[i], vs[j])``)."""

    xs: np.ndarray
    vs: np.ndarray
    V: np.ndarray
    Q: np.ndarray  #: (n_x, n_v, 3)
    gamma: float
    iterations: int

    def grid_states(self) -> np.ndarray:
        """All grid states as rows (x, v), in the order of ``V.ravel()``."""
        x, v = np.meshgrid(self.xs, self.vs, indexing="ij")
        return np.stack([x.ravel(), v.ravel()], axis=1)

    def value(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """V interpolated bilinearly at arbitrary states."""
        idx, w = _bilinear(self.xs, self.vs, np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64))
        return (self.V.ravel()[idx] * w).sum(axis=-1)


def mountain_car_step(x: np.ndarray, v: np.ndarray, action: int, force: float = 0.001):
    """The environment's step, vectorised: ``(x', v', terminated)`` for action 0, 1, 2."""
    env = MountainCarEnv
    a = action - 1
    v = np.clip(v + force * a - env.GRAVITY * np.cos(env.HILL_FREQUENCY * x), -env.MAX_SPEED, env.MAX_SPEED)
    x = np.clip(x + v, env.MIN_POSITION, env.MAX_POSITION)
    v = np.where((x == env.MIN_POSITION) & (v < 0.0), 0.0, v)
    return x, v, x >= env.GOAL_POSITION


def _bilinear(xs: np.ndarray, vs: np.ndarray, x: np.ndarray, v: np.ndarray):
    """Flat indices (..., 4) and weights (..., 4) of bilinear interpolation on the grid."""
    nx, nv = len(xs), len(vs)
    fx = np.clip((x - xs[0]) / (xs[1] - xs[0]), 0, nx - 1)
    fv = np.clip((v - vs[0]) / (vs[1] - vs[0]), 0, nv - 1)
    i0 = np.minimum(np.floor(fx).astype(np.int64), nx - 2)
    j0 = np.minimum(np.floor(fv).astype(np.int64), nv - 2)
    tx, tv = fx - i0, fv - j0
    idx = np.stack([i0 * nv + j0, (i0 + 1) * nv + j0, i0 * nv + j0 + 1, (i0 + 1) * nv + j0 + 1], axis=-1)
    w = np.stack([(1 - tx) * (1 - tv), tx * (1 - tv), (1 - tx) * tv, tx * tv], axis=-1)
    return idx, w


def mountain_car_optimum(
    n_x: int = 201, n_v: int = 201, gamma: float = 0.99, force: float = 0.001, tol: float = 1e-8, max_iterations: int = 20_000
) -> MountainCarOptimum:
    """Value iteration on an ``n_x x n_v`` grid over x in [-1.2, 0.5], v in [-0.07, 0.07]."""
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"gamma must lie in (0, 1), got {gamma!r}")
    env = MountainCarEnv
    xs = np.linspace(env.MIN_POSITION, env.MAX_POSITION, n_x)
    vs = np.linspace(-env.MAX_SPEED, env.MAX_SPEED, n_v)
    x, v = np.meshgrid(xs, vs, indexing="ij")
    x, v = x.ravel(), v.ravel()
    idx, w, reward, cont = [], [], [], []
    for a in range(3):
        x2, v2, term = mountain_car_step(x, v, a, force)
        i, wt = _bilinear(xs, vs, x2, v2)
        idx.append(i)
        w.append(wt)
        reward.append(np.where(term, 0.0, -1.0))
        cont.append(np.where(term, 0.0, gamma))
    idx, w = np.stack(idx, 1), np.stack(w, 1)  # (N, 3, 4)
    reward, cont = np.stack(reward, 1), np.stack(cont, 1)  # (N, 3)
    # grid states at the goal itself are terminal: V = 0
    at_goal = x >= env.GOAL_POSITION
    values, q, iteration = value_iteration(
        lambda v: reward + cont * (v[idx] * w).sum(-1), at_goal, tol, max_iterations
    )
    return MountainCarOptimum(xs, vs, values.reshape(n_x, n_v), q.reshape(n_x, n_v, 3), float(gamma), iteration)
