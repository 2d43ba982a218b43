"""Where is max_a Q > 0, and does the greedy policy ever go there? (diagnosis of a saved model)

Plays the (frozen, greedy) policy from 500 uniform random starts and records the visited states
on the 60 x 60 grid of the input code; compares max_a Q at visited and never-visited grid cells,
and counts how often each action is taken (the only outputs SARSA updates, once epsilon is ~0).

    python results/control/scripts/visitation.py model.zip --out visitation.json
"""
import argparse
import json

import numpy as np

from sb3_kwta.envs.mountain_car import mountain_car_step
from sb3_kwta.policies import ClosedFormNet
from sb3_kwta.sarsa import SARSA

p = argparse.ArgumentParser()
p.add_argument("model")
p.add_argument("--out", required=True)
a = p.parse_args()
model = SARSA.load(a.model, device="cpu")
net = ClosedFormNet(model.policy)
rng = np.random.default_rng(1)
n = 60
xs, vs = np.linspace(-1.2, 0.5, n + 1), np.linspace(-0.07, 0.07, n + 1)
visits = np.zeros((n, n), dtype=np.int64)
action_counts = np.zeros(3, dtype=np.int64)
steps_all, success = [], []
for _ in range(500):
    x, v = rng.uniform(-1.2, 0.5), rng.uniform(-0.07, 0.07)
    for t in range(3000):
        i, j = min(np.searchsorted(xs, x, "right") - 1, n - 1), min(np.searchsorted(vs, v, "right") - 1, n - 1)
        visits[i, j] += 1
        act = int(net.q_values_with_cache(np.array([[x, v]], dtype=np.float32))[0][0].argmax())
        action_counts[act] += 1
        x, v, done = mountain_car_step(x, v, act, 0.001)
        if done:
            break
    steps_all.append(t + 1); success.append(done)
cx, cv = (xs[:-1] + xs[1:]) / 2, (vs[:-1] + vs[1:]) / 2
grid = np.stack([a.ravel() for a in np.meshgrid(cx, cv, indexing="ij")], 1).astype(np.float32)
q = net.q_values_with_cache(grid)[0]
maxq = q.max(1).reshape(n, n)
visited = visits > 0
pos = maxq > 0
res = {
    "greedy_success_rate_500_uniform_starts": float(np.mean(success)), "greedy_steps_mean": float(np.mean(steps_all)),
    "frac_cells_visited": float(visited.mean()),
    "frac_cells_maxQ_above_0": float(pos.mean()),
    "frac_of_positive_cells_never_visited": float((pos & ~visited).sum() / max(pos.sum(), 1)),
    "max_Q_visited": float(maxq[visited].max()), "max_Q_unvisited": float(maxq[~visited].max()) if (~visited).any() else None,
    "positive_cells_x_range": [float(grid[pos.ravel(), 0].min()), float(grid[pos.ravel(), 0].max())] if pos.any() else None,
    "positive_cells_v_range": [float(grid[pos.ravel(), 1].min()), float(grid[pos.ravel(), 1].max())] if pos.any() else None,
    "action_fractions_on_greedy_paths": (action_counts / action_counts.sum()).tolist(),
    "mean_Q_by_action_over_grid": q.mean(0).tolist(),
    "mean_abs_Q_gap_forward_minus_best_other": float(np.abs(q[:, 2] - q[:, :2].max(1)).mean()),
    "output_weight_norms": np.linalg.norm(net.w2, axis=1).tolist(),
    "output_weight_means": net.w2.mean(1).tolist(),
}
print(json.dumps(res, indent=1))
json.dump(res, open(a.out, "w"), indent=1)
