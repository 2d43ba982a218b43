"""sb3-kwta: SARSA with k-Winners-Take-All sparse representations for Stable-Baselines3.

Implements J. Rafati and D. C. Noelle, *Learning sparse representations in
reinforcement learning*: the kWTA layer (Algorithm 2), on-policy SARSA
(Algorithm 1) and the paper's three tasks as Gymnasium environments.

Importing the package registers the environments ``sb3_kwta/PuddleWorld-v0``,
``sb3_kwta/MountainCar-v0`` and ``sb3_kwta/Acrobot-v0`` with Gymnasium, and the
policy name ``"KWTAPolicy"`` with SB3's ``DQN`` (so ``DQN("KWTAPolicy", env)`` works).
"""

from sb3_kwta._numba_cache import drop_stale_caches

drop_stale_caches()  # before any compiled function loads its cache

from gymnasium.envs.registration import register, registry  # noqa: E402
from stable_baselines3 import DQN  # noqa: E402

from sb3_kwta.encoding import GaussianEncoder  # noqa: E402
from sb3_kwta.envs import AcrobotEnv, MountainCarEnv, PuddleWorldEnv  # noqa: E402
from sb3_kwta.envs.vec_env import make_vec_env  # noqa: E402
from sb3_kwta.errors import DivergenceError, SpaceError  # noqa: E402
from sb3_kwta.kwta import KWTA, kwta  # noqa: E402
from sb3_kwta.policies import (  # noqa: E402
    KWTAExtractor,
    KWTAPolicy,
    LinearExtractor,
    RegularExtractor,
)
from sb3_kwta.sarsa import SARSA  # noqa: E402

__version__ = "0.1.0"

_ENVS = {
    "sb3_kwta/PuddleWorld-v0": "sb3_kwta.envs.puddle_world:PuddleWorldEnv",
    "sb3_kwta/MountainCar-v0": "sb3_kwta.envs.mountain_car:MountainCarEnv",
    "sb3_kwta/Acrobot-v0": "sb3_kwta.envs.acrobot:AcrobotEnv",
}
for _env_id, _entry_point in _ENVS.items():
    if _env_id not in registry:
        # The step limit T is a constructor argument of each environment (the paper's
        # episode cap), so no extra TimeLimit wrapper is registered.
        register(id=_env_id, entry_point=_entry_point)

# DQN looks policy names up in its class-level alias table; adding ours lets the
# paper's networks be compared under DQN by name as well as by class.
DQN.policy_aliases.setdefault("KWTAPolicy", KWTAPolicy)

__all__ = [
    "KWTA",
    "SARSA",
    "AcrobotEnv",
    "DivergenceError",
    "SpaceError",
    "GaussianEncoder",
    "KWTAExtractor",
    "KWTAPolicy",
    "LinearExtractor",
    "MountainCarEnv",
    "PuddleWorldEnv",
    "RegularExtractor",
    "kwta",
    "make_vec_env",
]
