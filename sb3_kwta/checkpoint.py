"""Resumable checkpoints: a run resumed from one continues bit for bit.

SB3's ``model.save`` keeps the weights, the optimizer and the algorithm's attributes,
but a run resumed from it does not continue the way the uninterrupted run would: the
environments restart, SARSA's epsilon-greedy generator is re-seeded by ``load``, and
the callbacks (the paper's epsilon schedules, the stopping rule) start from scratch.
A checkpoint here is an ordinary SB3 model zip with two more entries:

- ``sb3_kwta.json`` (SARSA's only): plain JSON of what is needed to rebuild the network
  (policy keyword arguments, the spaces) -- read by :func:`load_weights`, which never
  unpickles anything;
- ``sb3_kwta_resume.pkl``: a pickle of the rest of the run's state -- the algorithm's
  generator and episode accumulators (SARSA) or its replay buffer and action-space
  generator (SB3's DQN), Python/NumPy/torch global random states, every environment's
  internal state and ``np_random``, each wrapper's (e.g. ``Monitor``'s episode sums),
  and the callbacks' counters -- read by :func:`load_checkpoint`.

So ``SARSA.load(checkpoint)`` (``DQN.load``) still works, and a run resumed with
:func:`load_checkpoint` takes bit-for-bit the steps the uninterrupted run takes.

Trust: :func:`load_checkpoint` (like SB3's ``load``, which unpickles the ``data``
entry with cloudpickle) can execute code stored in the file; use it only on your
own files. :func:`load_weights` reads JSON and ``torch.load(weights_only=True)``
tensors only and is the way to load a model from a file you do not trust.
"""

from __future__ import annotations

import json
import os
import pickle
import time
import warnings
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecEnv

from sb3_kwta.atomic_file import atomic_write as _atomic_write
from sb3_kwta.atomic_file import remove_stale_temp_files
from sb3_kwta.errors import DivergenceError
from sb3_kwta.model_file import check_model_file
from sb3_kwta.run_state import (
    callback_state,
    flat_callbacks,
    get_env_state,
    global_rng_state,
    restore_callback,
    set_env_state,
    set_global_rng_state,
)
from sb3_kwta.sarsa import SARSA
from sb3_kwta.weights import (
    FORMAT_VERSION,
    META_ENTRY,
    check_finite_weights,
    load_weights,
    metadata,
    model_zip,
    save_model,
)

__all__ = [
    "ResumableCheckpointCallback",
    "check_model_file",
    "get_env_state",
    "load_checkpoint",
    "load_weights",
    "save_checkpoint",
    "save_model",
    "set_env_state",
]

RESUME_ENTRY = "sb3_kwta_resume.pkl"


def _resume_state(model: SARSA | DQN, callbacks: list[BaseCallback], pending_episodes: int) -> dict[str, Any]:
    env = model.get_env()
    common = {
        "format_version": FORMAT_VERSION,
        "algorithm": type(model).__name__,
        "global_rng": global_rng_state(),
        "env": None if env is None else get_env_state(env),
        "callbacks": [callback_state(cb) for cb in callbacks],
    }
    if isinstance(model, DQN):
        # SB3's save keeps the counters, _last_obs, the episode buffers and the schedules; it
        # leaves out the replay buffer, and load re-seeds the action space's generator (which
        # draws DQN's random actions)
        return {
            **common,
            "replay_buffer": model.replay_buffer,
            "action_space_rng": model.action_space.np_random.bit_generator.state,
        }
    return {
        **common,
        "rng": model._rng.bit_generator.state,
        "exploration_rate": model.exploration_rate,
        "exploration_schedule": model.exploration_schedule,
        "ep_abs_td_sum": getattr(model, "_ep_abs_td_sum", None),
        "ep_td_sum": getattr(model, "_ep_td_sum", None),
        "ep_steps": getattr(model, "_ep_steps", None),
        "ep_td_error_buffer": getattr(model, "ep_td_error_buffer", None),
        "ep_info_buffer": model.ep_info_buffer,
        "ep_success_buffer": model.ep_success_buffer,
        # SARSA counts a step's finished episodes after the callbacks: a checkpoint taken
        # inside a callback counts them now, as the uninterrupted run is about to.
        "episode_num": model._episode_num + pending_episodes,
        "last_obs": model._last_obs,
        "last_actions": model._last_actions,
        "last_episode_starts": model._last_episode_starts,
        "traces": getattr(model, "_traces", None),  # SARSA(lambda): the episodes' traces go on
    }


def save_checkpoint(
    model: SARSA | DQN,
    path: str | os.PathLike,
    callbacks: BaseCallback | Iterable[BaseCallback] | None = None,
    pending_episodes: int = 0,
) -> Path:
    """Write a resumable checkpoint of ``model``, its environment and ``callbacks``, atomically.

    The file is written to a temporary name next to ``path`` and renamed over it, so
    a crash during the save leaves the previous checkpoint whole. Weights with NaN or
    infinite values are never written: that raises :class:`~sb3_kwta.DivergenceError`.

    :param model: the SARSA model, or SB3's DQN (its replay buffer is saved too; take the
        checkpoint between rollouts, as :class:`ResumableCheckpointCallback` does); its env
        must be an in-process VecEnv such as DummyVecEnv
    :param path: the ``.zip`` file
    :param callbacks: the callbacks whose state to save, in the order :func:`load_checkpoint`
        will be given them (``CallbackList`` s are searched)
    :param pending_episodes: episodes finished on the current step that SARSA has not
        counted yet (set by :class:`ResumableCheckpointCallback`)
    :return: the path written
    """
    path = Path(path)
    if not isinstance(model, (SARSA, DQN)):
        raise ValueError(f"save_checkpoint writes resumable checkpoints of SARSA and DQN, got {type(model).__name__}")
    check_finite_weights(model)  # type: ignore[arg-type]  # the checkpointed model is SARSA or DQN
    # the plain-JSON description that load_weights reads is SARSA's (DQN's policies take classes)
    extra = {META_ENTRY: json.dumps(metadata(model), indent=1).encode()} if isinstance(model, SARSA) else {}
    state = pickle.dumps(_resume_state(model, flat_callbacks(callbacks), pending_episodes), pickle.HIGHEST_PROTOCOL)
    _atomic_write(path, model_zip(model, {**extra, RESUME_ENTRY: state}))  # type: ignore[arg-type]  # the checkpointed model is SARSA or DQN
    return path


def load_checkpoint(
    path: str | os.PathLike,
    env: gym.Env | VecEnv | None = None,
    callbacks: BaseCallback | Iterable[BaseCallback] | None = None,
    device: th.device | str = "cpu",
) -> SARSA | DQN:
    """Load a checkpoint of :func:`save_checkpoint` so that training continues exactly.

    The checkpoint names its algorithm: SARSA, or SB3's DQN, whose replay buffer and
    action-space generator are put back as well.

    Continue with ``model.learn(total - model.num_timesteps, callback=..., reset_num_timesteps=False)``.
    **Unpickles the file: only for files you trust** (use :func:`load_weights` otherwise). The
    temporary file of a save killed mid-write (``.<name>.tmp-<pid>``, its process gone) is removed.

    :param path: the checkpoint
    :param env: an environment built as the checkpointed one was (same wrappers, same
        number of envs); its state is overwritten by the saved one. ``None``: no env
        (the model can predict but not continue training)
    :param callbacks: callbacks constructed as the checkpointed ones, in the same order;
        their state is overwritten by the saved one
    :param device: torch device
    :raises FileNotFoundError, ValueError: missing file, not a model, not a checkpoint,
        or env/callbacks that do not match the saved ones
    """
    path = check_model_file(path)
    remove_stale_temp_files(path)  # a save killed mid-write: its run resumes from here
    with zipfile.ZipFile(path) as archive:
        if RESUME_ENTRY not in archive.namelist():
            raise ValueError(
                f"{str(path)!r} is a model but not a resumable checkpoint (no {RESUME_ENTRY!r}); "
                "load it with SARSA.load or load_weights"
            )
        state = pickle.loads(archive.read(RESUME_ENTRY))
    if state.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{str(path)!r} has checkpoint format {state.get('format_version')}, expected {FORMAT_VERSION}"
        )
    if env is not None and not isinstance(env, VecEnv):
        env = SARSA._wrap_env(env)
    algorithm = state.get("algorithm", "SARSA")
    if algorithm != "SARSA":
        return _load_dqn_checkpoint(path, state, env, callbacks, device)  # type: ignore[arg-type]  # a bare env was wrapped into a VecEnv just above
    # force_reset=True: the env's state, the observation, the actions and the carried pass are all
    # restored from the checkpoint below (force_reset=False would make load() take them from the env)
    model = SARSA.load(path, env=env, device=device, force_reset=True)

    # SB3's load re-runs _setup_model, which re-seeds all generators: put the saved ones back.
    model._rng = np.random.default_rng()
    model._rng.bit_generator.state = state["rng"]
    model.exploration_rate = state["exploration_rate"]
    model.exploration_schedule = state["exploration_schedule"]
    if state["ep_abs_td_sum"] is not None:
        model._ep_abs_td_sum, model._ep_steps = state["ep_abs_td_sum"], state["ep_steps"]
        model._ep_td_sum = state.get("ep_td_sum", np.zeros_like(state["ep_abs_td_sum"]))
        model.ep_td_error_buffer = state["ep_td_error_buffer"]
    model.ep_info_buffer, model.ep_success_buffer = state["ep_info_buffer"], state["ep_success_buffer"]
    model._episode_num = state["episode_num"]
    if env is not None:
        model._last_obs, model._last_actions = state["last_obs"], state["last_actions"]
        model._last_episode_starts = state["last_episode_starts"]
        model._traces = state.get("traces")
    _restore_globals_env_and_callbacks(model, state, callbacks, path)
    return model


def _restore_globals_env_and_callbacks(model: Any, state: dict[str, Any], callbacks: Any, path: Path) -> None:
    """Put back the global generators, the env's state and the callbacks' (the callbacks are
    checked first: a mismatch raises before they or the env are changed)."""
    flat = flat_callbacks(callbacks)
    if len(flat) != len(state["callbacks"]):
        raise ValueError(
            f"the checkpoint holds the state of {len(state['callbacks'])} callbacks "
            f"({[c['class'] for c in state['callbacks']]}), {len(flat)} were given ({[type(c).__name__ for c in flat]})"
        )
    set_global_rng_state(state["global_rng"])
    if model.get_env() is not None:
        if state["env"] is None:
            raise ValueError(f"{str(path)!r} was saved without an environment")
        set_env_state(model.get_env(), state["env"])
    for cb, saved in zip(flat, state["callbacks"]):
        restore_callback(cb, saved)


def _load_dqn_checkpoint(
    path: Path, state: dict[str, Any], env: VecEnv | None, callbacks: Any, device: th.device | str
) -> DQN:
    """:func:`load_checkpoint` of SB3's DQN."""
    if state["algorithm"] != "DQN":
        raise ValueError(
            f"{str(path)!r} is a checkpoint of {state['algorithm']}; load_checkpoint reads SARSA's and DQN's"
        )
    # force_reset=False keeps the saved _last_obs (SB3's save has it); the env's state is put back below
    model = DQN.load(path, env=env, device=device, force_reset=False)
    model.replay_buffer = state["replay_buffer"]
    model.replay_buffer.device = model.device
    # SB3's load re-runs _setup_model, which re-seeds the action space: put its generator back
    model.action_space.np_random.bit_generator.state = state["action_space_rng"]
    _restore_globals_env_and_callbacks(model, state, callbacks, path)
    return model


# --- the callback --------------------------------------------------------------------------


class ResumableCheckpointCallback(CallbackList):
    """Run ``callbacks``, then every ``save_freq`` calls write a resumable checkpoint to ``path``.

    The wrapped callbacks run first at each step, so the checkpoint holds their state
    after the step; give this one callback to ``learn`` in place of the others. The
    file ``path`` is replaced atomically, so it is always a complete checkpoint.

    Resume a run of ``total`` steps::

        cb = ResumableCheckpointCallback(save_freq, path, [MountainCarEpsilon(), StopOnConvergence(...)])
        if Path(path).exists():
            model = load_checkpoint(path, env, callbacks=cb)
        else:
            model = SARSA(..., env)
        model.learn(total - model.num_timesteps, callback=cb, reset_num_timesteps=False)

    SARSA updates at every step, so it is checkpointed at the ``save_freq``-th step itself. DQN
    is not: inside a step its transition is not stored yet and its
    gradient steps follow the rollout. It is checkpointed at the first rollout start at or after
    each multiple of ``save_freq`` calls (one rollout of ``train_freq`` later at most), and at the
    end of ``learn`` only if the last rollout was completed (a callback that stops training ends
    it mid-rollout). A DQN checkpoint with non-finite weights is skipped with a warning (the last
    one is kept and training goes on, as it would without checkpoints); SARSA's raises
    :class:`~sb3_kwta.DivergenceError`. On a resume the wrapped callbacks see
    ``on_training_start`` again, and with DQN the ``on_rollout_start`` of the rollout the
    checkpoint was taken in.

    :param save_freq: calls of ``on_step`` (vectorised steps) between checkpoints
    :param path: the checkpoint file (``.zip``)
    :param callbacks: the callbacks to run and to checkpoint
    :param save_on_training_end: also write one when ``learn`` returns
    :param verbose: 1 prints each save
    """

    def __init__(
        self,
        save_freq: int,
        path: str | os.PathLike,
        callbacks: Sequence[BaseCallback] = (),
        save_on_training_end: bool = True,
        verbose: int = 0,
    ) -> None:
        if not (isinstance(save_freq, int) and save_freq >= 1):
            raise ValueError(f"save_freq must be an integer >= 1, got {save_freq!r}")
        super().__init__(list(callbacks))
        self.verbose = verbose
        self.save_freq = save_freq
        self.path = Path(path)
        self.save_on_training_end = save_on_training_end
        self.n_saves = 0
        self.saved_at_call = 0  # n_calls at the last save
        self._in_rollout = False  # between on_rollout_start and on_rollout_end (DQN's clean points)
        #: wall-clock seconds of training up to the last save, summed over resumed sessions
        #: (None: resumed from a checkpoint written before it was kept)
        self.wall_time_s: float | None = 0.0
        self._wall_mark: float | None = None

    #: With episode-level wrapped callbacks, SARSA's compiled engine calls this one at episode
    #: ends and at every ``save_freq``-th call (:meth:`steps_to_next_call`).
    episode_level = True

    def steps_to_next_call(self) -> int:
        """``on_step`` calls until the next checkpoint is due."""
        return self.save_freq - self.n_calls % self.save_freq

    def state_dict(self) -> dict[str, Any]:
        return {
            "n_calls": self.n_calls,
            "num_timesteps": self.num_timesteps,
            "n_saves": self.n_saves,
            "saved_at_call": self.saved_at_call,
            "wall_time_s": self.wall_time_s,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.n_calls, self.num_timesteps, self.n_saves = state["n_calls"], state["num_timesteps"], state["n_saves"]
        # both missing from checkpoints written before DQN's were resumable
        self.saved_at_call = state.get("saved_at_call", self.n_calls)
        self.wall_time_s = state.get("wall_time_s")

    def _count_wall_time(self) -> None:
        now = time.perf_counter()
        if self._wall_mark is not None and self.wall_time_s is not None:
            self.wall_time_s += now - self._wall_mark
        self._wall_mark = now

    def save(self, pending_episodes: int = 0) -> Path:
        """Write the checkpoint now."""
        self.n_saves += 1
        self.saved_at_call = self.n_calls
        self._count_wall_time()
        try:
            path = save_checkpoint(self.model, self.path, callbacks=self, pending_episodes=pending_episodes)  # type: ignore[arg-type]  # the checkpointed model is SARSA or DQN
        except DivergenceError as exc:
            if isinstance(self.model, SARSA):
                raise
            warnings.warn(f"no checkpoint at timestep {self.model.num_timesteps}: {exc}", stacklevel=2)
            return self.path
        if self.verbose >= 1:
            print(f"Saved checkpoint at timestep {self.model.num_timesteps} to {path}")
        return path

    def _init_callback(self) -> None:
        super()._init_callback()
        self._in_rollout = False
        self._wall_mark = time.perf_counter()  # learn()'s set-up (and SARSA's kernel) counts, as in train_run

    def _on_step(self) -> bool:
        continue_training = super()._on_step()
        if isinstance(self.model, SARSA) and self.n_calls % self.save_freq == 0:
            # SARSA skips counting this step's episodes when training stops here.
            pending = int(np.sum(self.locals.get("dones", 0))) if continue_training else 0
            self.save(pending)
        return continue_training

    def _on_rollout_start(self) -> None:
        super()._on_rollout_start()
        # DQN between rollouts: the last one stored and trained on
        if not isinstance(self.model, SARSA) and self.n_calls // self.save_freq > self.saved_at_call // self.save_freq:
            self.save()
        self._in_rollout = True

    def _on_rollout_end(self) -> None:
        super()._on_rollout_end()
        self._in_rollout = False

    def _on_training_end(self) -> None:
        super()._on_training_end()
        if not self.save_on_training_end or self.saved_at_call == self.n_calls:
            return
        if isinstance(self.model, SARSA) or not self._in_rollout:  # DQN stopped mid-rollout: keep the last one
            self.save()
