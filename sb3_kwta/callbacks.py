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

All of them build on :class:`EpisodeStatsCallback`, which turns the per-step stream
of an SB3 learn loop into per-episode statistics (mean ``|delta|``, goal reached, length).
They talk to the algorithm only through SB3's callback interface and work with
``sb3_kwta.SARSA`` (which hands over its TD errors as ``locals["td_errors"]``) and
with SB3's ``DQN`` (whose one-step TD error is recomputed here, see
:func:`one_step_td_error`). The authors' code's variants and the control study's tests are the
research layer's (:mod:`sb3_kwta.paper.callbacks`).
"""

from __future__ import annotations

import copy
import random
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
            {k: v for k, v in vars(self).items() if k not in self._NOT_STATE and not isinstance(v, (gym.Env, VecEnv))}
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
            self.model._last_obs,  # type: ignore[arg-type]  # observations are arrays (Box or discrete spaces), never dicts
            self.locals["actions"],
            self.locals["rewards"],
            self.locals["new_obs"],
            self.locals["dones"],
            self.locals["infos"],
            self.model.gamma,  # type: ignore[attr-defined]  # SARSA and DQN both have gamma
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
                length = int(self.episode_length[env_index])  # type: ignore[index]  # allocated at training start, before any step
                mean_abs_td = float(self.episode_abs_td_sum[env_index] / length)  # type: ignore[index]  # allocated at training start, before any step
                self.episode_abs_td_sum[env_index] = 0.0  # type: ignore[index]  # allocated at training start, before any step
                self.episode_length[env_index] = 0  # type: ignore[index]  # allocated at training start, before any step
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
