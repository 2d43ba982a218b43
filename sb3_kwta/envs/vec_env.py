"""Vectorised versions of the paper's three tasks and Gymnasium's classic control: all
``n_envs`` copies stepped as numpy arrays.

SB3's usual stack for ``n`` envs is ``DummyVecEnv`` over ``n`` x (``Monitor`` over
Gymnasium's ``OrderEnforcing`` and ``PassiveEnvChecker`` over the env): per env step
five Python layers, a dict or two and a scalar physics step. With the small networks
of the paper that is most of a SARSA step's cost. The VecEnvs here step the state of
all envs at once with the same arithmetic as the single env's ``step()`` (the same
expressions on float64 arrays, or for the noise-free puddle world the env's own
:meth:`~sb3_kwta.envs.PuddleWorldEnv.transition` tabulated), so they give exactly
the same transitions, and they record what ``Monitor`` would (``info["episode"]``).

Each VecEnv still holds the single envs, for resets (so seeding and start
distributions are the env's own) and for ``get_attr``/``env_method``/``render``,
before which the envs' states are brought up to date.

Gymnasium's CartPole-v1, MountainCar-v0 and Acrobot-v1 get the same treatment, their
``step()`` compiled in :mod:`sb3_kwta.envs.classic_control`.

:func:`make_vec_env` returns the fast VecEnv for these six ids and SB3's
``make_vec_env`` (``Monitor`` + ``DummyVecEnv``) for anything else.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control import acrobot as gym_acrobot
from gymnasium.envs.classic_control import cartpole as gym_cartpole
from gymnasium.envs.classic_control import mountain_car as gym_mountain_car
from stable_baselines3.common import env_util
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv

from sb3_kwta.envs import classic_control
from sb3_kwta.envs.acrobot import AcrobotEnv
from sb3_kwta.envs.array_vec_env import (
    ACROBOT,
    GYM_ACROBOT,
    GYM_CARTPOLE,
    GYM_MOUNTAIN_CAR,
    MOUNTAIN_CAR,
    PUDDLE_WORLD,
    ArrayVecEnv,
)
from sb3_kwta.envs.mountain_car import MountainCarEnv
from sb3_kwta.envs.puddle_world import PuddleWorldEnv


class PuddleWorldVecEnv(ArrayVecEnv):
    """Noise-free :class:`PuddleWorldEnv`: every step is a lookup in the env's tabulated
    :meth:`~PuddleWorldEnv.transition` (next cell, reward, termination, wall)."""

    env_class = PuddleWorldEnv
    task = PUDDLE_WORLD
    extra_info = ("hit_wall",)

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        env = self.envs[0]
        for other in self.envs:
            if other.noise_std != 0.0:
                raise ValueError("PuddleWorldVecEnv needs noise_std == 0 (a finite MDP); use DummyVecEnv")
            if (other.layout_name, other.grid_size) != (env.layout_name, env.grid_size):
                raise ValueError("PuddleWorldVecEnv needs the same layout and grid in every env")
        cells = env.grid_cells()  # cell index c = i * grid_size + j
        n_actions = env.action_space.n
        next_cell = np.zeros((len(cells), n_actions), dtype=np.int64)
        rewards = np.zeros((len(cells), n_actions))
        terminates = np.zeros((len(cells), n_actions), dtype=bool)
        hits_wall = np.zeros((len(cells), n_actions), dtype=bool)
        for c, cell in enumerate(cells):
            for a in range(n_actions):
                new_cell, reward, terminated = env.transition(cell, a)
                next_cell[c, a] = new_cell[0] * env.grid_size + new_cell[1]
                rewards[c, a], terminates[c, a] = reward, terminated
                hits_wall[c, a] = new_cell == cell
        positions = np.array([env.position_of(cell) for cell in cells], dtype=np.float32)
        self.table = (next_cell, rewards, terminates, hits_wall, positions)
        self._start_cells = np.array([i * env.grid_size + j for i, j in env._start_cells], dtype=np.int64)

    def _observation(self, i: int) -> np.ndarray:
        return self.envs[i]._obs()

    def _load(self, i: int) -> None:
        env = self.envs[i]
        i_cell, j_cell = env.cell_of(*env.position)
        self.cell[i] = i_cell * env.grid_size + j_cell

    def _store(self, i: int) -> None:
        env = self.envs[i]
        env._cell = divmod(int(self.cell[i]), env.grid_size)


class MountainCarVecEnv(ArrayVecEnv):
    """:class:`MountainCarEnv`'s ``step()`` on arrays of positions and velocities."""

    env_class = MountainCarEnv
    task = MOUNTAIN_CAR
    state_dim = 2
    n_params = 5  # force, min_position, max_position, start (mountain_car.start_state), n_bins

    def _load(self, i: int) -> None:
        env = self.envs[i]
        self.state[i] = env.state
        start = env.START_DISTRIBUTIONS.index(env.start)
        self.params[i] = env.force, env.min_position, env.max_position, start, env.n_bins

    def _store(self, i: int) -> None:
        self.envs[i].state = self.state[i].copy()


class AcrobotVecEnv(ArrayVecEnv):
    """:class:`AcrobotEnv`'s compiled ``integrate()`` on an ``(n_envs, 4)`` array of states."""

    env_class = AcrobotEnv
    task = ACROBOT
    state_dim = 4

    def _load(self, i: int) -> None:
        env = self.envs[i]
        self.state[i] = env.state
        # the switches of acrobot.integrate, then the start (acrobot.start_state)
        self.params[i] = env.dynamics == "book", env.integrator == "rk4", env.START_DISTRIBUTIONS.index(env.start)

    def _store(self, i: int) -> None:
        self.envs[i].state = self.state[i].copy()


class ClassicControlVecEnv(ArrayVecEnv):
    """Base of the array VecEnvs of Gymnasium's classic-control envs (the bare env classes).

    The constants the env's ``step()`` reads from its attributes are read off each env when the
    VecEnv takes it over (:attr:`param_names`, then :meth:`_flags`). The episode cap is the
    ``TimeLimit`` that ``gymnasium.make`` adds (``max_steps``), none for a bare env.
    """

    param_names: tuple[str, ...]
    reports_success = False

    def __init__(
        self,
        env_fns: list[Callable[[], gym.Env]],
        max_steps: Sequence[int | None] | None = None,
        monitors: Sequence[Monitor | None] | None = None,
    ) -> None:
        super().__init__(env_fns, max_steps, monitors)
        for i, env in enumerate(self.envs):
            row = [float(getattr(env, name)) for name in self.param_names] + self._flags(env)
            self.params[i, : len(row)] = row

    @staticmethod
    def _own_step_limit(env: gym.Env) -> int | None:
        return None  # the TimeLimit wrapper enforces it, not the env

    def _flags(self, env: gym.Env) -> list[float]:
        """Per-env switches after the constants (1.0 or 0.0)."""
        return []

    @classmethod
    def supports(cls, env: gym.Env) -> bool:
        """Whether this env's ``step()`` is the one compiled here (no option it cannot follow)."""
        return True

    def _load(self, i: int) -> None:
        self.state[i] = np.asarray(self.envs[i].state, dtype=np.float64)

    def _store(self, i: int) -> None:
        self.envs[i].state = self.state[i].copy()


class CartPoleVecEnv(ClassicControlVecEnv):
    """Gymnasium's ``CartPoleEnv`` (``CartPole-v1``) on an ``(n_envs, 4)`` float64 state array."""

    env_class = gym_cartpole.CartPoleEnv
    task = GYM_CARTPOLE
    state_dim = 4
    n_params = len(classic_control.CARTPOLE_PARAMS) + 2
    param_names = classic_control.CARTPOLE_PARAMS

    def _flags(self, env: gym.Env) -> list[float]:
        return [float(env.kinematics_integrator == "euler"), float(env._sutton_barto_reward)]  # type: ignore[attr-defined]  # the concrete env class (checked by supports()/type())

    def _store(self, i: int) -> None:
        super()._store(i)
        self.envs[i].steps_beyond_terminated = None  # an ended episode is reset at once


class GymMountainCarVecEnv(ClassicControlVecEnv):
    """Gymnasium's ``MountainCarEnv`` (``MountainCar-v0``) on an ``(n_envs, 2)`` float64 array."""

    env_class = gym_mountain_car.MountainCarEnv
    task = GYM_MOUNTAIN_CAR
    state_dim = 2
    n_params = len(classic_control.MOUNTAIN_CAR_PARAMS)
    param_names = classic_control.MOUNTAIN_CAR_PARAMS


class GymAcrobotVecEnv(ClassicControlVecEnv):
    """Gymnasium's ``AcrobotEnv`` (``Acrobot-v1``) on an ``(n_envs, 4)`` float64 array of
    ``[theta1, theta2, dtheta1, dtheta2]``; observations are the env's cosines and sines."""

    env_class = gym_acrobot.AcrobotEnv
    task = GYM_ACROBOT
    state_dim = 4
    n_params = len(classic_control.ACROBOT_PARAMS) + 2
    param_names = classic_control.ACROBOT_PARAMS

    def _flags(self, env: gym.Env) -> list[float]:
        return [float(env.book_or_nips != "nips"), 2.0]  # type: ignore[attr-defined]  # the concrete env class (checked by supports()/type()) -- the "book" switch, the squares' exponent

    @classmethod
    def supports(cls, env: gym.Env) -> bool:
        # torque noise draws from the env's generator at every step
        return env.torque_noise_max == 0 and list(env.AVAIL_TORQUE) == [-1.0, 0.0, 1.0]  # type: ignore[attr-defined]  # the concrete env class (checked by supports()/type())

    def _observation(self, i: int) -> np.ndarray:
        return self.envs[i]._get_ob()

    def resets_compiled(self) -> bool:
        # Gymnasium keeps a reset state in float32 and takes numpy's float32 cos and sin of it for
        # the first observation (1 ulp off the compiled float64 ones in about 1 reset in 300)
        return False


#: The fast VecEnv of each registered task.
VEC_ENVS: dict[str, type[ArrayVecEnv]] = {
    "sb3_kwta/PuddleWorld-v0": PuddleWorldVecEnv,
    "sb3_kwta/MountainCar-v0": MountainCarVecEnv,
    "sb3_kwta/Acrobot-v0": AcrobotVecEnv,
    "CartPole-v1": CartPoleVecEnv,
    "MountainCar-v0": GymMountainCarVecEnv,
    "Acrobot-v1": GymAcrobotVecEnv,
}


#: Gymnasium wrappers that ``gymnasium.make`` adds and that only check API use.
_CHECK_WRAPPERS = (gym.wrappers.OrderEnforcing, gym.wrappers.PassiveEnvChecker)


def _unwrap(env: gym.Env) -> tuple[gym.Env, int | None, Monitor | None] | None:
    """``(bare env, TimeLimit's cap, SB3 Monitor)`` of an env whose only wrappers are SB3's
    ``Monitor`` (outermost, without ``info_keywords``), ``TimeLimit`` and make()'s API checks;
    ``None`` when any other wrapper is in the way."""
    monitor, limit, inner = None, None, env
    if type(inner) is Monitor:
        if inner.info_keywords or inner.needs_reset is False and inner.rewards:
            return None  # it would record keys we do not produce, or is mid-episode
        monitor, inner = inner, inner.env
    if type(inner) is gym.wrappers.TimeLimit:
        limit = inner._max_episode_steps
        elapsed = inner._elapsed_steps
        inner = inner.env
    else:
        elapsed = None
    while type(inner) in _CHECK_WRAPPERS:
        inner = inner.env  # type: ignore[attr-defined]  # the concrete env class (checked by supports()/type())
    if isinstance(inner, gym.Wrapper):
        return None
    if elapsed is not None and getattr(inner, "state", None) is not None:
        inner._elapsed_steps = elapsed  # continue a started episode from where its TimeLimit is
    return inner, limit, monitor


def as_array_vec_env(env: gym.Env) -> ArrayVecEnv | None:
    """The array VecEnv of a single env of a known task, bare or as ``gymnasium.make`` returns
    it (for Gymnasium's CartPole-v1, MountainCar-v0 and Acrobot-v1 also inside SB3's ``Monitor``,
    which keeps recording the episodes).

    ``None`` for anything else: another env, a noisy puddle world, an option the compiled step
    does not follow (Acrobot's torque noise), or an env with any other wrapper (a user's wrapper
    must keep running, so SB3's own stack is used).
    """
    unwrapped = _unwrap(env)
    if unwrapped is None:
        return None
    inner, limit, monitor = unwrapped
    vec_class = next((c for c in VEC_ENVS.values() if type(inner) is c.env_class), None)
    if vec_class is None or getattr(inner, "noise_std", 0.0) != 0.0:
        return None
    if not issubclass(vec_class, ClassicControlVecEnv):
        if limit is not None or monitor is not None:
            return None  # the paper's envs cap their own episodes
        return vec_class([lambda: inner])
    if not vec_class.supports(inner):
        return None
    return vec_class([lambda: inner], max_steps=[limit], monitors=[monitor])


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    **sb3_kwargs: Any,
) -> VecEnv:
    """``n_envs`` copies of ``env_id`` as one VecEnv, seeded as SB3's ``make_vec_env`` seeds.

    The three tasks of the paper (noise-free puddle world only) and Gymnasium's CartPole-v1,
    MountainCar-v0 and Acrobot-v1 get their array VecEnv (the episode cap is make()'s
    ``TimeLimit``: the registered ``max_episode_steps``, or the one in ``env_kwargs``); any other
    id, an option the compiled step does not follow, or extra arguments of SB3's
    ``make_vec_env`` (``wrapper_class``, ``monitor_dir``, ...) give SB3's ``make_vec_env``.
    """
    env_kwargs = dict(env_kwargs or {})
    vec_class = VEC_ENVS.get(env_id)
    if vec_class is None or sb3_kwargs or env_kwargs.get("noise_std", 0.0) != 0.0:
        return env_util.make_vec_env(env_id, n_envs, seed=seed, env_kwargs=env_kwargs, **sb3_kwargs)

    def make_env(rank: int) -> Callable[[], gym.Env]:
        def _init() -> gym.Env:
            # the bare env: make()'s OrderEnforcing/PassiveEnvChecker are per-step layers
            env = gym.make(env_id, **env_kwargs).unwrapped
            if seed is not None:
                env.action_space.seed(seed + rank)
            return env

        return _init

    if issubclass(vec_class, ClassicControlVecEnv):
        limit = env_kwargs.get("max_episode_steps", gym.spec(env_id).max_episode_steps)
        limit = None if limit == -1 else limit  # make()'s "no TimeLimit"
        if not vec_class.supports(gym.make(env_id, **env_kwargs).unwrapped):
            return env_util.make_vec_env(env_id, n_envs, seed=seed, env_kwargs=env_kwargs)
        venv = vec_class([make_env(i) for i in range(n_envs)], max_steps=[limit] * n_envs)
    else:
        venv = vec_class([make_env(i) for i in range(n_envs)])  # type: ignore[assignment]  # vec_class is an ArrayVecEnv subclass
    venv.seed(seed)
    return venv
