"""The kWTA bias on the CPU: the compiled row-by-row selection (``top_k_pair``) against
``torch.topk``, alone and inside DQN-kWTA's gradient step.

DQN with the paper's kWTA network is the slowest agent of the control study (issue 13): about
29 minutes per 1.2e5-step mountain-car run, and a profile put 38 % of its gradient step in
``torch.topk`` (batches of 128 x 2604 net inputs, k + 1 = 261 sorted values, though Algorithm 2
needs only the k-th and the (k+1)-th). Both selections are exact (``tests/test_kwta.py`` holds
them to the same values), so only the time differs. Each pair of timings is measured in the same run,
alternating, with one torch thread (as the study's workers use); the ratios are what to read.

It also measures what the study's DQN-kWTA costs per env step while it learns, on both tasks,
and so per seed at the zoo's budget and at 5e5 steps: the basis of the study's budget.

    python benchmarks/kwta_selection.py   # about 2 CPU minutes; writes benchmarks/results/kwta_selection.json
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import time
from pathlib import Path
from unittest import mock

import numpy as np
import torch as th
from stable_baselines3 import DQN

from sb3_kwta.envs.vec_env import make_vec_env
from sb3_kwta.policies import KWTAPolicy

HERE = Path(__file__).resolve().parent
kwta_module = importlib.import_module("sb3_kwta.kwta")  # the package's `kwta` attribute is the function
SHAPES = [(1, 2604), (128, 2604), (1, 8400), (32, 8400), (128, 8400)]  # mountain car's and acrobot's layers
compiled_bias = kwta_module.kwta_bias


def topk_bias(eta: th.Tensor, k: int, q: float = 0.25) -> th.Tensor:
    """The bias as ``kwta_bias`` computed it before: ``torch.topk`` of the top k + 1, sorted."""
    top = th.topk(eta.detach(), k + 1, dim=-1, sorted=True).values
    eta_k, eta_k1 = top[..., k - 1 : k], top[..., k : k + 1]
    return eta_k - q * (eta_k - eta_k1)


def cpu_seconds(fn, reps: int) -> float:
    start = time.process_time()
    for _ in range(reps):
        fn()
    return (time.process_time() - start) / reps


def selection(rounds: int) -> list[dict]:
    rows = []
    for batch, n in SHAPES:
        eta, k = th.randn(batch, n, generator=th.Generator().manual_seed(n)), round(0.1 * n)
        assert th.equal(compiled_bias(eta, k), topk_bias(eta, k))
        reps = max(20, 4000 // batch)
        times = {"torch_topk": [], "compiled": []}
        for _ in range(rounds):  # alternate, so that both see the same load
            times["torch_topk"].append(cpu_seconds(lambda: topk_bias(eta, k), reps))
            times["compiled"].append(cpu_seconds(lambda: compiled_bias(eta, k), reps))
        med = {name: float(np.median(t)) for name, t in times.items()}
        rows.append(
            dict(
                batch=batch,
                n_hidden=n,
                k=k,
                cpu_ms_torch_topk=med["torch_topk"] * 1e3,
                cpu_ms_compiled=med["compiled"] * 1e3,
                speedup=med["torch_topk"] / med["compiled"],
            )
        )
        print(rows[-1], flush=True)
    return rows


def dqn_gradient_step(rounds: int, gradient_steps: int) -> dict:
    """CPU seconds per gradient step of the study's mountain-car DQN-kWTA (its zoo settings)."""
    env = make_vec_env("sb3_kwta/MountainCar-v0", 1, seed=0)
    model = DQN(
        KWTAPolicy,
        env,
        learning_rate=0.004,
        batch_size=128,
        buffer_size=10_000,
        learning_starts=1000,
        gamma=0.98,
        train_freq=16,
        gradient_steps=8,
        seed=0,
        policy_kwargs=dict(net="kwta", n_hidden=2604, k_ratio=0.1, n_bins=60, optimizer_class=th.optim.Adam),
    )
    model.learn(2000)  # fills the buffer past learning_starts
    times = {"torch_topk": [], "compiled": []}
    for _ in range(rounds):
        for name, bias in (("torch_topk", topk_bias), ("compiled", compiled_bias)):
            with mock.patch.object(kwta_module, "kwta_bias", bias):
                start = time.process_time()
                model.train(gradient_steps=gradient_steps, batch_size=128)
                times[name].append((time.process_time() - start) / gradient_steps)
    med = {name: float(np.median(t)) for name, t in times.items()}
    return dict(
        task="sb3_kwta/MountainCar-v0",
        batch_size=128,
        n_hidden=2604,
        gradient_steps_per_round=gradient_steps,
        cpu_ms_torch_topk=med["torch_topk"] * 1e3,
        cpu_ms_compiled=med["compiled"] * 1e3,
        speedup=med["torch_topk"] / med["compiled"],
    )


#: The study's DQN-kWTA settings (hyperparams/dqn.yml with the paper's network, control.py's budgets).
STUDY_DQN_KWTA = {
    "sb3_kwta/MountainCar-v0": dict(
        learning_rate=0.004,
        batch_size=128,
        buffer_size=10_000,
        learning_starts=1000,
        gamma=0.98,
        target_update_interval=600,
        train_freq=16,
        gradient_steps=8,
        policy_kwargs=dict(net="kwta", n_hidden=2604, k_ratio=0.1, n_bins=60, optimizer_class=th.optim.Adam),
    ),
    "sb3_kwta/Acrobot-v0": dict(
        learning_rate=0.00063,
        batch_size=128,
        buffer_size=50_000,
        learning_starts=0,
        gamma=0.99,
        target_update_interval=250,
        train_freq=4,
        gradient_steps=-1,
        policy_kwargs=dict(net="kwta", n_hidden=8400, k_ratio=0.1, n_bins=20, optimizer_class=th.optim.Adam),
    ),
}
STUDY_BUDGETS = {"sb3_kwta/MountainCar-v0": (120_000, 500_000), "sb3_kwta/Acrobot-v0": (100_000, 500_000)}


def dqn_kwta_run_cost(steps: dict[str, int]) -> list[dict]:
    """CPU seconds per env step of the study's DQN-kWTA while it learns (past learning_starts),
    and what the zoo's budget and 5e5 steps cost per seed at that rate."""
    rows = []
    for env_id, kwargs in STUDY_DQN_KWTA.items():
        model = DQN(KWTAPolicy, make_vec_env(env_id, 1, seed=0), seed=0, **kwargs)
        model.learn(max(kwargs["learning_starts"], 200))
        start = time.process_time()
        model.learn(steps[env_id], reset_num_timesteps=False)
        per_step = (time.process_time() - start) / steps[env_id]
        zoo, long = STUDY_BUDGETS[env_id]
        rows.append(
            dict(
                env_id=env_id,
                steps_measured=steps[env_id],
                cpu_ms_per_env_step=per_step * 1e3,
                cpu_hours_zoo_budget=per_step * zoo / 3600,
                cpu_hours_5e5=per_step * long / 3600,
            )
        )
        print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", default=str(HERE / "results" / "kwta_selection.json"))
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    compiled_bias(th.zeros(2, 600), 60)  # compile (or load) the selection before any timing
    result = dict(
        command="python benchmarks/kwta_selection.py",
        machine=dict(
            platform=platform.platform(),
            cpu_count=os.cpu_count(),
            load_average_at_start=os.getloadavg(),
            torch=th.__version__,
            torch_threads=th.get_num_threads(),
        ),
        selection=selection(args.rounds),
        dqn_kwta_gradient_step=dqn_gradient_step(args.rounds, gradient_steps=100),
        dqn_kwta_run_cost=dqn_kwta_run_cost({"sb3_kwta/MountainCar-v0": 3000, "sb3_kwta/Acrobot-v0": 800}),
    )
    print(result["dqn_kwta_gradient_step"])
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
