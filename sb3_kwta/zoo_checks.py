"""The RL Zoo bridge's checks: what :mod:`sb3_kwta.zoo` refuses, in one line, before rl_zoo3 reads it.

rl_zoo3 evaluates strings of its hyperparameter files and command line, builds the env and the
algorithm deep inside its scripts, and stops with a traceback (or goes on with nonsense) on a
wrong value. Each check here meets one such input first: the entry of an env in a
``--conf-file`` (:func:`entry_of`, :func:`check_entry`, :func:`check_types`), ``--env`` and its
arguments (:func:`check_env`, :func:`check_env_kwargs`), the policy and its ``policy_kwargs``
(:func:`check_policy`), a ``-i`` model (:func:`check_trained_agent`), the evaluated command-line
options (:func:`check_evaluated_options`) and rl_zoo3's counts (:func:`check_counts`). Each
raises ``SystemExit`` with one line naming the file or option and what is allowed.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from sb3_kwta.errors import ConfigError, ExpressionError, one_line
from sb3_kwta.expressions import parse_expression
from sb3_kwta.policies import check_policy_kwargs
from sb3_kwta.sarsa import SARSA


def entry_of(conf_file: str | None, env_id: str) -> dict[str, Any] | None:
    """The zoo-format entry of ``env_id`` in a YAML ``conf_file`` (its ``default`` if it has one).

    :raises SystemExit: one line: the file is not valid YAML, or has no entry for ``env_id`` (nor a
        ``default``, nor rl_zoo3's ``atari`` entry); the message lists the entries it has
    """
    if conf_file is None or not conf_file.endswith((".yml", ".yaml")) or not Path(conf_file).is_file():
        return None
    try:
        entries = yaml.safe_load(Path(conf_file).read_text()) or {}
    except yaml.YAMLError as error:
        raise SystemExit(f"sb3_kwta.zoo: error: {conf_file} is not valid YAML: {one_line(error)}") from None
    if not isinstance(entries, dict):
        raise SystemExit(f"sb3_kwta.zoo: error: {conf_file} must map env ids to their entries")
    if not entries.keys() & {env_id, "default", "atari"}:
        raise SystemExit(
            f"sb3_kwta.zoo: error: --env {env_id}: no entry in {conf_file}; it has entries for "
            f"{', '.join(map(str, entries))} (give a --conf-file with an entry for it)"
        )
    return entries.get(env_id, entries.get("default"))


def check_env(ns: argparse.Namespace) -> None:
    """``--env`` must be registered (after ``--gym-packages`` are imported, as rl_zoo3 does), and the env
    must accept the entry's and ``--env-kwargs``' arguments: built once here, so a wrong one is one line
    before rl_zoo3 makes a log folder (it would stop with a traceback)."""
    import difflib

    import gymnasium as gym

    for module in ns.gym_packages:
        importlib.import_module(module)
    if ns.env not in gym.registry:
        close = difflib.get_close_matches(ns.env, list(gym.registry), n=3)
        raise SystemExit(
            f"sb3_kwta.zoo: error: --env {ns.env}: no such environment in Gymnasium's registry (with this "
            "package's sb3_kwta/... envs and those of the --gym-packages modules)"
            + (f"; did you mean {' or '.join(close)}?" if close else "")
        )


def check_env_kwargs(ns: argparse.Namespace, entry: dict[str, Any] | None, user_params: dict[str, Any]) -> None:
    """Build ``--env`` once with the arguments rl_zoo3 will give it (the entry's ``env_kwargs``, then
    ``-params env_kwargs``, then ``--env-kwargs``), so that a wrong one is one line naming them."""
    import gymnasium as gym

    kwargs = {**as_dict((entry or {}).get("env_kwargs")), **as_dict(user_params.get("env_kwargs"))}
    kwargs.update(ns.env_kwargs or {})
    try:
        gym.make(ns.env, **kwargs).close()
    except (TypeError, ValueError) as error:
        raise SystemExit(f"sb3_kwta.zoo: error: bad env_kwargs for {ns.env}: {one_line(error)}") from None


def as_dict(value: Any) -> dict[str, Any]:
    """``policy_kwargs``/``monitor_kwargs`` as rl_zoo3 reads them: a dict or a ``dict(...)`` string."""
    if value is None:
        return {}
    if isinstance(value, str):  # parsed, not evaluated (rl_zoo3 evaluates them)
        value = parse_expression(value)
    return dict(value)


#: Keys of a zoo entry that rl_zoo3 itself reads (not the algorithm's arguments).
ZOO_KEYS = (
    "n_timesteps",
    "n_envs",
    "env_wrapper",
    "callback",
    "frame_stack",
    "normalize",
    "policy",
    "monitor_kwargs",
    "vec_env_wrapper",
    "env_kwargs",
    "replay_buffer_kwargs",
)

#: The entry's strings that rl_zoo3 2.9 passes to ``eval`` (``exp_manager.py``, ``utils.py``).
ZOO_EVALUATED = ("policy_kwargs", "replay_buffer_kwargs", "monitor_kwargs", "normalize")


def check_entry(entry: dict[str, Any] | None, where: str, algo: str = "") -> None:
    """Refuse, before rl_zoo3 reads them, a SARSA entry's unknown keys and entry strings that are not
    plain expressions.

    rl_zoo3 runs ``eval`` on :data:`ZOO_EVALUATED` strings of a hyperparameter file; each must
    parse with :func:`~sb3_kwta.expressions.parse_expression` (literals, ``dict(...)``, the
    named activation and optimizer classes), whose evaluation cannot have side effects.

    :raises SystemExit: one line naming the file, the key and what is not allowed
    """
    if algo in ("sarsa", "dqn") and entry:
        import inspect

        from stable_baselines3 import DQN

        algorithm = SARSA if algo == "sarsa" else DQN
        allowed = {*inspect.signature(algorithm.__init__).parameters, *ZOO_KEYS}
        allowed -= {"self", "env", "policy_kwargs", "_init_setup_model"}
        unknown = sorted(set(entry) - allowed - {"policy", "policy_kwargs"})
        if unknown:
            raise SystemExit(
                f"sb3_kwta.zoo: error: unknown key(s) {', '.join(unknown)} in {where}; {algorithm.__name__} takes: "
                f"{', '.join(sorted(allowed))}"
            )
    for key in ZOO_EVALUATED:
        value = (entry or {}).get(key)
        if isinstance(value, str):
            try:
                value = parse_expression(value)
            except ExpressionError as exc:
                raise SystemExit(f"sb3_kwta.zoo: error: {key} of {where}: {exc}") from None
        if key != "normalize" and value is not None and not isinstance(value, dict):
            raise SystemExit(
                f"sb3_kwta.zoo: error: {key} of {where} must be a dict or a 'dict(...)' string, got {value!r}"
            )
    if algo in ("sarsa", "dqn"):
        check_types(entry or {}, where)


#: Entry keys that rl_zoo3 or the algorithm read as numbers (a "lin_<x>" string is rl_zoo3's
#: linear schedule, for the rates)
NUMERIC_KEYS = (
    "n_timesteps",
    "learning_rate",
    "gamma",
    "exploration_fraction",
    "exploration_initial_eps",
    "exploration_final_eps",
    "trace_lambda",
    "buffer_size",
    "learning_starts",
    "batch_size",
    "tau",
    "gradient_steps",
    "target_update_interval",
    "max_grad_norm",
)
SCHEDULED_KEYS = ("learning_rate",)
#: DQN's counts and their least value (SB3 takes ``buffer_size: -1`` or ``batch_size: 0`` and trains on)
COUNT_KEYS = {"buffer_size": 1, "batch_size": 1, "learning_starts": 0, "target_update_interval": 1}


def check_types(entry: dict[str, Any], where: str) -> None:
    """Refuse, in one line, an entry value of the wrong type that rl_zoo3 or SB3 would meet deep in
    a traceback (``learning_rate: fast``, ``gamma: [0.9]``, ``n_envs: two``, ``env_kwargs: 5``)."""
    import re

    for key in NUMERIC_KEYS:
        if key not in entry:
            continue
        value = entry[key]
        if isinstance(value, str) and key in SCHEDULED_KEYS and re.fullmatch(r"lin_[-+0-9.eE]+", value):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            schedule = " (or 'lin_<start>' for a linear schedule)" if key in SCHEDULED_KEYS else ""
            raise SystemExit(f"sb3_kwta.zoo: error: {key} of {where} must be a number{schedule}, got {value!r}")
        if key in COUNT_KEYS and value < COUNT_KEYS[key]:
            raise SystemExit(f"sb3_kwta.zoo: error: {key} of {where} must be >= {COUNT_KEYS[key]}, got {value!r}")
    n_envs = entry.get("n_envs", 1)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise SystemExit(f"sb3_kwta.zoo: error: n_envs of {where} must be an integer >= 1, got {n_envs!r}")
    env_kwargs = entry.get("env_kwargs")
    if env_kwargs is not None and not isinstance(env_kwargs, (dict, str)):
        raise SystemExit(f"sb3_kwta.zoo: error: env_kwargs of {where} must be a dict, got {env_kwargs!r}")


#: Arguments of an algorithm's constructor that SB3's ``save`` does not keep under their own name.
NOT_SAVED = frozenset({"policy", "env", "device", "_init_setup_model", "stats_window_size"})


def check_trained_agent(ns: argparse.Namespace) -> None:
    """``-i``: a readable model zip (checked without unpickling) saved by the algorithm ``--algo`` names.

    SB3 loads a DQN model as SARSA's (or the reverse) only to fail deep in a traceback or to go on
    with the wrong network. A model fits an algorithm when its saved attributes (the zip's plain JSON
    ``data``) include every argument of that algorithm's constructor; one that fits others but not
    ``--algo`` is refused, in one line naming them. (A file that fits none, e.g. saved by an older
    version with fewer arguments, is left to SB3's loader.)
    """
    import inspect
    import json
    import zipfile

    from rl_zoo3.utils import ALGOS

    from sb3_kwta.model_file import check_model_file

    path = Path(ns.trained_agent)
    if not (path.suffix == ".zip" and path.is_file()):
        return  # rl_zoo3's own check says what -i must be
    try:
        check_model_file(path)
        with zipfile.ZipFile(path) as archive:
            saved = set(json.loads(archive.read("data")))
    except ValueError as error:  # the package's ModelFileError, or data that is not JSON
        raise SystemExit(f"sb3_kwta.zoo: error: -i/--trained-agent {path}: {one_line(error)}") from None
    arguments = {algo: set(inspect.signature(cls).parameters) - NOT_SAVED for algo, cls in ALGOS.items()}
    fits = [algo for algo in ALGOS if arguments[algo] <= saved]
    if fits and ns.algo not in fits:
        most = max(len(arguments[algo]) for algo in fits)  # DDPG's arguments are all among DQN's attributes
        fits = [algo for algo in fits if len(arguments[algo]) == most]
        raise SystemExit(
            f"sb3_kwta.zoo: error: -i/--trained-agent {path} holds a model of --algo {' or '.join(fits)}, "
            f"not {ns.algo}: give that --algo, or a model trained with --algo {ns.algo}"
        )


def check_policy(
    ns: argparse.Namespace, params: dict[str, Any], user_params: dict[str, Any], entry: dict[str, Any]
) -> None:
    """Refuse, before rl_zoo3 builds anything, a policy the algorithm does not have or a
    ``policy_kwargs`` key its constructor does not take (``dict(n_hiden=10)``), in one line
    naming the allowed keys."""
    from stable_baselines3 import DQN

    policy = params.get("policy", entry.get("policy"))
    if policy is None:
        return  # rl_zoo3 reports the missing key

    def source(key: str) -> str:
        return "-params" if key in user_params else f"the {ns.env} entry of {ns.conf_file}"

    try:
        check_policy_kwargs(
            SARSA if ns.algo == "sarsa" else DQN,
            policy,
            as_dict(params.get("policy_kwargs", entry.get("policy_kwargs"))),
            where=f"policy_kwargs of {source('policy_kwargs')}",
            policy_where=f"policy of {source('policy')}",
        )
    except ConfigError as error:
        raise SystemExit(f"sb3_kwta.zoo: error: {error}") from None


#: rl_zoo3's options whose ``key:value`` items its parser passes to ``eval`` (``StoreDict``)
EVALUATED_OPTIONS = ("-params", "--hyperparams", "--env-kwargs", "--eval-env-kwargs")


def check_evaluated_options(args: Sequence[str]) -> None:
    """Check every value of :data:`EVALUATED_OPTIONS` with the package's expression parser
    (literals, ``dict(...)``, the named classes) before rl_zoo3's parser evaluates it, so that a
    command line from someone else cannot run code; anything else is refused in one line."""
    option = None
    for arg in args:
        if arg.startswith("-") and not arg[1:2].isdigit() and not arg.startswith("-."):
            name, sep, inline = arg.partition("=")
            option = name if name in EVALUATED_OPTIONS else None
            if option is None or not sep:
                continue
            arg = inline
        if option is None:
            continue
        key, sep, value = arg.partition(":")
        if not sep:
            continue  # rl_zoo3 reports the malformed item itself
        try:
            parse_expression(value)
        except ExpressionError as exc:
            raise SystemExit(f"sb3_kwta.zoo: error: {option} {key}: {exc}") from None


def quoted_policy(arg: str) -> str:
    """``policy:KWTAPolicy`` as rl_zoo3's ``-params`` needs it, ``policy:'KWTAPolicy'`` (it evaluates
    every value, and a bare class name is a NameError there)."""
    key, sep, value = arg.partition(":")
    if key == "policy" and sep and value.isidentifier():
        return f"policy:{value!r}"
    return arg


#: rl_zoo3's counts that must be >= 1 when given: rl_zoo3 takes 0 or less silently (``enjoy -n 0`` replays
#: nothing, ``--n-trials 0`` makes an empty study, ``--eval-episodes 0`` scores NaN) or fails in a traceback
#: (``--n-eval-envs 0``). ``train -n`` has its own check (:func:`sb3_kwta.zoo._train_defaults`).
COUNTS = {
    "train": ("n_trials", "eval_episodes", "n_eval_envs"),
    "enjoy": ("n_timesteps", "n_envs"),
    "record_video": ("n_timesteps", "n_envs"),
}


def check_counts(command: str, parser: argparse.ArgumentParser, ns: argparse.Namespace, given: set[str]) -> None:
    for action in parser._actions:
        value = getattr(ns, action.dest, None)
        if action.dest in COUNTS.get(command, ()) and action.dest in given and isinstance(value, int) and value < 1:
            raise SystemExit(f"sb3_kwta.zoo: error: {'/'.join(action.option_strings)} must be >= 1, got {value}")
