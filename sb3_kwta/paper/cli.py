"""Command-line interface: ``python -m sb3_kwta <command>`` or ``sb3-kwta <command>``.

Commands, in the spirit of RL Baselines3 Zoo:

- ``train``: one run from ``hyperparams/<algo>.yml`` (network, seed, zoo-style
  ``--hyperparams key:value`` overrides, ``--n-episodes``/``--n-timesteps``), writing
  the model, config, monitor CSVs, training curves (and TensorBoard logs with --tensorboard);
- ``evaluate``: the paper's frozen-weights evaluation of a saved run;
- ``plot``: the paper's figures from saved runs;
- ``reproduce``: the whole study (``--quick``: the puddle-world comparison in minutes);
- ``demo``: each task with a hand-written policy, as a picture.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


def _count(minimum: int, meaning: str = "") -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum`` (``meaning`` says what the values below 1 mean)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}{meaning}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}{meaning}, got {value}")
        return value

    parse.__name__ = "count"  # argparse names the type in its messages
    return parse


positive = _count(1)


def _demo(args: argparse.Namespace) -> None:
    from sb3_kwta.paper.demo import main as demo

    demo(out_dir=args.out)  # prints each saved picture


def _train(args: argparse.Namespace) -> None:
    from sb3_kwta.errors import ConfigError
    from sb3_kwta.model_file import check_model_file
    from sb3_kwta.paper.experiment import run_folder_state, train_run
    from sb3_kwta.paper.run_config import parse_overrides, resolve_config
    from sb3_kwta.strict_json import dumps

    config = resolve_config(
        args.algo,
        args.env,
        args.net,
        seed=args.seed,
        hyperparams=parse_overrides(args.hyperparams),
        n_episodes=args.n_episodes,
        n_timesteps=args.n_timesteps,
        eval_every=args.eval_every,
        n_test_episodes=args.n_test_episodes,
        hyperparams_dir=args.hyperparams_dir,
        preset=args.preset,
        differences=args.differences,
    )
    out = (
        Path(args.out)
        if args.out
        else Path(args.log_folder) / args.algo / f"{config['task']}_{config['net']}_seed{args.seed}"
    )
    state, steps = run_folder_state(out)
    if args.resume and state == "finished":
        print(f"{out} is a finished run ({steps} env steps): nothing to resume, nothing changed")
        return
    if state == "unfinished":  # e.g. killed before its first checkpoint: nothing to resume, not ours to delete
        raise ConfigError(
            f"{out} holds a run with no checkpoint to resume from and no finished model (killed before its "
            "first checkpoint, or its model.zip removed); delete the folder to start the run again there, "
            "or choose another --out"
        )
    if args.resume and state != "checkpoint":
        why = "no such folder" if not out.exists() else "not a run folder"
        raise ConfigError(
            f"--resume: {out} has no checkpoint.zip to resume from ({why}); run without --resume to start a new run"
        )
    if not args.resume and state != "new":
        raise ConfigError(
            f"{out} already holds a run ({state}); pass --resume to continue it from its checkpoint, "
            "or choose another --out"
        )
    if args.resume:
        check_model_file(out / "checkpoint.zip")  # a truncated or foreign checkpoint: one line, nothing trained
        print(f"resuming {out} from step {steps} (checkpoint.zip)")
    print(f"training {args.algo} ({config['net']}) on {config['env_id']}, seed {args.seed} -> {out}")
    summary = train_run(
        config,
        out,
        progress_bar=not args.no_progress,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        tensorboard=args.tensorboard,
    )
    print(dumps(summary))
    if summary["status"] == "ok" and not args.no_eval:
        _print_evaluation(out, config)


def _print_evaluation(run_dir: Path, config: dict, scoring: str = "paper", trust_pickle: bool = False) -> None:
    from sb3_kwta.paper.scoring import evaluate_run
    from sb3_kwta.strict_json import dumps

    result = evaluate_run(run_dir, config, scoring=scoring, trust_pickle=trust_pickle)
    text = dumps(result)
    (run_dir / "evaluation.json").write_text(text + "\n")
    print("evaluation (frozen weights, no exploration):")
    print(text)


def _evaluate(args: argparse.Namespace) -> None:
    from sb3_kwta.errors import ConfigError
    from sb3_kwta.paper.experiment import load_config

    run = Path(args.run)
    if not (run / "model.zip").exists() or not (run / "config.yml").exists():
        raise ConfigError(f"{run} is not a run folder (needs model.zip and config.yml from `train`)")
    config = load_config(run)
    if args.n_test_episodes is not None:
        config["n_test_episodes"] = args.n_test_episodes
    _print_evaluation(run, config, scoring=args.scoring, trust_pickle=args.trust_pickle)


def _ablation(args: argparse.Namespace) -> None:
    from sb3_kwta.paper import ablation, ablation_report

    out = Path(args.out)
    if args.plan:
        counts = ablation.stage_counts(out, args.seeds)
        print(f"runs per stage (seeds={args.seeds}): {counts}; total {sum(counts.values())}")
        return
    if not args.report_only:
        for stage in sorted(set(args.stages)):
            ablation.run_stage(
                stage,
                out,
                workers=args.workers,
                seeds=args.seeds,
                n_episodes=args.n_episodes if stage == 1 else args.paper_episodes,
                best_single=args.best_single,
                progress=not args.no_progress,
                settings=args.settings,
                stage1_episodes=args.n_episodes,
            )
    command = "python -m sb3_kwta " + " ".join(shlex.quote(a) for a in (args.argv or []) if a != "--report-only")
    report = ablation_report.summarize(out, command=command)
    print(f"report: {report}")


def _plot(args: argparse.Namespace) -> None:
    from sb3_kwta.errors import ConfigError
    from sb3_kwta.paper import figures
    from sb3_kwta.paper.experiment import load_config

    runs = {}
    for item in args.runs:
        run = Path(item)
        if not (run / "config.yml").exists():
            raise ConfigError(f"{run} is not a run folder (no config.yml)")
        runs[load_config(run)["net"]] = run
    tasks = {load_config(r)["task"] for r in runs.values()}
    if len(tasks) != 1:
        raise ConfigError(f"the runs must be of one task, got {sorted(tasks)}")
    task = tasks.pop()
    out = Path(args.out)
    if task == "puddle_world":
        paths = [
            figures.puddle_world_figure(runs, out / "puddle_world_3x3.png", trust_pickle=args.trust_pickle),
            figures.representation_figure(
                runs, out / "puddle_world_representation.png", trust_pickle=args.trust_pickle
            )[0],
        ]
    elif task == "mountain_car":
        paths = [figures.mountain_car_figure(runs, out / "mountain_car_3x3.png", trust_pickle=args.trust_pickle)]
    else:  # acrobot, and any Gymnasium task: training (and test) curves per network, named after the task
        name = "acrobot_2x3.png" if task == "acrobot" else f"{task.replace('/', '_')}_curves.png"
        paths = [figures.acrobot_figure(runs, out / name)]
    for path in paths:
        print(f"saved {path}")


def _reproduce(args: argparse.Namespace) -> None:
    from sb3_kwta.paper.budgets import BUDGETS
    from sb3_kwta.paper.runner import run_study
    from sb3_kwta.paper.study import summarize

    budget = BUDGETS["quick" if args.quick else args.budget]
    out = Path(args.out or ("results/quick" if budget.name == "quick" else f"results/{budget.name}"))
    print(f"study '{budget.name}': {budget.description}\noutput: {out}")
    if not args.report_only:
        from sb3_kwta.paper.distributed import make_executor

        executor = make_executor(args.backend, args.ray_address, workers=args.workers)
        run_study(
            budget,
            out,
            workers=args.workers,
            seeds=args.seeds,
            tasks=args.tasks,
            agents=args.agents,
            progress=not args.no_progress,
            executor=executor,
            engine=args.engine,
        )
    if budget.report == "control":  # the control study: its tables and figures read its own test logs
        from sb3_kwta.paper.control import report as control_report

        print(control_report(out))
        return
    report = summarize(out)  # the report shows the study's own command (study.json)
    print(f"report: {report}")
    print(report.read_text().split("\n## ", 1)[-1][:3000])


def build_parser() -> argparse.ArgumentParser:
    """The ``sb3-kwta`` command line: one subcommand per job."""
    from sb3_kwta.errors import OneLineArgumentParser

    parser = OneLineArgumentParser(
        prog="sb3-kwta", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of an error instead of its one-line message (or set SB3_KWTA_DEBUG=1)",
    )
    commands = parser.add_subparsers(dest="command", required=True)

    _add_demo_command(commands)
    _add_train_command(commands)
    _add_evaluate_command(commands)
    _add_ablation_command(commands)
    _add_plot_command(commands)
    _add_reproduce_command(commands)
    return parser


def _add_demo_command(commands: Any) -> None:
    """``sb3-kwta demo``."""
    demo = commands.add_parser("demo", help="run each task with a hand-written policy and save a picture of it")
    demo.add_argument("--out", default="runs/demo", help="folder for the pictures (default: runs/demo)")
    demo.set_defaults(func=_demo)


def _add_train_command(commands: Any) -> None:
    """``sb3-kwta train``: one run from the hyperparameter files."""
    from sb3_kwta.paper.differences import DIFFERENCES, PRESETS
    from sb3_kwta.paper.run_config import ALGO_NETS, ALGOS, ENV_TASK, TASKS, yaml_env_ids

    envs = [*TASKS, *ENV_TASK]
    train = commands.add_parser("train", help="train one agent with the settings of hyperparams/<algo>.yml")
    train.add_argument("--algo", choices=list(ALGOS), default="sarsa", help="algorithm (default: sarsa)")
    train.add_argument(
        "--env",
        default="puddle_world",
        metavar="ENV",
        help=f"task or environment id: {', '.join(envs)}, or any env id with an entry in the hyperparameter "
        f"files ({', '.join(e for e in yaml_env_ids() if e not in envs)}) (default: puddle_world)",
    )
    all_nets = sorted({n for nets in ALGO_NETS.values() for n in nets})
    train.add_argument(
        "--net",
        choices=all_nets,
        default=None,
        help="network: linear, regular, kwta (SARSA and DQN) or mlp (DQN only); default: kwta for sarsa, mlp for dqn",
    )
    train.add_argument("--seed", type=_count(0), default=0)
    train.add_argument(
        "--hyperparams",
        "-params",
        nargs="+",
        metavar="KEY:VALUE",
        default=None,
        help='overrides as in the zoo, e.g. learning_rate:0.01 policy_kwargs:"dict(n_hidden=100)" '
        "(policy_kwargs and env_kwargs are merged into the entry's)",
    )
    train.add_argument(
        "--preset",
        choices=list(PRESETS),
        default=None,
        help="the authors' 2015 Matlab code's choices at once (SARSA, puddle world; see README)",
    )
    train.add_argument(
        "--differences",
        nargs="+",
        choices=list(DIFFERENCES),
        default=None,
        metavar="NAME",
        help=f"switch on single differences of the authors' code: {', '.join(DIFFERENCES)}",
    )
    train.add_argument("--n-episodes", type=positive, default=None, help="cap on training episodes")
    train.add_argument(
        "--n-timesteps", "-n", type=positive, default=None, help="environment steps (overrides the file)"
    )
    train.add_argument(
        "--eval-every",
        type=_count(-1, " (0: no tests, -1: the task's default)"),
        default=-1,
        help="frozen test every this many episodes (default: 1000 for mountain car and acrobot, "
        "none for puddle world; 0: none)",
    )
    train.add_argument("--n-test-episodes", type=positive, default=None, help="episodes per test phase")
    train.add_argument("--out", default=None, help="run folder (default: <log-folder>/<algo>/<task>_<net>_seed<seed>)")
    train.add_argument("--log-folder", "-f", default="runs", help="parent of the default run folder (default: runs)")
    train.add_argument(
        "--hyperparams-dir",
        default=None,
        help="folder of sarsa.yml and dqn.yml (default: the ones installed with the package)",
    )
    train.add_argument("--no-eval", action="store_true", help="skip the evaluation after training")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument(
        "--tensorboard",
        action="store_true",
        help="also write TensorBoard logs to <out>/tensorboard (needs the tensorboard extra)",
    )
    train.add_argument(
        "--checkpoint-every",
        type=_count(0, " (0: never)"),
        default=10_000,
        metavar="STEPS",
        help="write <out>/checkpoint.zip every this many vectorised steps (DQN: at the next rollout start; 0: never; default 10000)",
    )
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run from <out>/checkpoint.zip, exactly as it would have run",
    )
    train.set_defaults(func=_train)


def _add_evaluate_command(commands: Any) -> None:
    """``sb3-kwta evaluate``: the paper's evaluation of a saved run."""
    from sb3_kwta.paper.scoring import SCORINGS

    evaluate = commands.add_parser("evaluate", help="the paper's frozen-weights evaluation of a saved run")
    evaluate.add_argument("run", help="a run folder written by `train`")
    evaluate.add_argument(
        "--n-test-episodes",
        type=positive,
        default=None,
        help="test episodes (mountain car, acrobot; default: the run's)",
    )
    evaluate.add_argument(
        "--scoring",
        choices=list(SCORINGS),
        default="paper",
        help="puddle world: the paper's text (default), the authors' Matlab code "
        "(discounted returns, tabular-SARSA reference, 441 cells, 83 moves, their goal test), "
        "or both",
    )
    evaluate.add_argument(
        "--trust-pickle",
        action="store_true",
        help="load the model with SB3's loader, which unpickles (only for files you trust; "
        "by default only its tensors and plain entries are read)",
    )
    evaluate.set_defaults(func=_evaluate)


def _add_ablation_command(commands: Any) -> None:
    """``sb3-kwta ablation``: the authors' code's choices one by one."""
    from sb3_kwta.paper.ablation import SETTINGS
    from sb3_kwta.paper.differences import DIFFERENCES

    abl = commands.add_parser(
        "ablation",
        help="issue 11: the authors' code's choices, one by one, on puddle world (resumable; results/ablation)",
    )
    abl.add_argument(
        "--stages",
        nargs="+",
        type=int,
        choices=[1, 2, 3],
        default=[1, 2, 3],
        help="1: all settings at --n-episodes; 2: default, preset and best single change at "
        "--paper-episodes; 3: 10 more kWTA seeds of the preset there (default: 1 2 3)",
    )
    abl.add_argument("--seeds", type=positive, default=20, help="seeds per network and setting (default 20)")
    abl.add_argument("--n-episodes", type=positive, default=6000, help="stage 1's training episodes (default 6000)")
    abl.add_argument(
        "--paper-episodes",
        type=positive,
        default=44_100,
        help="stages 2 and 3's training episodes (default: the paper's 44,100)",
    )
    abl.add_argument(
        "--best-single",
        choices=list(DIFFERENCES),
        default=None,
        help="stage 2's single change (default: the one of stage 1 with the lowest kWTA - Regular MSE)",
    )
    abl.add_argument(
        "--settings",
        nargs="+",
        choices=list(SETTINGS),
        default=None,
        metavar="SETTING",
        help=f"stage 1 only these settings (default: all): {', '.join(SETTINGS)}",
    )
    abl.add_argument("--workers", type=positive, default=1, help="processes (default 1)")
    abl.add_argument("--out", default="results/ablation", help="study folder (default results/ablation)")
    abl.add_argument("--report-only", action="store_true", help="only rebuild the tables, figures and REPORT.md")
    abl.add_argument("--plan", action="store_true", help="only print the number of runs per stage")
    abl.add_argument("--no-progress", action="store_true", help="no progress bar")
    abl.set_defaults(func=_ablation)


def _add_plot_command(commands: Any) -> None:
    """``sb3-kwta plot``: the paper's figures from saved runs."""
    plot = commands.add_parser("plot", help="the paper's figures from saved runs of one task (one run per network)")
    plot.add_argument("runs", nargs="+", help="run folders written by `train`")
    plot.add_argument("--out", default="figures", help="folder for the PNGs (default: figures)")
    plot.add_argument("--trust-pickle", action="store_true", help="load the models with SB3's loader (see evaluate)")
    plot.set_defaults(func=_plot)


def _add_reproduce_command(commands: Any) -> None:
    """``sb3-kwta reproduce``: a study of a budget, with its report."""
    from sb3_kwta.paper.budgets import AGENTS, BUDGETS
    from sb3_kwta.paper.run_config import TASKS

    reproduce = commands.add_parser(
        "reproduce", help="the study: tasks x agents x seeds on all cores, with REPORT.md (control: progress tables)"
    )
    reproduce.add_argument("--quick", action="store_true", help="the quick puddle-world comparison (= --budget quick)")
    reproduce.add_argument(
        "--budget",
        choices=list(BUDGETS),
        default="full",
        help="; ".join(f"{b.name}: {b.description}" for b in BUDGETS.values()).replace("%", "%%"),
    )
    reproduce.add_argument("--out", default=None, help="output folder (default: results/<budget>)")
    reproduce.add_argument("--workers", type=positive, default=None, help="processes (default: all cores)")
    reproduce.add_argument("--seeds", type=positive, default=None, help="seeds per agent (default: the budget's)")
    reproduce.add_argument("--tasks", nargs="+", choices=list(TASKS), default=None, help="only these tasks")
    reproduce.add_argument("--agents", nargs="+", choices=list(AGENTS), default=None, help="only these agents")
    reproduce.add_argument(
        "--report-only",
        action="store_true",
        help="only rebuild the tables, figures and report (control: progress.csv, metrics_*.csv, figures)",
    )
    reproduce.add_argument(
        "--engine",
        choices=["auto", "python", "compiled"],
        default=None,
        help="SARSA's engine for every run (default: the hyperparameter files', i.e. auto)",
    )
    reproduce.add_argument("--no-progress", action="store_true", help="no progress bar")
    reproduce.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local: a process pool (default); ray: each run a Ray task (pip install sb3-kwta[ray])",
    )
    reproduce.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="run on this Ray cluster (implies --backend ray; default: a Ray started on this machine)",
    )
    reproduce.set_defaults(func=_reproduce)


#: What the command line needs beyond the plugin (the ``paper`` extra).
PAPER_EXTRA = ("pandas", "scipy", "matplotlib", "yaml")


def missing_paper_extra() -> str | None:
    """The first module of the ``paper`` extra that is not installed, or None."""
    import importlib.util

    return next((name for name in PAPER_EXTRA if importlib.util.find_spec(name) is None), None)


def main(argv: Sequence[str] | None = None) -> None:
    missing = missing_paper_extra()
    if missing is not None:
        raise SystemExit(
            f"sb3-kwta: error: the command line needs the paper extra ({missing} is not installed): "
            "pip install 'sb3-kwta[paper]'"
        )
    from sb3_kwta.errors import UserError, debug_requested, one_line

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    debug = args.debug or debug_requested()
    try:
        args.func(args)
    except (
        UserError,
        FileNotFoundError,
        FileExistsError,
        NotADirectoryError,
        IsADirectoryError,
        PermissionError,
    ) as exc:  # a user mistake: one line, not a stack trace
        if debug:
            raise
        parser.exit(2, f"{parser.prog}: error: {one_line(exc)}\n")
