"""The array VecEnv: ``n_envs`` copies of one task stepped as numpy arrays (:class:`ArrayVecEnv`),
and the one compiled step every task's VecEnv shares (:func:`step_env`, :func:`step_envs`).

The tasks' VecEnvs (:mod:`sb3_kwta.envs.vec_env`) fill in how their state is kept; SARSA's
compiled engine steps them through :func:`step_env` inside its loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from numba import njit
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvStepReturn,
)

from sb3_kwta.envs import acrobot, classic_control, mountain_car, puddle_world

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
    hit_wall = False
    if task == PUDDLE_WORLD:
        next_cell, rewards, terminates, hits_wall = table[0], table[1], table[2], table[3]
        c = cell[i]
        cell[i] = next_cell[c, action]
        reward, terminated, hit_wall = rewards[c, action], terminates[c, action], hits_wall[c, action]
    elif task == MOUNTAIN_CAR:
        x, v, terminated = mountain_car.mountain_car_step(
            state[i, 0], state[i, 1], action, params[i, 0], params[i, 1], params[i, 2]
        )
        state[i, 0], state[i, 1] = x, v
        reward = mountain_car.GOAL_REWARD if terminated else mountain_car.STEP_REWARD
    elif task == GYM_CARTPOLE:
        p = params[i]
        reward, terminated = classic_control.cartpole_step(state[i], action, p, p[9] != 0.0, p[10] != 0.0)
    elif task == GYM_MOUNTAIN_CAR:
        reward, terminated = classic_control.gym_mountain_car_step(state[i], action, params[i])
    elif task == GYM_ACROBOT:
        p = params[i]
        reward, terminated = classic_control.gym_acrobot_step(
            state[i], action, p, p[classic_control.ACROBOT_BOOK] != 0.0
        )
    else:
        s = acrobot.integrate(state[i], float(action) - 1.0, params[i, 0] != 0.0, params[i, 1] != 0.0)
        state[i, :] = s
        terminated = acrobot.tip_height(s[0], s[1]) > acrobot.GOAL_HEIGHT
        reward = acrobot.GOAL_REWARD if terminated else acrobot.STEP_REWARD
    observe_env(task, i, state, cell, table, obs_out)
    return reward, terminated, hit_wall


@njit(cache=True)
def observe_env(task, i, state, cell, table, obs_out):
    """Env ``i``'s observation of its current state into ``obs_out`` (float32), as its ``step``
    and ``reset`` return it."""
    if task == PUDDLE_WORLD:
        positions = table[4]
        obs_out[0], obs_out[1] = positions[cell[i], 0], positions[cell[i], 1]
    elif task == GYM_ACROBOT:
        classic_control.acrobot_observation(state[i], obs_out)
    else:
        for j in range(obs_out.shape[0]):
            obs_out[j] = np.float32(state[i, j])


@njit(cache=True)
def reset_env(task, i, state, cell, params, table, starts, rng, obs_out):
    """Start a new episode of env ``i`` as its ``reset()`` without options would (the same
    draws from ``rng``, the env's ``np_random``) and write its first observation into ``obs_out``.

    For the compiled SARSA engine, which resets envs inside a stretch; ``starts``: the puddle
    world's start cells (:meth:`ArrayVecEnv.engine_resets`); the start distribution of the paper's
    mountain car and acrobot is in ``params`` (their VecEnvs' ``_load``). Not for Gymnasium's
    Acrobot-v1 (:meth:`ArrayVecEnv.resets_compiled`).
    """
    if task == PUDDLE_WORLD:
        cell[i] = starts[puddle_world.start_index(rng, starts.shape[0])]
    elif task == MOUNTAIN_CAR:
        p = params[i]
        state[i, 0], state[i, 1] = mountain_car.start_state(rng, int(p[3]), p[1], p[2], int(p[4]))
    elif task == ACROBOT:
        state[i, :] = acrobot.start_state(rng, int(params[i, 2]))
    elif task == GYM_CARTPOLE:
        classic_control.cartpole_start(rng, state[i])
    elif task == GYM_MOUNTAIN_CAR:
        classic_control.gym_mountain_car_start(rng, state[i])
    # Gymnasium's Acrobot-v1 resets in Python (GymAcrobotVecEnv.resets_compiled)
    observe_env(task, i, state, cell, table, obs_out)


@njit(cache=True)
def step_envs(task, actions, state, cell, params, table, obs, rewards, terminated, hit_wall):
    """:func:`step_env` for every env (the VecEnv's step)."""
    for i in range(actions.shape[0]):
        rewards[i], terminated[i], hit_wall[i] = step_env(task, i, actions[i], state, cell, params, table, obs[i])


#: No episode cap (a bare Gymnasium env without its TimeLimit).
NO_STEP_LIMIT = 2**62


def _record_in_monitor(monitor: Monitor, episode: dict[str, Any], episode_return: float, at: float) -> None:
    """What SB3's ``Monitor.step`` records at an episode's end (wall-clock time ``at``), for an env stepped without it."""
    elapsed = at - monitor.t_start
    monitor.episode_returns.append(episode_return)
    monitor.episode_lengths.append(episode["l"])
    monitor.episode_times.append(elapsed)
    monitor.total_steps += episode["l"]
    if monitor.results_writer:
        monitor.results_writer.write_row({"r": episode["r"], "l": episode["l"], "t": round(elapsed, 6)})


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
        self._start_cells = np.zeros(1, dtype=np.int64)  # the puddle world's (reset_env)
        # From here the arrays hold the state, and an env that was already reset (and stepped)
        # is continued from where it is, as DummyVecEnv over that env would continue it
        # (SARSA.load(..., env=env, force_reset=False)). _load reads only the env and the arrays.
        self._arrays_ready = True
        self._load_all()

    def engine_arrays(self) -> tuple:
        """``(task, state, cell, params, table)``: what :func:`step_env` steps, shared in place."""
        return self.task, self.state, self.cell, self.params, self.table

    def engine_resets(self) -> tuple[np.ndarray, tuple[np.random.Generator, ...]]:
        """``(start cells, the envs' np_random)``: what :func:`reset_env` draws a new episode from
        (read at each call: a seeded ``reset`` gives an env a new generator)."""
        return self._start_cells, tuple(env.np_random for env in self.envs)

    def resets_compiled(self) -> bool:
        """Whether :func:`reset_env` resets every env as its ``reset()`` would: not when an env
        renders (its ``reset()`` draws or records frames)."""
        return all(env.render_mode is None for env in self.envs)

    def episode_ended(
        self, i: int, episode_return: float, length: int, terminated: bool, at: float
    ) -> tuple[dict[str, Any], bool | None]:
        """Env ``i``'s episode that ended inside a compiled stretch (which also reset the env,
        :func:`reset_env`) at wall-clock time ``at``: Monitor's ``info["episode"]`` of it (recorded
        in its Monitor) and its ``info["is_success"]`` (None where the env reports none), as
        :meth:`complete_step` would give them."""
        self.reset_infos[i] = {}
        return self._episode_record(i, episode_return, length, at), (terminated if self.reports_success else None)

    def _episode_record(self, i: int, episode_return: float, length: int, at: float) -> dict[str, Any]:
        """Monitor's ``info["episode"]`` of env ``i``'s episode ended at time ``at``, recorded in its Monitor."""
        episode = {"r": round(episode_return, 6), "l": length, "t": round(at - self.t_start, 6)}
        if self.monitors[i] is not None:
            _record_in_monitor(self.monitors[i], episode, episode_return, at)  # type: ignore[arg-type]  # checked just above
        return episode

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
                info["episode"] = self._episode_record(
                    int(i), float(self.episode_returns[i]), int(self.elapsed_steps[i]), time.time()
                )
                info["terminal_observation"] = obs[i].copy()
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
