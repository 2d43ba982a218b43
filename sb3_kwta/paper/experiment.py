"""One training run from the zoo-format hyperparameter files (``hyperparams/*.yml``).

The files follow RL Baselines3 Zoo: an entry per environment id, ``policy_kwargs``
as a Python expression string, ``callback`` as a list of dotted class names each
optionally mapped to keyword arguments, plus ``n_timesteps``, ``n_envs`` and
``env_kwargs``. Everything else is a keyword argument of the algorithm.

:func:`resolve_config` turns (algo, env, net, overrides) into one plain, YAML-able
dict, the run's config; :func:`train_run` builds the env, model and callbacks from
it, trains, and writes the run folder:

    config.yml       the resolved config (enough to rebuild the run)
    model.zip        the trained model
    monitor/         SB3 Monitor CSVs (return, length, success per episode; envs other than the paper's tasks)
    episodes.csv     per training episode: steps, return, mean |delta|, success, epsilon
    test.csv         the frozen-weights test phases (FrozenTestCallback), if any
    summary.json     wall time, environment steps, episodes, why training stopped
    tensorboard/     TensorBoard logs, if asked for (``train_run(..., tensorboard=True)``, ``sb3-kwta train --tensorboard``)
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
import inspect
import json
import shutil
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch as th
import yaml
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import sb3_kwta  # noqa: F401  (registers the environments and DQN's "KWTAPolicy")
from sb3_kwta.callbacks import (
    EpisodeStatsCallback,
    FrozenTestCallback,
    StopOnConvergence,
)
from sb3_kwta.envs.vec_env import VEC_ENVS, make_vec_env
from sb3_kwta.errors import ConfigError, ExpressionError, ModelFileError, one_line
from sb3_kwta.expressions import parse_expression
from sb3_kwta.model_file import POLICY_ENTRY, check_model_file
from sb3_kwta.policies import NETS, check_policy_kwargs
from sb3_kwta.provenance import code_provenance
from sb3_kwta.sarsa import SARSA
from sb3_kwta.strict_json import write_json
from sb3_kwta.zoo import COUNT_KEYS, HYPERPARAMS_DIR

ALGOS: dict[str, type] = {"sarsa": SARSA, "dqn": DQN}

#: Short task names and their environment ids.
TASKS: dict[str, str] = {
    "puddle_world": "sb3_kwta/PuddleWorld-v0",
    "mountain_car": "sb3_kwta/MountainCar-v0",
    "acrobot": "sb3_kwta/Acrobot-v0",
}
ENV_TASK = {env_id: task for task, env_id in TASKS.items()}

#: Networks per algorithm: SARSA uses the paper's three; DQN also the zoo's MLP.
ALGO_NETS: dict[str, tuple[str, ...]] = {"sarsa": NETS, "dqn": ("mlp", *NETS)}

#: Keys the zoo's loader handles itself (not passed to the algorithm).
ZOO_KEYS = ("n_timesteps", "policy", "policy_kwargs", "n_envs", "env_kwargs", "callback", "env_wrapper")
#: Keys set by the run itself, never by a hyperparameter override.
_RUN_KEYS = ("self", "env", "seed", "verbose", "tensorboard_log", "device", "_init_setup_model")

#: Names a ``policy_kwargs`` string may use (the zoo evaluates it with torch imported).

#: Test phase every this many training episodes (the paper: 1000) for these tasks.
DEFAULT_EVAL_EVERY = {"puddle_world": None, "mountain_car": 1000, "acrobot": 1000}


# ------------------------------------------------- the authors' code, difference by difference
#: The paper's puddle-world epsilon callback and stopping rule as entry items (the defaults).
_PAPER_STOP = {"sb3_kwta.callbacks.StopOnConvergence": {"td_threshold": 0.01, "max_episodes": 44100}}


@dataclass(frozen=True)
class Difference:
    """One way the authors' 2015 Matlab code (root-master/td-sparse at a70aebe) differs from
    the paper's text, as hyperparameter overrides of the puddle-world SARSA entry.

    :param description: what the code does, in a few words
    :param nets: the networks it changes (on the others it is the default: no run differs)
    :param hyperparams: overrides as :func:`resolve_config` takes them; ``policy_kwargs``
        is a dict merged with the other differences'
    :param needs: a ``KWTAPolicy`` argument the option needs (``None``: none)
    """

    description: str
    nets: tuple[str, ...]
    hyperparams: dict[str, Any]
    needs: str | None = None


#: Every difference of the code the ablation study measures, each alone an option whose
#: default is the paper's value. ``epsilon_authors`` and ``epsilon_floor`` replace the same
#: callback and are never combined.
DIFFERENCES: dict[str, Difference] = {
    "epsilon_authors": Difference(
        "epsilon by the code's rule: after episode 500, x0.999 on success while the signed running mean of "
        "delta over all steps is within 0.2, else x1.01, in [0.001, 0.1] (AuthorsPuddleWorldEpsilon)",
        ("linear", "regular", "kwta"),
        {"callback": [{"sb3_kwta.paper.callbacks.AuthorsPuddleWorldEpsilon": {}}, _PAPER_STOP]},
    ),
    "epsilon_floor": Difference(
        "the paper's epsilon rule with the code's floor 0.001 (PuddleWorldEpsilon(floor=0.001))",
        ("linear", "regular", "kwta"),
        {
            "callback": [
                {
                    "sb3_kwta.callbacks.PuddleWorldEpsilon": {
                        "initial_epsilon": 0.1,
                        "td_threshold": 0.2,
                        "decay": 0.999,
                        "floor": 0.001,
                    }
                },
                _PAPER_STOP,
            ]
        },
    ),
    "no_bias": Difference(
        "no hidden and no output biases (the code zeroes them after every update of kWTA and Regular)",
        ("regular", "kwta"),
        {"policy_kwargs": {"bias": False}},
        needs="bias",
    ),
    "q_code": Difference(
        "kWTA inhibition b = eta_(k+1) + 0.25 (eta_k - eta_(k+1)), i.e. q = 0.75 in the paper's formula",
        ("kwta",),
        {"policy_kwargs": {"q": 0.75}},
    ),
    "zero_losers": Difference(
        "winners-only kWTA (losers' activity and gradient zero; the code's 'kwtaNN' scoring pass, not the "
        "variant its 2015 results script scores)",
        ("kwta",),
        {"policy_kwargs": {"zero_losers": True}},
    ),
    "carry_forward": Difference(
        "the code's loop: q(s', .) and the activity of s' carried from the pass before the update",
        ("linear", "regular", "kwta"),
        {"carry_forward": True},
    ),
}

#: Named sets of differences. ``authors2015``: the variant the code's 2015 results script
#: (``Results_4_26_2015.m``) scores, "allHiddenUnitsForwardAndAllGetErrorsShunt1": graded losers
#: that all get errors (so no ``zero_losers``), shunt 1, q = 0.75, no biases, the code's epsilon
#: rule and loop. Not reproduced: 221 hidden units (k = 22 either way) and 79 moves per training
#: episode (``ts < 80``) instead of 220 and T = 80.
PRESETS: dict[str, tuple[str, ...]] = {
    "authors2015": ("epsilon_authors", "no_bias", "q_code", "carry_forward"),
}


def check_differences(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The names, checked: known, no repeats, at most one epsilon rule; in :data:`DIFFERENCES` order."""
    unknown = sorted(set(names) - set(DIFFERENCES))
    if unknown:
        raise ConfigError(f"unknown difference(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(DIFFERENCES)}")
    if {"epsilon_authors", "epsilon_floor"} <= set(names):
        raise ConfigError("differences 'epsilon_authors' and 'epsilon_floor' both set the epsilon rule; choose one")
    return tuple(n for n in DIFFERENCES if n in names)


def effective_differences(names: tuple[str, ...] | list[str], net: str) -> tuple[str, ...]:
    """The differences among ``names`` that change network ``net`` (the others are its defaults)."""
    return tuple(n for n in check_differences(names) if net in DIFFERENCES[n].nets)


def difference_hyperparams(names: tuple[str, ...] | list[str], net: str) -> dict[str, Any]:
    """Overrides for :func:`resolve_config` that switch on ``names`` for ``net``.

    :raises ConfigError: if an option needs a ``KWTAPolicy`` argument this version lacks
    """
    from sb3_kwta.policies import KWTAPolicy

    params = inspect.signature(KWTAPolicy.__init__).parameters
    out: dict[str, Any] = {}
    policy_kwargs: dict[str, Any] = {}
    for name in effective_differences(names, net):
        diff = DIFFERENCES[name]
        if diff.needs and diff.needs not in params:
            raise ConfigError(f"difference {name!r} needs KWTAPolicy({diff.needs}=...), which this version lacks")
        for key, value in copy.deepcopy(diff.hyperparams).items():
            if key == "policy_kwargs":
                policy_kwargs.update(value)
            else:
                out[key] = value
    if policy_kwargs:
        out["policy_kwargs"] = kwargs_to_str(policy_kwargs)
    return out


def preset_hyperparams(preset: str, net: str) -> dict[str, Any]:
    """Overrides of a named preset (:data:`PRESETS`) for ``net``."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; allowed: {', '.join(PRESETS)}")
    return difference_hyperparams(PRESETS[preset], net)


# --------------------------------------------------------------------- the YAML files
def read_yaml(path: str | Path) -> Any:
    """A YAML file's content (``yaml.safe_load``).

    :param path: the file
    :raises ConfigError: the file is not valid YAML (the message names the file, the problem, its line and column)
    """
    try:
        return yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"{path} is not valid YAML: {one_line(error)}") from None


def yaml_env_ids(folder: str | Path | None = None) -> list[str]:
    """The env ids with an entry in ``sarsa.yml`` or ``dqn.yml`` of ``folder`` (default: the package's)."""
    ids: list[str] = []
    for algo in ALGOS:
        path = Path(folder or HYPERPARAMS_DIR) / f"{algo}.yml"
        if path.is_file():
            ids += [k for k in (read_yaml(path) or {}) if k not in ids]
    return ids


def task_of(env: str, hyperparams_dir: str | Path | None = None) -> str:
    """The task name of an environment id or short name (``puddle_world`` or ``sb3_kwta/PuddleWorld-v0``);
    any other env id with an entry in the hyperparameter files is its own task (``CartPole-v1``)."""
    if env in TASKS:
        return env
    if env in ENV_TASK:
        return ENV_TASK[env]
    others = [e for e in yaml_env_ids(hyperparams_dir) if e not in ENV_TASK]
    if env in others:
        return env
    allowed = ", ".join([*TASKS, *ENV_TASK, *others])
    raise ConfigError(f"unknown env {env!r}; allowed: {allowed}")


def env_id_of(env: str, hyperparams_dir: str | Path | None = None) -> str:
    task = task_of(env, hyperparams_dir)
    return TASKS.get(task, task)


def check_algo(algo: str) -> str:
    if algo not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}; allowed: {', '.join(ALGOS)}")
    return algo


def check_net(algo: str, net: str) -> str:
    if net not in ALGO_NETS[algo]:
        raise ConfigError(f"unknown net {net!r} for {algo}; allowed: {', '.join(ALGO_NETS[algo])}")
    return net


def read_hyperparams(algo: str, env: str, folder: str | Path | None = None) -> dict[str, Any]:
    """The raw zoo entry of ``env`` in ``<folder>/<algo>.yml`` (a deep copy)."""
    check_algo(algo)
    path = Path(folder or HYPERPARAMS_DIR) / f"{algo}.yml"
    if not path.is_file():
        raise ConfigError(f"no hyperparameter file {path} (give the folder that holds {algo}.yml)")
    entries = read_yaml(path) or {}
    if not isinstance(entries, dict):
        raise ConfigError(f"{path} must map env ids to their entries, got a {type(entries).__name__}")
    env_id = env_id_of(env, folder)
    if env_id not in entries:
        raise ConfigError(f"no entry for {env_id!r} in {path}; entries: {', '.join(entries)}")
    return copy.deepcopy(entries[env_id])


def parse_value(text: str) -> Any:
    """A command-line value: an allowed expression (:mod:`sb3_kwta.expressions`), else the string itself."""
    try:
        return parse_expression(text)
    except ExpressionError:
        return text


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["learning_rate:0.01", "policy_kwargs:dict(n_hidden=100)"]`` -> dict (the zoo's ``key:value``)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ConfigError(f"hyperparameter override {item!r} must look like key:value")
        out[key] = parse_value(value)
    return out


def eval_kwargs(value: str | dict[str, Any] | None, name: str = "policy_kwargs") -> dict[str, Any]:
    """A ``policy_kwargs`` (or ``name``) value of the zoo (a ``"dict(...)"`` string or a dict) as a dict."""
    if value is None:
        return {}
    if isinstance(value, str):
        try:
            value = parse_expression(value)
        except ExpressionError as exc:
            raise ConfigError(f"{name}: {exc}") from None
    if not isinstance(value, dict):
        raise ConfigError(f"{name} must be a dict, got {value!r}")
    return dict(value)


def kwargs_to_str(kwargs: dict[str, Any]) -> str:
    """Inverse of :func:`eval_kwargs`: the zoo's ``"dict(...)"`` string form."""

    def render(v: Any) -> str:
        if isinstance(v, type):
            if v.__module__.startswith("torch.optim"):
                return f"th.optim.{v.__name__}"
            if v.__module__.startswith("torch.nn"):
                return f"nn.{v.__name__}"
            raise ConfigError(f"cannot write class {v!r} in policy_kwargs")
        return repr(v)

    return "dict(" + ", ".join(f"{k}={render(v)}" for k, v in kwargs.items()) + ")"


def allowed_keys(algo: str, entry: dict[str, Any]) -> list[str]:
    params = inspect.signature(ALGOS[algo].__init__).parameters
    keys = {*ZOO_KEYS, *entry, *(p for p in params if p not in _RUN_KEYS)}
    return sorted(keys)


def _callback_list(entry: dict[str, Any]) -> list[Any]:
    cb = entry.get("callback")
    if cb is None:
        return []
    return list(cb) if isinstance(cb, list) else [cb]


def _callback_name(item: Any) -> str:
    return item if isinstance(item, str) else next(iter(item))


def set_max_episodes(entry: dict[str, Any], n_episodes: int) -> None:
    """Cap training at ``n_episodes``: the entry's StopOnConvergence gets ``max_episodes``
    (one that never converges is added if the entry has none)."""
    callbacks = _callback_list(entry)
    for i, item in enumerate(callbacks):
        if _callback_name(item).endswith("StopOnConvergence"):
            kwargs = {} if isinstance(item, str) else dict(item[_callback_name(item)] or {})
            kwargs["max_episodes"] = int(n_episodes)
            callbacks[i] = {_callback_name(item): kwargs}
            break
    else:
        # td_threshold 0: mean |delta| is never below it, so only the cap stops.
        callbacks.append(
            {"sb3_kwta.callbacks.StopOnConvergence": {"td_threshold": 0.0, "max_episodes": int(n_episodes)}}
        )
    entry["callback"] = callbacks


def max_episodes_of(entry: dict[str, Any]) -> int | None:
    for item in _callback_list(entry):
        if _callback_name(item).endswith("StopOnConvergence") and isinstance(item, dict):
            value = (item[_callback_name(item)] or {}).get("max_episodes")
            return None if value is None else int(value)
    return None


def resolve_config(
    algo: str,
    env: str,
    net: str | None = None,
    seed: int = 0,
    hyperparams: dict[str, Any] | None = None,
    n_episodes: int | None = None,
    n_timesteps: int | None = None,
    eval_every: int | None = -1,
    n_test_episodes: int | None = None,
    hyperparams_dir: str | Path | None = None,
    preset: str | None = None,
    differences: tuple[str, ...] | list[str] | None = None,
) -> dict[str, Any]:
    """The run's config: the zoo entry with the network choice and overrides applied.

    :param algo: ``"sarsa"`` or ``"dqn"``
    :param env: environment id or task name
    :param net: SARSA: ``linear``, ``regular``, ``kwta``; DQN also ``mlp`` (the zoo's);
        ``None``: the entry's own (``kwta`` for SARSA, ``mlp`` for DQN)
    :param seed: the run's seed
    :param hyperparams: overrides ``{key: value}``; ``policy_kwargs`` and ``env_kwargs``
        are merged key by key into the entry's, every other key replaces the entry's
    :param n_episodes: cap on training episodes (sets StopOnConvergence's
        ``max_episodes``); ``n_timesteps`` becomes ``n_episodes * T`` unless given
    :param n_timesteps: environment steps to train (an upper bound if a callback stops)
    :param eval_every: frozen test every this many training episodes; ``-1`` the task's
        default (1000 for mountain car and acrobot, none for puddle world), ``None`` none
    :param n_test_episodes: episodes per test phase (default 10; 1 for acrobot, whose
        start is fixed and dynamics deterministic)
    :param hyperparams_dir: folder of ``sarsa.yml``/``dqn.yml``
    :param preset: a named set of the authors' code's differences (:data:`PRESETS`, e.g.
        ``"authors2015"``; SARSA on puddle world), applied before ``hyperparams``
    :param differences: names of :data:`DIFFERENCES` to switch on (with ``preset``: added to it)
    """
    check_algo(algo)
    task, env_id = task_of(env, hyperparams_dir), env_id_of(env, hyperparams_dir)
    entry = read_hyperparams(algo, env_id, hyperparams_dir)
    known = [p for p in inspect.signature(ALGOS[algo].__init__).parameters if p not in _RUN_KEYS]
    unknown_entry = sorted(set(entry) - {*ZOO_KEYS, *known})
    if unknown_entry:
        raise ConfigError(
            f"unknown key(s) {', '.join(map(repr, unknown_entry))} in the {env_id} entry of {algo}.yml; "
            f"allowed: {', '.join(sorted({*ZOO_KEYS, *known}))}"
        )
    default_net = "kwta" if algo == "sarsa" else "mlp"
    net = check_net(algo, net or default_net)

    policy_kwargs = eval_kwargs(entry.get("policy_kwargs"))
    if algo == "sarsa":
        policy_kwargs["net"] = net
    elif net != "mlp":
        # DQN with the paper's network: the sizes of the SARSA entry, DQN's optimizer.
        paper = eval_kwargs(read_hyperparams("sarsa", env_id, hyperparams_dir).get("policy_kwargs"))
        policy_kwargs = {**paper, "net": net, "optimizer_class": th.optim.Adam}
        entry["policy"] = "KWTAPolicy"

    overrides = dict(hyperparams or {})
    if preset is not None or differences:
        if algo != "sarsa" or task != "puddle_world":
            raise ConfigError(f"presets and differences are defined for SARSA on puddle_world, got {algo} on {task}")
        if preset is not None and preset not in PRESETS:
            raise ConfigError(f"unknown preset {preset!r}; allowed: {', '.join(PRESETS)}")
        names = (*(PRESETS[preset] if preset else ()), *(differences or ()))
        chosen = difference_hyperparams(names, net)
        if "policy_kwargs" in chosen and "policy_kwargs" in overrides:
            chosen["policy_kwargs"] = kwargs_to_str(
                {**eval_kwargs(chosen["policy_kwargs"]), **eval_kwargs(overrides.pop("policy_kwargs"))}
            )
        overrides = {**chosen, **overrides}
    allowed = allowed_keys(algo, entry)
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ConfigError(
            f"unknown hyperparameter(s) {', '.join(map(repr, unknown))} for {algo}; allowed: {', '.join(allowed)}"
        )
    override_kwargs: dict[str, Any] = {}
    if "policy_kwargs" in overrides:
        override_kwargs = eval_kwargs(overrides.pop("policy_kwargs"))
        policy_kwargs.update(override_kwargs)
        if algo == "sarsa" and policy_kwargs.get("net", net) not in NETS:
            raise ConfigError(f"unknown net {policy_kwargs['net']!r}; allowed: {', '.join(NETS)}")
        net = policy_kwargs.get("net", net) if (algo == "sarsa" or entry.get("policy") == "KWTAPolicy") else net
    if "env_kwargs" in overrides:
        entry["env_kwargs"] = {
            **(entry.get("env_kwargs") or {}),
            **eval_kwargs(overrides.pop("env_kwargs"), "env_kwargs"),
        }
    entry.update(overrides)
    in_entry = f"the {env_id} entry of {algo}.yml"
    policy_where = f"policy of {'--hyperparams' if 'policy' in overrides else in_entry}"
    # the overrides' keys first, so that a misspelt one is named as the user's
    for kwargs, where in ((override_kwargs, "--hyperparams"), (policy_kwargs, in_entry)):
        check_policy_kwargs(ALGOS[algo], entry.get("policy"), kwargs, f"policy_kwargs of {where}", policy_where)
    entry["policy_kwargs"] = kwargs_to_str(policy_kwargs)
    if not isinstance(entry.get("env_kwargs") or {}, dict):
        raise ConfigError(f"env_kwargs must be a dict, got {entry['env_kwargs']!r}")
    n_envs = entry.get("n_envs", 1)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ConfigError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    for key, least in COUNT_KEYS.items():  # DQN's: SB3 trains on with buffer_size -1 or batch_size 0
        value = entry.get(key, least)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < least:
            raise ConfigError(f"{key} must be a number >= {least}, got {value!r}")

    max_steps = int((entry.get("env_kwargs") or {}).get("max_steps", 0)) or None
    if n_episodes is not None:
        set_max_episodes(entry, n_episodes)
        if n_timesteps is None and max_steps:
            n_timesteps = int(n_episodes) * max_steps * int(entry.get("n_envs", 1))
    if n_timesteps is not None:
        entry["n_timesteps"] = int(n_timesteps)
    if not (isinstance(entry.get("n_timesteps"), (int, float)) and int(entry["n_timesteps"]) >= 1):
        raise ConfigError(f"n_timesteps must be a number >= 1, got {entry.get('n_timesteps')!r}")
    if eval_every == -1:
        eval_every = DEFAULT_EVAL_EVERY.get(task)
    if n_test_episodes is None:
        n_test_episodes = 1 if task == "acrobot" else 10
    return {
        "algo": algo,
        "env_id": env_id,
        "task": task,
        "net": net,
        "seed": int(seed),
        "hyperparams": entry,
        "eval_every": eval_every,
        "n_test_episodes": int(n_test_episodes),
    }


# ------------------------------------------------------------------- building a run
#: Callbacks that moved to the research layer: the dotted names older run folders and files use.
MOVED_CALLBACKS = {
    f"sb3_kwta.callbacks.{name}": f"sb3_kwta.paper.callbacks.{name}"
    for name in ("AuthorsPuddleWorldEpsilon", "AuthorsAdaptiveRates", "GreedyStartsTestCallback")
}


def _import(dotted: str, what: str = "callback") -> Any:
    dotted = MOVED_CALLBACKS.get(dotted, dotted)
    module, _, name = dotted.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ConfigError(f"cannot import {what} {dotted!r}: {exc}") from None


def build_callbacks(entry: dict[str, Any]) -> list[BaseCallback]:
    """The entry's ``callback`` list, instantiated the way rl_zoo3's ``get_callback_list`` does."""
    out = []
    for item in _callback_list(entry):
        name = _callback_name(item)
        kwargs = {} if isinstance(item, str) else dict(item[name] or {})
        cls = _import(name)
        try:
            out.append(cls(**kwargs))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"bad arguments for callback {name}: {exc}") from None
    return out


def make_env(
    config: RunConfig | dict[str, Any],
    n_envs: int | None = None,
    seed: int | None = None,
    monitor_dir: str | None = None,
):
    """The run's VecEnv: the array VecEnv of one of the paper's tasks (SARSA's compiled engine
    steps it; ``episodes.csv`` is the per-episode log), else SB3's ``make_vec_env`` with each env
    in a Monitor recording success into ``monitor_dir``, under the entry's ``env_wrapper``s (as
    rl_zoo3 stacks them: the Monitor then sees no ``is_success``, so it records none)."""
    run = RunConfig.of(config)
    entry = run.hyperparams
    n_envs = int(entry.get("n_envs", 1)) if n_envs is None else n_envs
    if n_envs < 1:
        raise ConfigError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    wrap = env_wrapper_of(entry)
    if run.env_id in VEC_ENVS:
        monitor: dict[str, Any] = {}
    elif wrap is None:
        monitor = {"monitor_dir": monitor_dir, "monitor_kwargs": {"info_keywords": ("is_success",)}}
    else:
        monitor = {"monitor_dir": monitor_dir, "wrapper_class": wrap}
    try:
        return make_vec_env(
            run.env_id,
            n_envs=n_envs,
            seed=run.seed if seed is None else seed,
            env_kwargs=dict(entry.get("env_kwargs") or {}),
            **monitor,
        )
    except (TypeError, ValueError) as exc:  # the environment's own check of its env_kwargs
        raise ConfigError(f"bad env_kwargs for {run.env_id}: {exc}") from None


def env_wrapper_of(entry: dict[str, Any]) -> Callable[[gym.Env], gym.Env] | None:
    """The entry's ``env_wrapper`` (rl_zoo3's format: a dotted class name, a ``{name: kwargs}`` mapping,
    or a list of them, applied in order) as one function, or None."""
    spec = entry.get("env_wrapper")
    if not spec:
        return None
    layers = []
    for item in spec if isinstance(spec, list) else [spec]:
        name, kwargs = (item, {}) if isinstance(item, str) else next(iter(item.items()))
        layers.append((_import(name, "env_wrapper"), dict(kwargs or {})))

    def wrap(env: gym.Env) -> gym.Env:
        for cls, kwargs in layers:
            env = cls(env, **kwargs)
        return env

    return wrap


def algorithm_kwargs(config: RunConfig | dict[str, Any]) -> dict[str, Any]:
    """The entry without the zoo's own keys, with ``policy_kwargs`` evaluated."""
    entry = RunConfig.of(config).hyperparams
    kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
    kwargs["policy"] = entry["policy"]
    kwargs["policy_kwargs"] = eval_kwargs(entry.get("policy_kwargs"))
    if "train_freq" in kwargs and isinstance(kwargs["train_freq"], list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])  # as the zoo does
    return kwargs


def build_model(config: RunConfig | dict[str, Any], env, tensorboard_log: str | None = None):
    """The algorithm of ``config`` on ``env``, seeded with the run's seed."""
    run = RunConfig.of(config)
    try:
        return ALGOS[run.algo](
            env=env,
            seed=run.seed,
            verbose=0,
            device="cpu",
            tensorboard_log=tensorboard_log,
            **algorithm_kwargs(run),
        )
    except (TypeError, ValueError) as exc:  # the constructors' own checks name the parameter
        raise ConfigError(f"bad hyperparameters for {run.algo}: {exc}") from None


def tensorboard_available() -> bool:
    return importlib.util.find_spec("tensorboard") is not None


class EpisodeLogCallback(EpisodeStatsCallback):
    """Records every training episode (length, return, mean |delta|, goal reached,
    epsilon) for the training curves, and shows an episode progress bar if asked."""

    _NOT_STATE = EpisodeStatsCallback._NOT_STATE | {"_bar"}  # a checkpoint keeps no progress bar

    def __init__(self, total_episodes: int | None = None, progress_bar: bool = False):
        super().__init__()
        self.rows: list[dict[str, Any]] = []
        self.total_episodes = total_episodes
        self.show_progress = progress_bar
        self._bar = None

    def _on_training_start(self) -> None:
        if self.show_progress:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total_episodes, unit="ep", desc="episodes", dynamic_ncols=True)

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        info = self.locals["infos"][env_index]
        self.rows.append(
            {
                "episode": self.n_episodes,
                "timesteps": int(self.model.num_timesteps),
                "steps": int(length),
                "return": float(info.get("episode", {}).get("r", np.nan)),
                "td_error": float(mean_abs_td),
                "success": bool(reached_goal),
                "epsilon": float(self.model.exploration_rate),
            }
        )
        if self._bar is not None:
            self._bar.update(1)
            if self.n_episodes % 50 == 0:
                recent = self.rows[-50:]
                self._bar.set_postfix(
                    td=f"{np.mean([r['td_error'] for r in recent]):.3f}",
                    success=f"{np.mean([r['success'] for r in recent]):.2f}",
                )

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


def write_yaml(path: Path, data: Any) -> None:
    with open(path, "w") as f:
        yaml.safe_dump(data, f, sort_keys=False)


def load_config(run_dir: str | Path) -> dict[str, Any]:
    """The run's ``config.yml``.

    :raises FileNotFoundError: no ``config.yml`` in ``run_dir``
    :raises ConfigError: it is not valid YAML
    """
    return read_yaml(Path(run_dir) / "config.yml")


#: What :func:`run_folder_state` finds in a run folder.
RUN_STATES = ("new", "checkpoint", "finished", "unfinished")


def run_folder_state(out: str | Path) -> tuple[str, int | None]:
    """What a run folder holds: ``("new", None)`` (no folder, or none of a run's files),
    ``("checkpoint", steps)`` (a resumable ``checkpoint.zip`` at that step), ``("finished", steps)``
    (``summary.json`` of an ended run, ``ok`` with its ``model.zip`` or ``diverged``) or
    ``("unfinished", None)`` (a run's files but neither: killed before its first checkpoint).

    :raises ConfigError: ``out`` exists and is not a folder
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file, not a run folder")
    if (out / "checkpoint.zip").is_file():
        try:
            with zipfile.ZipFile(out / "checkpoint.zip") as archive:
                steps = json.loads(archive.read("data")).get("num_timesteps")
        except (zipfile.BadZipFile, KeyError, ValueError, OSError):
            steps = None  # resuming reports what is wrong with it
        return "checkpoint", steps
    summary = out / "summary.json"
    if summary.is_file():
        info = json.loads(summary.read_text())
        if info.get("status") == "diverged" or (info.get("status") == "ok" and (out / "model.zip").is_file()):
            return "finished", info.get("env_steps")
    if any((out / name).exists() for name in ("config.yml", "model.zip", "summary.json", "episodes.csv")):
        return "unfinished", None
    return "new", None


def load_model(run_dir: str | Path, trust_pickle: bool = False):
    """The trained model of a run folder (``model.zip``, algorithm and settings from ``config.yml``).

    By default nothing is unpickled, so a run folder from someone else cannot run code: the
    model is built from ``config.yml`` (parsed, not evaluated) and gets the network's tensors of
    ``model.zip`` (``torch.load(weights_only=True)``) and the plain JSON entries of its ``data``
    (``num_timesteps``, ``exploration_rate``). With ``trust_pickle`` SB3's own ``load`` is used
    (optimizer state and everything else it pickles; only for files you trust).

    :raises ModelFileError: the file is missing, not a model, or cannot be read without unpickling
    """
    run_dir = Path(run_dir)
    config = load_config(run_dir)
    path = check_model_file(run_dir / "model.zip")
    if trust_pickle:
        return ALGOS[config["algo"]].load(path, device="cpu")
    with zipfile.ZipFile(path) as archive, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch's warning about the pickle protocol of a refused file
        try:
            data = json.loads(archive.read("data"))
            with archive.open(POLICY_ENTRY) as f:
                weights = th.load(f, map_location="cpu", weights_only=True)
        except Exception as exc:  # a pickle where tensors should be, or damaged JSON
            raise ModelFileError(
                f"{path} cannot be read without unpickling ({type(exc).__name__}: "
                f"{one_line(exc)}); if you trust the file, pass --trust-pickle"
            ) from None
    model = build_model(config, make_env(config, n_envs=1))
    try:
        model.policy.load_state_dict(weights, strict=True)
    except (RuntimeError, TypeError) as exc:
        raise ModelFileError(
            f"the weights in {path} do not fit the network of {run_dir / 'config.yml'}: {str(exc).splitlines()[0]}"
        ) from None
    for key in ("num_timesteps", "exploration_rate"):
        if isinstance(data.get(key), (int, float)):
            setattr(model, key, data[key])
    return model


@dataclass
class RunConfig:
    """One run's settings, typed: what :func:`resolve_config` makes and ``config.yml`` keeps.

    As CleanRL's ``Args`` makes a script's settings visible, this names what a run reads;
    :func:`train_run` takes it or its dict (:meth:`as_dict`, the ``config.yml`` form).
    """

    algo: str  #: ``"sarsa"`` or ``"dqn"``
    env_id: str
    task: str  #: the short name (``puddle_world``, ...) or, for another env, its id
    net: str
    seed: int
    hyperparams: dict[str, Any]  #: the zoo entry: n_timesteps, policy, policy_kwargs, callback, ...
    eval_every: int | None  #: a frozen test every this many training episodes, or none
    n_test_episodes: int
    #: fixed-start greedy tests instead of FrozenTestCallback's episodes
    #: (``{"starts": [...], "grid_size": n, ...}``, see :func:`fixed_starts_test`)
    test: dict[str, Any] | None = None

    @classmethod
    def of(cls, config: RunConfig | dict[str, Any]) -> RunConfig:
        if isinstance(config, RunConfig):
            return config
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(config) - set(names))
        if unknown:
            raise ConfigError(
                f"unknown key(s) {', '.join(map(repr, unknown))} in the run config; allowed: {', '.join(names)}"
            )
        return cls(**copy.deepcopy(config))

    def as_dict(self) -> dict[str, Any]:
        """The plain, YAML-able dict (``config.yml``; ``test`` only when set)."""
        config = asdict(self)
        if config["test"] is None:
            del config["test"]
        return config

    @property
    def n_timesteps(self) -> int:
        return int(self.hyperparams["n_timesteps"])


def train_run(
    config: RunConfig | dict[str, Any],
    out_dir: str | Path,
    progress_bar: bool = False,
    save_model: bool = True,
    checkpoint_every: int | None = None,
    resume: bool = False,
    stop_at_episodes: int | None = None,
    tensorboard: bool = False,
) -> dict[str, Any]:
    """Train the run described by ``config`` and write its folder (see the module doc).

    With ``checkpoint_every`` a resumable ``checkpoint.zip`` is written every that many
    vectorised steps (DQN: at the first rollout start after them, with its replay buffer);
    with ``resume`` a run folder holding one continues from it exactly as the uninterrupted
    run would have (:mod:`sb3_kwta.checkpoint`).
    With ``stop_at_episodes`` (SARSA with a checkpoint) training pauses once that many episodes are
    done: the checkpoint, ``episodes.csv`` and ``test.csv`` so far are written, the summary's
    status is ``"partial"``, and a later call with ``resume=True`` continues (a staged study).
    A config with a ``"test"`` entry (``{"starts": [...], "grid_size": n}``) tests from those fixed
    starts every ``eval_every`` episodes (:class:`~sb3_kwta.paper.callbacks.GreedyStartsTestCallback`)
    instead of :class:`~sb3_kwta.callbacks.FrozenTestCallback`'s episodes.
    With ``tensorboard`` SB3's TensorBoard logs go to ``out_dir/tensorboard`` (as SB3, off by default).

    :return: the run's summary (also ``summary.json``)
    """
    run = RunConfig.of(config)
    if tensorboard and not tensorboard_available():
        raise ImportError("tensorboard=True needs the tensorboard package: pip install 'sb3-kwta[tensorboard]'")
    if stop_at_episodes is not None and run.algo != "sarsa":
        # DQN can only stop cleanly between rollouts, and its budget is in steps
        raise ValueError(f"stop_at_episodes pauses SARSA runs only, got algo={run.algo!r}")
    out = Path(out_dir)
    state, _ = run_folder_state(out)
    if state == "finished":
        return _finished_run(out, resume)
    resuming = resume and state == "checkpoint"
    if resuming and not checkpoint_every:
        raise ConfigError(
            f"resuming {out} from its checkpoint.zip needs checkpoint_every >= 1, got {checkpoint_every!r}"
        )
    if resuming and (out / "config.yml").exists() and load_config(out) != json.loads(json.dumps(run.as_dict())):
        raise ConfigError(f"cannot resume {out}: its config.yml differs from this command's settings")

    env, model, callbacks = _build_run(run, out, tensorboard)
    write_yaml(out / "config.yml", run.as_dict())
    stop = next((cb for cb in callbacks if isinstance(cb, StopOnConvergence)), None)
    log = EpisodeLogCallback(total_episodes=max_episodes_of(run.hyperparams), progress_bar=progress_bar)
    test = _test_callback(run)
    if test is not None:
        callbacks.append(test)
    run_callback: BaseCallback = CallbackList([log, *callbacks])
    previous_wall = 0.0  # training wall time before this call
    if checkpoint_every:
        model, run_callback, previous_wall = _checkpointed(
            model, env, out, checkpoint_every, [log, *callbacks], resuming, stop_at_episodes, log
        )

    start = time.perf_counter()
    status, error = "ok", None
    try:
        model.learn(
            run.n_timesteps - model.num_timesteps,
            callback=run_callback,
            reset_num_timesteps=model.num_timesteps == 0,
            log_interval=None if not tensorboard else 100,
            progress_bar=progress_bar and log.total_episodes is None,
        )
    except sb3_kwta.DivergenceError as exc:  # a legitimate outcome: the network diverged
        status, error = "diverged", str(exc)
    wall = previous_wall + time.perf_counter() - start
    stopped_by_rule = stop is not None and bool(stop.stop_reason)
    if status == "ok" and stop_at_episodes is not None and checkpoint_every and not stopped_by_rule:
        if run.algo == "sarsa" and log.n_episodes >= int(stop_at_episodes):
            status = "partial"  # paused: a later call resumes

    if save_model and status == "ok":
        model.save(out / "model.zip")
    _write_logs(out, log, test)
    summary = {
        "status": status,
        "error": error,
        "wall_time_s": wall,
        "env_steps": int(model.num_timesteps),
        "episodes": int(log.n_episodes),
        "stop_reason": "paused"
        if status == "partial"
        else (None if stop is None else (stop.stop_reason or "n_timesteps")),
        "converged": None if stop is None else bool(stop.converged),
        "tensorboard": tensorboard,
        "engine": getattr(model, "engine_used", None),  # SARSA: which engine ran
        "final_epsilon": float(getattr(model, "exploration_rate", float("nan"))),
        # the compiled kernels' arithmetic (KWTAPolicy); None for a torch-only policy (DQN's MlpPolicy)
        "strict_arithmetic": getattr(model.policy, "strict_arithmetic", None),
        "code": code_provenance(),
    }
    write_json(out / "summary.json", summary)
    if status != "partial" and (out / "checkpoint.zip").exists() and (out / "model.zip").exists():
        (out / "checkpoint.zip").unlink()  # finished: the model and the logs are the result
    env.close()
    return summary


def _finished_run(out: Path, resume: bool) -> dict[str, Any]:
    """A folder whose run has ended: its summary when resuming (nothing to continue), else an error."""
    if resume:
        return json.loads((out / "summary.json").read_text())
    raise ConfigError(
        f"{out} holds a finished run (model.zip, summary.json); it is not overwritten: "
        "choose another folder, or delete this one to train it again"
    )


def _build_run(run: RunConfig, out: Path, tensorboard: bool) -> tuple[Any, Any, list[BaseCallback]]:
    """The env, model and the entry's callbacks: every check of the settings, before the run writes
    anything (a folder this call created is removed again when one fails)."""
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        env = make_env(run, monitor_dir=str(out / "monitor"))
        model = build_model(run, env, tensorboard_log=str(out / "tensorboard") if tensorboard else None)
        return env, model, build_callbacks(run.hyperparams)
    except BaseException:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise


def _test_callback(run: RunConfig) -> BaseCallback | None:
    """The run's frozen tests every ``eval_every`` episodes: from fixed starts (a ``test`` entry) or
    :class:`~sb3_kwta.callbacks.FrozenTestCallback`'s episodes; None without ``eval_every``."""
    if not run.eval_every:
        return None
    if run.test:
        return fixed_starts_test(run)
    one_env = replace(run, hyperparams={**run.hyperparams, "n_envs": 1})
    return FrozenTestCallback(
        make_env(one_env, n_envs=1, seed=run.seed + 10_000),
        eval_every_episodes=int(run.eval_every),
        n_test_episodes=int(run.n_test_episodes),
    )


def _checkpointed(
    model, env, out: Path, every: int, callbacks: list[BaseCallback], resuming: bool, stop_at_episodes, log
) -> tuple[Any, BaseCallback, float]:
    """The run's callbacks inside :class:`~sb3_kwta.checkpoint.ResumableCheckpointCallback`, the model
    resumed from ``checkpoint.zip`` when ``resuming``, and the training wall time before this call
    (up to the checkpoint: a killed session's steps after it are trained again; or the paused
    run's summary for a checkpoint that does not keep it)."""
    from sb3_kwta.checkpoint import ResumableCheckpointCallback, load_checkpoint

    checkpointing = ResumableCheckpointCallback(every, out / "checkpoint.zip", callbacks)
    run_callback: BaseCallback = checkpointing
    previous_wall = 0.0
    if resuming:
        model = load_checkpoint(out / "checkpoint.zip", env, callbacks=checkpointing)
        if checkpointing.wall_time_s is not None:
            previous_wall = float(checkpointing.wall_time_s)
        elif (out / "summary.json").exists():
            previous_wall = float(json.loads((out / "summary.json").read_text()).get("wall_time_s", 0.0))
    if stop_at_episodes is not None:  # outside the checkpointed callbacks: each call sets its own
        run_callback = CallbackList([run_callback, _PauseAtEpisodes(log, int(stop_at_episodes))])
    return model, run_callback, previous_wall


def _write_logs(out: Path, log: EpisodeLogCallback, test: BaseCallback | None) -> None:
    """``episodes.csv`` and the tests' ``test.csv``, ``test_starts.csv``, ``interference.csv``."""
    # float32's 7 significant digits: the logs keep what the float32 networks computed, at half the size
    pd.DataFrame(log.rows).to_csv(out / "episodes.csv", index=False, float_format="%.7g")
    if test is None:
        return
    pd.DataFrame(test.results).to_csv(out / "test.csv", index=False, float_format="%.7g")
    if hasattr(test, "start_steps"):
        pd.DataFrame(test.start_steps, index=[r["episodes"] for r in test.results]).to_csv(
            out / "test_starts.csv", index_label="episodes"
        )
    if getattr(test, "probe_results", None):
        pd.DataFrame(test.probe_results).to_csv(out / "interference.csv", index=False, float_format="%.7g")


class _PauseAtEpisodes(BaseCallback):
    """Stops ``learn`` once ``counter.n_episodes`` reaches ``target`` (a stage of a staged study)."""

    episode_level = True

    def __init__(self, counter: EpisodeStatsCallback, target: int) -> None:
        super().__init__()
        self.counter, self.target = counter, target

    def _on_step(self) -> bool:
        return self.counter.n_episodes < self.target


def fixed_starts_test(config: RunConfig | dict[str, Any]) -> BaseCallback:
    """The :class:`~sb3_kwta.paper.callbacks.GreedyStartsTestCallback` of a config with a ``"test"`` entry
    (mountain car also scores max_a Q against the tabular optimum of its env's range and force)."""
    from sb3_kwta.paper.callbacks import GreedyStartsTestCallback

    run = RunConfig.of(config)
    spec = run.test or {}
    env_kwargs = dict(run.hyperparams.get("env_kwargs") or {})
    optimum = None
    if run.task == "mountain_car":
        from sb3_kwta.paper.mountain_car_optimum import optimum_for

        gamma = float(run.hyperparams.get("gamma", 0.99))
        optimum = lambda states: optimum_for(env_kwargs, gamma).value(states[:, 0], states[:, 1])  # noqa: E731

    def make_test_env(n: int):
        return make_vec_env(run.env_id, n_envs=n, seed=run.seed + 10_000, env_kwargs=env_kwargs)

    probe, probe_episodes = None, ()
    if spec.get("interference") and run.algo == "sarsa":
        from sb3_kwta.paper.representation import interference_probe, probe_grid

        space = gym.make(run.env_id, **env_kwargs).observation_space
        grid = probe_grid(space.low, space.high, int(spec["interference"]["points"]))
        probe = lambda model: interference_probe(model, grid)  # noqa: E731
        probe_episodes = spec["interference"]["episodes"]

    return GreedyStartsTestCallback(
        make_test_env,
        np.asarray(spec["starts"], dtype=np.float64),
        eval_every_episodes=int(run.eval_every),
        grid_size=int(spec.get("grid_size", 0)),
        optimum=optimum,
        eval_every_steps=spec.get("every_steps") if run.algo == "dqn" else None,
        probe=probe,
        probe_episodes=probe_episodes,
    )
