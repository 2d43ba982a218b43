"""The whole study: tasks x agents x seeds, spread over the machine's cores.

Agents: SARSA with the paper's Linear, Regular and kWTA networks, and SB3's DQN with
the zoo's MlpPolicy and with the paper's kWTA network (``KWTAPolicy``). Every run is
one :func:`sb3_kwta.paper.experiment.train_run` in a worker process followed by the paper's
evaluation; its folder ``<out>/runs/<task>/<agent>/seed<k>/`` gets ``result.json``
(written last, atomically) when it finishes, so a crash loses at most the runs in
flight and a rerun skips every run that has one. A run whose network diverges is a
result (``status: diverged``, success 0), not a crash.

:func:`summarize` then writes per task ``summary_<task>.csv`` (mean and s.e.m. over
seeds), ``ttests_<task>.csv`` (Welch's and Student's t between networks), the
figures, and ``REPORT.md`` beside the paper's published numbers.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import re
import signal
import traceback
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_kwta.strict_json import plain, write_json

#: agent name -> (algo, net)
AGENTS: dict[str, tuple[str, str]] = {
    "sarsa-linear": ("sarsa", "linear"),
    "sarsa-regular": ("sarsa", "regular"),
    "sarsa-kwta": ("sarsa", "kwta"),
    "dqn-mlp": ("dqn", "mlp"),
    "dqn-kwta": ("dqn", "kwta"),
    # the authors' code's settings (sb3_kwta.paper.control.AUTHORS_VARIANT) and DQN at 5e5 steps
    "sarsa-regular-authors": ("sarsa", "regular"),
    "sarsa-kwta-authors": ("sarsa", "kwta"),
    "dqn-mlp-5e5": ("dqn", "mlp"),
    "dqn-kwta-5e5": ("dqn", "kwta"),
}
SARSA_AGENTS = ("sarsa-linear", "sarsa-regular", "sarsa-kwta")

#: The paper's puddle-world numbers (NOTES.md; 20 runs per network).
PAPER_PUDDLE = {
    "success_rate": {"sarsa-linear": 0.933, "sarsa-regular": 0.990, "sarsa-kwta": 0.999},
    "ttests": {
        ("mse", "sarsa-regular", "sarsa-linear"): 4.692,
        ("mse", "sarsa-kwta", "sarsa-regular"): 6.663,
        ("success_rate", "sarsa-linear", "sarsa-regular"): 2.306,
        ("success_rate", "sarsa-regular", "sarsa-kwta"): 2.205,
    },
}

#: Pairs compared by t-tests (the paper's: Regular vs Linear, kWTA vs Regular).
PAIRS = [
    ("sarsa-regular", "sarsa-linear"),
    ("sarsa-kwta", "sarsa-regular"),
    ("sarsa-kwta", "sarsa-linear"),
    ("dqn-kwta", "dqn-mlp"),
]

METRICS = {
    "puddle_world": ["success_rate", "mse", "rmse", "mse_discounted", "episodes", "env_steps"],
    "mountain_car": [
        "test_steps",
        "test_success_rate",
        "test_td_error",
        "value_rmse",
        "value_corr",
        "episodes",
        "env_steps",
    ],
    "acrobot": ["test_steps", "test_success_rate", "test_td_error", "episodes", "env_steps"],
}
#: Columns of a run's ``result.json`` that differ between two runs of the same code and seed (its
#: timing) or say which code made it, not what it computed: ``results.csv`` and the report leave
#: them out (so a rerun regenerates them byte for byte), ``timing.csv`` keeps them.
RUN_INFO = ("wall_time_s", "code")
#: The main job runs with the compiled kernels' strict arithmetic (``KWTAPolicy(strict_arithmetic=True)``):
#: the same floats on any x86-64 CPU, so its committed results can be checked anywhere (tests/test_drift.py).
STRICT = {"policy_kwargs": "dict(strict_arithmetic=True)"}
TEST_METRICS = {
    "puddle_world": ["mse", "success_rate"],
    "mountain_car": ["test_steps", "value_rmse"],
    "acrobot": ["test_steps"],
}


@dataclass
class TaskBudget:
    """How much of one task to run: ``n_episodes`` (SARSA's; None means the paper's cap and
    stopping rule); ``dqn_timesteps`` None means the zoo's n_timesteps (DQN's budget is always
    in steps)."""

    agents: tuple[str, ...]
    seeds: int
    n_episodes: int | None = None
    dqn_timesteps: int | None = None
    eval_every: int | None = -1
    n_test_episodes: int | None = None
    hyperparams: dict[str, Any] = field(default_factory=dict)
    #: per agent: hyperparameter overrides, seeds, DQN timesteps (the control study's variants)
    agent_hyperparams: dict[str, dict[str, Any]] = field(default_factory=dict)
    agent_seeds: dict[str, int] = field(default_factory=dict)
    agent_timesteps: dict[str, int] = field(default_factory=dict)
    #: SARSA: a resumable checkpoint every this many steps (run_study resumes from it)
    checkpoint_every: int | None = None
    #: DQN's (with its replay buffer; at the next rollout start after this many steps)
    dqn_checkpoint_every: int | None = None
    #: a "test" entry of the run's config (fixed-start greedy tests, see train_run)
    test: dict[str, Any] | None = None


@dataclass
class Budget:
    name: str
    description: str
    tasks: dict[str, TaskBudget]
    #: staged order ``[(task, agents, episodes), ...]``: every unfinished run of ``agents`` on
    #: ``task`` is trained to ``episodes`` (None: to its end); workers take the stages in this
    #: order, a run's next stage once its previous one is done (see ``run_rounds``)
    rounds: list[tuple[str, tuple[str, ...], int | None]] | None = None


BUDGETS: dict[str, Budget] = {
    "tiny": Budget(
        "tiny",
        "smoke test: seconds",
        {"puddle_world": TaskBudget(("sarsa-linear", "sarsa-kwta"), seeds=2, n_episodes=5)},
    ),
    "main": Budget(
        "main",
        "the paper's puddle-world protocol: SARSA Linear/Regular/kWTA with the paper's settings, 20 seeds x "
        "6000 episodes (the paper: 20 runs of up to 44,100 episodes with its stopping rule), strict arithmetic: "
        "a few minutes on 2 cores",
        {"puddle_world": TaskBudget(SARSA_AGENTS, seeds=20, n_episodes=6000, hyperparams=STRICT)},
    ),
    "quick": Budget(
        "quick",
        "puddle world, SARSA Linear/Regular/kWTA, 3 seeds x 2000 episodes (paper: 20 x up to 44,100): "
        "about a minute on 2 cores",
        {"puddle_world": TaskBudget(SARSA_AGENTS, seeds=3, n_episodes=2000, hyperparams=STRICT)},
    ),
    "medium": Budget(
        "medium",
        "puddle world, all five agents, 5 seeds x 6000 episodes (DQN 1e5 steps); mountain car and acrobot, "
        "SARSA networks, 2 seeds x 300 episodes with a test every 100: about 1.5-2 hours on 2 cores",
        {
            "puddle_world": TaskBudget(tuple(AGENTS), seeds=5, n_episodes=6000, dqn_timesteps=100_000),
            "mountain_car": TaskBudget(SARSA_AGENTS, seeds=2, n_episodes=300, eval_every=100, n_test_episodes=5),
            "acrobot": TaskBudget(SARSA_AGENTS, seeds=2, n_episodes=300, eval_every=100),
        },
    ),
    "full": Budget(
        "full",
        "the paper's study: 3 tasks x 5 agents x 20 seeds, the paper's caps (44,100 / 200,000 / 200,000 "
        "episodes) and stopping rules, DQN at the zoo's n_timesteps. At the measured SARSA-kWTA speeds "
        "(benchmarks/README.md: ~14,000 / 3,500 / 1,500 steps/s per core) a puddle-world run takes at most "
        "~5 min, a mountain-car or acrobot run that reaches the 200,000-episode cap hours to days: "
        "days to weeks on 2 cores",
        {
            "puddle_world": TaskBudget(tuple(AGENTS), seeds=20),
            "mountain_car": TaskBudget(tuple(AGENTS), seeds=20),
            "acrobot": TaskBudget(tuple(AGENTS), seeds=20),
        },
    ),
}


@dataclass(frozen=True)
class RunSpec:
    task: str
    agent: str
    seed: int
    n_episodes: int | None
    n_timesteps: int | None
    eval_every: int | None
    n_test_episodes: int | None
    hyperparams: tuple[tuple[str, Any], ...] = ()
    checkpoint_every: int | None = None
    test: str | None = None  #: JSON of the config's "test" entry

    @property
    def algo(self) -> str:
        return AGENTS[self.agent][0]

    @property
    def net(self) -> str:
        return AGENTS[self.agent][1]

    def folder(self, out: Path) -> Path:
        return Path(out) / "runs" / self.task / self.agent / f"seed{self.seed}"


def plan(
    budget: Budget,
    seeds: int | None = None,
    tasks: list[str] | None = None,
    agents: list[str] | None = None,
    engine: str | None = None,
) -> list[RunSpec]:
    """Every run of a budget (optionally fewer seeds, a subset of tasks or agents; ``engine``
    sets SARSA's ``engine`` argument, see :class:`sb3_kwta.SARSA`)."""
    specs = []
    for task, tb in budget.tasks.items():
        if tasks and task not in tasks:
            continue
        for agent in tb.agents:
            if agents and agent not in agents:
                continue
            is_dqn = AGENTS[agent][0] == "dqn"
            hyperparams = {**tb.hyperparams, **tb.agent_hyperparams.get(agent, {})}
            if engine is not None and not is_dqn:
                hyperparams["engine"] = engine
            dqn_timesteps = tb.agent_timesteps.get(agent, tb.dqn_timesteps)
            n_seeds = min(seeds, tb.agent_seeds.get(agent, seeds)) if seeds else tb.agent_seeds.get(agent, tb.seeds)
            for seed in range(n_seeds):
                specs.append(
                    RunSpec(
                        task=task,
                        agent=agent,
                        seed=seed,
                        # DQN's budget is in steps: the given ones, else the zoo's n_timesteps of
                        # hyperparams/dqn.yml (an episode cap would turn into n_episodes x T steps)
                        n_episodes=None if is_dqn else tb.n_episodes,
                        n_timesteps=dqn_timesteps if is_dqn else None,
                        eval_every=tb.eval_every,
                        n_test_episodes=tb.n_test_episodes,
                        hyperparams=tuple(sorted(hyperparams.items())),
                        checkpoint_every=tb.dqn_checkpoint_every if is_dqn else tb.checkpoint_every,
                        test=None if tb.test is None else json.dumps(tb.test),
                    )
                )
    return specs


#: Puddle-world scorings of :func:`evaluate_run`: the paper's text, the authors' code, both.
SCORINGS = ("paper", "authors", "both")


def evaluate_run(
    run_dir: Path, config: dict[str, Any], scoring: str = "paper", trust_pickle: bool = False
) -> dict[str, Any]:
    """The paper's evaluation of a finished run folder (writes ``evaluation_episodes.csv``).

    :param scoring: puddle world only: ``"paper"`` (default; the paper's text,
        :func:`~sb3_kwta.paper.evaluation.evaluate_puddle_world`), ``"authors"`` (the authors'
        code, :func:`~sb3_kwta.paper.evaluation.authors_scoring`, with a tabular-SARSA
        reference trained here, seed 0; writes ``authors_cells.csv``) or ``"both"``
    :param trust_pickle: load the model with SB3's loader (see :func:`sb3_kwta.paper.experiment.load_model`)
    """
    import gymnasium as gym

    from sb3_kwta.paper.evaluation import (
        authors_scoring,
        compare_mountain_car_values,
        evaluate_frozen,
        evaluate_puddle_world,
    )
    from sb3_kwta.paper.experiment import env_wrapper_of, load_model
    from sb3_kwta.paper.mountain_car_optimum import optimum_for

    if scoring not in SCORINGS:
        raise ValueError(f"scoring must be one of {SCORINGS}, got {scoring!r}")
    model = load_model(run_dir, trust_pickle=trust_pickle)
    env_kwargs = dict(config["hyperparams"].get("env_kwargs") or {})
    task = config["task"]
    if task == "puddle_world":
        result = evaluate_puddle_world(model, env_kwargs) if scoring != "authors" else {"episodes": None}
        if scoring != "paper":
            authors = authors_scoring(model, env_kwargs)
            authors.pop("authors_cells").to_csv(run_dir / "authors_cells.csv", index=False)
            result.update(authors)
        if result["episodes"] is None:
            result.pop("episodes")
            return result
    elif scoring != "paper":
        raise ValueError(f"scoring {scoring!r} is defined for puddle_world only, not {task}")
    else:
        wrap = env_wrapper_of(config["hyperparams"]) or (lambda env: env)  # Gymnasium's tasks: GoalInfo
        result = evaluate_frozen(
            model,
            lambda: wrap(gym.make(config["env_id"], **env_kwargs)),
            n_episodes=int(config["n_test_episodes"]),
            seed=config["seed"] + 20_000,
        )
        if task == "mountain_car":
            values = compare_mountain_car_values(model, optimum_for(env_kwargs, float(model.gamma)))
            result.update({k: values[k] for k in ("value_rmse", "value_mae", "value_corr")})
    result.pop("episodes").to_csv(run_dir / "evaluation_episodes.csv", index=False)
    return result


def run_one(spec: RunSpec, out: str | Path, stop_at_episodes: int | None = None) -> dict[str, Any]:
    """Train, evaluate and write ``result.json`` for one run (in a worker process).

    A spec with ``checkpoint_every`` resumes from its folder's checkpoint; with
    ``stop_at_episodes`` it pauses there (status ``partial``, no ``result.json``). A run
    that finished after the queue was made (e.g. by another process on the same folder, with
    ``--agents``) is not trained again: its ``result.json`` is returned; one whose training ended
    but whose ``result.json`` is missing is evaluated again, not retrained.
    """
    import torch

    from sb3_kwta.paper.experiment import resolve_config, run_folder_state, train_run

    folder = spec.folder(Path(out))
    if (folder / "result.json").exists():
        return json.loads((folder / "result.json").read_text())
    torch.set_num_threads(1)
    config = resolve_config(
        spec.algo,
        spec.task,
        spec.net,
        seed=spec.seed,
        hyperparams=dict(spec.hyperparams),
        n_episodes=spec.n_episodes,
        n_timesteps=spec.n_timesteps,
        eval_every=spec.eval_every,
        n_test_episodes=spec.n_test_episodes,
    )
    if spec.test is not None:
        config["test"] = json.loads(spec.test)
    if run_folder_state(folder)[0] == "finished":  # trained, but its result was lost: evaluate only
        summary = json.loads((folder / "summary.json").read_text())
    else:
        summary = train_run(
            config,
            folder,
            checkpoint_every=spec.checkpoint_every,
            resume=spec.checkpoint_every is not None,
            stop_at_episodes=stop_at_episodes,
        )
    if summary["status"] == "partial":
        return {**asdict(spec), **summary}
    result: dict[str, Any] = {**asdict(spec), "algo": spec.algo, "net": spec.net, **summary}
    result.pop("hyperparams")
    result.pop("test", None)
    if summary["status"] == "ok":
        result.update(evaluate_run(folder, config))
    else:  # diverged: nothing to evaluate; it reached no goal
        result.update({"success_rate": 0.0, "test_success_rate": 0.0})
    write_json(folder / "result.json", result)
    return plain(result)  # as result.json holds it (undefined numbers as None)


@contextmanager
def workers_end_with_the_study() -> Iterator[None]:
    """On SIGTERM (``kill``, a session's end) terminate the pool's worker processes, then exit.

    A spawned worker outlives a killed parent and goes on with the runs already handed to it,
    so a restarted study would train the same run folder twice at once. Checkpoints are written
    atomically, so a worker terminated mid-run resumes from its last one.
    """

    def stop(signum: int, frame: Any) -> None:
        for child in multiprocessing.active_children():
            child.terminate()
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def record_failure(folder: Path, exc: BaseException) -> None:
    """A run that crashed: its traceback in ``failed.txt`` (no ``result.json``, so a rerun retries it)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "failed.txt").write_text("".join(traceback.format_exception(exc)))
    print(f"run {folder} failed: {exc!r}")


def run_study(
    budget: Budget,
    out: str | Path,
    workers: int | None = None,
    seeds: int | None = None,
    tasks: list[str] | None = None,
    agents: list[str] | None = None,
    progress: bool = True,
    executor: Executor | None = None,
    engine: str | None = None,
) -> list[dict]:
    """Run every not yet finished run of ``budget`` on ``workers`` processes (default: all cores).

    ``executor`` replaces the local process pool (e.g. :class:`sb3_kwta.paper.distributed.RayExecutor`):
    it gets ``submit(run_one, spec, out[, stop_at_episodes])`` per run (per stage of a budget
    with rounds) and is shut down at the end.
    """
    if budget.rounds is not None:
        from sb3_kwta.paper.control import run_rounds

        with executor if executor is not None else contextlib.nullcontext():
            return run_rounds(
                budget,
                out,
                workers=workers,
                seeds=seeds,
                tasks=tasks,
                agents=agents,
                progress=progress,
                executor=executor,
                engine=engine,
            )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs = plan(budget, seeds, tasks, agents, engine)
    todo = [s for s in specs if not (s.folder(out) / "result.json").exists()]
    write_json(
        out / "study.json",
        {
            "budget": budget.name,
            "description": budget.description,
            "n_runs": len(specs),
            "seeds": seeds,
            "tasks": tasks,
            "agents": agents,
            "engine": engine,
        },
    )
    print(f"{len(specs)} runs, {len(specs) - len(todo)} already finished, {len(todo)} to run")
    results = []
    if not todo:
        return results
    workers = workers or os.cpu_count() or 1
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), unit="run", desc="study", dynamic_ncols=True)
    if executor is None:
        ctx = multiprocessing.get_context("spawn")
        executor = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx)
    with executor as pool, workers_end_with_the_study():
        futures = {pool.submit(run_one, spec, str(out)): spec for spec in todo}
        for future in as_completed(futures):
            spec = futures[future]
            try:
                results.append(future.result())
            except Exception as exc:  # a crash of one run: record it, keep going, retry on rerun
                record_failure(spec.folder(out), exc)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{spec.task}/{spec.agent}/seed{spec.seed}")
    if bar is not None:
        bar.close()
    return results


# ----------------------------------------------------------------------- summaries
def collect(out: str | Path) -> pd.DataFrame:
    """All finished runs' ``result.json`` as one DataFrame."""
    rows = []
    for path in sorted(Path(out).glob("runs/*/*/seed*/result.json")):
        with open(path) as f:
            rows.append(json.load(f))
    return pd.DataFrame(rows)


def summary_table(results: pd.DataFrame, task: str) -> pd.DataFrame:
    """Mean and s.e.m. over seeds of each metric, one row per agent (in AGENTS order)."""
    from sb3_kwta.paper.stats import mean_sem

    df = results[results["task"] == task]
    rows = []
    for agent in [a for a in AGENTS if a in set(df["agent"])]:
        sub = df[df["agent"] == agent]
        row: dict[str, Any] = {
            "agent": agent,
            "seeds": len(sub),
            "diverged": int((sub["status"] == "diverged").sum()) if "status" in sub else 0,
        }
        for metric in METRICS[task]:
            if metric in sub:
                values = sub[metric].astype(float)
                row[f"{metric}_mean"], row[f"{metric}_sem"] = mean_sem(values)
                row[f"{metric}_median"] = float(values.median())
        rows.append(row)
    return pd.DataFrame(rows)


def ttest_table(results: pd.DataFrame, task: str) -> pd.DataFrame:
    """Welch's (and Student's) t and the Mann-Whitney test between the network pairs of :data:`PAIRS`
    for the task's metrics."""
    from sb3_kwta.paper.stats import mann_whitney_p, p_text, welch_ttest

    df = results[results["task"] == task]
    rows = []
    for metric in TEST_METRICS[task]:
        if metric not in df:
            continue
        for a, b in PAIRS:
            xa, xb = df.loc[df["agent"] == a, metric].astype(float), df.loc[df["agent"] == b, metric].astype(float)
            if len(xa) == 0 or len(xb) == 0:
                continue
            t = welch_ttest(xa, xb)
            # the paper gives |t| for its two pairs, in either order
            paper = None
            if task == "puddle_world":
                paper = PAPER_PUDDLE["ttests"].get((metric, a, b), PAPER_PUDDLE["ttests"].get((metric, b, a)))
            p_mw = mann_whitney_p(xa, xb)
            rows.append(
                {
                    "metric": metric,
                    "a": a,
                    "b": b,
                    **t.as_dict(),
                    "p_mannwhitney": p_mw,
                    "median_a": float(xa.median()),
                    "median_b": float(xb.median()),
                    "paper_t38": paper,
                    "report": f"{t.paper_style()} [Mann-Whitney: p {p_text(p_mw)}]",
                }
            )
    return pd.DataFrame(rows)


def markdown_table(df: pd.DataFrame, floatfmt: str = ".4g") -> str:
    """A DataFrame as a GitHub markdown table (no tabulate dependency)."""

    def cell(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return "n/a" if not np.isfinite(v) else format(v, floatfmt)
        return str(v)

    head = "| " + " | ".join(map(str, df.columns)) + " |"
    rule = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, rule, *body])


def _pm(table: pd.DataFrame, metric: str, scale: float = 1.0, fmt: str = ".3g") -> list[str]:
    m, s = table.get(f"{metric}_mean"), table.get(f"{metric}_sem")
    if m is None:
        return ["n/a"] * len(table)
    out = []
    for mv, sv in zip(m, s):
        if not np.isfinite(mv):
            out.append("n/a")
        elif not np.isfinite(sv):
            out.append(format(mv * scale, fmt))
        else:
            out.append(f"{format(mv * scale, fmt)} ± {format(sv * scale, fmt)}")
    return out


def display_table(table: pd.DataFrame, task: str) -> pd.DataFrame:
    """The summary as ``mean ± s.e.m.`` strings, with the paper's numbers where published."""
    out = pd.DataFrame({"agent": table["agent"], "seeds": table["seeds"]})
    if task == "puddle_world":
        out["success % (ours)"] = _pm(table, "success_rate", 100)
        out["success % (paper)"] = [
            f"{100 * PAPER_PUDDLE['success_rate'][a]:.1f}" if a in PAPER_PUDDLE["success_rate"] else "-"
            for a in table["agent"]
        ]
        out["MSE from optimal"] = _pm(table, "mse")
        out["MSE median"] = [format(v, ".3g") for v in table["mse_median"]]
        out["RMSE"] = _pm(table, "rmse")
        out["MSE (discounted)"] = _pm(table, "mse_discounted")
    else:
        out["test steps"] = _pm(table, "test_steps")
        out["test success %"] = _pm(table, "test_success_rate", 100)
        out["test mean abs TD"] = _pm(table, "test_td_error")
        if task == "mountain_car":
            out["RMSE max_a Q vs optimum"] = _pm(table, "value_rmse")
            out["corr with optimum"] = _pm(table, "value_corr")
    out["training episodes"] = _pm(table, "episodes", fmt=".5g")
    out["env steps"] = _pm(table, "env_steps", fmt=".4g")
    out["diverged"] = table["diverged"]
    return out


def seed_folders(agent_dir: str | Path) -> list[Path]:
    """The ``seed<n>`` run folders of one agent, by n (anything else there, e.g. a
    ``seed0.bak`` copy, is not a run)."""
    folders = [p for p in Path(agent_dir).glob("seed*") if p.is_dir() and re.fullmatch(r"seed\d+", p.name)]
    return sorted(folders, key=lambda p: int(p.name[4:]))


def representative_runs(out: Path, task: str, agents=SARSA_AGENTS) -> dict[str, Path]:
    """The lowest seed with a saved model for each agent (the figures' runs), keyed by net."""
    runs = {}
    for agent in agents:
        for folder in seed_folders(out / "runs" / task / agent):
            if (folder / "model.zip").exists() and (folder / "result.json").exists():
                runs[AGENTS[agent][1]] = folder
                break
    return runs


def make_figures(out: str | Path, results: pd.DataFrame) -> dict[str, list[Path]]:
    from sb3_kwta.paper import figures

    out = Path(out)
    fig_dir = out / "figures"
    made: dict[str, list[Path]] = {}
    for task in sorted(set(results["task"])):
        runs = representative_runs(out, task)
        paths: list[Path] = []
        if runs:
            if task == "puddle_world":
                paths.append(figures.puddle_world_figure(runs, fig_dir / "puddle_world_3x3.png"))
                rep_path, rep = figures.representation_figure(runs, fig_dir / "puddle_world_representation.png")
                rep.to_csv(out / "representation_puddle_world.csv", index=False)
                paths.append(rep_path)
            elif task == "mountain_car":
                paths.append(figures.mountain_car_figure(runs, fig_dir / "mountain_car_3x3.png"))
            else:
                paths.append(figures.acrobot_figure(runs, fig_dir / "acrobot_2x3.png"))
        if task == "puddle_world":
            table = summary_table(results, task)
            paper = {a: 100 * v for a, v in PAPER_PUDDLE["success_rate"].items()}
            paths.append(figures.mse_bar_chart(table, fig_dir / "puddle_world_mse.png", paper=paper))
        made[task] = paths
    return made


def study_command(study: dict[str, Any]) -> str:
    """The command that runs the study of a ``study.json``, with only what changes its results (no
    ``--out``, ``--workers`` or progress options), so every copy of a study writes the same report."""
    parts = ["python -m sb3_kwta reproduce", f"--budget {study.get('budget', '?')}"]
    for key in ("seeds", "engine"):
        if study.get(key) is not None:
            parts.append(f"--{key} {study[key]}")
    for key in ("tasks", "agents"):
        if study.get(key):
            parts.append(f"--{key} " + " ".join(study[key]))
    return " ".join(parts)


def poor_policy_section(out: Path) -> list[str]:
    """The report's lines on the seeds whose greedy policy is far below the optimum from some starts
    (:mod:`sb3_kwta.paper.poor_policies`); writes ``poor_policies_puddle_world.csv`` and the figure."""
    from sb3_kwta.paper import poor_policies

    runs = poor_policies.poor_runs(out)
    if runs.empty:
        return []
    runs.to_csv(out / "poor_policies_puddle_world.csv", index=False, float_format="%.7g")
    lines = [
        f"Seeds whose frozen greedy policy is at least {poor_policies.FAR_BELOW:g} reward points below the "
        "optimum (or fails) from some start, and whether they are the seeds whose epsilon froze "
        "(per run: `poor_policies_puddle_world.csv`):",
        "",
        markdown_table(poor_policies.poor_policy_table(runs), floatfmt=".3g"),
        "",
    ]
    figure = poor_policies.poor_paths_figure(out, runs, out / "figures" / "puddle_world_poor_paths.png")
    if figure is not None:
        lines += [f"![{figure.stem}](figures/{figure.name})", ""]
    return lines


def summarize(out: str | Path, command: str | None = None) -> Path:
    """Write the summary tables, t-tests, figures and ``REPORT.md`` of a study folder (the report
    shows ``command``, by default :func:`study_command` of its ``study.json``)."""
    out = Path(out)
    results = collect(out)
    if results.empty:
        raise ValueError(f"no finished runs under {out}/runs")
    info = [c for c in RUN_INFO if c in results]
    results.drop(columns=info).to_csv(out / "results.csv", index=False)
    timing = results[["task", "agent", "seed"]].assign(
        wall_time_s=results.get("wall_time_s"), strict_arithmetic=results.get("strict_arithmetic")
    )
    code = results["code"] if "code" in results else pd.Series([None] * len(results))
    for key in ("version", "commit", "dirty"):  # runs made before result.json had "code": empty
        timing[key] = [c.get(key) if isinstance(c, dict) else None for c in code]
    timing.to_csv(out / "timing.csv", index=False)
    figs = make_figures(out, results)
    study = json.loads((out / "study.json").read_text()) if (out / "study.json").exists() else {}
    if command is None and study:
        command = study_command(study)
    lines = [f"# Study report: {study.get('budget', '?')}", ""]
    if command:
        lines += ["Command:", "", "```", command, "```", ""]
    if study.get("description"):
        lines += [f"Budget: {study['description']}.", ""]
    lines += [
        f"{len(results)} finished runs. Tables: mean ± s.e.m. over seeds, and the median where one policy "
        "can decide a mean. Each run's wall time and the code that made it: `timing.csv`.",
        "",
    ]
    for task in [t for t in METRICS if t in set(results["task"])]:
        table = summary_table(results, task)
        table.to_csv(out / f"summary_{task}.csv", index=False)
        tt = ttest_table(results, task)
        tt.to_csv(out / f"ttests_{task}.csv", index=False)
        lines += [f"## {task.replace('_', ' ').title()}", "", markdown_table(display_table(table, task)), ""]
        if task == "puddle_world":
            lines += [
                "Success: greedy episodes with frozen weights from all non-puddle grid starts that reach the "
                "goal within T. MSE: mean over successful starts of (G - G*)^2 with G the undiscounted return "
                "and G* the exact optimal agent's (value iteration); the paper's values are published only "
                "as a bar chart (kWTA: less than one reward point from optimal).",
                "",
            ]
        if not tt.empty:
            show = tt[["metric", "a", "b", "mean_a", "mean_b", "report", "paper_t38"]].copy()
            show["paper_t38"] = [
                ("-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3f}")
                for v in show["paper_t38"]
            ]
            lines += [
                "t-tests (a vs b; Student's t with the paper's df n_a + n_b - 2, Welch's t and df and the "
                "two-sided Mann-Whitney U test in brackets; ours is signed, positive when a has the larger "
                "mean; the paper gives magnitudes |t(38)|):",
                "",
                markdown_table(show),
                "",
            ]
        if task == "puddle_world":
            lines += poor_policy_section(out)
        for path in figs.get(task, []):
            lines += [f"![{path.stem}](figures/{path.name})", ""]
    report = out / "REPORT.md"
    report.write_text("\n".join(lines))
    return report


def _register_control_budget() -> None:
    import sys

    control = sys.modules.get("sb3_kwta.paper.control")
    if control is not None and not hasattr(control, "CONTROL_BUDGET"):
        return  # the control module is importing this one; it registers its budget itself
    from sb3_kwta.paper.control import CONTROL_BUDGET

    BUDGETS[CONTROL_BUDGET.name] = CONTROL_BUDGET


_register_control_budget()
