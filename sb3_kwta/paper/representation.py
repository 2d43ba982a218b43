"""The mechanism the paper argues for, measured on trained puddle-world networks.

Rafati & Noelle argue that kWTA helps because its sparse, local code lets one SARSA
update at a state change the values of *distant* states little ("less interference").
Two measures of a trained network, over the 441 grid states:

- :func:`interference`: apply one SARSA update at state ``s`` (the greedy action, a TD
  error ``delta``, the network's own update rule with the model's learning rate), and
  measure the change of the greedy value ``V(s') = max_a Q(s', a)`` at every other grid
  state: ``|dV(s')| / |dV(s)|``, against the distance ``|s - s'|``. The weights are restored
  after each update, so every state is probed on the same trained network.
- :func:`locality`: which hidden units are among the ``k`` most active (the kWTA winners
  for kWTA; the same count for Regular and Linear) at each state: the fraction of those
  units two states share against their distance, and how many units are among them in
  more than half of all states (a local code has none; a code dominated by a fixed set of
  units has about ``k``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import torch as th

from sb3_kwta.envs.puddle_world import PuddleWorldEnv

#: Distance bins of the interference and locality curves (grid steps are 0.05; the
#: largest distance on the unit square is sqrt(2)).
DISTANCE_EDGES = np.array([0.0, 0.051, 0.101, 0.151, 0.251, 0.401, 0.601, 0.801, 1.001, 1.5])
#: Pairs at most this far apart are "neighbours" in the scalar summaries, at least
#: :data:`FAR` apart "far".
NEAR, FAR = 0.051, 0.6


def _grid(env_kwargs: dict[str, Any] | None) -> tuple[PuddleWorldEnv, np.ndarray, np.ndarray]:
    env = PuddleWorldEnv(**dict(env_kwargs or {}))
    positions = env.grid_positions()
    dist = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    return env, positions, dist


def _binned(values: np.ndarray, dist: np.ndarray, name: str) -> pd.DataFrame:
    which = np.digitize(dist, DISTANCE_EDGES) - 1
    rows = []
    for b in range(len(DISTANCE_EDGES) - 1):
        mask = which == b
        if mask.any():
            rows.append(
                {
                    "distance": float(dist[mask].mean()),
                    "bin_low": float(DISTANCE_EDGES[b]),
                    "bin_high": float(DISTANCE_EDGES[b + 1]),
                    name: float(values[mask].mean()),
                    "pairs": int(mask.sum()),
                }
            )
    return pd.DataFrame(rows)


def interference_matrix(
    model: Any, obs: np.ndarray, delta: float = 1.0, learning_rate: float | None = None
) -> np.ndarray:
    """``R[s, s'] = |dV(s')| / |dV(s)|`` after one SARSA update at ``obs[s]`` (see :func:`interference`).

    :return: ``(n, n)`` array; a row is NaN when the update leaves ``V(s)`` unchanged
    """
    policy = model.policy
    lr = float(model.lr_schedule(1.0) if learning_rate is None else learning_rate)
    net = policy.closed_form_net()
    obs = np.asarray(obs, dtype=np.float32)
    saved = {k: v.detach().clone() for k, v in policy.state_dict().items()}
    v0 = net.q_values_with_cache(obs)[0].max(axis=1).astype(np.float64)
    n = len(obs)
    ratios = np.full((n, n), np.nan)
    try:
        for s in range(n):
            q_s, cache = net.q_values_with_cache(obs[s : s + 1])
            action = np.array([int(q_s[0].argmax())])
            net.td_update(cache, action, np.array([lr * delta], dtype=np.float32))
            dv = np.abs(net.q_values_with_cache(obs)[0].max(axis=1) - v0)
            with th.no_grad():
                policy.load_state_dict(saved)  # copies in place: the numpy views stay valid
            if dv[s] > 0:
                ratios[s] = dv / dv[s]
    finally:
        with th.no_grad():
            policy.load_state_dict(saved)
    return ratios


def interference(
    model: Any, env_kwargs: dict[str, Any] | None = None, delta: float = 1.0, learning_rate: float | None = None
) -> tuple[pd.DataFrame, dict[str, float]]:
    """How much one SARSA update at ``s`` changes ``V(s') = max_a Q(s', a)`` elsewhere.

    For every grid state ``s``: ``a`` = the greedy action at ``s``; one update
    ``w += alpha * delta * grad q(s, a)`` with the policy's closed-form rule (the one
    training uses: kWTA bias constant, losers' gradient per ``zero_losers``); ``dV`` at all
    441 states; the weights restored. States whose ``V(s)`` does not move are skipped.

    :param model: a trained ``SARSA`` model with a :class:`~sb3_kwta.policies.KWTAPolicy`
    :param env_kwargs: the task's arguments (the grid)
    :param delta: the TD error of the probe update (its sign and size cancel to first order)
    :param learning_rate: alpha (default: the model's, 0.005 in the paper)
    :return: per distance bin the mean ratio ``|dV(s')| / |dV(s)|`` (column ``ratio``), and a
        summary: ``interference_near`` (neighbours, |s - s'| = 0.05), ``interference_far``
        (|s - s'| >= 0.6), ``interference_mean`` (all pairs s' != s)
    """
    env, positions, dist = _grid(env_kwargs)
    ratios = interference_matrix(model, positions, delta, learning_rate)
    n = len(positions)
    off = ~np.eye(n, dtype=bool) & np.isfinite(ratios)
    table = _binned(ratios[off], dist[off], "ratio")
    summary = {
        "interference_near": float(ratios[off & (dist <= NEAR)].mean()),
        "interference_far": float(ratios[off & (dist >= FAR)].mean()),
        "interference_mean": float(ratios[off].mean()),
    }
    return table, summary


def hidden_activity(model: Any, obs: np.ndarray) -> np.ndarray:
    """What the Q head sees at each observation: the hidden layer (the input code for Linear)."""
    with th.no_grad():
        return model.policy.q_net.features_extractor(th.as_tensor(np.asarray(obs, dtype=np.float32))).cpu().numpy()


def locality(
    model: Any, env_kwargs: dict[str, Any] | None = None, k: int | None = None
) -> tuple[pd.DataFrame, dict[str, float]]:
    """Which units are among the ``k`` most active at each grid state, and how local that is.

    :param model: a trained model with a :class:`~sb3_kwta.policies.KWTAPolicy`
    :param env_kwargs: the task's arguments (the grid)
    :param k: units per state (default: the policy's ``k`` for Regular and kWTA, 10 % of the
        input code for Linear)
    :return: per distance bin the mean fraction of shared top-``k`` units (``shared_top_k``),
        and a summary: ``shared_near``, ``shared_far``, ``majority_units`` (units in the top
        ``k`` at more than half of the states), ``k``, ``n_units``
    """
    env, positions, dist = _grid(env_kwargs)
    top = top_k_units(model, positions, k)
    n, units = top.shape
    k = int(top[0].sum())
    shared = (top @ top.T) / k
    off = ~np.eye(n, dtype=bool)
    table = _binned(shared[off], dist[off], "shared_top_k")
    summary = {
        "shared_near": float(shared[off & (dist <= NEAR)].mean()),
        "shared_far": float(shared[off & (dist >= FAR)].mean()),
        "majority_units": int((top.mean(axis=0) > 0.5).sum()),
        "k": int(k),
        "n_units": int(units),
    }
    return table, summary


# ------------------------------------------------------- over training, on the control tasks
#: Points per state variable of the fixed probe grid of each control task (over its
#: observation box): 21 x 21 = 441 states on mountain car (puddle world's count), 4^4 = 256 on
#: acrobot (an acrobot probe costs 256 updates x 256 forward passes of the 8400-unit net).
PROBE_POINTS = {"mountain_car": 21, "acrobot": 4}


class ProbeGrid(NamedTuple):
    """The states an interference probe updates and measures at, and how their distance is defined.

    ``positions`` are the states scaled to the unit cube by the observation box (each variable
    ``(s - low) / (high - low)``; the distance is Euclidean there, as the population code sees
    it, with no wrap-around of acrobot's angles). ``near``: grid neighbours (one grid step in
    one variable); ``far``: at least puddle world's share of the cube's diagonal, 0.6 / sqrt(2)
    (0.6 on the unit square, 0.85 on acrobot's 4-D cube).
    """

    states: np.ndarray
    positions: np.ndarray
    near: float
    far: float


def probe_grid(low: np.ndarray, high: np.ndarray, points: int) -> ProbeGrid:
    """A ``points``^d grid over the box ``[low, high]`` (see :class:`ProbeGrid`)."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    axes = [np.linspace(0.0, 1.0, points)] * len(low)
    positions = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    states = (low + positions * (high - low)).astype(np.float32)
    step = 1.0 / (points - 1)
    return ProbeGrid(states, positions, near=step * 1.001, far=0.6 / np.sqrt(2) * np.sqrt(len(low)))


def interference_probe(model: Any, grid: ProbeGrid, delta: float = 1.0) -> dict[str, float]:
    """:func:`interference` and :func:`locality`'s summaries on any task's :class:`ProbeGrid`.

    :return: ``interference_near`` / ``_far`` / ``_mean`` (mean ``|dV(s')| / |dV(s)|`` over the
        pairs of grid neighbours, of far pairs, of all pairs), ``shared_near`` / ``shared_far``
        (mean fraction of the top-``k`` units two states share), ``majority_units`` (units in
        the top ``k`` at more than half of the grid), ``k``, ``n_units``, ``probed`` (states
        whose own ``V`` moved, the rows of the ratio)
    """
    dist = np.linalg.norm(grid.positions[:, None, :] - grid.positions[None, :, :], axis=-1)
    ratios = interference_matrix(model, grid.states, delta)
    n = len(grid.states)
    off = ~np.eye(n, dtype=bool)
    finite = off & np.isfinite(ratios)
    near, far = dist <= grid.near, dist >= grid.far
    summary = {
        "interference_near": float(ratios[finite & near].mean()),
        "interference_far": float(ratios[finite & far].mean()),
        "interference_mean": float(ratios[finite].mean()),
        "probed": int(np.isfinite(ratios).any(axis=1).sum()),
    }
    top = top_k_units(model, grid.states)
    k = int(top[0].sum())
    shared = (top @ top.T) / k
    summary.update(
        {
            "shared_near": float(shared[off & near].mean()),
            "shared_far": float(shared[off & far].mean()),
            "majority_units": int((top.mean(axis=0) > 0.5).sum()),
            "k": k,
            "n_units": int(top.shape[1]),
        }
    )
    return summary


def top_k_units(model: Any, obs: np.ndarray, k: int | None = None) -> np.ndarray:
    """``(n, units)`` 0/1 mask of the ``k`` most active hidden units (the input code's for Linear)
    at each observation; ``k`` defaults to the policy's (10 % of the input code for Linear)."""
    codes = hidden_activity(model, obs)
    n, units = codes.shape
    if k is None:
        k = int(model.policy.k) if getattr(model.policy, "net", "kwta") != "linear" else max(1, round(0.1 * units))
    top = np.zeros((n, units))
    top[np.arange(n)[:, None], np.argsort(-codes, axis=1, kind="stable")[:, :k]] = 1.0
    return top


#: The SARSA agents of a study whose trained networks :func:`study_representation` measures.
STUDY_AGENTS = ("sarsa-linear", "sarsa-regular", "sarsa-kwta")


def study_representation(out: str | Path, agents: tuple[str, ...] = STUDY_AGENTS) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Interference and locality of every saved puddle-world SARSA model of a study folder.

    :param out: a study folder (``runs/puddle_world/<agent>/seed<n>/model.zip`` and ``config.yml``)
    :return: one row per run (``agent``, ``seed``, the summaries of :func:`interference` and
        :func:`locality`), and the interference curves (``agent``, ``seed``, ``distance``,
        ``ratio``)
    """
    from sb3_kwta.paper.budgets import seed_folders
    from sb3_kwta.paper.experiment import load_config, load_model

    rows, curves = [], []
    for agent in agents:
        for folder in seed_folders(Path(out, "runs", "puddle_world", agent)):
            if not (folder / "model.zip").exists():
                continue
            config = load_config(folder)
            env_kwargs = dict(config["hyperparams"].get("env_kwargs") or {})
            model = load_model(folder)
            curve, inter = interference(model, env_kwargs)
            _, local = locality(model, env_kwargs)
            seed = int(folder.name[4:])
            rows.append({"agent": agent, "seed": seed, **inter, **local})
            curves.append(curve[["distance", "ratio"]].assign(agent=agent, seed=seed))
    if not rows:
        raise FileNotFoundError(f"no saved models of {list(agents)} under {Path(out, 'runs', 'puddle_world')}")
    return pd.DataFrame(rows), pd.concat(curves, ignore_index=True)


def representation_report(out: str | Path) -> Path:
    """Write ``interference_<task>.csv`` (per run), ``interference_curves_<task>.csv`` and the
    figure ``figures/interference_<task>.png`` of a study folder; print a summary table with
    Welch's t of kWTA against Regular and Linear. Returns the figure's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    from sb3_kwta.paper.figures import save_figure
    from sb3_kwta.paper.stats import welch_ttest

    out = Path(out)
    runs, curves = study_representation(out)
    runs.to_csv(out / "interference_puddle_world.csv", index=False, float_format="%.7g")
    curves.to_csv(out / "interference_curves_puddle_world.csv", index=False, float_format="%.7g")
    columns = ["interference_near", "interference_far", "shared_near", "shared_far", "majority_units"]
    print(runs.groupby("agent")[columns].agg(["mean", "std"]).round(3).to_string())
    kwta = runs[runs["agent"] == "sarsa-kwta"]
    for other in ("sarsa-regular", "sarsa-linear"):
        peer = runs[runs["agent"] == other]
        if len(kwta) >= 2 and len(peer) >= 2:
            t = welch_ttest(kwta["interference_far"], peer["interference_far"])
            print(
                f"interference_far kWTA - {other}: {t.mean_a - t.mean_b:+.3f}, Welch t = {t.t:.2f} "
                f"(df {t.df:.1f}), p = {t.p:.3g}"
            )
    fig, ax = plt.subplots(figsize=(6, 4))
    for agent, group in curves.groupby("agent", sort=False):
        table = group.groupby("distance")["ratio"]
        mean, sem, n = table.mean(), table.sem(), table.count()
        half = sem * stats.t.ppf(0.975, np.maximum(n - 1, 1))
        ax.plot(mean.index, mean.values, marker="o", label=f"{agent} (n={group['seed'].nunique()})")
        ax.fill_between(mean.index, (mean - half).values, (mean + half).values, alpha=0.2)
    ax.set_xlabel("|s - s'|")
    ax.set_ylabel("|dV(s')| / |dV(s)| after one update at s")
    ax.set_title("interference of trained networks (mean, 95 % CI over seeds)")
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, out / "figures" / "interference_puddle_world.png", dpi=120)


def main(argv: list[str] | None = None) -> None:
    """``python -m sb3_kwta.paper.representation <study folder>``: :func:`representation_report`."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m sb3_kwta.paper.representation", description=representation_report.__doc__
    )
    parser.add_argument("out", help="a study folder with saved puddle-world SARSA models, e.g. results/main")
    print(representation_report(parser.parse_args(argv).out))


if __name__ == "__main__":
    main()
