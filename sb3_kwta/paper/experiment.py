"""One training run: its env, model and callbacks built from a run's config, trained, its folder written.

:func:`sb3_kwta.paper.run_config.resolve_config` makes the config from the zoo-format files
(:class:`~sb3_kwta.paper.run_config.RunConfig`, typed); :func:`train_run` builds the env, model
and callbacks from it, trains, and writes the run folder:

    config.yml       the resolved config (enough to rebuild the run)
    model.zip        the trained model
    monitor/         SB3 Monitor CSVs (return, length, success per episode; envs other than the paper's tasks)
    episodes.csv     per training episode: steps, return, mean |delta|, success, epsilon
    test.csv         the frozen-weights test phases (FrozenTestCallback), if any
    summary.json     wall time, environment steps, episodes, why training stopped
    tensorboard/     TensorBoard logs, if asked for (``train_run(..., tensorboard=True)``, ``sb3-kwta train --tensorboard``)
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import shutil
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import sb3_kwta  # noqa: F401  (registers the environments and DQN's "KWTAPolicy")
from sb3_kwta.callbacks import (
    EpisodeStatsCallback,
    FrozenTestCallback,
    StopOnConvergence,
)
from sb3_kwta.envs.vec_env import VEC_ENVS, make_vec_env
from sb3_kwta.errors import ConfigError, ModelFileError, one_line
from sb3_kwta.model_file import POLICY_ENTRY, check_model_file
from sb3_kwta.paper.run_config import (
    ALGOS,
    ZOO_KEYS,
    RunConfig,
    callback_list,
    callback_name,
    eval_kwargs,
    max_episodes_of,
    read_yaml,
)
from sb3_kwta.provenance import code_provenance
from sb3_kwta.strict_json import write_json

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
    for item in callback_list(entry):
        name = callback_name(item)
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
