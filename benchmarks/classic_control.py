"""SARSA's speed on Gymnasium's CartPole-v1, MountainCar-v0 and Acrobot-v1 (issue 24).

For each task and network (``KWTAPolicy``'s default sizes: 220 hidden units, 10 % winners), the
env steps per CPU second of:

- ``python``: ``SARSA(engine="python")`` on SB3's own stack (``DummyVecEnv`` over ``Monitor``
  over ``gym.make``): what ``SARSA("KWTAPolicy", "CartPole-v1")`` ran before these tasks had a
  compiled step;
- ``generic``: ``SARSA(engine="auto")`` on the same SB3 stack, which the compiled step does not
  take over: the generic compiled engine (the env steps in Python through the ``DummyVecEnv``,
  the rest of each step compiled), what any env a user brings gets;
- ``compiled``: ``SARSA("KWTAPolicy", env_id)`` as a user writes it (``engine="auto"``, which now
  takes the compiled engine);
- ``compiled_eval``: the same with SB3's ``EvalCallback`` every 5 % of the budget (5 episodes);
  the CPU seconds of the evaluations themselves are taken out, so this is the training rate;
- ``bare``: the engine's compiled stretch as one call through every episode end (the kernel resets
  the envs from their own generators and draws the first actions): SARSA with no Python at all,
  the limit for this arithmetic;
- ``dqn``: SB3's ``DQN("MlpPolicy")`` with rl_zoo3's tuned settings for the task.

Speeds are medians over ``--reps`` round-robin repetitions (the machine is shared: compare the
ratios, measured in the same run). Writes ``benchmarks/results/classic_control.json`` and prints
a Markdown table.

    python benchmarks/classic_control.py            # about 10 CPU minutes
    python benchmarks/classic_control.py --quick
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3 import DQN
from stable_baselines3.common import callbacks as sb3_callbacks
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta import SARSA
from sb3_kwta.engine import CompiledEngine
from sb3_kwta.engine_loops import DIVERGED, N_EPISODE_COLUMNS, run_steps
from sb3_kwta.expressions import parse_expression

HERE = Path(__file__).resolve().parent
TASKS = ("CartPole-v1", "MountainCar-v0", "Acrobot-v1")
NETS = ("linear", "regular", "kwta")
MODES = ("python", "generic", "compiled", "compiled_eval", "bare", "dqn")
#: env steps per measurement (the slow modes take fewer)
STEPS = {"python": 10_000, "generic": 30_000, "compiled": 60_000, "compiled_eval": 60_000, "bare": 60_000, "dqn": 5_000}
EPSILON = 0.1


def sarsa(env, engine: str, net: str, seed: int) -> SARSA:
    return SARSA(
        "KWTAPolicy",
        env,
        engine=engine,
        seed=seed,
        exploration_initial_eps=EPSILON,
        exploration_final_eps=EPSILON,
        policy_kwargs=dict(net=net),
    )


def zoo_dqn(env_id: str, seed: int) -> DQN:
    """DQN with rl_zoo3's tuned hyperparameters for the task (``rl_zoo3/hyperparams/dqn.yml``)."""
    import rl_zoo3

    entry = yaml.safe_load((Path(rl_zoo3.__file__).parent / "hyperparams" / "dqn.yml").read_text())[env_id]
    kwargs = {k: v for k, v in entry.items() if k not in ("n_timesteps", "policy", "env_wrapper", "normalize")}
    if isinstance(kwargs.get("policy_kwargs"), str):  # the zoo's "dict(net_arch=[256, 256])"
        kwargs["policy_kwargs"] = parse_expression(kwargs["policy_kwargs"])
    return DQN("MlpPolicy", env_id, seed=seed, **kwargs)


class _EvaluationClock:
    """CPU seconds spent inside ``evaluate_policy`` (EvalCallback calls it through its module)."""

    def __init__(self) -> None:
        self.seconds, self._original = 0.0, sb3_callbacks.evaluate_policy

    def __enter__(self) -> _EvaluationClock:
        def timed(*args, **kwargs):
            start = time.process_time()
            try:
                return self._original(*args, **kwargs)
            finally:
                self.seconds += time.process_time() - start

        sb3_callbacks.evaluate_policy = timed
        return self

    def __exit__(self, *exc) -> None:
        sb3_callbacks.evaluate_policy = self._original


def bare_rate(env_id: str, net: str, n_steps: int, seed: int) -> float:
    """Env steps per CPU second of SARSA entirely in compiled code, from a briefly trained model:
    one stretch of the engine's kernel through every episode end (it resets the envs itself)."""
    model = sarsa(env_id, "compiled", net, seed)
    model.learn(2000)
    run = CompiledEngine(model, model.policy.closed_form_net())
    run._load_state(model)

    def stretch(n: int) -> tuple[int, int, int]:
        records = np.zeros((n + 1, N_EPISODE_COLUMNS))
        return run_steps(*run._call_arguments(model, 2**62, n)[:-2], records, n)

    stretch(100)  # compiled (or loaded from numba's cache) and warm
    start = time.process_time()
    done, why, _ = stretch(n_steps)
    return done / (time.process_time() - start) if why != DIVERGED else float("nan")


def learn_rate(env_id: str, mode: str, net: str, n_steps: int, seed: int) -> float:
    """Env steps per CPU second of ``learn(n_steps)`` after a short warm-up (compile, first episodes)."""
    if mode == "dqn":
        model = zoo_dqn(env_id, seed)
    elif mode in ("python", "generic"):
        model = sarsa(
            DummyVecEnv([lambda: Monitor(gym.make(env_id))]), "python" if mode == "python" else "auto", net, seed
        )
    else:
        model = sarsa(env_id, "auto", net, seed)
    model.learn(1000)
    callback = None
    if mode == "compiled_eval":
        callback = EvalCallback(Monitor(gym.make(env_id)), eval_freq=n_steps // 20, n_eval_episodes=5, verbose=0)
    with _EvaluationClock() as clock:
        start = time.process_time()
        model.learn(n_steps, callback=callback, reset_num_timesteps=False)
        seconds = time.process_time() - start - clock.seconds
    if mode.startswith("compiled") or mode == "generic":
        assert model.engine_used == mode.split("_")[0], (env_id, mode, net)
    return n_steps / seconds


def measure(reps: int, quick: bool) -> list[dict[str, Any]]:
    configs = [
        (task, mode, net) for task in TASKS for net in NETS for mode in MODES if not (mode == "dqn" and net != NETS[0])
    ]
    rates: dict[tuple[str, str, str], list[float]] = {config: [] for config in configs}
    for rep in range(reps):
        for task, mode, net in configs:
            n_steps = STEPS[mode] // (5 if quick else 1)
            rate = bare_rate(task, net, n_steps, rep) if mode == "bare" else learn_rate(task, mode, net, n_steps, rep)
            rates[(task, mode, net)].append(rate)
            print(
                f"rep {rep} {task:15s} {mode:14s} {net if mode != 'dqn' else 'mlp':8s} {rate:10.0f} steps/CPU s",
                flush=True,
            )
    rows = []
    for (task, mode, net), values in rates.items():
        rows.append(
            dict(
                task=task,
                mode=mode,
                net=net if mode != "dqn" else "mlp",
                steps_per_cpu_s=statistics.median(values),
                reps=values,
            )
        )
    return rows


def ratio_table(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rate = {(r["task"], r["mode"], r["net"]): r["steps_per_cpu_s"] for r in rows}
    table = []
    for task in TASKS:
        for net in NETS:
            compiled = rate[(task, "compiled", net)]
            table.append(
                dict(
                    task=task,
                    net=net,
                    python=rate[(task, "python", net)],
                    generic=rate[(task, "generic", net)],
                    compiled=compiled,
                    compiled_eval=rate[(task, "compiled_eval", net)],
                    bare=rate[(task, "bare", net)],
                    generic_over_python=rate[(task, "generic", net)] / rate[(task, "python", net)],
                    compiled_over_python=compiled / rate[(task, "python", net)],
                    compiled_over_bare=compiled / rate[(task, "bare", net)],
                    eval_over_compiled=rate[(task, "compiled_eval", net)] / compiled,
                    compiled_over_dqn=compiled / rate[(task, "dqn", "mlp")],
                )
            )
    return table


def markdown(table: list[dict[str, Any]], rows: list[dict[str, Any]]) -> str:
    dqn = {r["task"]: r["steps_per_cpu_s"] for r in rows if r["mode"] == "dqn"}
    lines = [
        "| task | net | Python loop | generic | generic / Python | compiled | compiled / Python | compiled / bare loop "
        "| with EvalCallback / without | compiled / DQN |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in table:
        lines.append(
            f"| {r['task']} | {r['net']} | {r['python']:,.0f} | {r['generic']:,.0f} | {r['generic_over_python']:.1f}x "
            f"| {r['compiled']:,.0f} | {r['compiled_over_python']:.1f}x "
            f"| {r['compiled_over_bare']:.2f} | {r['eval_over_compiled']:.2f} | {r['compiled_over_dqn']:.0f}x |"
        )
    lines.append("")
    lines.append("DQN (zoo settings) steps per CPU second: " + ", ".join(f"{t} {v:,.0f}" for t, v in dqn.items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="a fifth of the steps, one repetition")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "classic_control.json")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    reps = 1 if args.quick else args.reps
    rows = measure(reps, args.quick)
    table = ratio_table(rows)
    result = dict(
        command="python benchmarks/classic_control.py" + (" --quick" if args.quick else ""),
        machine=dict(platform=platform.platform(), processor=platform.processor(), cpus=os.cpu_count()),
        epsilon=EPSILON,
        steps=STEPS,
        rows=rows,
        ratios=table,
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(markdown(table, rows))


if __name__ == "__main__":
    main()
