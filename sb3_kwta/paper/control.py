"""The control-task study: mountain car and acrobot at budgets that test the paper's claims.

``sb3-kwta reproduce --budget control`` runs :data:`~sb3_kwta.paper.budgets.CONTROL_BUDGET` in *rounds*
(:func:`~sb3_kwta.paper.runner.run_stages`): every unfinished mountain-car SARSA run is trained to 1000 episodes, then
all to 3000, then to the cap, so a study stopped at any moment has informative partial
results for every network and seed; acrobot's runs (whose checkpoints are 2-4 times larger)
go to their end one after another, seed-major, DQN first. The rounds set the order in which
stages start, not barriers: a run's next stage starts when its previous one has ended, and a
round may begin while an earlier round's last runs finish, so no worker sits idle. Each run
keeps a resumable checkpoint (:mod:`sb3_kwta.checkpoint`) in its folder, written every
``checkpoint_every`` steps (SARSA) or ``dqn_checkpoint_every`` steps (DQN, with its replay
buffer) and at each pause; rerunning the
same command resumes every unfinished run from it (on another machine too, once the folder is
copied) and skips every run with a ``result.json``. A
finished run keeps its final model (float32), ``episodes.csv`` (every training episode),
``test.csv`` (a frozen greedy test every 100 episodes) and ``test_starts.csv`` (steps per
test start); its checkpoint is deleted.

The tests (:class:`~sb3_kwta.paper.callbacks.GreedyStartsTestCallback`): mountain car from the
fixed states of :func:`~sb3_kwta.paper.callbacks.mountain_car_test_starts` ((-0.5, 0) and 50
uniform random states, the same for every run), with max_a Q against the tabular optimum
and the greedy policy on a 41 x 41 grid; acrobot from rest.

Agents: SARSA Linear / Regular / kWTA with the paper's settings; the authors' code's settings
(:data:`~sb3_kwta.paper.budgets.AUTHORS_VARIANT`) for Regular and kWTA; SB3's DQN (zoo-derived settings of
``hyperparams/dqn.yml``) with MlpPolicy and with the kWTA network at the zoo's budgets, and at
5e5 steps (acrobot: MlpPolicy only, see :data:`~sb3_kwta.paper.budgets.ACROBOT_AGENTS`).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_kwta.paper.budgets import (
    CONTROL_AGENTS,
)
from sb3_kwta.paper.stats import bootstrap_mean_ci

#: A run's ``summary.json`` status once it has ended (a diverged run is a legitimate outcome).
_FINISHED = ("ok", "diverged")


# ------------------------------------------------------------------ progress (partial) report
def collect_tests(out: str | Path) -> pd.DataFrame:
    """Every test phase of every run folder, finished or not (``test.csv``, or for a paused run its
    checkpoint's callbacks are not read: ``test.csv`` is written at each pause too), with the
    run's ``task``, ``agent``, ``seed``, ``status``, ``wall_s`` (the run's wall time per step
    times the test's steps) and ``cpu_s`` (training CPU seconds as measured, or ``wall_s`` for
    runs begun before the tests measured it: ``cpu_measured`` says which)."""
    import pandas as pd

    rows = []
    for path in sorted(Path(out).glob("runs/*/*/seed*/test.csv")):
        if path.stat().st_size <= 1 or not re.fullmatch(r"seed\d+", path.parent.name):
            continue
        df = pd.read_csv(path)
        task, agent, seed = path.parts[-4], path.parts[-3], int(path.parts[-2][4:])
        summary = (
            json.loads((path.parent / "summary.json").read_text()) if (path.parent / "summary.json").exists() else {}
        )
        df["task"], df["agent"], df["seed"] = task, agent, seed
        df["status"] = summary.get("status")
        # wall time per env step of the run so far, to put the tests on a time axis
        steps = max(int(summary.get("env_steps", 0)), 1)
        df["wall_s"] = df["timesteps"] * float(summary.get("wall_time_s", np.nan)) / steps
        # training CPU seconds as measured at each test; runs begun before the test callback
        # measured it (or resumed from such a checkpoint) get the wall-time estimate instead
        measured = "train_cpu_s" in df and bool(df["train_cpu_s"].notna().all())
        df["cpu_s"] = df["train_cpu_s"] if measured else df["wall_s"]
        df["cpu_measured"] = measured
        rows.append(df)
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()


def partial_runs_warning(tests: pd.DataFrame) -> str:
    """A figure title's warning when some of the runs it draws are unfinished, else ``""``."""
    if tests.empty:
        return ""
    status = tests.groupby(["agent", "seed"])["status"].last()
    unfinished = int((~status.isin(_FINISHED)).sum())
    return f" -- PARTIAL: {unfinished} of {len(status)} runs unfinished" if unfinished else ""


def progress_table(out: str | Path, last: int = 5) -> pd.DataFrame:
    """Per task and agent: seeds, episodes reached (min over seeds), and the mean over the last
    ``last`` tests of each seed (test steps, success, value RMSE, policy change), mean ± s.e.m."""
    import pandas as pd

    from sb3_kwta.paper.stats import mean_sem

    tests = collect_tests(out)
    rows = []
    for (task, agent), df in tests.groupby(["task", "agent"], sort=False):
        per_seed = df.sort_values("timesteps").groupby("seed").tail(last).groupby("seed")
        row = {
            "task": task,
            "agent": agent,
            "seeds": df["seed"].nunique(),
            "finished": int((df.groupby("seed")["status"].last() == "ok").sum()),
            "episodes (min over seeds)": int(df.groupby("seed")["episodes"].max().min()),
            "env steps (min)": int(df.groupby("seed")["timesteps"].max().min()),
        }
        for col in ("test_steps", "test_success_rate", "value_rmse", "policy_change", "frac_forward"):
            if col in df and df[col].notna().any():
                m, s = mean_sem(per_seed[col].mean().dropna())
                row[col] = f"{m:.3g} ± {s:.2g}" if np.isfinite(s) else f"{m:.3g}"
        rows.append(row)
    return pd.DataFrame(rows)


def cost_table(out: str | Path) -> pd.DataFrame:
    """What each agent's runs cost, from their last test: runs, env steps per run, training CPU
    seconds per run (min-max) and in hours summed over its runs, and whether the CPU is measured
    (``no``: runs begun before the tests measured it, counted at their wall time). The last row is
    the whole folder."""
    import pandas as pd

    tests = collect_tests(out)
    if tests.empty:
        return pd.DataFrame()
    last = tests.sort_values("timesteps").groupby(["task", "agent", "seed"]).tail(1)
    rows = []
    for (task, agent), df in last.groupby(["task", "agent"], sort=True):
        rows.append(
            {
                "task": task,
                "agent": agent,
                "runs": len(df),
                "env steps per run (mean)": f"{df['timesteps'].mean():.3g}",
                "training CPU s per run": f"{df['cpu_s'].min():.0f}-{df['cpu_s'].max():.0f}",
                "training CPU h, all runs": round(float(df["cpu_s"].sum()) / 3600, 2),
                "CPU measured": "yes" if df["cpu_measured"].all() else "no (wall time)",
            }
        )
    rows.append(
        {
            "task": "all",
            "agent": "all",
            "runs": len(last),
            "env steps per run (mean)": "",
            "training CPU s per run": "",
            "training CPU h, all runs": round(float(last["cpu_s"].sum()) / 3600, 2),
            "CPU measured": "yes" if last["cpu_measured"].all() else "partly",
        }
    )
    return pd.DataFrame(rows)


def kwta_vs_p_text(k: np.ndarray, v: np.ndarray) -> str:
    """Welch's t and Mann-Whitney p of kWTA's per-seed values against another agent's; "n/a" when
    neither group varies (every seed 1.0, say), where no test is defined."""
    from sb3_kwta.paper.stats import mann_whitney_p, welch_ttest

    if np.ptp(k) == 0 and np.ptp(v) == 0:
        return "n/a"
    return f"{welch_ttest(k, v).p:.2g} / {mann_whitney_p(k, v):.2g}"


def per_agent_summary(per_seed: pd.DataFrame, first: dict[str, Any], kwta_of) -> pd.DataFrame:
    """One row per agent of ``per_seed`` (index agent, seed; a column per metric): ``first``, the
    seeds, each metric's mean over seeds with its 95 % bootstrap interval, and the tests of the
    agent ``kwta_of(agent)`` against this one where that is another agent of the table."""
    import pandas as pd

    agents = [a for a in CONTROL_AGENTS if a in per_seed.index.get_level_values(0)]
    rows = []
    for agent in agents:
        values = per_seed.loc[agent]
        row: dict[str, Any] = {**first, "agent": agent, "seeds": len(values)}
        kwta = kwta_of(agent)
        for m in values:
            v = values[m].dropna().to_numpy()
            if not v.size:
                continue
            low, high = bootstrap_mean_ci(v)
            row[m] = f"{v.mean():.3g} [{low:.3g}, {high:.3g}]"
            if kwta != agent and kwta in agents:
                k = per_seed.loc[kwta][m].dropna().to_numpy()
                if k.size >= 2 and v.size >= 2:
                    row[f"{m}: kWTA vs this, Welch p / MW p"] = kwta_vs_p_text(k, v)
        rows.append(row)
    return pd.DataFrame(rows)


def metrics_at(
    out: str | Path,
    task: str,
    episodes: int,
    window: int = 500,
    metrics: tuple[str, ...] = ("test_steps", "test_success_rate", "value_rmse", "policy_change", "frac_forward"),
) -> pd.DataFrame:
    """Every SARSA agent's tests at one training budget: per seed the mean of its tests in
    ``(episodes - window, episodes]`` (seeds that have not reached ``episodes`` are left out),
    then per agent the mean over seeds with a 95 % bootstrap interval, and kWTA against each
    other agent (Welch's t and Mann-Whitney p over seeds). DQN agents are left out (their
    budget is in steps)."""
    import pandas as pd

    tests = collect_tests(out)
    if tests.empty:
        return pd.DataFrame()
    tests = tests[(tests["task"] == task) & ~tests["agent"].str.startswith("dqn")]
    reached = tests.groupby(["agent", "seed"])["episodes"].transform("max") >= episodes
    window_rows = tests[reached & (tests["episodes"] > episodes - window) & (tests["episodes"] <= episodes)]
    per_seed = window_rows.groupby(["agent", "seed"])[[m for m in metrics if m in tests]].mean()
    return per_agent_summary(per_seed, {"task": task, "episodes": episodes}, lambda agent: "sarsa-kwta")


def dqn_metrics(
    out: str | Path,
    task: str,
    last: int = 5,
    metrics: tuple[str, ...] = (
        "test_steps",
        "test_success_rate",
        "value_rmse",
        "max_q",
        "policy_change",
        "frac_forward",
    ),
) -> pd.DataFrame:
    """SB3's DQN at the end of its step budget, finished runs only: per seed the mean of its
    ``last`` tests (every 1e4 steps), per agent the mean over seeds with a 95 % bootstrap
    interval, and DQN with the kWTA network against DQN with the MLP at the same budget (the zoo's,
    or 5e5 steps): Welch's t and Mann-Whitney p over seeds. Does the paper's network help DQN?
    (``max_q``, mountain car: the largest max_a Q on the test grid; no return exceeds 0.)"""
    import pandas as pd

    tests = collect_tests(out)
    if tests.empty:
        return pd.DataFrame()
    tests = tests[(tests["task"] == task) & tests["agent"].str.startswith("dqn") & (tests["status"] == "ok")]
    per_seed = (
        tests.sort_values("timesteps")
        .groupby(["agent", "seed"])
        .tail(last)
        .groupby(["agent", "seed"])[[m for m in metrics if m in tests]]
        .mean()
    )
    # the kWTA agent of each one's budget: dqn-kwta for dqn-mlp, dqn-kwta-5e5 for dqn-mlp-5e5
    return per_agent_summary(per_seed, {"task": task}, lambda agent: agent.replace("mlp", "kwta"))


#: DQN's values *diverge* in a run when a test from ``DIVERGENCE_FROM`` steps on (past the
#: epsilon decay of the 1.2e5-step budget) scores max_a Q against the tabular optimum at an RMSE
#: above ``DIVERGENCE_RMSE``. Written down on 2026-12-24 with 6 DQN-MLP and 3 DQN-kWTA seeds at 5e5
#: steps seen (their largest RMSE from 1e5 steps on: 3.9-7.4 in the bounded runs, 4.1e3-4.5e4 in
#: the others, so any threshold from 10 to 4000 counts them alike), before the other seeds ran.
DIVERGENCE_RMSE = 100.0
DIVERGENCE_FROM = 100_000


def dqn_divergence(
    out: str | Path, task: str = "mountain_car", threshold: float = DIVERGENCE_RMSE, from_step: int = DIVERGENCE_FROM
) -> pd.DataFrame:
    """Mountain car's DQN claim as a count: per DQN agent, its finished seeds, how many diverge
    (a test from ``from_step`` steps on with ``value_rmse`` above ``threshold`` or not finite, or
    a run that ended ``diverged``: its weights were no longer finite), the exact 95 % interval of
    that fraction, each seed's largest RMSE from ``from_step`` on, and Fisher's exact test of the
    kWTA network's count against the MLP's at the same budget (two-sided). Seeds with no scored
    test from ``from_step`` on (a run that diverged before it) count by their status alone."""
    import pandas as pd

    from sb3_kwta.paper.stats import binomial_ci, fisher_p

    tests = collect_tests(out)
    if tests.empty or "value_rmse" not in tests:
        return pd.DataFrame()
    tests = tests[
        (tests["task"] == task) & tests["agent"].str.startswith("dqn") & tests["status"].isin(["ok", "diverged"])
    ]
    if tests.empty:
        return pd.DataFrame()
    late = tests[tests["timesteps"] >= from_step]
    # a NaN or infinite RMSE is values that are no longer numbers: diverged, and largest
    largest = (
        late.assign(value_rmse=late["value_rmse"].where(np.isfinite(late["value_rmse"]), np.inf))
        .groupby(["agent", "seed"])["value_rmse"]
        .max()
        .reindex(tests.groupby(["agent", "seed"]).size().index)
    )
    ended_diverged = tests.groupby(["agent", "seed"])["status"].first() == "diverged"
    counts = {}
    rows = []
    for agent, per_seed in largest.groupby(level="agent", sort=False):
        diverged = (per_seed > threshold) | ended_diverged.loc[per_seed.index]
        n, k = len(per_seed), int(diverged.sum())
        counts[agent] = (k, n)
        low, high = binomial_ci(k, n)
        rows.append(
            {
                "task": task,
                "agent": agent,
                "seeds": n,
                f"diverge (RMSE > {threshold:g} or not finite from {from_step:,} steps)": k,
                "fraction [95 % CI]": f"{k / n:.2g} [{low:.2g}, {high:.2g}]",
                "largest RMSE per seed": " ".join(f"{v:.3g}" for v in per_seed.sort_index(level="seed")),
            }
        )
    for row in rows:
        kwta = row["agent"].replace("mlp", "kwta")
        if kwta != row["agent"] and kwta in counts:
            row["kWTA vs this, Fisher p"] = fisher_p(*counts[kwta], *counts[row["agent"]])
    return pd.DataFrame(rows)


def _training_success(folder: Path, windows: list[int | tuple[int, int]]) -> list[float]:
    """The share of a run's training episodes that reached the goal in each window: an ``int`` is
    its last that many episodes, ``(a, b)`` episodes ``a + 1`` to ``b`` (NaN without a log or
    without those episodes). The log is read once for all the windows."""
    import pandas as pd

    path = folder / "episodes.csv"
    if not path.exists():
        return [float("nan")] * len(windows)
    return success_shares(pd.read_csv(path, usecols=["success"])["success"], windows)


def success_shares(success: pd.Series, windows: list[int | tuple[int, int]]) -> list[float]:
    """The share of the episodes of ``success`` (one row per training episode, in order) in each
    window, as :func:`_training_success` defines them (NaN for a window without episodes)."""
    shares = []
    for window in windows:
        chosen = success.iloc[window[0] : window[1]] if isinstance(window, tuple) else success.tail(window)
        shares.append(float(chosen.mean()) if len(chosen) else float("nan"))
    return shares


def finished_sarsa_tests(out: str | Path, task: str) -> pd.DataFrame:
    """The tests of a task's finished SARSA runs (diverged ones included: a legitimate outcome)."""
    tests = collect_tests(out)
    if tests.empty:
        return tests
    finished = tests["status"].isin(_FINISHED)
    return tests[(tests["task"] == task) & finished & ~tests["agent"].str.startswith("dqn")]


def learning_by_rule(tests: pd.DataFrame, last: int = 5, min_successes: int = 3) -> pd.DataFrame:
    """The acrobot rule applied after every test: at each of a seed's tests, whether at least
    ``min_successes`` of its ``last`` tests so far (this one included) reached the goal. A seed
    with fewer than ``last`` tests so far is judged on those it has. Columns ``agent``, ``seed``,
    ``episodes``, ``timesteps``, ``learns``; at a run's last test ``learns`` is the verdict
    ``seeds_that_learn`` counts."""
    import pandas as pd

    parts = []
    for (agent, seed), g in tests.sort_values("timesteps").groupby(["agent", "seed"], sort=False):
        passed = (g["test_success_rate"] > 0.5).astype(int).rolling(last, min_periods=1).sum()
        parts.append(
            pd.DataFrame(
                {
                    "agent": agent,
                    "seed": seed,
                    "episodes": g["episodes"].to_numpy(),
                    "timesteps": g["timesteps"].to_numpy(),
                    "learns": (passed >= min_successes).to_numpy(),
                }
            )
        )
    return (
        pd.concat(parts, ignore_index=True)
        if parts
        else pd.DataFrame(columns=["agent", "seed", "episodes", "timesteps", "learns"])
    )


def seeds_that_learn(
    out: str | Path,
    task: str = "acrobot",
    last: int = 5,
    min_successes: int = 3,
    train_window: int = 100,
    train_share: float = 0.9,
    early: tuple[int, int] = (500, 1500),
) -> pd.DataFrame:
    """The acrobot claim ("only kWTA learns") as a count: a seed *learns* when its frozen greedy
    policy reaches the goal in at least ``min_successes`` of its ``last`` tests (acrobot: from rest,
    every 100 episodes, so the last 500 episodes of a run that trains to the 5000-episode cap; an
    authors'-variant run that meets its stopping rule earlier, its last 500). SARSA agents only
    (DQN's tests come every 1e4 steps: its last 5 are half of its run). Per agent, finished seeds
    (diverged ones count as not learning): how many learn, the exact (Clopper-Pearson) 95 %
    interval of that fraction, the first episode with a successful test (median over the seeds
    that have one), and Fisher's exact test of kWTA's count against this agent's (two-sided; the
    authors' variants against the authors' kWTA). The paper's claim is kWTA against Regular; the
    other p-values are not corrected for the several comparisons. Beside it, the training
    stream's view (epsilon-greedy, from the task's starts): per seed the share of its last
    ``train_window`` training episodes that reach the goal, and how many seeds reach it in at
    least ``train_share`` of them, and the same share in its episodes ``early[0] + 1`` to
    ``early[1]`` (a network can learn in training and then lose it); and, exploratory (added after
    the runs were seen), a Mann-Whitney test of kWTA's last-``train_window`` shares against this
    agent's."""
    import pandas as pd

    from sb3_kwta.paper.stats import binomial_ci, fisher_p, mann_whitney_p

    tests = finished_sarsa_tests(out, task)
    if tests.empty:
        return pd.DataFrame()
    verdicts = learning_by_rule(tests, last, min_successes).groupby(["agent", "seed"]).tail(1)
    counts: dict[str, tuple[int, int]] = {}
    shares: dict[str, np.ndarray] = {}
    rows = []
    for agent in [a for a in CONTROL_AGENTS if a in set(tests["agent"])]:
        df = tests[tests["agent"] == agent]
        learned = int(verdicts.loc[verdicts["agent"] == agent, "learns"].sum())
        n = int(df["seed"].nunique())
        counts[agent] = (learned, n)
        ci_low, ci_high = binomial_ci(learned, n)
        firsts = df[df["test_success_rate"] > 0.5].groupby("seed")["episodes"].min()
        # the training stream's view: the share of each seed's last episodes that reach the goal
        folders = [Path(out) / "runs" / task / agent / f"seed{seed}" for seed in sorted(df["seed"].unique())]
        shares_of_seeds = np.array([_training_success(folder, [train_window, early]) for folder in folders])
        training, earlier = shares_of_seeds[:, 0], shares_of_seeds[:, 1]
        shares[agent] = training
        rows.append(
            {
                "task": task,
                "agent": agent,
                "seeds": n,
                "learn": learned,
                "fraction [95 % CI]": f"{learned / n:.2g} [{ci_low:.2g}, {ci_high:.2g}]",
                "first successful test (median episode, over seeds with one)": float(firsts.median())
                if len(firsts)
                else np.nan,
                f"training: episodes {early[0] + 1}-{early[1]} at the goal (per seed)": " ".join(
                    f"{v:.2f}" for v in earlier
                ),
                f"training: last {train_window} episodes at the goal (per seed)": " ".join(
                    f"{v:.2f}" for v in training
                ),
                f"learn in training (>= {train_share:.0%})": int((training >= train_share).sum()),
            }
        )
    for row in rows:  # the authors' variants against the authors' kWTA, the others against the paper's
        kwta = "sarsa-kwta-authors" if row["agent"].endswith("-authors") else "sarsa-kwta"
        if kwta in counts and row["agent"] != kwta:
            (k, nk), (o, no) = counts[kwta], counts[row["agent"]]
            row["kWTA vs this, Fisher p"] = fisher_p(k, nk, o, no)
            # exploratory (chosen after the runs were seen): the training shares, seed by seed
            kt, ot = shares[kwta][~np.isnan(shares[kwta])], shares[row["agent"]][~np.isnan(shares[row["agent"]])]
            if len(kt) and len(ot):
                row[f"kWTA vs this, last {train_window} training episodes, Mann-Whitney p"] = mann_whitney_p(kt, ot)
    return pd.DataFrame(rows)


def report(out: str | Path) -> str:
    """Write a control study folder's progress figures, the paper's figures, ``progress.csv``,
    ``metrics_<task>_e<N>.csv`` (SARSA at fixed budgets), ``dqn_<task>.csv`` (DQN at the end of its
    budget), ``dqn_divergence_mountain_car.csv`` (DQN's seeds whose values run away), ``cost.csv``
    (training CPU per agent), ``learners_acrobot.csv`` and its figure;
    returns their tables (markdown) and the figures' paths as text. The interference over training
    is :mod:`sb3_kwta.paper.control_interference`'s own command (it reads several folders)."""
    from sb3_kwta.paper.control_figures import divergence_figure, learners_figure, paper_figures, progress_figures
    from sb3_kwta.paper.tables import markdown_table

    out = Path(out)
    paths = progress_figures(out) + paper_figures(out)
    table = progress_table(out)
    table.to_csv(out / "progress.csv", index=False)
    parts = [markdown_table(table)]
    for task, budgets in (("mountain_car", (1000, 3000, 10_000)), ("acrobot", (500, 1500, 5000))):
        for episodes in budgets:
            at = metrics_at(out, task, episodes)
            if not at.empty:
                at.to_csv(out / f"metrics_{task}_e{episodes}.csv", index=False)
                parts.append(f"{task} at {episodes} episodes (tests in the last 500):\n\n{markdown_table(at)}")
    for task in ("mountain_car", "acrobot"):
        dqn = dqn_metrics(out, task)
        if not dqn.empty:
            dqn.to_csv(out / f"dqn_{task}.csv", index=False)
            parts.append(f"{task}, DQN at the end of its budget (its last 5 tests):\n\n{markdown_table(dqn)}")
    divergence = dqn_divergence(out)
    if not divergence.empty:
        divergence.to_csv(out / "dqn_divergence_mountain_car.csv", index=False)
        figure = divergence_figure(out)  # None without finished 5e5-step runs
        if figure is not None:
            paths.append(figure)
        parts.append(f"mountain_car, DQN seeds whose values diverge:\n\n{markdown_table(divergence)}")
    cost = cost_table(out)
    if not cost.empty:
        cost.to_csv(out / "cost.csv", index=False)
        parts.append(f"training cost (each run's last test):\n\n{markdown_table(cost)}")
    learners = seeds_that_learn(out)
    if not learners.empty:
        learners.to_csv(out / "learners_acrobot.csv", index=False)
        paths.append(learners_figure(out))
        parts.append(
            f"acrobot: seeds whose greedy policy succeeds in >= 3 of their last 5 tests:\n\n{markdown_table(learners)}"
        )
    parts.append("\n".join(str(p) for p in paths))
    return "\n\n".join(parts)


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description="progress figures and table of a control study folder")
    parser.add_argument("out")
    args = parser.parse_args(argv)
    print(report(args.out))


if __name__ == "__main__":
    main()
