"""Vectorised versions of the three tasks: all ``n_envs`` copies stepped as numpy arrays.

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

:func:`make_vec_env` returns the fast VecEnv for the three ids and SB3's
``make_vec_env`` (``Monitor`` + ``DummyVecEnv``) for anything else.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common import env_util
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from sb3_kwta.envs.acrobot import AcrobotEnv
from sb3_kwta.envs.mountain_car import MountainCarEnv
from sb3_kwta.envs.puddle_world import PuddleWorldEnv

_TWO_PI = 2.0 * math.pi


class ArrayVecEnv(DummyVecEnv):
    """A ``DummyVecEnv`` whose ``step`` advances all envs as arrays (see the module docstring).

    Subclasses hold the state of every env in arrays and define :meth:`_step_arrays`,
    :meth:`_load` (env -> arrays, after a reset) and :meth:`_store` (arrays -> env).
    Infos per step: ``is_success`` (and what the single env adds), and at an episode's
    end ``terminal_observation``, ``TimeLimit.truncated`` and Monitor's
    ``episode = {"r", "l", "t"}``.
    """

    env_class: type[gym.Env]
    #: False until a subclass has made its state arrays: ``DummyVecEnv.__init__`` already asks
    #: the envs for ``render_mode`` through :meth:`get_attr`, before those arrays exist.
    _arrays_ready = False

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        for env in self.envs:
            if type(env) is not self.env_class:
                raise TypeError(f"{type(self).__name__} steps {self.env_class.__name__}s, got {type(env).__name__}")
        self.max_steps = np.array([env.max_steps for env in self.envs])
        self.elapsed_steps = np.zeros(self.num_envs, dtype=np.int64)
        self.episode_returns = np.zeros(self.num_envs)
        self.t_start = time.time()

    # ------------------------------------------------------------- subclass API
    def _step_arrays(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Advance every env by its action: ``(obs float32, rewards, terminated, extra info arrays)``."""
        raise NotImplementedError

    def _load(self, i: int) -> None:
        raise NotImplementedError

    def _store(self, i: int) -> None:
        raise NotImplementedError

    def _take_over_states(self) -> None:
        """Called last in a subclass's ``__init__``: from now on the arrays hold the state, and an
        env that was already reset (and stepped) is continued from where it is, as ``DummyVecEnv``
        over that env would continue it (``SARSA.load(..., env=env, force_reset=False)``)."""
        self._arrays_ready = True
        self._load_all()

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
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [
            {"is_success": term, "TimeLimit.truncated": trunc}  # as DummyVecEnv: on every step
            for term, trunc in zip(terminated.tolist(), truncated.tolist())
        ]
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
                # the env's own reset: its seeding, its start distribution
                obs[i], self.reset_infos[i] = self.envs[i].reset()
                self._reset_stats(i)
        return obs, rewards.astype(np.float32), dones, infos

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # the episode statistics are recorded as Monitor records them
        if wrapper_class is Monitor:
            return [True] * len(self._get_indices(indices))
        return super().env_is_wrapped(wrapper_class, indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        self._store_all()
        return super().get_attr(attr_name, indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._store_all()
        super().set_attr(attr_name, value, indices)
        self._load_all()

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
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
                self.elapsed_steps[i] = env._elapsed_steps

    @staticmethod
    def _has_state(env: gym.Env) -> bool:
        return getattr(env, "state", None) is not None or getattr(env, "_cell", None) is not None


class PuddleWorldVecEnv(ArrayVecEnv):
    """Noise-free :class:`PuddleWorldEnv`: every step is a lookup in the env's tabulated
    :meth:`~PuddleWorldEnv.transition` (next cell, reward, termination, wall)."""

    env_class = PuddleWorldEnv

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
        self.next_cell = np.zeros((len(cells), n_actions), dtype=np.int64)
        self.rewards = np.zeros((len(cells), n_actions))
        self.terminates = np.zeros((len(cells), n_actions), dtype=bool)
        self.hits_wall = np.zeros((len(cells), n_actions), dtype=bool)
        for c, cell in enumerate(cells):
            for a in range(n_actions):
                next_cell, reward, terminated = env.transition(cell, a)
                self.next_cell[c, a] = next_cell[0] * env.grid_size + next_cell[1]
                self.rewards[c, a], self.terminates[c, a] = reward, terminated
                self.hits_wall[c, a] = next_cell == cell
        self.positions = np.array([env.position_of(cell) for cell in cells], dtype=np.float32)
        self.cell = np.zeros(self.num_envs, dtype=np.int64)
        self._take_over_states()

    def _step_arrays(self, actions):
        c, a = self.cell, actions
        rewards, terminated, hit_wall = self.rewards[c, a], self.terminates[c, a], self.hits_wall[c, a]
        self.cell = self.next_cell[c, a]
        return self.positions[self.cell], rewards, terminated, {"hit_wall": hit_wall}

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

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        self.force = np.array([env.force for env in self.envs])
        self.x, self.v = np.zeros(self.num_envs), np.zeros(self.num_envs)
        self._take_over_states()

    def _step_arrays(self, actions):
        E = MountainCarEnv
        a = actions.astype(np.int64) - 1
        acceleration = self.force * a - E.GRAVITY * np.cos(E.HILL_FREQUENCY * self.x)
        v = np.minimum(np.maximum(self.v + acceleration, -E.MAX_SPEED), E.MAX_SPEED)
        x = np.minimum(np.maximum(self.x + v, E.MIN_POSITION), E.MAX_POSITION)
        v[(x == E.MIN_POSITION) & (v < 0.0)] = 0.0  # inelastic left wall
        terminated = x >= E.GOAL_POSITION
        rewards = np.where(terminated, E.GOAL_REWARD, E.STEP_REWARD)
        self.x, self.v = x, v
        return np.stack([x, v], axis=1).astype(np.float32), rewards, terminated, {}

    def _load(self, i: int) -> None:
        self.x[i], self.v[i] = self.envs[i].state

    def _store(self, i: int) -> None:
        self.envs[i].state = np.array([self.x[i], self.v[i]], dtype=np.float64)


class AcrobotVecEnv(ArrayVecEnv):
    """:class:`AcrobotEnv`'s ``integrate()`` on an ``(n_envs, 4)`` array of states."""

    env_class = AcrobotEnv

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        env = self.envs[0]
        for other in self.envs:
            if (other.dynamics, other.integrator) != (env.dynamics, env.integrator):
                raise ValueError("AcrobotVecEnv needs the same dynamics and integrator in every env")
        self.dynamics, self.integrator = env.dynamics, env.integrator
        self.state = np.zeros((self.num_envs, 4))
        self.torques = np.array(AcrobotEnv.TORQUES)
        self._take_over_states()

    def accelerations(self, s: np.ndarray, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`AcrobotEnv.equations_of_motion` on a batch of states."""
        return AcrobotEnv.equations_of_motion(
            s[:, 0], s[:, 1], s[:, 2], s[:, 3], torque, self.dynamics == "book", cos=np.cos, sin=np.sin
        )

    def _derivative(self, s: np.ndarray, torque: np.ndarray) -> np.ndarray:
        ddth1, ddth2 = self.accelerations(s, torque)
        return np.stack([s[:, 2], s[:, 3], ddth1, ddth2], axis=1)

    @staticmethod
    def _bound_and_wrap(s: np.ndarray) -> np.ndarray:
        E = AcrobotEnv
        return np.stack([
            np.remainder(s[:, 0] + math.pi, _TWO_PI) - math.pi,
            np.remainder(s[:, 1] + math.pi, _TWO_PI) - math.pi,
            np.minimum(np.maximum(s[:, 2], -E.MAX_VEL_1), E.MAX_VEL_1),
            np.minimum(np.maximum(s[:, 3], -E.MAX_VEL_2), E.MAX_VEL_2),
        ], axis=1)

    #: Below this many envs, each env's own scalar :meth:`AcrobotEnv.integrate` is faster
    #: than ~200 numpy calls on tiny arrays (21 us against 200 us per step for one env).
    ARRAY_MIN_ENVS = 8

    def _step_arrays(self, actions):
        if self.num_envs < self.ARRAY_MIN_ENVS:
            s = np.array([
                env.integrate(state, AcrobotEnv.TORQUES[a]) for env, state, a in zip(self.envs, self.state, actions.tolist())
            ])
        else:
            s = self._integrate(self.state, self.torques[actions])
        self.state = s
        E = AcrobotEnv
        tip_height = -E.LINK_LENGTH_1 * np.cos(s[:, 0]) - E.LINK_LENGTH_2 * np.cos(s[:, 0] + s[:, 1])
        terminated = tip_height > E.GOAL_HEIGHT
        rewards = np.where(terminated, E.GOAL_REWARD, E.STEP_REWARD)
        return s.astype(np.float32), rewards, terminated, {}

    def _integrate(self, s: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """:meth:`AcrobotEnv.integrate` on a batch of states."""
        E = AcrobotEnv
        dt = E.DT
        for _ in range(E.SUBSTEPS):
            if self.integrator == "euler":
                ddth1, ddth2 = self.accelerations(s, torque)
                dth1 = np.minimum(np.maximum(s[:, 2] + dt * ddth1, -E.MAX_VEL_1), E.MAX_VEL_1)
                dth2 = np.minimum(np.maximum(s[:, 3] + dt * ddth2, -E.MAX_VEL_2), E.MAX_VEL_2)
                s = np.stack([s[:, 0] + dt * dth1, s[:, 1] + dt * dth2, dth1, dth2], axis=1)
            else:
                k1 = self._derivative(s, torque)
                k2 = self._derivative(s + dt / 2 * k1, torque)
                k3 = self._derivative(s + dt / 2 * k2, torque)
                k4 = self._derivative(s + dt * k3, torque)
                s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            s = self._bound_and_wrap(s)
        return s

    def _load(self, i: int) -> None:
        self.state[i] = self.envs[i].state

    def _store(self, i: int) -> None:
        self.envs[i].state = self.state[i].copy()


#: The fast VecEnv of each registered task.
VEC_ENVS: dict[str, type[ArrayVecEnv]] = {
    "sb3_kwta/PuddleWorld-v0": PuddleWorldVecEnv,
    "sb3_kwta/MountainCar-v0": MountainCarVecEnv,
    "sb3_kwta/Acrobot-v0": AcrobotVecEnv,
}


#: Gymnasium wrappers that ``gymnasium.make`` adds and that only check API use.
_CHECK_WRAPPERS = (gym.wrappers.OrderEnforcing, gym.wrappers.PassiveEnvChecker)


def as_array_vec_env(env: gym.Env) -> ArrayVecEnv | None:
    """The array VecEnv of a single task env, bare or as ``gymnasium.make`` returns it.

    ``None`` for anything else: another env, a noisy puddle world, or an env with any wrapper
    beyond make()'s API checks (a user's wrapper must keep running, so SB3's own stack is used).
    """
    inner = env
    while isinstance(inner, _CHECK_WRAPPERS):
        inner = inner.env
    vec_class = next((c for c in VEC_ENVS.values() if type(inner) is c.env_class), None)
    if vec_class is None or getattr(inner, "noise_std", 0.0) != 0.0:
        return None
    return vec_class([lambda: inner])


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    **sb3_kwargs: Any,
) -> VecEnv:
    """``n_envs`` copies of ``env_id`` as one VecEnv, seeded as SB3's ``make_vec_env`` seeds.

    The three tasks of the paper get their array VecEnv (noise-free puddle world only);
    any other id, or extra arguments of SB3's ``make_vec_env`` (``wrapper_class``,
    ``monitor_dir``, ...), give SB3's ``make_vec_env``.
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

    venv = vec_class([make_env(i) for i in range(n_envs)])
    venv.seed(seed)
    return venv
