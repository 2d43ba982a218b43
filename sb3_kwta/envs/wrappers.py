"""Wrappers for Gymnasium's own classic-control tasks, so the paper's callbacks can read their goal.

The paper's epsilon rules (:mod:`sb3_kwta.callbacks`) and success rates read
``info["is_success"]`` at an episode's end, which this package's tasks report and Gymnasium's
do not. :class:`GoalInfo` adds it and changes nothing else.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

#: Which episode end is the goal of Gymnasium's classic-control tasks: reaching the flag or the
#: height is termination; CartPole's goal is lasting until the time limit.
GOAL_END = {"MountainCar-v0": "terminated", "Acrobot-v1": "terminated", "CartPole-v1": "truncated"}


class GoalInfo(gym.Wrapper):
    """Sets ``info["is_success"]`` at each episode's end.

    :param env: the env to wrap
    :param goal_end: ``"terminated"`` (the goal ends the episode: MountainCar-v0, Acrobot-v1) or
        ``"truncated"`` (lasting to the time limit is the goal: CartPole-v1)
    """

    def __init__(self, env: gym.Env, goal_end: str = "terminated") -> None:
        if goal_end not in ("terminated", "truncated"):
            raise ValueError(f"goal_end must be 'terminated' or 'truncated', got {goal_end!r}")
        super().__init__(env)
        self.goal_end = goal_end

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            success = terminated if self.goal_end == "terminated" else truncated and not terminated
            info = {**info, "is_success": bool(success)}
        return obs, reward, terminated, truncated, info
