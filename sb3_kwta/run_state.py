"""The state of a run that SB3's ``save`` leaves out: environments, callbacks, global generators.

- :func:`get_env_state` / :func:`set_env_state`: every layer of an environment (each wrapper,
  each env of an in-process VecEnv) with its attributes, so ``np_random`` generators, a
  ``Monitor``'s episode sums and a ``DummyVecEnv``'s buffers come back; links between layers and
  open files do not;
- :func:`callback_state` / :func:`restore_callback`: a callback's counters (or its own
  ``state_dict()``) and the envs it holds (a frozen test's env);
- :func:`global_rng_state` / :func:`set_global_rng_state`: Python's, NumPy's and torch's global
  generators.

:mod:`sb3_kwta.checkpoint` puts these in a checkpoint.
"""

from __future__ import annotations

import io
import pickle
import random
from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

__all__ = [
    "callback_state",
    "flat_callbacks",
    "get_env_state",
    "global_rng_state",
    "restore_callback",
    "set_env_state",
    "set_global_rng_state",
]

# Attributes that link an environment layer to the next one or to an open file: never state.
_ENV_LINKS = frozenset({"env", "envs", "venv", "results_writer"})


def _pickled_attributes(obj: Any, skip: frozenset[str]) -> bytes:
    state = {k: v for k, v in vars(obj).items() if k not in skip and not isinstance(v, io.IOBase)}
    try:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as e:
        for key, value in state.items():
            try:
                pickle.dumps(value)
            except Exception:
                raise TypeError(
                    f"cannot checkpoint {type(obj).__name__}: its attribute {key!r} ({type(value).__name__}) "
                    f"cannot be pickled ({e})"
                ) from e
        raise


def _gym_layers(env: gym.Env) -> list[gym.Env]:
    layers = [env]
    while isinstance(layers[-1], gym.Wrapper):
        layers.append(layers[-1].env)
    return layers


def _vec_layers(venv: VecEnv) -> list[VecEnv]:
    layers = [venv]
    while isinstance(layers[-1], VecEnvWrapper):
        layers.append(layers[-1].venv)
    return layers


def get_env_state(env: VecEnv | gym.Env) -> dict[str, Any]:
    """The internal state of an environment, all its wrappers and (for a VecEnv) all its envs.

    Each layer's attributes are pickled, so ``np_random`` generators, a ``Monitor``'s
    episode sums and a ``DummyVecEnv``'s buffers are included; links between layers
    and open files (a ``Monitor``'s CSV writer) are not.

    :param env: a ``VecEnv`` whose base exposes ``.envs`` (``DummyVecEnv``, or any
        in-process VecEnv), or a Gymnasium env
    :raises ValueError: for a VecEnv whose envs live in other processes
    """
    if isinstance(env, gym.Env):
        return {
            "kind": "gym",
            "layers": [(type(e).__name__, _pickled_attributes(e, _ENV_LINKS)) for e in _gym_layers(env)],
        }
    layers = _vec_layers(env)
    base = layers[-1]
    envs = getattr(base, "envs", None)
    if envs is None and not hasattr(base, "np_random") and not hasattr(base, "_np_random"):
        raise ValueError(
            f"cannot checkpoint the environments of a {type(base).__name__}: their state lives outside this "
            "process; use a DummyVecEnv (or an in-process VecEnv) for resumable training"
        )
    return {
        "kind": "vec",
        "layers": [(type(v).__name__, _pickled_attributes(v, _ENV_LINKS)) for v in layers],
        "envs": None if envs is None else [get_env_state(e) for e in envs],
    }


def set_env_state(env: VecEnv | gym.Env, state: dict[str, Any]) -> None:
    """Put back a state from :func:`get_env_state` into an environment of the same structure.

    :raises ValueError: the wrappers, env classes or number of envs differ
    """
    if state["kind"] == "gym":
        layers: list[Any] = _gym_layers(env) if isinstance(env, gym.Env) else []
    else:
        layers = _vec_layers(env) if isinstance(env, VecEnv) else []
    saved_names = [name for name, _ in state["layers"]]
    names = [type(e).__name__ for e in layers]
    if names != saved_names:
        raise ValueError(
            f"the checkpoint's environment is {' > '.join(saved_names)} but the given one is {' > '.join(names) or type(env).__name__}"
        )
    if state["kind"] == "vec":
        envs = getattr(layers[-1], "envs", None)
        if (envs is None) != (state["envs"] is None) or (envs is not None and len(envs) != len(state["envs"])):
            n_saved = None if state["envs"] is None else len(state["envs"])
            raise ValueError(
                f"the checkpoint has {n_saved} envs, the given VecEnv has {None if envs is None else len(envs)}"
            )
        for sub_env, sub_state in zip(envs or [], state["envs"] or []):
            set_env_state(sub_env, sub_state)
    for layer, (_, blob) in zip(layers, state["layers"]):
        vars(layer).update(pickle.loads(blob))


def flat_callbacks(callbacks: BaseCallback | Iterable[BaseCallback] | None) -> list[BaseCallback]:
    """Every callback of ``callbacks``, the members of each ``CallbackList`` after the list itself."""
    if callbacks is None:
        return []
    if isinstance(callbacks, BaseCallback):
        callbacks = [callbacks]
    flat: list[BaseCallback] = []
    for cb in callbacks:
        flat.append(cb)
        if isinstance(cb, CallbackList):
            flat.extend(flat_callbacks(cb.callbacks))
    return flat


def callback_state(cb: BaseCallback) -> dict[str, Any]:
    """A callback's state (its ``state_dict()``, else its counters) and that of the envs it holds."""
    state = cb.state_dict() if hasattr(cb, "state_dict") else {"n_calls": cb.n_calls, "num_timesteps": cb.num_timesteps}
    envs = {k: get_env_state(v) for k, v in vars(cb).items() if isinstance(v, (VecEnv, gym.Env))}
    return {"class": type(cb).__name__, "state": state, "envs": envs}


def restore_callback(cb: BaseCallback, saved: dict[str, Any]) -> None:
    """Put back a state of :func:`callback_state` into a callback of the same class."""
    if saved["class"] != type(cb).__name__:
        raise ValueError(
            f"the checkpoint holds a {saved['class']} where the given callbacks have a {type(cb).__name__}"
        )
    if hasattr(cb, "load_state_dict"):
        cb.load_state_dict(saved["state"])
    else:
        cb.n_calls, cb.num_timesteps = saved["state"]["n_calls"], saved["state"]["num_timesteps"]
    for name, env_state in saved["envs"].items():
        set_env_state(getattr(cb, name), env_state)


def global_rng_state() -> tuple[Any, Any, th.Tensor]:
    """Python's, NumPy's and torch's global generator states."""
    return random.getstate(), np.random.get_state(), th.get_rng_state()


def set_global_rng_state(state: tuple[Any, Any, th.Tensor]) -> None:
    """Put back a state of :func:`global_rng_state`."""
    py_state, np_state, th_state = state
    random.setstate(py_state)
    np.random.set_state(np_state)
    th.set_rng_state(th_state)
