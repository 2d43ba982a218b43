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

import functools
from dataclasses import dataclass

import numpy as np

from sb3_kwta.envs.mountain_car import (
    GOAL_POSITION,
    MAX_POSITION,
    MAX_SPEED,
    MIN_POSITION,
    mountain_car_step,
)
from sb3_kwta.paper.optimum import value_iteration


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


def step_states(
    x: np.ndarray,
    v: np.ndarray,
    action: int,
    force: float = 0.001,
    min_position: float = MIN_POSITION,
    max_position: float = MAX_POSITION,
):
    """The environment's own step (:func:`sb3_kwta.envs.mountain_car.mountain_car_step`, the one
    definition of the dynamics) applied to arrays of states: ``(x', v', at goal)``."""
    x, v = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64))
    out = np.array(
        [
            mountain_car_step(xi, vi, int(action), float(force), float(min_position), float(max_position))
            for xi, vi in zip(x.ravel().tolist(), v.ravel().tolist())
        ],
        dtype=np.float64,
    ).reshape(*x.shape, 3)
    return out[..., 0], out[..., 1], out[..., 2].astype(bool)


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
    n_x: int = 201,
    n_v: int = 201,
    gamma: float = 0.99,
    force: float = 0.001,
    tol: float = 1e-8,
    max_iterations: int = 20_000,
    min_position: float = MIN_POSITION,
    max_position: float = MAX_POSITION,
) -> MountainCarOptimum:
    """Value iteration on an ``n_x x n_v`` grid over x in [min_position, max_position] (the
    paper's [-1.2, 0.5] by default; the authors' code: [-1.5, 0.6], the goal stays at 0.5),
    v in [-0.07, 0.07]."""
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"gamma must lie in (0, 1), got {gamma!r}")
    if not min_position < GOAL_POSITION <= max_position:
        raise ValueError(
            f"need min_position < {GOAL_POSITION} (the goal) <= max_position, got "
            f"min_position={min_position!r}, max_position={max_position!r}"
        )
    xs = np.linspace(min_position, max_position, n_x)
    vs = np.linspace(-MAX_SPEED, MAX_SPEED, n_v)
    x, v = np.meshgrid(xs, vs, indexing="ij")
    x, v = x.ravel(), v.ravel()
    idx, w, reward, cont = [], [], [], []
    for a in range(3):
        x2, v2, term = step_states(x, v, a, force, min_position, max_position)
        i, wt = _bilinear(xs, vs, x2, v2)
        idx.append(i)
        w.append(wt)
        reward.append(np.where(term, 0.0, -1.0))
        cont.append(np.where(term, 0.0, gamma))
    idx, w = np.stack(idx, 1), np.stack(w, 1)  # (N, 3, 4)
    reward, cont = np.stack(reward, 1), np.stack(cont, 1)  # (N, 3)
    # grid states at the goal itself are terminal: V = 0
    at_goal = x >= GOAL_POSITION
    values, q, iteration = value_iteration(lambda v: reward + cont * (v[idx] * w).sum(-1), at_goal, tol, max_iterations)
    return MountainCarOptimum(xs, vs, values.reshape(n_x, n_v), q.reshape(n_x, n_v, 3), float(gamma), iteration)


@functools.lru_cache(maxsize=8)
def _cached_optimum(gamma: float, force: float, min_position: float, max_position: float) -> MountainCarOptimum:
    return mountain_car_optimum(gamma=gamma, force=force, min_position=min_position, max_position=max_position)


def optimum_for(env_kwargs: dict | None = None, gamma: float = 0.99) -> MountainCarOptimum:
    """The 201 x 201 optimum of the task a :class:`MountainCarEnv` built with ``env_kwargs``
    poses (its ``force``, ``min_position``, ``max_position``; computed once per process)."""
    kw = dict(env_kwargs or {})
    return _cached_optimum(
        float(gamma),
        float(kw.get("force", 0.001)),
        float(kw.get("min_position", MIN_POSITION)),
        float(kw.get("max_position", MAX_POSITION)),
    )
