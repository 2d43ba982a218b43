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

import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control import acrobot as gym_acrobot
from gymnasium.envs.classic_control import cartpole as gym_cartpole
from gymnasium.envs.classic_control import mountain_car as gym_mountain_car
from numba import njit
from stable_baselines3.common import env_util
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvStepReturn,
)

from sb3_kwta.envs import acrobot, classic_control, mountain_car
from sb3_kwta.envs.acrobot import AcrobotEnv
from sb3_kwta.envs.mountain_car import MountainCarEnv
from sb3_kwta.envs.puddle_world import PuddleWorldEnv

#: The puddle-world table of a VecEnv of another task (typed alike, so one compiled step serves all).
_NO_TABLE = (
    np.zeros((1, 1), dtype=np.int64),
    np.zeros((1, 1)),
    np.zeros((1, 1), dtype=bool),
    np.zeros((1, 1), dtype=bool),
    np.zeros((1, 2), dtype=np.float32),
)

#: Task codes of :func:`step_env`: the paper's three, then Gymnasium's CartPole-v1,
#: MountainCar-v0 and Acrobot-v1 (:mod:`sb3_kwta.envs.classic_control`).
PUDDLE_WORLD, MOUNTAIN_CAR, ACROBOT, GYM_CARTPOLE, GYM_MOUNTAIN_CAR, GYM_ACROBOT = range(6)


@njit(cache=True)
def step_env(task, i, action, state, cell, params, table, obs_out):
    """Advance env ``i`` of an array VecEnv by ``action``: ``(reward, terminated, hit_wall)``.

    Writes the new observation (float32) into ``obs_out``. The one stepping function of the
    array VecEnvs and of the compiled SARSA engine (:mod:`sb3_kwta.engine`); it calls each
    task's own compiled dynamics. The arrays are an :class:`ArrayVecEnv`'s (see
    :meth:`ArrayVecEnv.engine_arrays`): ``state`` ``(n, d)`` float64 physical states,
    ``cell`` the puddle-world grid cells, ``params`` per-env constants, ``table`` the
    puddle world's tabulated :meth:`~PuddleWorldEnv.transition`.
    """
    if task == PUDDLE_WORLD:
        next_cell, rewards, terminates, hits_wall, positions = table
        c = cell[i]
        new = next_cell[c, action]
        cell[i] = new
        obs_out[0], obs_out[1] = positions[new, 0], positions[new, 1]
        return rewards[c, action], terminates[c, action], hits_wall[c, action]
    if task == MOUNTAIN_CAR:
        x, v, terminated = mountain_car.mountain_car_step(
            state[i, 0], state[i, 1], action, params[i, 0], params[i, 1], params[i, 2]
        )
        state[i, 0], state[i, 1] = x, v
        obs_out[0], obs_out[1] = np.float32(x), np.float32(v)
        reward = mountain_car.GOAL_REWARD if terminated else mountain_car.STEP_REWARD
        return reward, terminated, False
    if task == GYM_CARTPOLE:
        p = params[i]
        reward, terminated = classic_control.cartpole_step(state[i], action, p, p[9] != 0.0, p[10] != 0.0)
        for j in range(4):
            obs_out[j] = np.float32(state[i, j])
        return reward, terminated, False
    if task == GYM_MOUNTAIN_CAR:
        reward, terminated = classic_control.gym_mountain_car_step(state[i], action, params[i])
        obs_out[0], obs_out[1] = np.float32(state[i, 0]), np.float32(state[i, 1])
        return reward, terminated, False
    if task == GYM_ACROBOT:
        p = params[i]
        reward, terminated = classic_control.gym_acrobot_step(
            state[i], action, p, p[classic_control.ACROBOT_BOOK] != 0.0
        )
        classic_control.acrobot_observation(state[i], obs_out)
        return reward, terminated, False
    s = acrobot.integrate(state[i], float(action) - 1.0, params[i, 0] != 0.0, params[i, 1] != 0.0)
    for j in range(4):
        state[i, j] = s[j]
        obs_out[j] = np.float32(s[j])
    terminated = acrobot.tip_height(s[0], s[1]) > acrobot.GOAL_HEIGHT
    reward = acrobot.GOAL_REWARD if terminated else acrobot.STEP_REWARD
    return reward, terminated, False


@njit(cache=True)
def step_envs(task, actions, state, cell, params, table, obs, rewards, terminated, hit_wall):
    """:func:`step_env` for every env (the VecEnv's step)."""
    for i in range(actions.shape[0]):
        rewards[i], terminated[i], hit_wall[i] = step_env(task, i, actions[i], state, cell, params, table, obs[i])


class ArrayVecEnv(DummyVecEnv):
    """A ``DummyVecEnv`` whose ``step`` advances all envs as arrays (see the module docstring).

    The state of every env lives in the arrays of :meth:`engine_arrays`, which the compiled
    :func:`step_envs` advances; subclasses fill them and define :meth:`_load` (env -> arrays,
    after a reset) and :meth:`_store` (arrays -> env). Infos per step: ``is_success`` (and
    what the single env adds), and at an episode's end ``terminal_observation``,
    ``TimeLimit.truncated`` and Monitor's ``episode = {"r", "l", "t"}``.
    """

    env_class: type[gym.Env]
    #: False until the state arrays exist: ``DummyVecEnv.__init__`` already asks the envs for
    #: ``render_mode`` through :meth:`get_attr`, before them.
    _arrays_ready = False
    task: int  #: task code of :func:`step_env`
    state_dim: int = 1  #: columns of :attr:`state`
    n_params: int = 3  #: columns of :attr:`params`
    reports_success: bool = True  #: the single env's info has ``is_success`` (a termination)
    extra_info: tuple[str, ...] = ()  #: per-step info keys the single env adds (from ``hit_wall``)
    #: the wrapped envs: the concrete task classes, whose own attributes the subclasses read
    envs: list[Any]

    def __init__(
        self,
        env_fns: list[Callable[[], gym.Env]],
        max_steps: Sequence[int | None] | None = None,
        monitors: Sequence[Monitor | None] | None = None,
    ) -> None:
        super().__init__(env_fns)
        for env in self.envs:
            if type(env) is not self.env_class:
                raise TypeError(f"{type(self).__name__} steps {self.env_class.__name__}s, got {type(env).__name__}")
        n = self.num_envs
        if max_steps is None:
            max_steps = [self._own_step_limit(env) for env in self.envs]
        self.max_steps = np.array([NO_STEP_LIMIT if m is None else m for m in max_steps], dtype=np.int64)
        #: SB3 Monitors the envs were taken out of: each ended episode is recorded in its own
        self.monitors = list(monitors) if monitors is not None else [None] * n
        self.elapsed_steps = np.zeros(n, dtype=np.int64)
        self.episode_returns = np.zeros(n)
        self.t_start = time.time()
        self.state = np.zeros((n, self.state_dim))
        self.cell = np.zeros(n, dtype=np.int64)
        self.params = np.zeros((n, self.n_params))
        self.table = _NO_TABLE
        # From here the arrays hold the state, and an env that was already reset (and stepped)
        # is continued from where it is, as DummyVecEnv over that env would continue it
        # (SARSA.load(..., env=env, force_reset=False)). _load reads only the env and the arrays.
        self._arrays_ready = True
        self._load_all()

    def engine_arrays(self) -> tuple:
        """``(task, state, cell, params, table)``: what :func:`step_env` steps, shared in place."""
        return self.task, self.state, self.cell, self.params, self.table

    def _step_arrays(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Advance every env by its action: ``(obs float32, rewards, terminated, extra info arrays)``."""
        n = self.num_envs
        obs = np.empty((n, self.observation_space.shape[0]), dtype=np.float32)  # type: ignore[index]  # a Box observation space: its shape is set
        rewards, terminated, hit_wall = np.empty(n), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        step_envs(self.task, actions.astype(np.int64), *self.engine_arrays()[1:], obs, rewards, terminated, hit_wall)  # type: ignore[call-arg]  # numba's dispatcher takes the kernel's own arguments
        return obs, rewards, terminated, {key: hit_wall for key in self.extra_info}

    def current_observations(self) -> np.ndarray | None:
        """The observations the envs are at (the state they were taken over in, or have been
        stepped to), or ``None`` when an env has no state yet (it was never reset)."""
        if not all(self._has_state(env) for env in self.envs):
            return None
        self._store_all()
        return np.stack([self._observation(i) for i in range(self.num_envs)])

    # ------------------------------------------------------------- subclass API
    @staticmethod
    def _own_step_limit(env: gym.Env) -> int | None:
        """The episode cap the env enforces itself (the paper's envs: ``max_steps``)."""
        return env.max_steps  # type: ignore[attr-defined]  # the concrete env class (checked by supports()/type())

    def _observation(self, i: int) -> np.ndarray:
        """Env ``i``'s observation of its current state (float32), as its ``step`` returns it."""
        return np.asarray(self.state[i], dtype=np.float32)

    def _load(self, i: int) -> None:
        raise NotImplementedError

    def _store(self, i: int) -> None:
        raise NotImplementedError

    # ----------------------------------------------------------------- VecEnv API
    def reset(self):
        obs = super().reset()
        for i in range(self.num_envs):
            self._reset_stats(i)
        return obs

    def _reset_stats(self, i: int) -> None:
        self._load(i)
        self.elapsed_steps[i] = 0
        self.episode_returns[i] = 0.0

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, extra = self._step_arrays(np.asarray(self.actions).reshape(self.num_envs))
        self.elapsed_steps += 1
        self.episode_returns += rewards
        truncated = ~terminated & (self.elapsed_steps >= self.max_steps)
        return self.complete_step(obs, rewards.astype(np.float32), terminated, truncated, extra)

    def complete_step(
        self,
        obs: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        extra: dict[str, np.ndarray],
    ) -> VecEnvStepReturn:
        """The infos of a step whose arrays have advanced, and the resets of the envs it ended.

        ``step_wait`` ends with it; so does a compiled SARSA stretch (:mod:`sb3_kwta.engine`),
        which advances the arrays (and the step and return counters) itself.
        """
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [
            {"is_success": term, "TimeLimit.truncated": trunc}  # as DummyVecEnv: on every step
            for term, trunc in zip(terminated.tolist(), truncated.tolist())
        ]
        if not self.reports_success:
            for info in infos:
                del info["is_success"]
        for key, values in extra.items():
            for info, value in zip(infos, values.tolist()):
                info[key] = value
        if dones.any():
            for i in np.flatnonzero(dones):
                info = infos[i]
                info["episode"] = {
                    "r": round(float(self.episode_returns[i]), 6),
                    "l": int(self.elapsed_steps[i]),
                    "t": round(time.time() - self.t_start, 6),
                }
                info["terminal_observation"] = obs[i].copy()
                if self.monitors[i] is not None:
                    _record_in_monitor(self.monitors[i], info["episode"], float(self.episode_returns[i]))  # type: ignore[arg-type]  # checked just above
                # the env's own reset: its seeding, its start distribution
                obs[i], self.reset_infos[i] = self.envs[i].reset()
                self._reset_stats(i)  # type: ignore[arg-type]  # numpy integers index as ints
        return obs, rewards, dones, infos

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # the episode statistics are recorded as Monitor records them
        if wrapper_class is Monitor:
            return [True] * len(self._get_indices(indices))  # type: ignore[arg-type]  # SB3's _get_indices gives a list or range
        return super().env_is_wrapped(wrapper_class, indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        self._store_all()
        return super().get_attr(attr_name, indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._store_all()
        super().set_attr(attr_name, value, indices)
        self._load_all()

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        self._store_all()
        result = super().env_method(method_name, *method_args, indices=indices, **method_kwargs)
        self._load_all()
        return result

    def get_images(self) -> Sequence[np.ndarray | None]:
        self._store_all()
        return super().get_images()

    def _store_all(self) -> None:
        if not self._arrays_ready:
            return
        for i, env in enumerate(self.envs):
            if self._has_state(env):
                self._store(i)
                env._elapsed_steps = int(self.elapsed_steps[i])

    def _load_all(self) -> None:
        if not self._arrays_ready:
            return
        for i, env in enumerate(self.envs):
            if self._has_state(env):
                self._load(i)
                self.elapsed_steps[i] = getattr(env, "_elapsed_steps", 0)

    @staticmethod
    def _has_state(env: gym.Env) -> bool:
        return getattr(env, "state", None) is not None or getattr(env, "_cell", None) is not None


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

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        self.params[:, 0] = [env.force for env in self.envs]
        self.params[:, 1] = [env.min_position for env in self.envs]
        self.params[:, 2] = [env.max_position for env in self.envs]

    def _load(self, i: int) -> None:
        self.state[i] = self.envs[i].state

    def _store(self, i: int) -> None:
        self.envs[i].state = self.state[i].copy()


class AcrobotVecEnv(ArrayVecEnv):
    """:class:`AcrobotEnv`'s compiled ``integrate()`` on an ``(n_envs, 4)`` array of states."""

    env_class = AcrobotEnv
    task = ACROBOT
    state_dim = 4

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        self.params[:, 0] = [env.dynamics == "book" for env in self.envs]
        self.params[:, 1] = [env.integrator == "rk4" for env in self.envs]

    def _load(self, i: int) -> None:
        self.state[i] = self.envs[i].state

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


#: No episode cap (a bare Gymnasium env without its TimeLimit).
NO_STEP_LIMIT = 2**62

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


def _record_in_monitor(monitor: Monitor, episode: dict[str, Any], episode_return: float) -> None:
    """What SB3's ``Monitor.step`` records at an episode's end, for an env stepped without it."""
    elapsed = time.time() - monitor.t_start
    monitor.episode_returns.append(episode_return)
    monitor.episode_lengths.append(episode["l"])
    monitor.episode_times.append(elapsed)
    monitor.total_steps += episode["l"]
    if monitor.results_writer:
        monitor.results_writer.write_row({"r": episode["r"], "l": episode["l"], "t": round(elapsed, 6)})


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
