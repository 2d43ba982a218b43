"""RL Baselines3 Zoo with SARSA: ``python -m sb3_kwta.zoo <command> <rl_zoo3 arguments>``.

``command`` is one of rl_zoo3's own scripts (``train``, ``enjoy``, ``record_video``,
``record_training``, ``plot_train``, ``plot_from_file``, ``all_plots``) and every argument
is rl_zoo3's, e.g.::

    python -m sb3_kwta.zoo train --algo sarsa --env sb3_kwta/PuddleWorld-v0 -n 100000 -f logs
    python -m sb3_kwta.zoo enjoy --algo sarsa --env sb3_kwta/PuddleWorld-v0 -f logs
    python -m sb3_kwta.zoo train --algo sarsa --env sb3_kwta/PuddleWorld-v0 -n 50000 -f logs \\
        -optimize --n-trials 20 [--storage postgresql://user@host/db --study-name puddle]
    python -m sb3_kwta.zoo train --algo sarsa --env sb3_kwta/PuddleWorld-v0 -n 50000 -f logs --trial-id 3

rl_zoo3 knows its algorithms only through module-level tables (see rl_zoo3 2.9's
``train.py``, ``enjoy.py`` and ``exp_manager.py``): :func:`register` puts
:class:`~sb3_kwta.SARSA` into ``rl_zoo3.utils.ALGOS`` and its Optuna search space
(:mod:`sb3_kwta.hyperparams_opt`) into ``HYPERPARAMS_SAMPLER``/``HYPERPARAMS_CONVERTER``,
in place, so rl_zoo3's own scripts see it. Importing :mod:`sb3_kwta` registers the
environments, so no ``--gym-packages`` is needed.

The arguments are parsed by the script's own ``argparse`` parser (so abbreviations such as
``--optimize`` or ``--conf``, joined short options such as ``-flogs2`` and ``=`` forms mean
what they mean to rl_zoo3), then this module fills in defaults, each of which an explicit
argument overrides (:func:`zoo_arguments`):

- ``--conf-file``: the package's ``sarsa.yml`` for SARSA; for another algorithm (``dqn``)
  the package's file when it has an entry for the env, else the zoo's own file;
- ``--num-threads 1`` (torch's default thread pool is 2-9x slower on a busy 2-core machine);
- for this package's environments, Monitor's ``info_keywords=("is_success",)`` (so
  ``plot_train -y success`` has its column), and ``--no-render`` for ``enjoy`` and
  ``record_video`` (the envs draw ``rgb_array`` frames, not ``human`` windows);
- with ``-optimize`` or ``--trial-id``: ``--storage sqlite:///<log folder>/<algo>/optuna.db``
  and ``--study-name <algo>_<env>_<n_timesteps>steps`` (one study per budget), so that every
  process started with the same command (or the same database URL on several machines) adds
  trials to one shared study, and ``--trial-id N`` finds the study it came from;
- SARSA, tuning or replaying a trial: ``callback: None`` in the hyperparameters (the YAML's
  epsilon callbacks would replace the tuned exploration schedule), and the entry's
  ``policy_kwargs`` (e.g. ``low``/``high`` of an unbounded observation, a chosen ``net``)
  kept under the sampled ones;
- ``--trial-id N`` (any algorithm): the trial's parameters are loaded here and passed as
  hyperparameters, which also makes trial 0 work (rl_zoo3 2.9 skips a falsy trial id).

rl_zoo3 and optuna (and seaborn, for the plots) are the optional extra
``pip install sb3-kwta[zoo]``; ``record_training`` also needs the ``ffmpeg`` program.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import runpy
import shutil
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from functools import partial
from pathlib import Path
from typing import Any

import yaml

import sb3_kwta  # noqa: F401  (registers the environments)
from sb3_kwta.errors import (
    OneLineArgumentParser,
    UserError,
    debug_requested,
    one_line,
)
from sb3_kwta.hyperparams_opt import (
    convert_dqn_kwta_params,
    convert_sarsa_params,
    progress_trial_eval_callback,
    sample_dqn_kwta_params,
    sample_sarsa_params,
)
from sb3_kwta.sarsa import SARSA
from sb3_kwta.zoo_checks import (
    as_dict,
    check_counts,
    check_entry,
    check_env,
    check_env_kwargs,
    check_evaluated_options,
    check_policy,
    check_trained_agent,
    entry_of,
    quoted_policy,
)
from sb3_kwta.zoo_display import draws_with_pygame, figures_saved_when_headless, record_video_through_sb3_kwta

__all__ = ["COMMANDS", "HYPERPARAMS_DIR", "main", "register", "zoo_arguments", "zoo_parser"]


def hyperparams_dir() -> Path:
    """The folder of the zoo-format files ``sarsa.yml`` and ``dqn.yml``.

    An installed package (``pip install sb3-kwta``) carries them as package data,
    ``sb3_kwta/hyperparams/``; a source checkout or an editable install reads the
    repository's ``hyperparams/``, the files the package data is built from.
    """
    package = Path(__file__).resolve().parent
    packaged = package / "hyperparams"
    return packaged if (packaged / "sarsa.yml").is_file() else package.parent / "hyperparams"


#: Folder of the zoo-format files (see :func:`hyperparams_dir`).
HYPERPARAMS_DIR = hyperparams_dir()

#: rl_zoo3's scripts: (module, function), or (module, None) for a module run as ``__main__``.
COMMANDS: dict[str, tuple[str, str | None]] = {
    "train": ("rl_zoo3.train", "train"),
    "enjoy": ("rl_zoo3.enjoy", "enjoy"),
    "record_video": ("rl_zoo3.record_video", None),
    "record_training": ("rl_zoo3.record_training", None),
    "plot_train": ("rl_zoo3.plots", "plot_train"),
    "plot_from_file": ("rl_zoo3.plots", "plot_from_file"),
    "all_plots": ("rl_zoo3.plots", "all_plots"),
}

#: Environments of this package: they report ``is_success`` and draw only ``rgb_array``.
OWN_ENV_PREFIX = "sb3_kwta/"


def register() -> None:
    """Add SARSA to rl_zoo3's algorithm table and its sampler to the Optuna tables."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    ALGOS.setdefault("sarsa", SARSA)
    HYPERPARAMS_SAMPLER.setdefault("sarsa", sample_sarsa_params)
    HYPERPARAMS_CONVERTER.setdefault("sarsa", convert_sarsa_params)


# --- running rl_zoo3's scripts -------------------------------------------------------------


class _ParserReady(Exception):
    def __init__(self, parser: argparse.ArgumentParser) -> None:
        super().__init__("parser captured")
        self.parser = parser


@contextmanager
def _parse_args_replaced(replacement: Callable[..., argparse.Namespace]) -> Iterator[None]:
    original = argparse.ArgumentParser.parse_args
    argparse.ArgumentParser.parse_args = replacement  # type: ignore[method-assign, assignment]
    try:
        yield
    finally:
        argparse.ArgumentParser.parse_args = original  # type: ignore[method-assign]


def _script(command: str) -> Callable[[], Any]:
    module_name, function_name = COMMANDS[command]
    try:
        if function_name is None:  # rl_zoo3's record_* scripts are module-level code
            if importlib.util.find_spec(module_name) is None:  # a missing rl_zoo3 fails here, not in runpy
                raise ImportError(f"No module named {module_name!r}")
            return partial(runpy.run_module, module_name, run_name="__main__", alter_sys=True)
        return getattr(importlib.import_module(module_name), function_name)
    except ImportError as error:
        raise SystemExit(
            f"{error}: rl_zoo3's {command} needs the zoo extra, pip install 'sb3-kwta[zoo]' "
            "(rl_zoo3, optuna and seaborn for the plots)"
        ) from error


def zoo_parser(command: str) -> argparse.ArgumentParser:
    """rl_zoo3's own argument parser of ``command``.

    rl_zoo3 builds each parser inside its script, so the script is run up to its
    ``parse_args()`` call, where the parser is taken and the script stopped.
    """
    register()  # the parsers' --algo choices come from ALGOS

    def capture(self: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> argparse.Namespace:
        raise _ParserReady(self)

    saved_argv = sys.argv
    sys.argv = [f"python -m sb3_kwta.zoo {command}"]  # the parser's prog
    try:
        with _parse_args_replaced(capture):
            _script(command)()
    except _ParserReady as ready:
        return ready.parser
    finally:
        sys.argv = saved_argv
    raise RuntimeError(f"rl_zoo3's {command} script ended without parsing its arguments")


def _given(parser: argparse.ArgumentParser, args: list[str]) -> set[str]:
    """The destinations that ``args`` set explicitly: ``args`` parsed again with every default
    suppressed, so that only what was given lands in the namespace."""
    saved_defaults = [(action, action.default) for action in parser._actions]
    saved_parser_defaults = parser._defaults
    try:
        for action, _ in saved_defaults:
            action.default = argparse.SUPPRESS
        parser._defaults = {}
        return set(vars(parser.parse_known_args(args)[0]))
    finally:
        for action, default in saved_defaults:
            action.default = default
        parser._defaults = saved_parser_defaults


# --- the bridge's defaults -----------------------------------------------------------------


def _study_defaults(ns: argparse.Namespace, entry: dict[str, Any] | None) -> Path | None:
    """Fill in ``--storage`` and ``--study-name``; return the folder the default storage needs (made
    only once every check has passed), or None."""
    folder = None
    if ns.storage is None:
        folder = Path(ns.log_folder) / ns.algo
        ns.storage = f"sqlite:///{folder / 'optuna.db'}"
    if ns.study_name is None:
        budget = ns.n_timesteps if ns.n_timesteps > 0 else (entry or {}).get("n_timesteps")
        label = "default-budget" if budget is None else f"{int(float(budget))}steps"
        ns.study_name = f"{ns.algo}_{ns.env.replace('/', '-')}_{label}"
    return folder


def _load_trial_params(ns: argparse.Namespace) -> dict[str, Any]:
    import optuna

    storage: Any = ns.storage
    database = storage if storage.endswith(".log") else storage.partition("sqlite:///")[2]
    if database and not Path(database).is_file():  # optuna would create an empty one
        raise SystemExit(
            f"sb3_kwta.zoo: error: --trial-id {ns.trial_id}: no study database {database} "
            f"(--storage {ns.storage}); give --storage and --study-name of the study the trial came from"
        )
    if storage.endswith(".log"):  # as rl_zoo3 opens a journal file
        storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))  # type: ignore[attr-defined]  # optuna.storages.journal is a submodule optuna imports
    try:
        study = optuna.load_study(study_name=ns.study_name, storage=storage)
    except KeyError as error:  # optuna's "Record does not exist"
        names = optuna.get_all_study_names(storage)
        raise SystemExit(
            f"sb3_kwta.zoo: error: --trial-id {ns.trial_id}: no study {ns.study_name!r} in {ns.storage} "
            f"(studies there: {names}); give --storage and --study-name of the study the trial came from"
        ) from error
    trials = {trial.number: trial for trial in study.trials}
    if ns.trial_id not in trials:
        raise SystemExit(
            f"sb3_kwta.zoo: error: --trial-id {ns.trial_id}: study {ns.study_name!r} in {ns.storage} has trials "
            f"{sorted(trials)} (give --storage/--study-name of the study the trial came from)"
        )
    return dict(trials[ns.trial_id].params)


def _own_conf_file(algo: str, env: str) -> str | None:
    """This project's ``hyperparams/<algo>.yml`` where it has the entry (all of SARSA's), else
    ``None`` (rl_zoo3's own file of that algorithm)."""
    own_conf = HYPERPARAMS_DIR / f"{algo}.yml"
    if not own_conf.is_file():
        return None
    own_entries = yaml.safe_load(own_conf.read_text()) or {}
    return str(own_conf) if algo == "sarsa" or env in own_entries else None


def _replayed_trial(ns: argparse.Namespace, base: dict[str, Any] | None, dqn_kwta: bool) -> dict[str, Any]:
    """The hyperparameters of trial ``ns.trial_id`` of an Optuna study, converted as its sampler
    made them (``base``: the entry's policy_kwargs, for SARSA and DQN with KWTAPolicy)."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER

    trial_params = _load_trial_params(ns)
    if ns.algo == "sarsa":
        converted = convert_sarsa_params(trial_params, policy_kwargs=base)
    elif dqn_kwta:
        converted = convert_dqn_kwta_params(trial_params, policy_kwargs=base)
    else:
        converted = HYPERPARAMS_CONVERTER[ns.algo](trial_params)
    print(f"sb3_kwta.zoo: trial {ns.trial_id} of study {ns.study_name!r}: {converted}")
    return converted


def _train_defaults(ns: argparse.Namespace, given: set[str]) -> Callable[[], None]:
    """Adjust a parsed ``train`` namespace in place; return what to set up before the run."""
    if "n_timesteps" in given and ns.n_timesteps < 1:  # rl_zoo3 would train the YAML's whole budget
        raise SystemExit(
            f"sb3_kwta.zoo: error: -n/--n-timesteps must be >= 1, got {ns.n_timesteps} "
            "(leave it out to train the entry's n_timesteps)"
        )
    check_env(ns)
    if "conf_file" not in given:
        ns.conf_file = _own_conf_file(ns.algo, ns.env) or ns.conf_file
    if "num_threads" not in given:
        ns.num_threads = 1
    user_params = dict(ns.hyperparams or {})
    params: dict[str, Any] = {}
    entry = entry_of(ns.conf_file, ns.env)
    check_entry(entry, f"the {ns.env} entry of {ns.conf_file}", ns.algo)
    check_entry(user_params, "-params", ns.algo)
    check_env_kwargs(ns, entry, user_params)
    if (
        ns.env.startswith(OWN_ENV_PREFIX)
        and "monitor_kwargs" not in user_params
        and "monitor_kwargs" not in (entry or {})
    ):
        params["monitor_kwargs"] = "dict(info_keywords=('is_success',))"  # as a zoo YAML writes it

    tuning, replaying = ns.optimize_hyperparameters, ns.trial_id is not None
    prepare_tables: Callable[[], None] = lambda: None  # noqa: E731
    study_folder = _study_defaults(ns, entry) if tuning or replaying else None
    if ns.algo == "sarsa" and (tuning or replaying):
        if "callback" not in user_params:
            print("sb3_kwta.zoo: SARSA's own epsilon schedule is tuned, so the YAML's callbacks are dropped")
            params["callback"] = None
        base = as_dict(user_params.get("policy_kwargs", (entry or {}).get("policy_kwargs")))

        def prepare_tables() -> None:
            from rl_zoo3.hyperparams_opt import (
                HYPERPARAMS_CONVERTER,
                HYPERPARAMS_SAMPLER,
            )

            HYPERPARAMS_SAMPLER["sarsa"] = partial(sample_sarsa_params, policy_kwargs=base)
            HYPERPARAMS_CONVERTER["sarsa"] = partial(convert_sarsa_params, policy_kwargs=base)
            import rl_zoo3.exp_manager

            # a trial's value: the mean of all its evaluations (see progress_trial_eval_callback)
            rl_zoo3.exp_manager.TrialEvalCallback = progress_trial_eval_callback()  # type: ignore[assignment, misc]  # rl_zoo3's table is replaced in place on purpose

    dqn_kwta = ns.algo == "dqn" and user_params.get("policy", (entry or {}).get("policy")) == "KWTAPolicy"
    if dqn_kwta:
        base = as_dict(user_params.get("policy_kwargs", (entry or {}).get("policy_kwargs")))
        if "net_arch" in base:  # the DQN entry's MLP sizes: KWTAPolicy has n_hidden and k instead
            print(f"sb3_kwta.zoo: KWTAPolicy takes no net_arch; dropped net_arch={base.pop('net_arch')!r}")
            params["policy_kwargs"] = base
            if "policy_kwargs" in user_params:
                user_params["policy_kwargs"] = base
    if dqn_kwta and (tuning or replaying):  # rl_zoo3's DQN sampler gives a net_arch KWTAPolicy does not take

        def prepare_tables() -> None:
            from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

            HYPERPARAMS_SAMPLER["dqn"] = partial(sample_dqn_kwta_params, policy_kwargs=base)
            HYPERPARAMS_CONVERTER["dqn"] = partial(convert_dqn_kwta_params, policy_kwargs=base)

    if replaying:
        params.update(_replayed_trial(ns, base if ns.algo == "sarsa" or dqn_kwta else None, dqn_kwta))
    params.update(user_params)  # the user's -params win over everything
    if ns.algo in ("sarsa", "dqn"):
        check_policy(ns, params, user_params, entry or {})
    if ns.trained_agent:
        check_trained_agent(ns)
    ns.hyperparams = params or None

    def setup() -> None:
        prepare_tables()
        if study_folder is not None and tuning:
            study_folder.mkdir(parents=True, exist_ok=True)
        _refused_setup_leaves_no_run_folder()

    return setup


def _refused_setup_leaves_no_run_folder() -> None:
    """Make rl_zoo3's ``ExperimentManager.setup_experiment`` remove the run folder it made when it fails.

    It makes the folder and the monitor files before it builds the model, so a setting the algorithm
    refuses (``learning_rate:-1``, a space SARSA cannot code) left a folder holding only
    ``0.monitor.csv``. The run's folder (rl_zoo3's ``save_path``, a new run number) is removed if it
    did not exist before the call, then the log folders above it that the call made, if empty (another
    process may have started a run in them meanwhile).
    """
    from rl_zoo3.exp_manager import ExperimentManager

    original = ExperimentManager.setup_experiment
    if getattr(original, "removes_a_refused_run", False):
        return  # patched already (main called again in one process)

    def setup_experiment(self: Any) -> Any:
        run = Path(self.save_path)
        made = [folder for folder in (run, *run.parents) if not folder.exists()]
        try:
            return original(self)
        except BaseException:
            if made and made[0] == run:
                shutil.rmtree(run, ignore_errors=True)
                for folder in made[1:]:
                    with suppress(OSError):
                        folder.rmdir()  # only if empty
            raise

    setup_experiment.removes_a_refused_run = True  # type: ignore[attr-defined]
    ExperimentManager.setup_experiment = setup_experiment  # type: ignore[method-assign]  # rl_zoo3's class, patched in place on purpose


def zoo_arguments(command: str, args: Sequence[str]) -> tuple[argparse.Namespace, Callable[[], None]]:
    """
    The arguments rl_zoo3's ``command`` runs with: ``args`` parsed by its own parser, plus
    this module's defaults (see the module docstring).

    :param command: the rl_zoo3 script (``train``, ``enjoy``, ...)
    :param args: its arguments as given
    :return: the namespace the script will see, and a function that prepares rl_zoo3's
        tables for it (call it just before running the script)
    """
    if command not in COMMANDS:
        raise ValueError(f"command must be one of {sorted(COMMANDS)}, got {command!r}")
    args = [quoted_policy(a) for a in args]
    check_evaluated_options(args)
    parser = zoo_parser(command)
    parser.error = partial(OneLineArgumentParser.error, parser)  # type: ignore[method-assign, arg-type]  # rl_zoo3's parser: its usage errors in one line
    ns = parser.parse_args(args)
    given = _given(parser, args)
    check_counts(command, parser, ns, given)
    setup: Callable[[], None] = lambda: None  # noqa: E731
    env_id = getattr(ns, "env", "")
    env_id = getattr(env_id, "gym_id", env_id)  # enjoy/record_*: an EnvironmentName ("/" as "-")
    if command == "train":
        setup = _train_defaults(ns, given)
    elif "num_threads" in vars(ns) and "num_threads" not in given:
        ns.num_threads = 1
    if command in ("record_video", "record_training") and draws_with_pygame(env_id):
        # the frames of Gymnasium's classic control, toy text and Box2D tasks are drawn with pygame
        raise SystemExit(
            f"sb3_kwta.zoo: error: {command} draws the frames of {env_id} with pygame, which is not installed: "
            "pip install pygame (or replay it without frames: enjoy --no-render)"
        )
    if command in ("enjoy", "record_video") and env_id.startswith(OWN_ENV_PREFIX) and "no_render" not in given:
        ns.no_render = True
    elif command == "enjoy" and "no_render" not in given and importlib.util.find_spec("pygame") is None:
        # Gymnasium's classic control draws its window with pygame, which rl_zoo3 does not install
        print(
            "sb3_kwta.zoo: pygame is not installed, so enjoy runs without a window (--no-render); "
            "pip install pygame to watch"
        )
        ns.no_render = True
    return ns, setup


#: Gymnasium's packages whose environments draw their frames (``human`` and ``rgb_array``) with pygame.
def main(argv: Sequence[str] | None = None) -> None:
    """
    Run one rl_zoo3 script with SARSA registered.

    :param argv: ``[command, *rl_zoo3 arguments]``; defaults to ``sys.argv[1:]``
    """
    try:
        _main(argv)
    except SystemExit as stop:
        if not isinstance(stop.code, str):
            raise
        # the bridge's own one-line errors: on stderr, status 2 (as the sb3-kwta command's)
        print(stop.code, file=sys.stderr)
        raise SystemExit(2) from None


def _main(argv: Sequence[str] | None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = f"usage: python -m sb3_kwta.zoo {{{','.join(COMMANDS)}}} [rl_zoo3 arguments]\n{__doc__}"
    if argv[:1] in (["-h"], ["--help"]):
        print(usage)
        raise SystemExit(0)
    if not argv or argv[0] not in COMMANDS:
        given = f"unknown command {argv[0]!r}" if argv else "a command is needed"
        raise SystemExit(
            f"sb3_kwta.zoo: error: {given}; allowed: {', '.join(COMMANDS)} (python -m sb3_kwta.zoo --help)"
        )
    command, args = argv[0], argv[1:]
    script = _script(command)  # a missing extra is reported before anything else
    if command == "record_training" and shutil.which("ffmpeg") is None:
        raise SystemExit(
            "rl_zoo3's record_training joins the videos with the ffmpeg program, which is not on PATH: "
            "install ffmpeg (e.g. apt-get install ffmpeg), or record single videos with record_video"
        )
    namespace, setup = zoo_arguments(command, args)
    setup()

    def parsed(self: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> argparse.Namespace:
        return namespace

    saved_argv = sys.argv
    sys.argv = [f"-m sb3_kwta.zoo {command}", *args]  # what rl_zoo3 writes to command.txt
    try:
        with (
            _parse_args_replaced(parsed),
            figures_saved_when_headless(
                command, getattr(namespace, "exp_folder", None) or getattr(namespace, "log_folder", None) or "."
            ),
        ):
            if command == "record_training":
                with record_video_through_sb3_kwta():
                    script()
            else:
                script()
    except (UserError, OSError) as error:  # the package's checks, path problems: one line
        if debug_requested():
            raise
        raise SystemExit(f"sb3_kwta.zoo: error: {one_line(error)}") from None
    except AssertionError as error:
        # rl_zoo3 checks a user's paths with assert ("The trained_agent must be a valid path ...",
        # "The ... folder was not found"): its message, in one line
        frames = traceback.extract_tb(error.__traceback__)
        if not str(error) or "rl_zoo3" not in frames[-1].filename or debug_requested():
            raise
        raise SystemExit(f"sb3_kwta.zoo: error: {one_line(error)}") from None
    except (ValueError, TypeError) as error:
        frames = traceback.extract_tb(error.__traceback__)
        value_error = isinstance(error, ValueError)
        if (
            value_error
            and command == "plot_from_file"
            and "empty sequence" in str(error)
            and frames[-1].name == "plot_from_file"
        ):
            # rl_zoo3's all_plots stores a single run's last evaluations as one number, which it then skips
            raise SystemExit(
                "sb3_kwta.zoo: error: plot_from_file needs at least 2 runs (seeds) of each algorithm and env "
                "in its file; this one holds a single run per entry (train another seed, then all_plots again)"
            ) from None
        in_setup = any(f.name == "setup_experiment" and "rl_zoo3" in f.filename for f in frames)
        debug = debug_requested()
        if (in_setup or (value_error and "rl_zoo3" in frames[-1].filename)) and not debug:
            # rl_zoo3's own checks of a user's settings ("Hyperparameters not found for <algo>-<env> in <file>"),
            # and what SB3 or torch refuse as rl_zoo3 builds the model from them ("Invalid learning rate: -1.0")
            raise SystemExit(f"sb3_kwta.zoo: error: {one_line(error)}") from None
        # optuna's study.best_trial, read by rl_zoo3's report after tuning, fails without a completed trial
        if not value_error or not any(f.name == "best_trial" and "optuna" in f.filename for f in frames):
            raise
        raise SystemExit(
            "no trial of the study completed: each was pruned or failed (a diverging SARSA trial is pruned, "
            "with its error printed above); try smaller learning rates or a longer budget (-n)"
        ) from error
    finally:
        sys.argv = saved_argv


if __name__ == "__main__":
    main()
