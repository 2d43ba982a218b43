"""The paper's three tasks as Gymnasium environments.

Each environment enforces its own episode cap T through the ``max_steps``
constructor argument (``truncated=True`` when reached) and reports
``info["is_success"]``. They import only numpy, gymnasium, numba (their dynamics and start
distributions are compiled functions, shared with the array VecEnvs and SARSA's compiled
engine) and (for rendering) matplotlib.
"""

from sb3_kwta.envs.acrobot import AcrobotEnv
from sb3_kwta.envs.mountain_car import MountainCarEnv
from sb3_kwta.envs.puddle_world import (
    PUDDLE_LAYOUTS,
    Puddle,
    PuddleLayout,
    PuddleWorldEnv,
)

__all__ = ["PUDDLE_LAYOUTS", "AcrobotEnv", "MountainCarEnv", "Puddle", "PuddleLayout", "PuddleWorldEnv"]
