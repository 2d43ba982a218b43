"""The paper's training protocol as Stable-Baselines3 callbacks (section 4).

Rafati & Noelle change the exploration probability epsilon per episode, stop
training on a convergence rule, and test the frozen greedy policy every 1000
training episodes. Each of these is one callback here:

- :class:`PuddleWorldEpsilon`, :class:`MountainCarEpsilon`, :class:`AcrobotEpsilon`:
  the three epsilon schedules; :class:`AuthorsPuddleWorldEpsilon`: the rule of the
  authors' 2015 Matlab code for puddle world, which differs from the paper's text;
- :class:`StopOnConvergence`: "until the average absolute value of delta was below
  ... and the goal location was consistently reached, or a maximum of ... episodes";
- :class:`FrozenTestCallback`: "no changes to the weights and no exploration during
  the testing phase".

All of them build on :class:`EpisodeStatsCallback`, which turns the per-step stream
of an SB3 learn loop into per-episode statistics (mean |delta|, goal reached, length).
They talk to the algorithm only through SB3's callback interface and work with
``sb3_kwta.SARSA`` (which hands over its TD errors as ``locals["td_errors"]``) and
with SB3's ``DQN`` (whose one-step TD error is recomputed here, see
:func:`one_step_td_error`).
"""

from __future__ import annotations

import copy
import random
import time
from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import ConstantSchedule
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecEnv,
    VecNormalize,
    sync_envs_normalization,
)

__all__ = [
    "PAPER_EPSILON",
    "PAPER_STOPPING",
    "AcrobotEpsilon",
    "AuthorsAdaptiveRates",
    "AuthorsPuddleWorldEpsilon",
    "EpisodeStatsCallback",
    "EpsilonScheduleCallback",
    "FrozenTestCallback",
    "GreedyStartsTestCallback",
    "MountainCarEpsilon",
    "PuddleWorldEpsilon",
    "StopOnConvergence",
    "mountain_car_test_starts",
    "one_step_td_error",
    "set_exploration_rate",
    "set_learning_rate",
]


def set_exploration_rate(model: Any, epsilon: float) -> None:
    """
    Set the model's epsilon so that it survives the algorithm's own schedule.

    Both ``SARSA`` and SB3's ``DQN`` re-read ``model.exploration_schedule`` after the
    callbacks of a step have run; replacing the schedule by a constant one makes the
    callback's value the one the next action is drawn with.

    :param model: an SB3 algorithm with ``exploration_rate`` and ``exploration_schedule``
    :param epsilon: the new exploration probability
    """
    model.exploration_rate = float(epsilon)
    model.exploration_schedule = ConstantSchedule(float(epsilon))


def set_learning_rate(model: Any, alpha: float) -> None:
    """
    Set the model's learning rate alpha from now on (at an episode's end).

    SARSA reads ``model.lr_schedule`` at every step (its compiled engine at every stretch),
    so a constant schedule makes ``alpha`` the step size of the next update.

    :param model: an SB3 algorithm with ``lr_schedule``
    :param alpha: the new learning rate
    """
    model.learning_rate = float(alpha)
    model.lr_schedule = ConstantSchedule(float(alpha))


def one_step_td_error(
    policy: Any,
    obs: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    new_obs: np.ndarray,
    dones: np.ndarray,
    infos: list[dict[str, Any]],
    gamma: float,
    next_q_net: th.nn.Module | None = None,
    vec_normalize_env: VecNormalize | None = None,
) -> np.ndarray:
    """
    One-step TD error of a vectorised transition with a greedy next action.

    ``delta = r + gamma (1 - terminated) max_a' q_next(s', a') - q(s, a)``, with
    ``q = policy.q_net``. For a finished episode ``s'`` is
    ``infos[i]["terminal_observation"]``; a time-limit truncation
    (``infos[i]["TimeLimit.truncated"]``) still bootstraps, a termination does not
    (the paper: ``delta = r - q(s, a)`` at the goal).

    With ``next_q_net = policy.q_net_target`` this is DQN's TD error; with
    ``next_q_net = policy.q_net`` and greedy actions it is the SARSA error of the
    frozen greedy policy (its next action is the arg max).

    :param policy: the model's policy (``policy.q_net``, ``policy.obs_to_tensor``)
    :param obs: observations before the step, shape ``(n_envs, ...)``
    :param actions: actions taken, shape ``(n_envs,)``
    :param rewards: rewards received, shape ``(n_envs,)``
    :param new_obs: observations returned by ``VecEnv.step`` (already reset for done envs)
    :param dones: episode-end flags, shape ``(n_envs,)``
    :param infos: the step's info dicts
    :param gamma: discount factor
    :param next_q_net: network evaluating ``s'``; defaults to ``policy.q_net``
    :param vec_normalize_env: unused (kept for compatibility): ``VecNormalize`` already
        normalises the terminal observations it puts into the infos
    :return: the TD error per env, float array of shape ``(n_envs,)``
    """
    next_obs = np.array(new_obs, copy=True)
    terminated = np.zeros(len(dones), dtype=bool)
    for i in np.flatnonzero(dones):
        terminated[i] = not infos[i].get("TimeLimit.truncated", False)
        terminal_obs = infos[i].get("terminal_observation")
        if terminal_obs is not None:
            # VecNormalize already normalises infos["terminal_observation"] in its step_wait
            next_obs[i] = terminal_obs
    q_net = policy.q_net
    next_q_net = q_net if next_q_net is None else next_q_net
    with th.no_grad():
        obs_tensor = policy.obs_to_tensor(obs)[0]
        next_obs_tensor = policy.obs_to_tensor(next_obs)[0]
        actions_tensor = th.as_tensor(np.asarray(actions), device=obs_tensor.device).long().reshape(-1, 1)
        q_sa = q_net(obs_tensor).gather(1, actions_tensor).squeeze(1)
        q_next = next_q_net(next_obs_tensor).max(dim=1).values
    not_terminated = th.as_tensor(~terminated, dtype=q_sa.dtype, device=q_sa.device)
    rewards_tensor = th.as_tensor(np.asarray(rewards), dtype=q_sa.dtype, device=q_sa.device)
    delta = rewards_tensor + gamma * not_terminated * q_next - q_sa
    return delta.cpu().numpy().astype(np.float64)


class EpisodeStatsCallback(BaseCallback):
    """
    Base class: per-episode statistics of the training stream, for any number of envs.

    At each step it adds ``|delta|`` of every env to that env's running sum and counts
    the step; when an env's episode ends it calls
    :meth:`_on_episode_end` with ``(env index, mean |delta| of the episode, goal
    reached, length)`` and starts that env's next episode from zero. Two envs ending
    on the same step are two episodes.

    With ``SARSA`` (whose learn loop passes ``locals["td_errors"]``) the statistics of a
    finished episode come from its ``info``, where SARSA puts them: ``td_error`` (mean
    ``|delta|``), ``td_error_signed`` (mean ``delta``) and ``td_error_steps``. Nothing is done
    at other steps, so these callbacks are episode-level (:attr:`episode_level`) and SARSA's
    compiled engine calls them only when an episode ends. With SB3's ``DQN`` ``delta`` is
    recomputed each step with :func:`one_step_td_error` from ``model._last_obs`` (still the
    pre-step observation while callbacks run), the online network and the target network,
    and summed here. "Goal reached" is the finished episode's ``info["is_success"]``
    (``False`` if absent).

    A subclass whose rule ignores ``delta`` sets :attr:`uses_td_error` to ``False``:
    then no TD error is recomputed for DQN and ``mean_abs_td`` is NaN unless the learn
    loop provides ``td_errors``.

    :attr:`n_episodes` counts episodes over all envs and is kept across ``learn()``
    calls. The per-env partial sums are plain attributes too; they restart only when
    the number of envs changes.

    :param verbose: verbosity level: 0 no output, 1 info messages
    """

    uses_td_error: bool = True
    #: SARSA needs to call ``on_step`` only at steps on which an episode ends
    episode_level: bool = True

    def __init__(self, verbose: int = 0):
        super().__init__(verbose=verbose)
        self.n_episodes = 0
        self.episode_abs_td_sum: np.ndarray | None = None
        self.episode_length: np.ndarray | None = None

    def _init_callback(self) -> None:
        # a learn() that starts at step 0 also resets the envs: no episode is under way
        self._reset_episode_sums(int(self.model.n_envs), fresh=self.model.num_timesteps == 0)

    def _reset_episode_sums(self, n_envs: int, fresh: bool = False) -> None:
        if fresh or self.episode_length is None or len(self.episode_length) != n_envs:
            self.episode_abs_td_sum = np.zeros(n_envs, dtype=np.float64)
            self.episode_length = np.zeros(n_envs, dtype=np.int64)

    #: Attributes that wire the callback to a running ``learn``, not state of the run.
    _NOT_STATE = frozenset({"model", "locals", "globals", "parent"})

    def state_dict(self) -> dict[str, Any]:
        """
        The callback's state: a deep copy of its plain attributes (step and episode
        counters, per-env sums, epsilon and phase flags, recent episodes, test results).

        Environments (e.g. :class:`FrozenTestCallback`'s ``test_env``) are left out;
        :func:`sb3_kwta.checkpoint.save_checkpoint` saves their state separately.

        :return: attribute name -> value
        """
        return copy.deepcopy(
            {
                k: v
                for k, v in vars(self).items()
                if k not in self._NOT_STATE and not isinstance(v, (gym.Env, VecEnv))
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """
        Restore a state from :meth:`state_dict` (of a callback of the same class).

        :param state: attribute name -> value
        """
        unknown = set(state) - set(vars(self))
        if unknown:
            raise ValueError(f"{type(self).__name__} has no attributes {sorted(unknown)} (state of another callback?)")
        for key, value in copy.deepcopy(state).items():
            setattr(self, key, value)

    def _step_td_errors(self) -> np.ndarray:
        td_errors = self.locals.get("td_errors")
        if td_errors is not None:
            return np.asarray(td_errors, dtype=np.float64).reshape(-1)
        if not self.uses_td_error:
            return np.full(len(self.locals["dones"]), np.nan)
        policy = self.model.policy
        return one_step_td_error(
            policy,
            self.model._last_obs,
            self.locals["actions"],
            self.locals["rewards"],
            self.locals["new_obs"],
            self.locals["dones"],
            self.locals["infos"],
            self.model.gamma,
            next_q_net=getattr(policy, "q_net_target", None),
            vec_normalize_env=self.model.get_vec_normalize_env(),
        )

    def _on_step(self) -> bool:
        dones = np.asarray(self.locals["dones"], dtype=bool).reshape(-1)
        infos = self.locals["infos"]
        from_infos = "td_errors" in self.locals  # SARSA reports each episode's statistics
        if not from_infos:
            self._reset_episode_sums(len(dones))
            assert self.episode_abs_td_sum is not None and self.episode_length is not None
            self.episode_abs_td_sum += np.abs(self._step_td_errors())
            self.episode_length += 1
        continue_training = True
        for env_index in np.flatnonzero(dones):
            info = infos[env_index]
            if from_infos:
                length, mean_abs_td = int(info["td_error_steps"]), float(info["td_error"])
            else:
                length = int(self.episode_length[env_index])
                mean_abs_td = float(self.episode_abs_td_sum[env_index] / length)
                self.episode_abs_td_sum[env_index] = 0.0
                self.episode_length[env_index] = 0
            reached_goal = bool(info.get("is_success", False))
            self.n_episodes += 1
            if self._on_episode_end(int(env_index), mean_abs_td, reached_goal, length) is False:
                continue_training = False
        return self._after_step() and continue_training

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> bool | None:
        """
        Hook called once per finished episode, after :attr:`n_episodes` was incremented.

        :param env_index: index of the env whose episode ended
        :param mean_abs_td: mean of ``|delta|`` over the episode's steps
        :param reached_goal: whether the episode ended at the goal (``info["is_success"]``)
        :param length: number of steps of the episode
        :return: ``False`` to stop training (after the remaining episodes of this step
            have been processed), anything else to continue
        """
        return None

    def _after_step(self) -> bool:
        """
        Hook called once per step after all episode ends of the step were processed.

        :return: ``False`` to stop training
        """
        return True


class EpsilonScheduleCallback(EpisodeStatsCallback):
    """
    Base class of the paper's epsilon schedules.

    :attr:`epsilon` is the current value. It is written to the model at the start of
    every ``learn()`` (so the algorithm's own schedule, e.g. DQN's linear one, never
    acts) and whenever it changes, through :func:`set_exploration_rate`, and it is
    logged as ``rollout/exploration_rate``.

    :param initial_epsilon: epsilon at the start of training
    :param decay: factor applied at each decay event
    :param floor: lower bound of epsilon
    :param verbose: verbosity level
    """

    def __init__(self, initial_epsilon: float, decay: float, floor: float, verbose: int = 0):
        super().__init__(verbose=verbose)
        self.initial_epsilon = initial_epsilon
        self.decay = decay
        self.floor = floor
        self.epsilon = max(initial_epsilon, floor)

    def _on_training_start(self) -> None:
        set_exploration_rate(self.model, self.epsilon)
        self.logger.record("rollout/exploration_rate", self.epsilon)

    def _decay_epsilon(self) -> None:
        self.epsilon = max(self.epsilon * self.decay, self.floor)
        set_exploration_rate(self.model, self.epsilon)

    def _after_step(self) -> bool:
        self.logger.record("rollout/exploration_rate", self.epsilon)
        return True


class PuddleWorldEpsilon(EpsilonScheduleCallback):
    """
    Puddle world: "epsilon was set to ... 0.1, and it remained at this value for much of
    the learning process. Once the average magnitude of delta over an episode fell below
    0.2, the value of epsilon was reduced by 0.1% each time the goal location was reached."

    Choices where the paper is silent:

    - the decay phase, once entered, is permanent (:attr:`decay_started`);
    - the episode whose mean ``|delta|`` first falls below ``td_threshold`` already
      decays epsilon if it reached the goal (``decay_on_crossing_episode=True``).

    The authors' Matlab code differs (:class:`AuthorsPuddleWorldEpsilon`): after episode
    500 it multiplies by 0.999 when the running mean of the *signed* delta over all
    training steps so far is below 0.2 in magnitude and the episode reached the goal,
    by 1.01 otherwise, and bounds epsilon to ``[0.001, 0.1]``. ``floor=0.001`` gives the
    paper's rule with the code's lower bound (the ablation's ``epsilon_floor``).

    :param initial_epsilon: epsilon before the decay phase (paper: 0.1)
    :param td_threshold: mean ``|delta|`` of an episode that starts the decay phase (paper: 0.2)
    :param decay: factor per goal reached in the decay phase (paper: 0.999, "0.1%")
    :param floor: lower bound of epsilon (the paper names none)
    :param decay_on_crossing_episode: whether the episode that starts the decay phase
        counts as a goal reached in it
    :param verbose: verbosity level
    """

    def __init__(
        self,
        initial_epsilon: float = 0.1,
        td_threshold: float = 0.2,
        decay: float = 0.999,
        floor: float = 0.0,
        decay_on_crossing_episode: bool = True,
        verbose: int = 0,
    ):
        super().__init__(initial_epsilon=initial_epsilon, decay=decay, floor=floor, verbose=verbose)
        self.td_threshold = td_threshold
        self.decay_on_crossing_episode = decay_on_crossing_episode
        self.decay_started = False

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        crossing = False
        if not self.decay_started and mean_abs_td < self.td_threshold:
            self.decay_started = crossing = True
            if self.verbose >= 1:
                print(f"PuddleWorldEpsilon: decay phase starts at episode {self.n_episodes}")
        if self.decay_started and reached_goal and (self.decay_on_crossing_episode or not crossing):
            self._decay_epsilon()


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


class MountainCarEpsilon(EpsilonScheduleCallback):
    """
    Mountain car: "epsilon was initialized to 0.1 and it was decreased by 1% after each
    episode until reaching a value of 0.0001". Every episode counts, reached or not.

    :param initial_epsilon: epsilon at the start (paper: 0.1)
    :param decay: factor per episode (paper: 0.99)
    :param floor: lower bound (paper: 0.0001)
    :param verbose: verbosity level
    """

    uses_td_error = False

    def __init__(self, initial_epsilon: float = 0.1, decay: float = 0.99, floor: float = 1e-4, verbose: int = 0):
        super().__init__(initial_epsilon=initial_epsilon, decay=decay, floor=floor, verbose=verbose)

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        self._decay_epsilon()


class AcrobotEpsilon(EpsilonScheduleCallback):
    """
    Acrobot: "epsilon is set to ... 0.05. When the agent first reaches the goal, the value
    of epsilon starts to decrease, being reduced by 0.1% each time the goal location is
    reached ... approaches to lower bound of 0.0001".

    Choice where the paper is ambiguous: the first goal reached already decays epsilon
    ("reduced ... each time the goal location is reached" includes the first time), so
    after ``n`` successes epsilon is ``max(0.05 * 0.999**n, 0.0001)``. With
    ``decay_on_first_goal=False`` the first success only starts the decay and the
    second one is the first reduction. Failed episodes never change epsilon.

    :param initial_epsilon: epsilon until the goal is first reached (paper: 0.05)
    :param decay: factor per goal reached (paper: 0.999)
    :param floor: lower bound (paper: 0.0001)
    :param decay_on_first_goal: whether the first success itself decays epsilon
    :param verbose: verbosity level
    """

    uses_td_error = False

    def __init__(
        self,
        initial_epsilon: float = 0.05,
        decay: float = 0.999,
        floor: float = 1e-4,
        decay_on_first_goal: bool = True,
        verbose: int = 0,
    ):
        super().__init__(initial_epsilon=initial_epsilon, decay=decay, floor=floor, verbose=verbose)
        self.decay_on_first_goal = decay_on_first_goal
        self.n_goals_reached = 0

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        if not reached_goal:
            return
        self.n_goals_reached += 1
        if self.decay_on_first_goal or self.n_goals_reached > 1:
            self._decay_epsilon()


#: The paper's epsilon schedule per task (defaults of each class are the paper's values).
PAPER_EPSILON: dict[str, type[EpsilonScheduleCallback]] = {
    "puddle_world": PuddleWorldEpsilon,
    "mountain_car": MountainCarEpsilon,
    "acrobot": AcrobotEpsilon,
}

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
                actions, _ = model.predict(obs, deterministic=True)
                new_obs, rewards, dones, infos = env.step(actions)
                delta = one_step_td_error(
                    policy, obs, actions, rewards, new_obs, dones, infos, model.gamma, next_q_net=policy.q_net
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
        defaults = dict(epsilon_bounds=(1e-4, 0.05), epsilon_success=0.99, epsilon_failure=1.01,
                        alpha_bounds=(1e-5, 1e-4), alpha_success=0.99, alpha_failure=1.01)
        return cls(**{**defaults, **kwargs})

    @staticmethod
    def _clip(value: float, bounds: tuple[float, float]) -> float:
        return min(max(value, bounds[0]), bounds[1])

    def _on_training_start(self) -> None:
        set_exploration_rate(self.model, self.epsilon)
        set_learning_rate(self.model, self.alpha)

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        success = reached_goal and self.n_episodes > self.warmup
        self.epsilon = self._clip(self.epsilon * (self.epsilon_success if success else self.epsilon_failure),
                                  self.epsilon_bounds)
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

    :param make_test_env: ``n -> VecEnv`` of ``n`` envs of the task (an :class:`~sb3_kwta.envs.vec_env.ArrayVecEnv`)
    :param starts: ``(n, d)`` physical start states
    :param eval_every_episodes: training episodes between tests (the issue: 100; the paper: 1000)
    :param grid_size: points per state variable of the policy grid (0: none)
    :param optimum: optional ``states -> V*(states)`` for ``value_rmse``
    :param eval_every_steps: test every this many environment steps instead (DQN, whose budget
        is in steps; the callback is then step-level)
    :param probe: optional ``model -> dict`` measured in the first test phase at or after each of
        ``probe_episodes`` (e.g. :func:`sb3_kwta.analysis.representation.interference_probe`);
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
        from sb3_kwta.envs.vec_env import step_envs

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
                q_grid = np.concatenate([q(chunk) for chunk in np.array_split(self._grid, max(1, len(self._grid) // 512))])
                greedy = q_grid.argmax(axis=1)
                row["policy_change"] = (np.nan if self.previous_greedy is None
                                        else float((greedy != self.previous_greedy).mean()))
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
                self.probe_results.append({"episodes": self.n_episodes, "timesteps": int(self.model.num_timesteps),
                                           **self.probe(self.model)})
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
