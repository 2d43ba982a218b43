"""Several envs per update, validated on mountain car: n_envs = 1 vs 8 at the paper's alpha, and 8
at alpha / 8 (the README's old advice), SARSA-kWTA with the paper's settings, frozen greedy tests
from fixed starts every 100 training episodes (over all envs), recorded against env steps.

    python results/control/scripts/nenvs.py --seeds 0 1 2 --steps 100000 --out results/control/nenvs
"""

import argparse
import time
from pathlib import Path

import pandas as pd

from sb3_kwta import SARSA
from sb3_kwta.callbacks import MountainCarEpsilon
from sb3_kwta.envs.vec_env import make_vec_env
from sb3_kwta.paper.callbacks import GreedyStartsTestCallback, mountain_car_test_starts

MC = "sb3_kwta/MountainCar-v0"
p = argparse.ArgumentParser()
p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
p.add_argument("--steps", type=int, default=100_000)
p.add_argument("--net", default="kwta")
p.add_argument("--n-starts", type=int, default=20)
p.add_argument("--configs", nargs="+", default=["1:0.001", "8:0.001", "8:0.000125"])
p.add_argument("--out", required=True)
a = p.parse_args()
out = Path(a.out)
out.mkdir(parents=True, exist_ok=True)
for seed in a.seeds:
    for cfg in a.configs:
        n_envs, alpha = int(cfg.split(":")[0]), float(cfg.split(":")[1])
        path = out / f"{a.net}_n{n_envs}_alpha{alpha:g}_seed{seed}.csv"
        if path.exists():
            continue
        env = make_vec_env(MC, n_envs=n_envs, seed=seed)
        model = SARSA(
            "KWTAPolicy",
            env,
            learning_rate=alpha,
            seed=seed,
            policy_kwargs=dict(net=a.net, n_hidden=2604, k_ratio=0.1, n_bins=60),
        )
        test = GreedyStartsTestCallback(
            lambda n: make_vec_env(MC, n_envs=n, seed=10_000 + seed),
            mountain_car_test_starts(a.n_starts - 1),
            eval_every_episodes=100,
            grid_size=41,
        )
        t0, c0 = time.perf_counter(), time.process_time()
        model.learn(a.steps, callback=[MountainCarEpsilon(), test])
        if not test.results:  # fewer than 100 episodes in the budget: test once at the end
            test.run_test_phase()
        df = pd.DataFrame(test.results)
        df["total_episodes"] = test.n_episodes
        df["n_envs"], df["alpha"], df["seed"], df["net"] = n_envs, alpha, seed, a.net
        df["run_wall_s"], df["run_cpu_s"], df["engine"] = (
            time.perf_counter() - t0,
            time.process_time() - c0,
            model.engine_used,
        )
        df.to_csv(path, index=False)
        print(path, df[["timesteps", "test_steps", "test_success_rate"]].tail(3).to_dict("records"), flush=True)
