"""The paper's figures from saved runs (matplotlib, Agg backend, PNG).

- :func:`puddle_world_figure`: 3 x 3, value map ``max_a Q``, greedy policy arrows and
  TD-error learning curve for each network (paper, Fig. "plots:puddleworld");
- :func:`mse_bar_chart`: mean squared deviation from the optimal return and success
  rate, mean +- s.e.m. over seeds (Fig. "plot:mse-plot");
- :func:`mountain_car_figure`: 3 x 3, value map, training curves (TD error and
  steps), test curves (Fig. "plots:mountain-car");
- :func:`acrobot_figure`: 2 x 3, training and test curves (Fig. "plots:acrobot");
- :func:`representation_figure`: the overlap of hidden codes of two states as a
  function of their distance, per network (the sparse, local code the paper argues for).

Every function takes run folders written by :func:`sb3_kwta.paper.experiment.train_run`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch as th  # noqa: E402

from sb3_kwta.envs.puddle_world import PuddleWorldEnv  # noqa: E402
from sb3_kwta.paper.evaluation import q_values  # noqa: E402
from sb3_kwta.paper.experiment import load_config, load_model  # noqa: E402

NET_LABELS = {"linear": "Linear", "regular": "Regular", "kwta": "kWTA", "mlp": "MLP"}


def _smooth(values: np.ndarray, n_points: int = 200) -> tuple[np.ndarray, np.ndarray]:
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return np.array([]), np.array([])
    window = max(1, values.size // n_points)
    smoothed = pd.Series(values).rolling(window, min_periods=1).mean().to_numpy()
    return np.arange(1, values.size + 1), smoothed


def _episodes(run_dir: Path) -> pd.DataFrame:
    path = Path(run_dir) / "episodes.csv"
    return pd.read_csv(path) if path.exists() and path.stat().st_size > 1 else pd.DataFrame()


def _test(run_dir: Path) -> pd.DataFrame:
    path = Path(run_dir) / "test.csv"
    if not path.exists() or path.stat().st_size <= 1:
        return pd.DataFrame()
    df = pd.read_csv(path)
    return df.groupby("episodes", as_index=False)[["mean_abs_td", "steps", "success"]].mean() if len(df) else df


def _has_model(run_dir: Path) -> bool:
    return (Path(run_dir) / "model.zip").exists()


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` (folders made as needed) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def _td_and_steps(ax, episodes: pd.DataFrame, x: np.ndarray | None = None, td_col="td_error", steps_col="steps"):
    if episodes.empty:
        ax.text(0.5, 0.5, "no episodes", ha="center", transform=ax.transAxes)
        return
    if x is None:
        x, td = _smooth(episodes[td_col].to_numpy())
        _, steps = _smooth(episodes[steps_col].to_numpy())
    else:
        td, steps = episodes[td_col].to_numpy(), episodes[steps_col].to_numpy()
    ax.plot(x, td, color="tab:blue", lw=1)
    ax.set_ylabel("mean |TD error|", color="tab:blue")
    ax.set_xlabel("episode")
    twin = ax.twinx()
    twin.plot(x, steps, color="tab:orange", lw=1)
    twin.set_ylabel("steps", color="tab:orange")


# ------------------------------------------------------------------- puddle world
def puddle_world_figure(runs: dict[str, Path], path: str | Path, trust_pickle: bool = False) -> Path:
    """3 x 3: value map, greedy policy and TD-error curve for each network (columns)."""
    nets = list(runs)
    fig, axes = plt.subplots(3, len(nets), figsize=(4.2 * len(nets), 11), squeeze=False)
    for col, net in enumerate(nets):
        run = Path(runs[net])
        env = PuddleWorldEnv(**(load_config(run)["hyperparams"].get("env_kwargs") or {}))
        g = env.grid_size
        ax_v, ax_p, ax_t = axes[0, col], axes[1, col], axes[2, col]
        ax_v.set_title(f"{NET_LABELS.get(net, net)}: values max_a Q")
        if _has_model(run):
            model = load_model(run, trust_pickle=trust_pickle)
            q = q_values(model, env.grid_positions().astype(np.float32)).reshape(g, g, -1)
            im = ax_v.imshow(q.max(-1).T, origin="lower", extent=(0, 1, 0, 1), cmap="viridis")
            fig.colorbar(im, ax=ax_v, fraction=0.046)
            best = q.argmax(-1)
            dx = np.array([0, 0, 1, -1])[best]
            dy = np.array([1, -1, 0, 0])[best]
            xs, ys = np.meshgrid(np.linspace(0, 1, g), np.linspace(0, 1, g), indexing="ij")
            ax_p.imshow(env.puddle_map(101), origin="lower", extent=(0, 1, 0, 1), cmap="Blues_r", vmin=-40, vmax=0)
            ax_p.quiver(xs, ys, dx, dy, angles="xy", scale_units="xy", scale=30, width=0.004)
        else:
            ax_v.text(0.5, 0.5, "no model (diverged?)", ha="center", transform=ax_v.transAxes)
        ax_p.set_title("greedy policy")
        for ax in (ax_v, ax_p):
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_aspect("equal")
        episodes = _episodes(run)
        if not episodes.empty:
            x, td = _smooth(episodes["td_error"].to_numpy())
            ax_t.plot(x, td, lw=1)
        ax_t.set_title("training: mean |TD error| per episode")
        ax_t.set_xlabel("episode")
        ax_t.set_yscale("log")
    return save_figure(fig, path)


def mse_bar_chart(table: pd.DataFrame, path: str | Path, paper: dict[str, float] | None = None) -> Path:
    """Bars of MSE from optimal and success rate per agent, error bars one s.e.m.

    :param table: one row per agent with columns ``agent``, ``mse_mean``, ``mse_sem``,
        ``success_rate_mean``, ``success_rate_sem``
    :param paper: published success rates per agent (drawn as markers)
    """
    fig, (ax_m, ax_s) = plt.subplots(1, 2, figsize=(10, 4))
    labels = table["agent"].tolist()
    pos = np.arange(len(labels))
    ax_m.bar(pos, table["mse_mean"], yerr=table["mse_sem"], capsize=5, color="tab:blue")
    ax_m.set_xticks(pos, labels, rotation=20)
    ax_m.set_ylabel("mean squared deviation from optimal return")
    ax_m.set_title("MSE from the optimal agent (successful starts)")
    ax_s.bar(pos, 100 * table["success_rate_mean"], yerr=100 * table["success_rate_sem"], capsize=5, color="tab:green")
    if paper:
        for i, agent in enumerate(labels):
            if agent in paper:
                ax_s.plot(i, paper[agent], "k*", ms=12, label="paper" if i == 0 else None)
        ax_s.legend(loc="lower right")
    ax_s.set_xticks(pos, labels, rotation=20)
    ax_s.set_ylabel("success rate (%)")
    ax_s.set_title("goal reached from non-puddle starts")
    return save_figure(fig, path)


# ------------------------------------------------------------------- mountain car, acrobot
def mountain_car_figure(
    runs: dict[str, Path], path: str | Path, resolution: int = 61, trust_pickle: bool = False
) -> Path:
    """3 x 3: value map max_a Q over (x, v); training TD error and steps; test TD error and steps."""
    nets = list(runs)
    fig, axes = plt.subplots(3, len(nets), figsize=(4.6 * len(nets), 11), squeeze=False, layout="constrained")
    for col, net in enumerate(nets):
        run = Path(runs[net])
        ax = axes[0, col]
        ax.set_title(f"{NET_LABELS.get(net, net)}: values max_a Q")
        if _has_model(run):
            model = load_model(run, trust_pickle=trust_pickle)
            xs = np.linspace(-1.2, 0.5, resolution)
            vs = np.linspace(-0.07, 0.07, resolution)
            grid = np.stack(np.meshgrid(xs, vs, indexing="ij"), -1).reshape(-1, 2).astype(np.float32)
            v = q_values(model, grid).max(1).reshape(resolution, resolution)
            im = ax.imshow(v.T, origin="lower", aspect="auto", extent=(-1.2, 0.5, -0.07, 0.07), cmap="viridis")
            fig.colorbar(im, ax=ax, fraction=0.046)
        ax.set_xlabel("position x")
        ax.set_ylabel("velocity v")
        _td_and_steps(axes[1, col], _episodes(run))
        axes[1, col].set_title("training")
        _test_curves(axes[2, col], run)
    return save_figure(fig, path)


def _test_curves(ax, run: Path) -> None:
    test = _test(run)
    ax.set_title("test (frozen weights, greedy)")
    if test.empty:
        ax.text(0.5, 0.5, "no test phase", ha="center", transform=ax.transAxes)
        return
    _td_and_steps(ax, test, x=test["episodes"].to_numpy(), td_col="mean_abs_td")
    ax.set_xlabel("training episodes")


def _training_return(ax, episodes: pd.DataFrame) -> None:
    ax.set_title("training return (epsilon-greedy, smoothed)")
    if episodes.empty:
        ax.text(0.5, 0.5, "no episodes", ha="center", transform=ax.transAxes)
        return
    x, returns = _smooth(episodes["return"].to_numpy())
    ax.plot(x, returns, color="tab:green", lw=1)
    ax.set_xlabel("episode")
    ax.set_ylabel("return")


def acrobot_figure(runs: dict[str, Path], path: str | Path) -> Path:
    """2 x 3: training curves (TD error, steps) and test curves per network; for any task, and a
    run without frozen tests (one trained by ``sb3-kwta train`` on a Gymnasium env) shows its
    training return in the second row instead."""
    nets = list(runs)
    fig, axes = plt.subplots(2, len(nets), figsize=(4.6 * len(nets), 7.5), squeeze=False, layout="constrained")
    for col, net in enumerate(nets):
        run = Path(runs[net])
        _td_and_steps(axes[0, col], _episodes(run))
        axes[0, col].set_title(f"{NET_LABELS.get(net, net)}: training")
        if _test(run).empty:
            _training_return(axes[1, col], _episodes(run))
        else:
            _test_curves(axes[1, col], run)
    return save_figure(fig, path)


# ------------------------------------------------------------------- the representation
def hidden_codes(model: Any, obs: np.ndarray) -> np.ndarray:
    """The features the Q head sees: the hidden layer h(s) (the input code for Linear)."""
    policy = model.policy
    with th.no_grad():
        return policy.q_net.features_extractor(th.as_tensor(np.asarray(obs, dtype=np.float32))).cpu().numpy()


def code_overlap(codes: np.ndarray, positions: np.ndarray, k: int | None = None, n_bins: int = 15) -> pd.DataFrame:
    """Mean overlap of the codes of two states against their distance ``|s - s'|``.

    Two overlaps per pair: the cosine similarity of the codes, and the fraction of
    shared top-k units (``k`` default: 10 % of the units).
    """
    # float64, and the table written at 7 digits: a float32 matrix product's last bits depend on the
    # BLAS kernel a machine picks, which made the committed table differ from a fresh run's at 1e-7
    codes = np.asarray(codes, dtype=np.float64)
    n, units = codes.shape
    k = k or max(1, round(0.1 * units))
    norm = codes / np.maximum(np.linalg.norm(codes, axis=1, keepdims=True), 1e-12)
    cosine = norm @ norm.T
    top = np.zeros_like(codes, dtype=np.float64)
    top[np.arange(n)[:, None], np.argsort(-codes, axis=1)[:, :k]] = 1.0
    shared = (top @ top.T) / k
    dist = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    iu = np.triu_indices(n, 1)
    d, c, s = dist[iu], cosine[iu], shared[iu]
    edges = np.linspace(0, d.max() + 1e-9, n_bins + 1)
    which = np.digitize(d, edges) - 1
    rows = []
    for b in range(n_bins):
        mask = which == b
        if mask.any():
            rows.append(
                {
                    "distance": 0.5 * (edges[b] + edges[b + 1]),
                    "cosine": c[mask].mean(),
                    "shared_top_k": s[mask].mean(),
                    "pairs": int(mask.sum()),
                }
            )
    return pd.DataFrame(rows)


def representation_figure(
    runs: dict[str, Path], path: str | Path, trust_pickle: bool = False
) -> tuple[Path, pd.DataFrame]:
    """Overlap of the codes of puddle-world grid states against their distance, per network.

    :return: the figure's path and its data (columns ``net``, ``distance``, ``cosine``,
        ``shared_top_k``, ``pairs``, plus the mean fraction of active units ``active``)
    """
    fig, (ax_c, ax_k) = plt.subplots(1, 2, figsize=(11, 4))
    frames = []
    for net, run in runs.items():
        run = Path(run)
        if not _has_model(run):
            continue
        env = PuddleWorldEnv(**(load_config(run)["hyperparams"].get("env_kwargs") or {}))
        positions = env.grid_positions()
        codes = hidden_codes(load_model(run, trust_pickle=trust_pickle), positions.astype(np.float32))
        df = code_overlap(codes, positions)
        df["net"] = net
        # fraction of units above sigmoid(-1) (the kWTA winners' floor) or 0.5 of the max
        df["active"] = float(np.mean(codes > 0.5 * codes.max(axis=1, keepdims=True)))
        frames.append(df)
        label = f"{NET_LABELS.get(net, net)} ({codes.shape[1]} units)"
        ax_c.plot(df["distance"], df["cosine"], "o-", label=label)
        ax_k.plot(df["distance"], df["shared_top_k"], "o-", label=label)
    ax_c.set_xlabel("|s - s'|")
    ax_c.set_ylabel("cosine similarity of h(s), h(s')")
    ax_c.set_title("code overlap vs distance")
    ax_k.set_xlabel("|s - s'|")
    ax_k.set_ylabel("fraction of shared top-10% units")
    ax_k.set_title("shared most-active units vs distance")
    for ax in (ax_c, ax_k):
        ax.legend()
        ax.set_ylim(-0.05, 1.05)
    data = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return save_figure(fig, path), data
