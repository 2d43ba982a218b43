"""The paper's training protocol as Stable-Baselines3 callbacks (section 4).

Rafati & Noelle change the exploration probability epsilon per episode, stop
training on a convergence rule, and test the frozen greedy policy every 1000
training episodes. Each of these is one callback here:

- :class:`PuddleWorldEpsilon`, :class:`MountainCarEpsilon`, :class:`AcrobotEpsilon`:
  the three epsilon schedules;
- :class:`StopOnConvergence`: "until the average absolute value of delta was below
  ... and the goal location was consistently reached, or a maximum of ... episodes";
- :class:`FrozenTestCallback`: "no changes to the weights and no exploration during
  the testing phase".

The epsilon schedules live in :mod:`sb3_kwta.epsilon_schedules` and the base class in
:mod:`sb3_kwta.episode_stats`; all are importable from here. All of them build on
:class:`EpisodeStatsCallback`, which turns the per-step stream
of an SB3 learn loop into per-episode statistics (mean ``|delta|``, goal reached, length).
They talk to the algorithm only through SB3's callback interface and work with
``sb3_kwta.SARSA`` (which hands over its TD errors as ``locals["td_errors"]``) and
with SB3's ``DQN`` (whose one-step TD error is recomputed here, see
:func:`one_step_td_error`). The authors' code's variants and the control study's tests are the
research layer's (:mod:`sb3_kwta.paper.callbacks`).
"""

from __future__ import annotations

import random
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecEnv,
    sync_envs_normalization,
)

from sb3_kwta.episode_stats import (
    EpisodeStatsCallback,
    one_step_td_error,
    set_exploration_rate,
    set_learning_rate,
)
from sb3_kwta.epsilon_schedules import (
    PAPER_EPSILON,
    AcrobotEpsilon,
    EpsilonScheduleCallback,
    MountainCarEpsilon,
    PuddleWorldEpsilon,
)

#: Every callback of the protocol is importable from here (the zoo files name them
#: ``sb3_kwta.callbacks.<Name>``), wherever it is defined.
__all__ = [
    "PAPER_EPSILON",
    "PAPER_STOPPING",
    "AcrobotEpsilon",
    "EpisodeStatsCallback",
    "EpsilonScheduleCallback",
    "FrozenTestCallback",
    "MountainCarEpsilon",
    "PuddleWorldEpsilon",
    "StopOnConvergence",
    "one_step_td_error",
    "set_exploration_rate",
    "set_learning_rate",
]


#: The paper's stopping thresholds per task, keyword arguments of :class:`StopOnConvergence`.
PAPER_STOPPING: dict[str, dict[str, float | int]] = {
    "puddle_world": {"td_threshold": 0.01, "max_episodes": 44_100},
    "mountain_car": {"td_threshold": 0.05, "max_episodes": 200_000},
    "acrobot": {"td_threshold": 0.05, "max_episodes": 200_000},
}


class StopOnConvergence(EpisodeStatsCallback):
    """
    The paper's stopping rule: "until the average absolute value of delta was below
    ``td_threshold`` and the goal location was consistently reached, or a maximum of
    ``max_episodes`` episodes had been completed".

    Training stops (``on_step`` returns ``False``) at the step where either

    - the last ``window`` episodes (over all envs, in the order they ended) are all
      recorded, the mean of their per-episode mean ``|delta|`` is below
      ``td_threshold``, and at least a fraction ``min_success_rate`` of them reached
      the goal; or
    - :attr:`n_episodes` has reached ``max_episodes``.

    "Consistently reached" is not quantified in the paper; ``window=100`` episodes with
    ``min_success_rate=1.0`` is this package's choice. The authors' Matlab puddle-world
    code instead counts consecutive "good" episodes (``|mean delta| < 0.1`` and goal
    reached) and stops when that count exceeds the number of grid states (441) and the
    current ``|mean delta| < 0.05``; its "mean delta" is signed and, because the list of
    deltas is never cleared between episodes, a running mean over all steps so far.

    Use :meth:`paper` (or :data:`PAPER_STOPPING`) for the per-task numbers.
    :attr:`recent_abs_td`, :attr:`recent_success`, :attr:`n_episodes`,
    :attr:`converged` are plain attributes, so a checkpoint can store and restore them.

    :param td_threshold: bound on the window's mean ``|delta|``
    :param window: number of most recent episodes the rule looks at
    :param min_success_rate: fraction of the window that must have reached the goal
    :param max_episodes: stop after this many episodes over all envs (``None``: no cap)
    :param verbose: verbosity level: 1 prints why training stopped
    """

    def __init__(
        self,
        td_threshold: float,
        window: int = 100,
        min_success_rate: float = 1.0,
        max_episodes: int | None = None,
        verbose: int = 0,
    ):
        super().__init__(verbose=verbose)
        assert window >= 1, "window must hold at least one episode"
        self.td_threshold = td_threshold
        self.window = window
        self.min_success_rate = min_success_rate
        self.max_episodes = max_episodes
        self.recent_abs_td: list[float] = []
        self.recent_success: list[bool] = []
        self.converged = False
        self.stop_reason: str | None = None

    @classmethod
    def paper(cls, task: str, **kwargs: Any) -> StopOnConvergence:
        """
        The stopping rule with the paper's numbers for ``task``.

        :param task: ``"puddle_world"``, ``"mountain_car"`` or ``"acrobot"``
        :param kwargs: overrides of the other constructor arguments
        :return: the callback
        """
        return cls(**{**PAPER_STOPPING[task], **kwargs})

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> bool:
        self.recent_abs_td.append(mean_abs_td)
        self.recent_success.append(reached_goal)
        del self.recent_abs_td[: -self.window]
        del self.recent_success[: -self.window]
        if (
            len(self.recent_abs_td) == self.window
            and float(np.mean(self.recent_abs_td)) < self.td_threshold
            and float(np.mean(self.recent_success)) >= self.min_success_rate
        ):
            self.converged = True
            self.stop_reason = "converged"
        elif self.max_episodes is not None and self.n_episodes >= self.max_episodes:
            self.stop_reason = "max_episodes"
        else:
            return True
        if self.verbose >= 1:
            print(f"StopOnConvergence: stopping after {self.n_episodes} episodes ({self.stop_reason})")
        return False


def _rng_states() -> tuple[Any, ...]:
    cuda_states = th.cuda.get_rng_state_all() if th.cuda.is_available() else None
    return random.getstate(), np.random.get_state(), th.get_rng_state(), cuda_states


def _restore_rng_states(states: tuple[Any, ...]) -> None:
    random.setstate(states[0])
    np.random.set_state(states[1])
    th.set_rng_state(states[2])
    if states[3] is not None:
        th.cuda.set_rng_state_all(states[3])


class FrozenTestCallback(EpisodeStatsCallback):
    """
    The paper's test phase: "after every epoch of 1000 training episodes ... the weight
    parameters were frozen and no exploration was allowed".

    Every ``eval_every_episodes`` training episodes (over all envs) it plays
    ``n_test_episodes`` episodes on ``test_env`` with the greedy action
    ``model.predict(obs, deterministic=True)`` and records for each one a row of
    :attr:`results`: ``episodes`` (training episodes so far), ``timesteps``,
    ``mean_abs_td`` (mean ``|delta|`` of SARSA's error ``r + gamma q(s', a') - q(s, a)``
    with the greedy ``a'`` and ``q = model.policy.q_net``, ``delta = r - q(s, a)`` at a
    termination), ``steps``, ``return`` and ``success`` (``info["is_success"]``). The
    means are logged as ``test/td_error``, ``test/ep_len_mean``, ``test/ep_rew_mean``,
    ``test/success_rate`` (recorded, not dumped: they appear in the algorithm's next
    logger dump).

    Nothing is learned, the policy is put in evaluation mode, and Python's, NumPy's and
    torch's global random states are restored afterwards, so the training run continues
    exactly as without the test. Only ``test_env`` is stepped; it must end its episodes
    by itself (the tasks' step limit ``T``). With several test envs, episodes are spread
    evenly over them as in SB3's ``evaluate_policy``.

    :param test_env: environment for the test episodes (a gymnasium ``Env`` or a ``VecEnv``),
        separate from the training envs
    :param eval_every_episodes: training episodes between test phases (paper: 1000)
    :param n_test_episodes: test episodes per test phase
    :param verbose: verbosity level: 1 prints a summary per test phase
    """

    uses_td_error = False

    def __init__(
        self,
        test_env: gym.Env | VecEnv,
        eval_every_episodes: int = 1000,
        n_test_episodes: int = 1,
        verbose: int = 0,
    ):
        super().__init__(verbose=verbose)
        if not isinstance(test_env, VecEnv):
            env = test_env
            test_env = DummyVecEnv([lambda: env])
        self.test_env = test_env
        self.eval_every_episodes = eval_every_episodes
        self.n_test_episodes = n_test_episodes
        self.next_test_at = eval_every_episodes
        self.results: list[dict[str, Any]] = []

    def _after_step(self) -> bool:
        if self.n_episodes >= self.next_test_at:
            # Several envs can end episodes on one step: test once, then move the mark
            # past the current count.
            while self.next_test_at <= self.n_episodes:
                self.next_test_at += self.eval_every_episodes
            self.run_test_phase()
        return True

    def run_test_phase(self) -> list[dict[str, Any]]:
        """
        Play the test episodes now, record and log them.

        :return: the rows added to :attr:`results`
        """
        model = self.model
        policy = model.policy
        env = self.test_env
        training_env = model.get_env()
        if training_env is not None:
            sync_envs_normalization(training_env, env)
        n_envs = env.num_envs
        targets = np.array([(self.n_test_episodes + i) // n_envs for i in range(n_envs)])
        counts = np.zeros(n_envs, dtype=np.int64)
        abs_td_sum = np.zeros(n_envs)
        steps = np.zeros(n_envs, dtype=np.int64)
        returns = np.zeros(n_envs)
        rows: list[dict[str, Any]] = []

        rng_states = _rng_states()
        was_training = policy.training
        policy.set_training_mode(False)
        try:
            obs = env.reset()
            while (counts < targets).any():
                actions, _ = model.predict(obs, deterministic=True)  # type: ignore[arg-type]  # observations are arrays (Box or discrete spaces), never dicts
                new_obs, rewards, dones, infos = env.step(actions)
                delta = one_step_td_error(
                    policy,
                    obs,  # type: ignore[arg-type]  # observations are arrays (Box or discrete spaces)
                    actions,
                    rewards,
                    new_obs,  # type: ignore[arg-type]  # the same
                    dones,
                    infos,
                    model.gamma,  # type: ignore[attr-defined]  # SARSA and DQN both have gamma
                    next_q_net=policy.q_net,  # type: ignore[arg-type]  # a module, typed by nn.Module.__getattr__
                )
                abs_td_sum += np.abs(delta)
                steps += 1
                returns += rewards
                for i in np.flatnonzero(dones):
                    if counts[i] < targets[i]:
                        rows.append(
                            {
                                "episodes": self.n_episodes,
                                "timesteps": model.num_timesteps,
                                "mean_abs_td": float(abs_td_sum[i] / steps[i]),
                                "steps": int(steps[i]),
                                "return": float(returns[i]),
                                "success": bool(infos[i].get("is_success", False)),
                            }
                        )
                        counts[i] += 1
                    abs_td_sum[i] = returns[i] = 0.0
                    steps[i] = 0
                obs = new_obs
        finally:
            policy.set_training_mode(was_training)
            _restore_rng_states(rng_states)

        self.results.extend(rows)
        self.logger.record("test/td_error", float(np.mean([r["mean_abs_td"] for r in rows])))
        self.logger.record("test/ep_len_mean", float(np.mean([r["steps"] for r in rows])))
        self.logger.record("test/ep_rew_mean", float(np.mean([r["return"] for r in rows])))
        self.logger.record("test/success_rate", float(np.mean([r["success"] for r in rows])))
        if self.verbose >= 1:
            print(
                f"Test after {self.n_episodes} episodes: success {np.mean([r['success'] for r in rows]):.2f}, "
                f"steps {np.mean([r['steps'] for r in rows]):.1f}"
            )
        return rows
