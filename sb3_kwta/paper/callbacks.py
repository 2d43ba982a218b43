"""Callbacks of the paper's research: the authors' code's variants and the control study's test.

- :class:`AuthorsPuddleWorldEpsilon`: the epsilon rule of the authors' 2015 Matlab code for
  puddle world, which differs from the paper's text;
- :class:`AuthorsAdaptiveRates`: the same code's adaptive epsilon and alpha on mountain car and
  acrobot;
- :class:`GreedyStartsTestCallback`: the control study's frozen greedy test from fixed starts
  (:func:`mountain_car_test_starts`), with the value map against the optimum and an optional
  probe (the interference measure of :mod:`sb3_kwta.paper.representation`).

They build on the plugin's :class:`~sb3_kwta.callbacks.EpisodeStatsCallback` and are named in
the studies' settings by their dotted path (``sb3_kwta.paper.callbacks.AuthorsAdaptiveRates``).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import numpy as np
import torch as th

from sb3_kwta.callbacks import (
    EpisodeStatsCallback,
    EpsilonScheduleCallback,
    set_exploration_rate,
    set_learning_rate,
)

__all__ = ["AuthorsAdaptiveRates", "AuthorsPuddleWorldEpsilon", "GreedyStartsTestCallback", "mountain_car_test_starts"]


class AuthorsPuddleWorldEpsilon(EpsilonScheduleCallback):
    """
    Puddle world, the epsilon rule of the authors' 2015 Matlab code
    (``sarsa_gridworld_kwta.m`` at commit ``a70aebe`` of ``root-master/td-sparse``), not
    the paper's text (:class:`PuddleWorldEpsilon` is the paper's and the default).

    At the end of every episode (``n`` = episodes so far, this one included)::

        m = (sum of delta over all training steps so far) / (number of those steps)
        if n > start_after and |m| < td_threshold and the episode reached the goal:
            epsilon = clip(epsilon * decay,  floor, ceiling)
        else:
            epsilon = clip(epsilon * growth, floor, ceiling)

    ``m`` is *signed* and never reset: the code appends every step's delta to one list
    that is created once before the first episode, and its "mean delta of the episode" is
    the mean of that list. Unlike the paper's rule the decay is not permanent: a failed
    episode, or one after the running mean drifted out of the band, raises epsilon by 1 %
    (up to the ceiling), so epsilon stays 0.1 until episode ``start_after``.

    Differences from the code that remain: the code leaves out of its list the delta of
    the step that reaches the goal (``r - q(s, a)``); here every step counts, because the
    learn loop reports one mean per episode (one step of each successful episode).

    The per-episode signed mean is read from ``infos[i]["td_error_signed"]`` (over
    ``infos[i]["td_error_steps"]`` steps), where ``SARSA`` puts it; with SB3's ``DQN`` it is
    summed per step from the recomputed TD errors (:meth:`_step_td_errors`).

    :param initial_epsilon: epsilon at the start (code: 0.1)
    :param td_threshold: bound on ``|m|`` for a decay (code: 0.2)
    :param decay: factor of a decay episode (code: 0.999)
    :param growth: factor of every other episode (code: 1.01)
    :param floor: lower bound of epsilon (code: 0.001)
    :param ceiling: upper bound of epsilon (code: 0.1)
    :param start_after: episodes before any decay (code: 500; "ei > 500")
    :param verbose: verbosity level
    """

    def __init__(
        self,
        initial_epsilon: float = 0.1,
        td_threshold: float = 0.2,
        decay: float = 0.999,
        growth: float = 1.01,
        floor: float = 0.001,
        ceiling: float = 0.1,
        start_after: int = 500,
        verbose: int = 0,
    ):
        for name, value in (("initial_epsilon", initial_epsilon), ("floor", floor), ("ceiling", ceiling)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        if floor > ceiling:
            raise ValueError(f"floor must be <= ceiling, got floor={floor!r}, ceiling={ceiling!r}")
        if not 0.0 < decay <= 1.0:
            raise ValueError(f"decay must lie in (0, 1], got {decay!r}")
        if not growth >= 1.0:
            raise ValueError(f"growth must be >= 1, got {growth!r}")
        if not td_threshold > 0.0:
            raise ValueError(f"td_threshold must be > 0, got {td_threshold!r}")
        if isinstance(start_after, bool) or not isinstance(start_after, (int, np.integer)) or start_after < 0:
            raise ValueError(f"start_after must be an integer >= 0, got {start_after!r}")
        super().__init__(initial_epsilon=initial_epsilon, decay=decay, floor=floor, verbose=verbose)
        self.epsilon = min(max(initial_epsilon, floor), ceiling)
        self.td_threshold = td_threshold
        self.growth = growth
        self.ceiling = ceiling
        self.start_after = int(start_after)
        self.signed_td_sum = 0.0  #: sum of delta over all training steps so far
        self.n_td_steps = 0  #: number of those steps
        self.n_decays = 0
        self._episode_signed_sum: np.ndarray | None = None

    @property
    def running_mean_td(self) -> float:
        """The code's "mean delta": signed mean over all training steps so far (NaN before any)."""
        return self.signed_td_sum / self.n_td_steps if self.n_td_steps else float("nan")

    def _step_td_errors(self) -> np.ndarray:
        # Called per step only when the learn loop reports no episode statistics (SB3's DQN):
        # sum the signed errors here (the base class takes their absolute values).
        td_errors = super()._step_td_errors()
        if self._episode_signed_sum is None or len(self._episode_signed_sum) != len(td_errors):
            self._episode_signed_sum = np.zeros(len(td_errors))
        self._episode_signed_sum += td_errors
        return td_errors

    def _episode_signed_total(self, env_index: int, length: int) -> tuple[float, int]:
        """Sum of the episode's signed TD errors and their number."""
        info = self.locals["infos"][env_index]
        if self._episode_signed_sum is not None:
            total = float(self._episode_signed_sum[env_index])
            self._episode_signed_sum[env_index] = 0.0
        if "td_error_signed" in info:
            n = int(info.get("td_error_steps", length))
            return float(info["td_error_signed"]) * n, n
        assert self._episode_signed_sum is not None, "no td_error_signed in infos and no per-step td_errors"
        return total, int(length)

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        total, n = self._episode_signed_total(env_index, length)
        self.signed_td_sum += total
        self.n_td_steps += n
        decays = self.n_episodes > self.start_after and abs(self.running_mean_td) < self.td_threshold and reached_goal
        factor = self.decay if decays else self.growth
        self.n_decays += int(decays)
        self.epsilon = min(max(self.epsilon * factor, self.floor), self.ceiling)
        set_exploration_rate(self.model, self.epsilon)


# ------------------------------------------------------------ mountain car and acrobot
class AuthorsAdaptiveRates(EpisodeStatsCallback):
    """
    The authors' code's rule for epsilon and alpha (repository ``root-master/td-sparse``,
    commit a70aebe, ``main_MountainCar.m`` and ``main_Acrobot.m``), not the paper's text.

    After each episode: if the goal was reached and more than ``warmup`` episodes have
    been played, ``epsilon *= epsilon_success`` and ``alpha *= alpha_success``; otherwise
    (every failure, and every episode of the warm-up) ``epsilon *= epsilon_failure`` and
    ``alpha *= alpha_failure``. Both are clipped to their ``[min, max]`` bounds and start
    at their maxima. Use it in place of the paper's epsilon callback.
    Defaults: mountain car (:meth:`mountain_car`); :meth:`acrobot` gives acrobot's.

    :param epsilon_bounds: ``(min, max)`` of epsilon
    :param epsilon_success: factor after a success
    :param epsilon_failure: factor after a failure
    :param alpha_bounds: ``(min, max)`` of alpha
    :param alpha_success: factor after a success
    :param alpha_failure: factor after a failure
    :param warmup: episodes during which every episode counts as a failure (the code's ``ei > 50``)
    :param verbose: verbosity level
    """

    uses_td_error = False

    def __init__(
        self,
        epsilon_bounds: tuple[float, float] = (1e-4, 0.1),
        epsilon_success: float = 0.999,
        epsilon_failure: float = 1.01,
        alpha_bounds: tuple[float, float] = (2e-4, 1e-3),
        alpha_success: float = 0.99,
        alpha_failure: float = 1.1,
        warmup: int = 50,
        verbose: int = 0,
    ):
        super().__init__(verbose=verbose)
        for name, (lo, hi) in (("epsilon_bounds", epsilon_bounds), ("alpha_bounds", alpha_bounds)):
            if not 0.0 <= lo <= hi:
                raise ValueError(f"{name} must be (min, max) with 0 <= min <= max, got {(lo, hi)!r}")
        self.epsilon_bounds = (float(epsilon_bounds[0]), float(epsilon_bounds[1]))
        self.alpha_bounds = (float(alpha_bounds[0]), float(alpha_bounds[1]))
        self.epsilon_success, self.epsilon_failure = float(epsilon_success), float(epsilon_failure)
        self.alpha_success, self.alpha_failure = float(alpha_success), float(alpha_failure)
        self.warmup = int(warmup)
        self.epsilon = self.epsilon_bounds[1]
        self.alpha = self.alpha_bounds[1]

    @classmethod
    def mountain_car(cls, **kwargs: Any) -> AuthorsAdaptiveRates:
        """``main_MountainCar.m``: epsilon in [1e-4, 0.1] x0.999 / x1.01, alpha in [2e-4, 1e-3] x0.99 / x1.1."""
        return cls(**kwargs)

    @classmethod
    def acrobot(cls, **kwargs: Any) -> AuthorsAdaptiveRates:
        """``main_Acrobot.m``: epsilon in [1e-4, 0.05] x0.99 / x1.01, alpha in [1e-5, 1e-4] x0.99 / x1.01."""
        defaults = dict(
            epsilon_bounds=(1e-4, 0.05),
            epsilon_success=0.99,
            epsilon_failure=1.01,
            alpha_bounds=(1e-5, 1e-4),
            alpha_success=0.99,
            alpha_failure=1.01,
        )
        return cls(**{**defaults, **kwargs})

    @staticmethod
    def _clip(value: float, bounds: tuple[float, float]) -> float:
        return min(max(value, bounds[0]), bounds[1])

    def _on_training_start(self) -> None:
        set_exploration_rate(self.model, self.epsilon)
        set_learning_rate(self.model, self.alpha)

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        success = reached_goal and self.n_episodes > self.warmup
        self.epsilon = self._clip(
            self.epsilon * (self.epsilon_success if success else self.epsilon_failure), self.epsilon_bounds
        )
        self.alpha = self._clip(self.alpha * (self.alpha_success if success else self.alpha_failure), self.alpha_bounds)
        set_exploration_rate(self.model, self.epsilon)
        set_learning_rate(self.model, self.alpha)

    def _after_step(self) -> bool:
        self.logger.record("rollout/exploration_rate", self.epsilon)
        self.logger.record("train/learning_rate", self.alpha)
        return True


def mountain_car_test_starts(n_random: int = 50, seed: int = 2024) -> np.ndarray:
    """The fixed test starts of mountain car: ``(-0.5, 0)`` (the authors' test start) first, then
    ``n_random`` states drawn uniformly from the paper's box x in [-1.2, 0.5), v in [-0.07, 0.07)
    with a fixed generator, the same for every run. Shape ``(n_random + 1, 2)``."""
    rng = np.random.default_rng(seed)
    random_starts = np.stack([rng.uniform(-1.2, 0.5, n_random), rng.uniform(-0.07, 0.07, n_random)], axis=1)
    return np.concatenate([[[-0.5, 0.0]], random_starts])


def _grid_states(low: np.ndarray, high: np.ndarray, n: int) -> np.ndarray:
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(low, high)]
    return np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1).astype(np.float32)


class GreedyStartsTestCallback(EpisodeStatsCallback):
    """
    Frozen greedy test from fixed start states every ``eval_every_episodes`` training episodes.

    All starts are played at once, as one array VecEnv of the task (the environment's own
    compiled step) with the greedy action ``argmax_a q(s, a)`` (lowest index on ties, as
    ``predict``) of the frozen network: SARSA's compiled forward pass when it has one, else
    the torch Q network (DQN). Episodes end at the goal or at the env's cap T. Nothing is
    learned, no random number is drawn, so training continues exactly as without the test.

    Each test phase adds one row to :attr:`results`: ``episodes``, ``timesteps``,
    ``test_steps`` (mean over starts), ``test_success_rate``, ``test_return``, ``steps_first``
    (the first start: mountain car's (-0.5, 0), acrobot's rest), and on a ``grid_size``^d grid of
    states over the observation box: ``policy_change`` (fraction of grid states whose greedy
    action differs from the previous test's), ``frac_forward`` (greedy action 2), ``max_q``
    (max over the grid of max_a Q) and, if ``optimum`` is given (a callable from grid states to
    optimal values), ``value_rmse`` of max_a Q against it. Per start, :attr:`start_steps`
    keeps the steps of every phase.

    :param make_test_env: ``n -> VecEnv`` of ``n`` envs of the task (an :class:`~sb3_kwta.envs.array_vec_env.ArrayVecEnv`)
    :param starts: ``(n, d)`` physical start states
    :param eval_every_episodes: training episodes between tests (the issue: 100; the paper: 1000)
    :param grid_size: points per state variable of the policy grid (0: none)
    :param optimum: optional ``states -> V*(states)`` for ``value_rmse``
    :param eval_every_steps: test every this many environment steps instead (DQN, whose budget
        is in steps; the callback is then step-level)
    :param probe: optional ``model -> dict`` measured in the first test phase at or after each of
        ``probe_episodes`` (e.g. :func:`sb3_kwta.paper.representation.interference_probe`);
        each adds a row ``{episodes, timesteps, **probe(model)}`` to :attr:`probe_results`. It
        must leave the weights as it found them; its CPU time is not training time either.
    :param probe_episodes: training episode counts at which to probe
    :param verbose: 1 prints each test
    """

    uses_td_error = False
    _NOT_STATE = EpisodeStatsCallback._NOT_STATE | {"test_env", "optimum", "_grid", "_optimal", "_cpu_mark", "probe"}

    def __init__(
        self,
        make_test_env: Any,
        starts: np.ndarray,
        eval_every_episodes: int = 100,
        grid_size: int = 0,
        optimum: Any = None,
        eval_every_steps: int | None = None,
        probe: Any = None,
        probe_episodes: Iterable[int] = (),
        verbose: int = 0,
    ):
        super().__init__(verbose=verbose)
        self.probe = probe
        self.probe_pending = sorted(int(e) for e in probe_episodes) if probe is not None else []
        self.probe_results: list[dict[str, Any]] = []
        self.eval_every_steps = None if eval_every_steps is None else int(eval_every_steps)
        self.next_test_at_step = self.eval_every_steps
        if self.eval_every_steps is not None:
            self.episode_level = False  # an instance attribute: SARSA then runs its Python loop
        self.starts = np.asarray(starts, dtype=np.float64)
        self.test_env = make_test_env(len(self.starts))
        self.eval_every_episodes = int(eval_every_episodes)
        self.next_test_at = self.eval_every_episodes
        self.grid_size = int(grid_size)
        self.optimum = optimum
        self._grid = None
        self._optimal = None
        self.previous_greedy: np.ndarray | None = None
        self.results: list[dict[str, Any]] = []
        self.start_steps: list[list[int]] = []
        #: process CPU seconds spent training (tests excluded), summed over resumed sessions
        self.train_cpu_s = 0.0
        self._cpu_mark: float | None = None

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._cpu_mark = time.process_time()

    def _on_training_end(self) -> None:
        super()._on_training_end()
        self._count_training_cpu()
        self._cpu_mark = None  # nothing after learn() returns is training

    def _count_training_cpu(self) -> None:
        """Add the CPU seconds since the last mark (while training) and move the mark to now."""
        if self._cpu_mark is not None:
            now = time.process_time()
            self.train_cpu_s += now - self._cpu_mark
            self._cpu_mark = now

    def state_dict(self) -> dict[str, Any]:
        self._count_training_cpu()  # a checkpoint keeps the CPU seconds up to its own step
        return super().state_dict()

    def _q_function(self) -> Any:
        policy = self.model.policy
        if getattr(policy, "has_closed_form_update", False):
            net = policy.closed_form_net()
            return lambda obs: net.q_values_with_cache(np.ascontiguousarray(obs, dtype=np.float32))[0]

        def q(obs: np.ndarray) -> np.ndarray:
            with th.no_grad():
                return policy.q_net(th.as_tensor(np.asarray(obs, dtype=np.float32))).cpu().numpy()

        return q

    def _after_step(self) -> bool:
        if self.eval_every_steps is not None:
            if self.model.num_timesteps >= self.next_test_at_step:
                while self.next_test_at_step <= self.model.num_timesteps:
                    self.next_test_at_step += self.eval_every_steps
                self.run_test_phase()
        elif self.n_episodes >= self.next_test_at:
            while self.next_test_at <= self.n_episodes:
                self.next_test_at += self.eval_every_episodes
            self.run_test_phase()
        return True

    def play(self, q: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Greedy episodes from every start: ``(steps, returns, success)``."""
        from sb3_kwta.envs.array_vec_env import step_envs

        venv = self.test_env
        venv.reset()
        task, state, cell, params, table = venv.engine_arrays()
        n = len(self.starts)
        state[:] = self.starts
        obs = self.starts.astype(np.float32)
        steps = np.zeros(n, dtype=np.int64)
        returns = np.zeros(n)
        success = np.zeros(n, dtype=bool)
        active = np.ones(n, dtype=bool)
        cap = np.asarray(venv.max_steps)
        rewards, terminated, hit_wall = np.empty(n), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        new_obs = obs.copy()
        while active.any():
            idx = np.flatnonzero(active)
            actions = np.zeros(n, dtype=np.int64)
            actions[idx] = q(obs[idx]).argmax(axis=1)
            # every env is stepped (one compiled call); finished ones are frozen again below
            frozen_state = state.copy()
            step_envs(task, actions, state, cell, params, table, new_obs, rewards, terminated, hit_wall)
            state[~active] = frozen_state[~active]
            steps[idx] += 1
            returns[idx] += rewards[idx]
            success[idx] |= terminated[idx]
            obs[idx] = new_obs[idx]
            active &= ~terminated & (steps < cap)
        return steps, returns, success

    def run_test_phase(self) -> dict[str, Any]:
        """Play the test now and record it; returns the row added to :attr:`results`."""
        self._count_training_cpu()
        policy = self.model.policy
        was_training = policy.training
        policy.set_training_mode(False)
        try:
            q = self._q_function()
            steps, returns, success = self.play(q)
            row: dict[str, Any] = {
                "episodes": self.n_episodes,
                "timesteps": int(self.model.num_timesteps),
                "train_cpu_s": round(self.train_cpu_s, 3),
                "test_steps": float(steps.mean()),
                "test_success_rate": float(success.mean()),
                "test_return": float(returns.mean()),
                "steps_first": int(steps[0]),
                "epsilon": float(getattr(self.model, "exploration_rate", np.nan)),
                "alpha": float(self.model.lr_schedule(1.0)),
            }
            if self.grid_size:
                if self._grid is None:
                    space = self.model.observation_space
                    self._grid = _grid_states(space.low, space.high, self.grid_size)
                q_grid = np.concatenate(
                    [q(chunk) for chunk in np.array_split(self._grid, max(1, len(self._grid) // 512))]
                )
                greedy = q_grid.argmax(axis=1)
                row["policy_change"] = (
                    np.nan if self.previous_greedy is None else float((greedy != self.previous_greedy).mean())
                )
                self.previous_greedy = greedy
                row["frac_forward"] = float((greedy == q_grid.shape[1] - 1).mean())
                row["max_q"] = float(q_grid.max())
                if self.optimum is not None:
                    if self._optimal is None:
                        self._optimal = self.optimum(self._grid)
                    row["value_rmse"] = float(np.sqrt(np.mean((q_grid.max(axis=1) - self._optimal) ** 2)))
            if self.probe_pending and self.n_episodes >= self.probe_pending[0]:
                while self.probe_pending and self.probe_pending[0] <= self.n_episodes:
                    self.probe_pending.pop(0)
                self.probe_results.append(
                    {"episodes": self.n_episodes, "timesteps": int(self.model.num_timesteps), **self.probe(self.model)}
                )
        finally:
            policy.set_training_mode(was_training)
            if self._cpu_mark is not None:
                self._cpu_mark = time.process_time()  # the test's own CPU time is not training
        self.results.append(row)
        self.start_steps.append(steps.tolist())
        for key in ("test_steps", "test_success_rate", "test_return"):
            self.logger.record(f"test/{key}", row[key])
        if self.verbose >= 1:
            print(f"test after {self.n_episodes} episodes: {row}")
        return row
