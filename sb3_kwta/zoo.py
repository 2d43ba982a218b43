"""RL Baselines3 Zoo with SARSA: ``python -m sb3_kwta.zoo <command> <rl_zoo3 arguments>``.

``command`` is one of rl_zoo3's own scripts (``train``, ``enjoy``, ``plot_train``,
``plot_from_file``, ``all_plots``) and every argument is rl_zoo3's, e.g.::

    python -m sb3_kwta.zoo train --algo sarsa --env sb3_kwta/PuddleWorld-v0 -n 100000 -f logs
    python -m sb3_kwta.zoo enjoy --algo sarsa --env sb3_kwta/PuddleWorld-v0 -f logs
    python -m sb3_kwta.zoo train --algo sarsa --env sb3_kwta/PuddleWorld-v0 -n 50000 -f logs \\
        -optimize --n-trials 20 [--storage postgresql://user@host/db --study-name puddle]

rl_zoo3 knows its algorithms only through module-level tables (see rl_zoo3 2.9's
``train.py``, ``enjoy.py`` and ``exp_manager.py``): :func:`register` puts
:class:`~sb3_kwta.SARSA` into ``rl_zoo3.utils.ALGOS`` and its Optuna search space
(:mod:`sb3_kwta.hyperparams_opt`) into ``HYPERPARAMS_SAMPLER``/``HYPERPARAMS_CONVERTER``,
in place, so rl_zoo3's own ``train``/``enjoy`` see it. Importing :mod:`sb3_kwta` registers the environments, so
no ``--gym-packages`` is needed. Beyond that this module only fills in defaults,
each of which an explicit argument overrides:

- ``--conf-file hyperparams/<algo>.yml`` of this repository when that file exists
  (``sarsa``, ``dqn``); the zoo's own files know nothing of these tasks;
- with ``-optimize``: ``--storage sqlite:///<log folder>/<algo>/optuna.db`` and
  ``--study-name <algo>_<env>``, so that every process started with the same command
  (or the same database server URL, e.g. ``postgresql://...``, on several machines)
  adds trials to one shared study; for SARSA also ``-params callback:None``, because
  the paper's epsilon callbacks of the YAML would overwrite the sampled schedule;
- for ``enjoy`` on this package's environments ``--no-render`` (they draw only
  ``rgb_array`` frames, not ``human`` windows).

rl_zoo3 and optuna are the optional extra ``pip install sb3-kwta[zoo]``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

import sb3_kwta  # noqa: F401  (registers the environments)
from sb3_kwta.hyperparams_opt import convert_sarsa_params, sample_sarsa_params
from sb3_kwta.sarsa import SARSA

#: The repository's zoo-format hyperparameter files (present in a source checkout).
HYPERPARAMS_DIR = Path(__file__).resolve().parent.parent / "hyperparams"

#: rl_zoo3's scripts (the plots need the zoo's plotting extra, seaborn).
COMMANDS = {
    "train": ("rl_zoo3.train", "train"),
    "enjoy": ("rl_zoo3.enjoy", "enjoy"),
    "plot_train": ("rl_zoo3.plots", "plot_train"),
    "plot_from_file": ("rl_zoo3.plots", "plot_from_file"),
    "all_plots": ("rl_zoo3.plots", "all_plots"),
}


def register() -> None:
    """Add SARSA to rl_zoo3's algorithm table and its sampler to the Optuna tables."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    ALGOS.setdefault("sarsa", SARSA)
    HYPERPARAMS_SAMPLER.setdefault("sarsa", sample_sarsa_params)
    HYPERPARAMS_CONVERTER.setdefault("sarsa", convert_sarsa_params)


def _value(args: list[str], *flags: str) -> str | None:
    for i, arg in enumerate(args):
        for flag in flags:
            if arg == flag and i + 1 < len(args):
                return args[i + 1]
            if arg.startswith(flag + "="):
                return arg.split("=", 1)[1]
    return None


def _has(args: list[str], *flags: str) -> bool:
    return any(arg == flag or arg.startswith(flag + "=") for arg in args for flag in flags)


def zoo_arguments(command: str, args: Sequence[str]) -> list[str]:
    """
    The rl_zoo3 arguments actually run: ``args`` plus this module's defaults.

    :param command: the rl_zoo3 script (``train``, ``enjoy``, ...)
    :param args: its arguments as given
    :return: the arguments with the defaults listed in the module docstring added
    """
    args = list(args)
    algo = _value(args, "--algo") or "ppo"  # rl_zoo3's default
    env_id = _value(args, "--env") or "CartPole-v1"
    conf = HYPERPARAMS_DIR / f"{algo}.yml"
    if command == "train" and not _has(args, "-conf", "--conf-file") and conf.is_file():
        args += ["--conf-file", str(conf)]
    if command == "train" and _has(args, "-optimize", "--optimize-hyperparameters"):
        log_folder = Path(_value(args, "-f", "--log-folder") or "logs")
        if not _has(args, "--storage"):
            (log_folder / algo).mkdir(parents=True, exist_ok=True)
            args += ["--storage", f"sqlite:///{log_folder / algo / 'optuna.db'}"]
        if not _has(args, "--study-name"):
            args += ["--study-name", f"{algo}_{env_id.replace('/', '-')}"]
        params = next((i for i, arg in enumerate(args) if arg in ("-params", "--hyperparams")), None)
        if algo == "sarsa" and not any(arg.startswith("callback:") for arg in args):
            print("sb3_kwta.zoo: tuning SARSA's own epsilon schedule, so the YAML's callbacks are dropped")
            if params is None:
                args += ["-params", "callback:None"]
            else:
                args.insert(params + 1, "callback:None")
    if command == "enjoy" and env_id.startswith("sb3_kwta/") and not _has(args, "--no-render"):
        args.append("--no-render")
    return args


def main(argv: Sequence[str] | None = None) -> None:
    """
    Run one rl_zoo3 script with SARSA registered.

    :param argv: ``[command, *rl_zoo3 arguments]``; defaults to ``sys.argv[1:]``
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        raise SystemExit(f"usage: python -m sb3_kwta.zoo {{{','.join(COMMANDS)}}} [rl_zoo3 arguments]\n{__doc__}")
    module_name, function_name = COMMANDS[argv[0]]
    try:
        script = getattr(importlib.import_module(module_name), function_name)
    except ImportError as error:
        raise SystemExit(f"{error}: the zoo is an optional extra, pip install 'sb3-kwta[zoo]'") from error
    register()
    saved_argv = sys.argv
    # rl_zoo3's scripts parse sys.argv themselves.
    sys.argv = [f"python -m sb3_kwta.zoo {argv[0]}", *zoo_arguments(argv[0], argv[1:])]
    try:
        script()
    finally:
        sys.argv = saved_argv


if __name__ == "__main__":
    main()
