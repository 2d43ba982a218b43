"""A run's configuration: the zoo-format hyperparameter files (``hyperparams/*.yml``) resolved.

The files follow RL Baselines3 Zoo: an entry per environment id, ``policy_kwargs``
as a Python expression string, ``callback`` as a list of dotted class names each
optionally mapped to keyword arguments, plus ``n_timesteps``, ``n_envs`` and
``env_kwargs``. Everything else is a keyword argument of the algorithm.

:func:`resolve_config` turns (algo, env, net, overrides) into one plain, YAML-able dict, the
run's config (``config.yml``); :class:`RunConfig` is the same, typed, as
:func:`sb3_kwta.paper.experiment.train_run` reads it.
"""

from __future__ import annotations

import copy
import inspect
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import torch as th
import yaml
from stable_baselines3 import DQN

from sb3_kwta.errors import ConfigError, ExpressionError, one_line
from sb3_kwta.expressions import parse_expression
from sb3_kwta.paper.differences import PRESETS, difference_hyperparams
from sb3_kwta.policies import NETS, check_policy_kwargs
from sb3_kwta.sarsa import SARSA
from sb3_kwta.zoo import HYPERPARAMS_DIR
from sb3_kwta.zoo_checks import COUNT_KEYS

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


def callback_list(entry: dict[str, Any]) -> list[Any]:
    cb = entry.get("callback")
    if cb is None:
        return []
    return list(cb) if isinstance(cb, list) else [cb]


def callback_name(item: Any) -> str:
    return item if isinstance(item, str) else next(iter(item))


def set_max_episodes(entry: dict[str, Any], n_episodes: int) -> None:
    """Cap training at ``n_episodes``: the entry's StopOnConvergence gets ``max_episodes``
    (one that never converges is added if the entry has none)."""
    callbacks = callback_list(entry)
    for i, item in enumerate(callbacks):
        if callback_name(item).endswith("StopOnConvergence"):
            kwargs = {} if isinstance(item, str) else dict(item[callback_name(item)] or {})
            kwargs["max_episodes"] = int(n_episodes)
            callbacks[i] = {callback_name(item): kwargs}
            break
    else:
        # td_threshold 0: mean |delta| is never below it, so only the cap stops.
        callbacks.append(
            {"sb3_kwta.callbacks.StopOnConvergence": {"td_threshold": 0.0, "max_episodes": int(n_episodes)}}
        )
    entry["callback"] = callbacks


def max_episodes_of(entry: dict[str, Any]) -> int | None:
    for item in callback_list(entry):
        if callback_name(item).endswith("StopOnConvergence") and isinstance(item, dict):
            value = (item[callback_name(item)] or {}).get("max_episodes")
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
    entry = _read_entry(algo, env_id, hyperparams_dir)
    net, policy_kwargs = _network(
        algo, check_net(algo, net or ("kwta" if algo == "sarsa" else "mlp")), entry, env_id, hyperparams_dir
    )
    overrides = dict(hyperparams or {})
    if preset is not None or differences:
        overrides = _with_differences(overrides, algo, task, net, preset, differences)
    net = _apply_overrides(algo, env_id, entry, overrides, policy_kwargs, net)
    _check_counts(entry)
    _set_budget(entry, n_episodes, n_timesteps)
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


def _read_entry(algo: str, env_id: str, hyperparams_dir: str | Path | None) -> dict[str, Any]:
    """The env's entry of ``<algo>.yml``, its keys checked against the zoo's and the algorithm's."""
    entry = read_hyperparams(algo, env_id, hyperparams_dir)
    known = [p for p in inspect.signature(ALGOS[algo].__init__).parameters if p not in _RUN_KEYS]
    unknown_entry = sorted(set(entry) - {*ZOO_KEYS, *known})
    if unknown_entry:
        raise ConfigError(
            f"unknown key(s) {', '.join(map(repr, unknown_entry))} in the {env_id} entry of {algo}.yml; "
            f"allowed: {', '.join(sorted({*ZOO_KEYS, *known}))}"
        )
    return entry


def _network(
    algo: str, net: str, entry: dict[str, Any], env_id: str, hyperparams_dir: str | Path | None
) -> tuple[str, dict[str, Any]]:
    """``(net, policy_kwargs)`` of the entry with the chosen network: SARSA's ``net`` argument; DQN
    with one of the paper's networks takes the SARSA entry's sizes and DQN's optimizer."""
    policy_kwargs = eval_kwargs(entry.get("policy_kwargs"))
    if algo == "sarsa":
        policy_kwargs["net"] = net
    elif net != "mlp":
        paper = eval_kwargs(read_hyperparams("sarsa", env_id, hyperparams_dir).get("policy_kwargs"))
        policy_kwargs = {**paper, "net": net, "optimizer_class": th.optim.Adam}
        entry["policy"] = "KWTAPolicy"
    return net, policy_kwargs


def _with_differences(
    overrides: dict[str, Any],
    algo: str,
    task: str,
    net: str,
    preset: str | None,
    differences: tuple[str, ...] | list[str] | None,
) -> dict[str, Any]:
    """The overrides of a preset and differences (SARSA on puddle world), under the user's."""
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
    return {**chosen, **overrides}


def _apply_overrides(
    algo: str,
    env_id: str,
    entry: dict[str, Any],
    overrides: dict[str, Any],
    policy_kwargs: dict[str, Any],
    net: str,
) -> str:
    """Write the overrides into the entry (``policy_kwargs`` and ``env_kwargs`` merged key by key),
    check the policy's keyword arguments; return the network the run ends up with."""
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
    return net


def _check_counts(entry: dict[str, Any]) -> None:
    """``env_kwargs`` a dict, ``n_envs`` and DQN's counts in range (SB3 trains on with ``buffer_size -1``)."""
    if not isinstance(entry.get("env_kwargs") or {}, dict):
        raise ConfigError(f"env_kwargs must be a dict, got {entry['env_kwargs']!r}")
    n_envs = entry.get("n_envs", 1)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ConfigError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    for key, least in COUNT_KEYS.items():
        value = entry.get(key, least)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < least:
            raise ConfigError(f"{key} must be a number >= {least}, got {value!r}")


def _set_budget(entry: dict[str, Any], n_episodes: int | None, n_timesteps: int | None) -> None:
    """An episode cap (StopOnConvergence's ``max_episodes``; ``n_timesteps`` then ``n_episodes * T``
    unless given) and the steps to train, checked."""
    max_steps = int((entry.get("env_kwargs") or {}).get("max_steps", 0)) or None
    if n_episodes is not None:
        set_max_episodes(entry, n_episodes)
        if n_timesteps is None and max_steps:
            n_timesteps = int(n_episodes) * max_steps * int(entry.get("n_envs", 1))
    if n_timesteps is not None:
        entry["n_timesteps"] = int(n_timesteps)
    if not (isinstance(entry.get("n_timesteps"), (int, float)) and int(entry["n_timesteps"]) >= 1):
        raise ConfigError(f"n_timesteps must be a number >= 1, got {entry.get('n_timesteps')!r}")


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
