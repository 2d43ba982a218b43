"""Per-episode statistics of an SB3 learn loop: :class:`EpisodeStatsCallback`, the base of the
paper's protocol callbacks (:mod:`sb3_kwta.callbacks`), and the helpers that set a model's epsilon
and learning rate or recompute DQN's one-step TD error.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import ConstantSchedule
from stable_baselines3.common.vec_env import (
    VecEnv,
    VecNormalize,
)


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
