"""Where is max_a Q > 0, and does the greedy policy ever go there? (diagnosis of a saved model)

Plays the frozen greedy policy from 500 uniform random starts (all at once, the env's compiled
step) and records the visited cells of the 60 x 60 grid of the input code; compares max_a Q at
visited and never-visited cells, and counts the actions taken (once epsilon is ~0 the only
outputs SARSA updates).

    python results/control/scripts/visitation.py model.zip --out visitation.json
"""

import argparse
import json

import numpy as np

from sb3_kwta.envs.vec_env import make_vec_env, step_envs
from sb3_kwta.policies import ClosedFormNet
from sb3_kwta.sarsa import SARSA

p = argparse.ArgumentParser()
p.add_argument("model")
p.add_argument("--out", required=True)
p.add_argument("--n-starts", type=int, default=500)
a = p.parse_args()
model = SARSA.load(a.model, device="cpu")
net = ClosedFormNet(model.policy)
rng = np.random.default_rng(1)
n, m = 60, a.n_starts
edges_x, edges_v = np.linspace(-1.2, 0.5, n + 1), np.linspace(-0.07, 0.07, n + 1)
visits = np.zeros((n, n), dtype=np.int64)
action_counts = np.zeros(3, dtype=np.int64)
venv = make_vec_env("sb3_kwta/MountainCar-v0", n_envs=m, seed=0)
venv.reset()
task, state, cell, params, table = venv.engine_arrays()
state[:, 0], state[:, 1] = rng.uniform(-1.2, 0.5, m), rng.uniform(-0.07, 0.07, m)
obs = state.astype(np.float32)
active = np.ones(m, dtype=bool)
steps = np.zeros(m, dtype=np.int64)
success = np.zeros(m, dtype=bool)
rew, term, wall = np.empty(m), np.empty(m, dtype=bool), np.empty(m, dtype=bool)
new_obs = obs.copy()
while active.any():
    idx = np.flatnonzero(active)
    i = np.clip(np.searchsorted(edges_x, state[idx, 0], "right") - 1, 0, n - 1)
    j = np.clip(np.searchsorted(edges_v, state[idx, 1], "right") - 1, 0, n - 1)
    np.add.at(visits, (i, j), 1)
    actions = np.zeros(m, dtype=np.int64)
    actions[idx] = net.q_values_with_cache(np.ascontiguousarray(obs[idx]))[0].argmax(1)
    np.add.at(action_counts, actions[idx], 1)
    frozen = state.copy()
    step_envs(task, actions, state, cell, params, table, new_obs, rew, term, wall)
    state[~active] = frozen[~active]
    obs[idx] = new_obs[idx]
    steps[idx] += 1
    success[idx] |= term[idx]
    active &= ~term & (steps < 3000)
cx, cv = (edges_x[:-1] + edges_x[1:]) / 2, (edges_v[:-1] + edges_v[1:]) / 2
grid = np.stack([g.ravel() for g in np.meshgrid(cx, cv, indexing="ij")], 1).astype(np.float32)
q = net.q_values_with_cache(grid)[0]
maxq = q.max(1).reshape(n, n)
visited, pos = visits > 0, maxq > 0
res = {
    "greedy_success_rate": float(success.mean()),
    "greedy_steps_mean": float(steps.mean()),
    "frac_cells_visited_by_greedy_paths": float(visited.mean()),
    "frac_cells_maxQ_above_0": float(pos.mean()),
    "frac_of_positive_cells_never_visited": float((pos & ~visited).sum() / max(pos.sum(), 1)),
    "max_Q_visited_cells": float(maxq[visited].max()),
    "max_Q_unvisited_cells": float(maxq[~visited].max()) if (~visited).any() else None,
    "mean_maxQ_visited": float(maxq[visited].mean()),
    "mean_maxQ_unvisited": float(maxq[~visited].mean()),
    "positive_cells_x_range": [float(grid[pos.ravel(), 0].min()), float(grid[pos.ravel(), 0].max())]
    if pos.any()
    else None,
    "positive_cells_v_range": [float(grid[pos.ravel(), 1].min()), float(grid[pos.ravel(), 1].max())]
    if pos.any()
    else None,
    "action_fractions_on_greedy_paths": (action_counts / action_counts.sum()).tolist(),
    "grid_frac_greedy_forward": float((q.argmax(1) == 2).mean()),
    "grid_mean_gap_forward_minus_best_other": float((q[:, 2] - q[:, :2].max(1)).mean()),
}
print(json.dumps(res, indent=1))
json.dump(res, open(a.out, "w"), indent=1)
np.savez_compressed(a.out.replace(".json", ".npz"), visits=visits, maxq=maxq, greedy=q.argmax(1).reshape(n, n))
