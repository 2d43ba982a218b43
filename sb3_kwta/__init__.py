"""sb3-kwta: SARSA with k-Winners-Take-All sparse representations for Stable-Baselines3.

Implements J. Rafati and D. C. Noelle, *Learning sparse representations in
reinforcement learning*: the kWTA layer (Algorithm 2), on-policy SARSA
(Algorithm 1) and the paper's three tasks as Gymnasium environments.
"""

from gymnasium.envs.registration import register, registry

from sb3_kwta.envs import AcrobotEnv, MountainCarEnv, PuddleWorldEnv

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

__all__ = ["AcrobotEnv", "MountainCarEnv", "PuddleWorldEnv"]
