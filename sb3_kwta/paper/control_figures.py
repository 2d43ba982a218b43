"""The control study's figures: frozen-test progress, the paper's figures from the runs, and the
acrobot learners over training (:func:`sb3_kwta.paper.control.report` draws them all).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sb3_kwta.paper.budgets import AUTHORS_AGENTS, CONTROL_AGENTS, SARSA_AGENTS, seed_folders
from sb3_kwta.paper.control import collect_tests, finished_sarsa_tests, learning_by_rule, partial_runs_warning
from sb3_kwta.paper.stats import bootstrap_mean_ci


def agent_color(agent: str) -> str:
    """One colour per agent in every figure of the study."""
    return f"C{CONTROL_AGENTS.index(agent) % 10}" if agent in CONTROL_AGENTS else "0.5"


def plot_band(ax, df, x, y, label, color=None):
    """Mean over seeds and a 95 % bootstrap band, drawn only where every seed has data. Where
    the seeds are measured at the same x (SARSA's tests, every 100 episodes, some seeds further
    than others) those points;
    otherwise (steps and CPU seconds, DQN's episode counts) each seed's curve interpolated onto
    40 points spaced evenly (on the episode axis) or logarithmically (from the smallest positive x)."""
    import pandas as pd

    n_seeds = df["seed"].nunique()
    per_seed = [g.sort_values(x) for _, g in df.groupby("seed")]
    longest = max((g[x].to_numpy() for g in per_seed), key=len)
    if all(np.array_equal(g[x].to_numpy(), longest[: len(g)]) for g in per_seed):  # one cadence
        wide = df.pivot_table(index=x, columns="seed", values=y)
    else:
        positive = df[x][df[x] > 0]
        if positive.empty:
            return
        low, high = float(positive.min()), float(df[x].max())
        grid = np.linspace(low, high, 40) if x == "episodes" else np.geomspace(low, high, 40)
        wide = pd.DataFrame(
            {int(g["seed"].iloc[0]): np.interp(grid, g[x], g[y], left=np.nan, right=np.nan) for g in per_seed},
            index=grid,
        )
    wide = wide[wide.notna().sum(axis=1) == n_seeds]
    if wide.empty:
        return
    bands = np.array([bootstrap_mean_ci(row.to_numpy()) for _, row in wide.iterrows()])
    (line,) = ax.plot(wide.index, wide.mean(axis=1).values, label=f"{label} (n={n_seeds})", color=color)
    ax.fill_between(wide.index, bands[:, 0], bands[:, 1], alpha=0.2, color=line.get_color())


def progress_figures(out: str | Path) -> list[Path]:
    """Test curves of every agent per task (mean and 95 % CI over seeds), partial runs included."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from sb3_kwta.paper.figures import save_figure

    out = Path(out)
    tests = collect_tests(out)
    paths = []
    if tests.empty:
        return paths
    for task in sorted(set(tests["task"])):
        df = tests[tests["task"] == task]
        panels = [
            ("episodes", "test_steps"),
            ("timesteps", "test_steps"),
            ("cpu_s", "test_steps"),
            ("episodes", "test_success_rate"),
        ]
        if task == "mountain_car":
            panels += [("episodes", "value_rmse"), ("episodes", "policy_change")]
        fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), constrained_layout=True)
        for ax, (x, y) in zip(np.atleast_1d(axes), panels):
            for agent in [a for a in CONTROL_AGENTS if a in set(df["agent"])]:
                sub = df[df["agent"] == agent]
                if y not in sub or sub[y].isna().all():
                    continue
                # the authors' mountain car spans [-1.5, 0.6]: its RMSE is against that range's optimum
                own = " (own range)" if y == "value_rmse" and agent in AUTHORS_AGENTS else ""
                plot_band(ax, sub.dropna(subset=[y]), x, y, agent + own, color=agent_color(agent))
            ax.set_xlabel(
                {
                    "episodes": "training episodes",
                    "timesteps": "environment steps",
                    "cpu_s": "training CPU seconds"
                    + ("" if df["cpu_measured"].all() else " (some: wall-time estimate)"),
                }[x]
            )
            ax.set_ylabel(y.replace("_", " "))
            if y in ("test_steps", "value_rmse"):  # RMSE: a diverging DQN run goes from 4 to 1e4
                ax.set_yscale("log")
            if x != "episodes":
                ax.set_xscale("log")  # DQN's 1.2e5 steps next to SARSA's millions
                ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        np.atleast_1d(axes)[0].legend(fontsize=7)
        fig.suptitle(
            f"{task.replace('_', ' ')}: frozen greedy tests (mean, 95 % bootstrap CI over seeds)"
            + partial_runs_warning(df)
        )
        paths.append(save_figure(fig, out / "figures" / f"{task}_progress.png"))
    return paths


def episode_curves(out: str | Path, task: str, agent: str, bin_size: int = 100) -> pd.DataFrame:
    """Training curves of every seed of one agent: mean |delta|, steps and the share of episodes
    that reach the goal per ``bin_size`` training episodes (columns ``seed``, ``episodes`` = the
    bin's last episode, ``td_error``, ``steps``, ``success``), partial runs included
    (``episodes.csv`` is written at each pause)."""
    import pandas as pd

    rows = []
    for folder in seed_folders(Path(out, "runs", task, agent)):
        path = folder / "episodes.csv"
        if not path.exists() or path.stat().st_size <= 1:
            continue
        df = pd.read_csv(path)
        full = len(df) // bin_size * bin_size  # only complete bins
        if full == 0:
            continue
        columns = [c for c in ("td_error", "steps", "success") if c in df]
        binned = df.iloc[:full][columns].astype(float).groupby(np.arange(full) // bin_size).mean()
        binned["episodes"] = (binned.index + 1) * bin_size
        binned["seed"] = int(folder.name[4:])
        rows.append(binned)
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()


def _value_map(folder: Path, xs: np.ndarray, vs: np.ndarray) -> np.ndarray | None:
    """max_a Q of a run's final model (or its latest checkpoint) on the grid ``xs x vs``."""
    from sb3_kwta.paper.evaluation import q_values
    from sb3_kwta.paper.experiment import load_config
    from sb3_kwta.paper.run_config import ALGOS

    path = next((folder / name for name in ("model.zip", "checkpoint.zip") if (folder / name).exists()), None)
    if path is None:
        return None
    model = ALGOS[load_config(folder)["algo"]].load(path, device="cpu")
    grid = np.stack(np.meshgrid(xs, vs, indexing="ij"), -1).reshape(-1, 2)
    return q_values(model, grid).max(axis=1).reshape(len(xs), len(vs))


def paper_figures(out: str | Path, resolution: int = 61) -> list[Path]:
    """The paper's figures with every seed: mountain car 3 x 4 and acrobot 2 x 4.

    Columns 1-3, one per network (the paper's settings): mountain car's mean over seeds of
    max_a Q on the (x, v) plane (its last model or checkpoint), training mean |delta| and
    steps per 100 episodes, and the frozen test's steps; acrobot the last two. Column 4:
    the tabular optimum V* (mountain car), the RMSE of max_a Q against it, and the test steps
    of every network and DQN on one axis against training episodes. Bands: 95 % bootstrap
    intervals over seeds, drawn where every seed has data.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from sb3_kwta.envs.mountain_car import MAX_POSITION, MAX_SPEED, MIN_POSITION
    from sb3_kwta.paper.figures import NET_LABELS, save_figure
    from sb3_kwta.paper.mountain_car_optimum import optimum_for

    out = Path(out)
    tests = collect_tests(out)
    paths = []
    for task in ("mountain_car", "acrobot"):
        if not Path(out, "runs", task).is_dir():
            continue
        task_tests = tests[tests["task"] == task] if not tests.empty else tests
        rows = 3 if task == "mountain_car" else 2
        fig, axes = plt.subplots(rows, 4, figsize=(19, 4.0 * rows), squeeze=False, layout="constrained")
        value_axes, maps = [], []
        for col, agent in enumerate(SARSA_AGENTS):
            label = NET_LABELS[agent.split("-")[1]]
            row = 0
            if task == "mountain_car":
                xs = np.linspace(MIN_POSITION, MAX_POSITION, resolution)
                vs = np.linspace(-MAX_SPEED, MAX_SPEED, resolution)
                found = [
                    m
                    for m in (_value_map(f, xs, vs) for f in seed_folders(Path(out, "runs", task, agent)))
                    if m is not None
                ]
                ax = axes[0, col]
                seeds = "1 seed" if len(found) == 1 else f"mean of {len(found)} seeds"
                ax.set_title(f"{label}: max_a Q, {seeds} with a final model")
                if found:
                    maps.append(np.mean(found, axis=0))
                    value_axes.append(ax)
                ax.set_xlabel("position x")
                ax.set_ylabel("velocity v")
                row = 1
            curves = episode_curves(out, task, agent)
            ax = axes[row, col]
            ax.set_title(f"{label}: training (per 100 episodes)")
            if not curves.empty:
                plot_band(ax, curves, "episodes", "td_error", "mean |TD error|", color="tab:blue")
                twin = ax.twinx()
                plot_band(twin, curves, "episodes", "steps", "steps", color="tab:orange")
                twin.set_yscale("log")
                twin.set_ylabel("steps per episode", color="tab:orange")
            ax.set_ylabel("mean |TD error|", color="tab:blue")
            ax.set_xlabel("training episodes")
            ax = axes[row + 1, col]
            ax.set_title(f"{label}: frozen greedy test")
            sub = task_tests[task_tests["agent"] == agent] if not task_tests.empty else task_tests
            if len(sub):
                plot_band(ax, sub, "episodes", "test_steps", "test steps", color="tab:green")
                ax.set_yscale("log")
            ax.set_ylabel("test steps (mean over starts)")
            ax.set_xlabel("training episodes")
        if task == "mountain_car":
            xs = np.linspace(MIN_POSITION, MAX_POSITION, resolution)
            vs = np.linspace(-MAX_SPEED, MAX_SPEED, resolution)
            x, v = np.meshgrid(xs, vs, indexing="ij")
            maps.append(optimum_for({}, 0.99).value(x, v))
            value_axes.append(axes[0, 3])
            axes[0, 3].set_title("tabular optimum V* (value iteration, 201 x 201)")
            low, high = min(float(m.min()) for m in maps), max(float(m.max()) for m in maps)
            for ax, m in zip(value_axes, maps):
                im = ax.imshow(
                    m.T,
                    origin="lower",
                    aspect="auto",
                    cmap="viridis",
                    vmin=low,
                    vmax=high,
                    extent=(MIN_POSITION, MAX_POSITION, -MAX_SPEED, MAX_SPEED),
                )
            fig.colorbar(im, ax=axes[0, :].tolist(), fraction=0.02, label="value (one scale for all)")
            ax = axes[1, 3]
            ax.set_title("max_a Q against the optimum (41 x 41 grid)")
            for agent in SARSA_AGENTS:
                sub = task_tests[task_tests["agent"] == agent] if not task_tests.empty else task_tests
                if len(sub) and "value_rmse" in sub and sub["value_rmse"].notna().any():
                    plot_band(
                        ax, sub.dropna(subset=["value_rmse"]), "episodes", "value_rmse", agent, color=agent_color(agent)
                    )
            ax.set_ylabel("RMSE")
            ax.set_xlabel("training episodes")
            ax.legend(fontsize=7)
        if task != "mountain_car":
            axes[0, 3].axis("off")
        ax = axes[rows - 1, 3]
        ax.set_title("test steps, every network and DQN")
        for agent in [a for a in CONTROL_AGENTS if not task_tests.empty and a in set(task_tests["agent"])]:
            plot_band(
                ax, task_tests[task_tests["agent"] == agent], "episodes", "test_steps", agent, color=agent_color(agent)
            )
        ax.set_yscale("log")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("training episodes")
        ax.set_ylabel("test steps")
        ax.legend(fontsize=7)
        fig.suptitle(
            f"{task.replace('_', ' ')}: the paper's figure with every seed (mean, 95 % bootstrap band)"
            + partial_runs_warning(task_tests)
        )
        paths.append(save_figure(fig, out / "figures" / f"{task}_paper_figure.png", dpi=100))
    return paths


def learners_figure(out: str | Path, task: str = "acrobot", last: int = 5, min_successes: int = 3) -> Path | None:
    """The acrobot claim over training, finished SARSA runs only: left, the share of each agent's
    seeds that learn by the rule of ``seeds_that_learn`` applied after every test (a run that
    stopped early keeps its last verdict); right, the share of training episodes that reach the
    goal, per 100 episodes (mean and 95 % bootstrap band over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_kwta.paper.figures import save_figure

    tests = finished_sarsa_tests(out, task)
    if tests.empty:
        return None
    verdicts = learning_by_rule(tests, last, min_successes)
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for agent in [a for a in CONTROL_AGENTS if a in set(verdicts["agent"])]:
        wide = (
            verdicts[verdicts["agent"] == agent]
            .pivot_table(index="episodes", columns="seed", values="learns")
            .sort_index()
            .ffill()
        )
        left.step(
            wide.index, wide.mean(axis=1), where="post", color=agent_color(agent), label=f"{agent} (n={wide.shape[1]})"
        )
        training = episode_curves(out, task, agent)
        training = training[training["seed"].isin(wide.columns)] if not training.empty else training
        if "success" in training:
            plot_band(right, training, "episodes", "success", agent, color=agent_color(agent))
    left.set(
        xlabel="training episodes",
        ylabel="share of seeds that learn",
        ylim=(-0.03, 1.03),
        title=f"greedy test: >= {min_successes} of the last {last} tests reach the goal",
    )
    right.set(
        xlabel="training episodes",
        ylabel="share of episodes at the goal",
        ylim=(-0.03, 1.03),
        title="training (epsilon-greedy), per 100 episodes",
    )
    left.legend(fontsize=7)
    fig.suptitle(f"{task.replace('_', ' ')}: which seeds learn (finished SARSA runs)")
    return save_figure(fig, Path(out) / "figures" / f"{task}_learners.png")


def divergence_figure(out: str | Path, task: str = "mountain_car") -> Path | None:
    """DQN's values over training at 5e5 steps, one line per seed (finished runs): left, the value
    RMSE of max_a Q against the tabular optimum (log scale) with :func:`dqn_divergence`'s
    threshold and the step from which it counts; right, the largest max_a Q on the test grid
    (symmetric log scale; no return exceeds 0)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_kwta.paper.control import DIVERGENCE_FROM, DIVERGENCE_RMSE
    from sb3_kwta.paper.figures import save_figure

    tests = collect_tests(out)
    if tests.empty or "value_rmse" not in tests:
        return None
    tests = tests[
        (tests["task"] == task)
        & tests["agent"].isin(["dqn-mlp-5e5", "dqn-kwta-5e5"])
        & tests["status"].isin(["ok", "diverged"])
    ]
    if tests.empty:
        return None
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for agent, runs in tests.groupby("agent", sort=False):
        for i, (_, run) in enumerate(runs.sort_values("timesteps").groupby("seed")):
            label = f"{agent} (n={runs['seed'].nunique()})" if i == 0 else None
            style = dict(color=agent_color(agent), lw=1, alpha=0.8, label=label)
            left.plot(run["timesteps"], run["value_rmse"], **style)
            if "max_q" in run:
                right.plot(run["timesteps"], run["max_q"], **style)
    left.axhline(DIVERGENCE_RMSE, color="0.3", ls="--", lw=0.8)
    left.axvline(DIVERGENCE_FROM, color="0.3", ls=":", lw=0.8)
    left.set(xlabel="environment steps", ylabel="value RMSE against the optimum", yscale="log")
    left.set_title(f"diverges: RMSE > {DIVERGENCE_RMSE:g} from {DIVERGENCE_FROM:,} steps", fontsize=9)
    right.set(xlabel="environment steps", ylabel="largest max_a Q on the test grid", yscale="symlog")
    right.axhline(0, color="0.3", lw=0.8)
    left.legend(fontsize=7)
    fig.suptitle(f"{task.replace('_', ' ')}: DQN's values at 5e5 steps, one line per seed (finished runs)")
    return save_figure(fig, Path(out) / "figures" / f"{task}_dqn_divergence.png")
