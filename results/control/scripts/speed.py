"""Measured SARSA speed on mountain car and acrobot with the compiled engine (steps/s per net,
n_envs 1 and 8), written to results/control/speed.json. The machine's load is recorded with it:
these numbers are for the machine as it was, not an idle one.

    python results/control/scripts/speed.py --out results/control/speed.json
"""

import argparse
import json
import os
import time

from sb3_kwta import SARSA
from sb3_kwta.envs.vec_env import make_vec_env

TASKS = {
    "mountain_car": ("sb3_kwta/MountainCar-v0", dict(n_hidden=2604, n_bins=60), 1e-3, 30_000),
    "acrobot": ("sb3_kwta/Acrobot-v0", dict(n_hidden=8400, n_bins=20), 1e-4, 12_000),
}

p = argparse.ArgumentParser()
p.add_argument("--out", required=True)
p.add_argument("--scale", type=float, default=1.0)
p.add_argument("--cases", nargs="*", default=None, help="task:net:n_envs:n_hidden (n_hidden 0: the paper's)")
a = p.parse_args()
rows = []
cases = [(t, n, 1, None) for t in TASKS for n in ("linear", "regular", "kwta")]
cases += [
    ("mountain_car", "kwta", 8, None),
    ("mountain_car", "regular", 8, None),
    ("acrobot", "kwta", 1, 16_800),
    ("acrobot", "kwta", 8, None),
]
if a.cases:
    cases = [(c.split(":")[0], c.split(":")[1], int(c.split(":")[2]), int(c.split(":")[3]) or None) for c in a.cases]
for task, net, n_envs, n_hidden in cases:
    env_id, kwargs, alpha, steps = TASKS[task]
    kwargs = {**kwargs, **({"n_hidden": n_hidden} if n_hidden else {})}
    env = make_vec_env(env_id, n_envs=n_envs, seed=0)
    model = SARSA(
        "KWTAPolicy",
        env,
        learning_rate=alpha,
        seed=0,
        exploration_initial_eps=0.05,
        exploration_final_eps=0.05,
        policy_kwargs=dict(net=net, **kwargs),
    )
    try:
        model.learn(500 * n_envs)  # compile
    except Exception as exc:  # e.g. DivergenceError: the summed update of n envs at this alpha
        rows.append(dict(task=task, net=net, n_envs=n_envs, error=repr(exc)))
        print(rows[-1], flush=True)
        continue
    n = int(steps * a.scale) if net != "linear" else int(steps * 10 * a.scale)
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(n, reset_num_timesteps=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    row = dict(
        task=task,
        net=net,
        n_envs=n_envs,
        n_hidden=kwargs["n_hidden"] if net != "linear" else 0,
        env_steps=n,
        wall_s=wall,
        cpu_s=cpu,
        steps_per_s_wall=n / wall,
        steps_per_s_cpu=n / cpu,
        load_avg_1min=load0,
        engine=model.engine_used,
    )
    print(row, flush=True)
    rows.append(row)
json.dump({"cores": os.cpu_count(), "rows": rows}, open(a.out, "w"), indent=1)
