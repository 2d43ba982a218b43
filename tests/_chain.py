"""A tiny deterministic task for exact checks of SARSA: a chain of cells on [0, 1]."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class ChainEnv(gym.Env):
    """Cells 0..n-1 at x = i / (n - 1); action 0 steps left, 1 right; the right end is the goal.

    Reward -1 per step, 0 on reaching the goal (terminated); truncated after ``max_steps``.
    ``start=None`` draws the start cell uniformly (not the goal) with ``self.np_random``.
    """

    metadata = {"render_modes": []}

    def __init__(self, n: int = 6, max_steps: int = 50, start: int | None = 0) -> None:
        self.n, self.max_steps, self.start = n, max_steps, start
        self.observation_space = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Discrete(2)

    def _obs(self) -> np.ndarray:
        return np.array([self.cell / (self.n - 1)], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cell = self.start if self.start is not None else int(self.np_random.integers(self.n - 1))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.cell = int(np.clip(self.cell + (1 if action == 1 else -1), 0, self.n - 1))
        self.t += 1
        terminated = self.cell == self.n - 1
        truncated = not terminated and self.t >= self.max_steps
        return self._obs(), 0.0 if terminated else -1.0, terminated, truncated, {"is_success": terminated}
