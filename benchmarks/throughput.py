"""Throughput of SARSA.learn() against SB3's DQN and a bare numpy/torch loop (issue 5).

For each task (puddle world, mountain car, acrobot) with the paper's network sizes:

- ``sarsa``: ``SARSA(...).learn(N)`` env steps/s, nets linear/regular/kwta, n_envs 1 and 16
  (on :func:`sb3_kwta.envs.vec_env.make_vec_env`);
- ``dqn``: SB3 ``DQN("MlpPolicy")`` with the zoo-derived settings of ``hyperparams/dqn.yml``
  (on the same VecEnv, n_envs 1);
- ``bare``: the same SARSA arithmetic (encode, forward on [s; s'], a', TD error, weight
  change) in plain numpy and in plain torch, no SB3 and no Gymnasium: observations are
  drawn in advance from the observation box, so the loop is the arithmetic alone.

All speed measurements run in this one process, one after another, round-robin over
the configurations for ``--reps`` repetitions (so a load change on a shared machine
hits every configuration alike); the median is reported. Peak memory is measured
separately, one subprocess per configuration: the process's peak resident set size
(Linux ``VmHWM``, reset after the imports) minus its size after the imports, over the
model's construction and a short run.

Time to solve (puddle world): env steps and training wall-clock time until the greedy
policy first succeeds from >= 99 % of the grid starts outside the puddles
(:func:`sb3_kwta.analysis.evaluation.evaluate_puddle_world`), checked every 1000
episodes, for SARSA-kWTA (with the paper's epsilon schedule) and DQN, median over seeds.

Targets (issue 5): SARSA n_envs=1 >= 5x DQN's steps/s on every task; >= 0.5x the bare
loop; n_envs=16 >= 6x the agent-steps/s of n_envs=1 in puddle world. For every SARSA
configuration that misses the bare-loop target, ``learn()`` is profiled (cProfile) and
its time split into the environment step, the forward pass, the update, the
epsilon-greedy draws, the callback hand-off and the loop's own code: the JSON's
``targets`` and ``profiles`` sections.

Writes ``benchmarks/results/throughput.json`` and the table in ``benchmarks/README.md``.

    python benchmarks/throughput.py            # full run
    python benchmarks/throughput.py --quick    # a few minutes
    python benchmarks/throughput.py --targets-only   # re-profile the misses of the existing JSON
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml

import sb3_kwta  # noqa: F401  (registers the envs)
from sb3_kwta import SARSA, DivergenceError
from sb3_kwta.envs.vec_env import make_vec_env

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: The paper's network sizes and learning rates (section "Results", hyperparams/sarsa.yml).
TASKS: dict[str, dict[str, Any]] = {
    "sb3_kwta/PuddleWorld-v0": dict(n_bins=20, n_hidden=220, k=22, learning_rate=0.005),
    "sb3_kwta/MountainCar-v0": dict(n_bins=60, n_hidden=2604, k=260, learning_rate=0.001),
    "sb3_kwta/Acrobot-v0": dict(n_bins=20, n_hidden=8400, k=840, learning_rate=0.0001),
}
NETS = ("linear", "regular", "kwta")

#: Used only if hyperparams/dqn.yml is missing: RL-Zoo's tuned DQN settings
#: (rl-baselines3-zoo hyperparams/dqn.yml, MountainCar-v0 and Acrobot-v1).
_ZOO_MOUNTAIN_CAR = dict(
    learning_rate=4e-3, batch_size=128, buffer_size=10000, learning_starts=1000, gamma=0.98,
    target_update_interval=600, train_freq=16, gradient_steps=8, exploration_fraction=0.2,
    exploration_final_eps=0.07, policy_kwargs=dict(net_arch=[256, 256]),
)
_ZOO_ACROBOT = dict(
    learning_rate=6.3e-4, batch_size=128, buffer_size=50000, learning_starts=0, gamma=0.99,
    target_update_interval=250, train_freq=4, gradient_steps=-1, exploration_fraction=0.12,
    exploration_final_eps=0.1, policy_kwargs=dict(net_arch=[256, 256]),
)
_DQN_FALLBACK = {
    "sb3_kwta/PuddleWorld-v0": _ZOO_MOUNTAIN_CAR,
    "sb3_kwta/MountainCar-v0": _ZOO_MOUNTAIN_CAR,
    "sb3_kwta/Acrobot-v0": _ZOO_ACROBOT,
}
_DQN_KEYS = (
    "learning_rate", "batch_size", "buffer_size", "learning_starts", "gamma", "target_update_interval",
    "train_freq", "gradient_steps", "exploration_fraction", "exploration_final_eps", "policy_kwargs",
)


def dqn_settings(env_id: str) -> tuple[dict[str, Any], dict[str, Any], str]:
    """DQN keyword arguments, env kwargs and where they come from."""
    path = ROOT / "hyperparams" / "dqn.yml"
    if path.exists():
        entry = yaml.safe_load(path.read_text())[env_id]
        kwargs = {key: entry[key] for key in _DQN_KEYS if key in entry}
        if isinstance(kwargs.get("policy_kwargs"), str):
            kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"], {"dict": dict})  # zoo format
        return kwargs, dict(entry.get("env_kwargs") or {}), "hyperparams/dqn.yml"
    return dict(_DQN_FALLBACK[env_id]), {}, "RL-Zoo dqn.yml (fallback in benchmarks/throughput.py)"


# ----------------------------------------------------------------------------- bare loop
class BareNumpy:
    """One SARSA step of the paper's network in plain numpy (one env, closed-form gradient)."""

    def __init__(self, low, high, n_bins, n_hidden, k, net, n_actions, lr, rng):
        centres = [np.linspace(lo, hi, n_bins + 1) for lo, hi in zip(low, high)]
        sigma = [np.full(n_bins + 1, (hi - lo) / n_bins) for lo, hi in zip(low, high)]
        self.var = np.repeat(np.arange(len(low)), n_bins + 1)
        self.c = np.concatenate(centres).astype(np.float32)
        self.inv = (0.5 / np.concatenate(sigma) ** 2).astype(np.float32)
        n_in = self.c.size
        u = lambda *shape: rng.uniform(-0.05, 0.05, shape).astype(np.float32)  # noqa: E731
        self.net, self.k, self.lr = net, k, lr
        n_feat = n_in if net == "linear" else n_hidden
        self.W1, self.b1 = (u(n_hidden, n_in), u(n_hidden)) if net != "linear" else (None, None)
        self.W2, self.b2 = u(n_actions, n_feat), u(n_actions)

    def forward(self, s2):
        x = np.exp(-((s2.take(self.var, axis=1) - self.c) ** 2) * self.inv)
        x[x < 1e-20] = 0.0  # as the fast path: products would be subnormal (slow) and change nothing
        if self.net == "linear":
            return x, None, x @ self.W2.T + self.b2
        eta = x @ self.W1.T + self.b1
        if self.net == "kwta":
            n, k = eta.shape[1], self.k
            top = np.partition(eta, n - k - 1, axis=1)
            e_k1, e_k = top[:, n - k - 1 : n - k], top[:, n - k :].min(1, keepdims=True)
            eta = eta - (e_k - 0.25 * (e_k - e_k1)) - 1.0
        h = 1.0 / (1.0 + np.exp(-eta))
        return x, h, h @ self.W2.T + self.b2

    def update(self, x, h, a, step):
        if h is None:
            self.W2[a] += step * x[0]
        else:
            err_h = step * self.W2[a] * h[0] * (1.0 - h[0])
            self.W2[a] += step * h[0]
            self.W1 += np.outer(err_h, x[0])
            self.b1 += err_h
        self.b2[a] += step


class BareTorch(BareNumpy):
    """The same in plain torch tensors (in-place ``addr_`` for the rank-one update)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for name in ("c", "inv", "W1", "b1", "W2", "b2"):
            value = getattr(self, name)
            setattr(self, name, None if value is None else th.from_numpy(value))
        self.var = th.from_numpy(self.var)

    @th.no_grad()
    def forward(self, s2):
        s2 = th.from_numpy(s2)
        x = th.exp(-((s2.index_select(1, self.var) - self.c) ** 2) * self.inv).contiguous()
        x[x < 1e-20] = 0.0
        if self.net == "linear":
            return x, None, th.addmm(self.b2, x, self.W2.T).numpy()
        eta = th.addmm(self.b1, x, self.W1.T)
        if self.net == "kwta":
            top = th.topk(eta, self.k + 1, dim=1).values
            e_k, e_k1 = top[:, self.k - 1 : self.k], top[:, self.k : self.k + 1]
            eta = eta - (e_k - 0.25 * (e_k - e_k1)) - 1.0
        h = th.sigmoid(eta)
        return x, h, th.addmm(self.b2, h, self.W2.T).numpy()

    @th.no_grad()
    def update(self, x, h, a, step):
        step = float(step)
        if h is None:
            self.W2[a].add_(x[0], alpha=step)
        else:
            err_h = self.W2[a] * h[0] * (1.0 - h[0]) * step
            self.W2[a].add_(h[0], alpha=step)
            self.W1.addr_(err_h, x[0])
            self.b1.add_(err_h)
        self.b2[a] += step


def bare_loop(kind: str, env_id: str, net: str, n_steps: int, seed: int = 0) -> float:
    """Env steps/s of the bare SARSA arithmetic on ``n_steps`` pre-drawn observations."""
    import gymnasium as gym

    env = gym.make(env_id).unwrapped  # only for the observation box; not used in the loop
    low, high = env.observation_space.low.astype(np.float64), env.observation_space.high.astype(np.float64)
    n_actions = env.action_space.n
    cfg = TASKS[env_id]
    rng = np.random.default_rng(seed)
    cls = BareNumpy if kind == "numpy" else BareTorch
    model = cls(low, high, cfg["n_bins"], cfg["n_hidden"], cfg["k"], net, n_actions, cfg["learning_rate"], rng)
    states = rng.uniform(low, high, size=(4096, len(low))).astype(np.float32)
    gamma, eps = 0.99, 0.1
    a = 0
    start = time.perf_counter()
    for t in range(n_steps):
        i = t % 4095
        x, h, q = model.forward(states[i : i + 2])  # [s; s'], one pass
        a_next = int(rng.integers(n_actions)) if rng.random() < eps else int(q[1].argmax())
        delta = -1.0 + gamma * q[1, a_next] - q[0, a]
        model.update(x, h, a, cfg["learning_rate"] * delta)
        a = a_next
    return n_steps / (time.perf_counter() - start)


# ------------------------------------------------------------------------ SB3 configs
def make_model(algo: str, env_id: str, net: str | None, n_envs: int, seed: int = 0):
    if algo == "sarsa":
        cfg = TASKS[env_id]
        venv = make_vec_env(env_id, n_envs, seed=seed)
        # one update sums the errors of all envs (Algorithm 1 with n_envs > 1): alpha / n_envs keeps
        # the step of the paper's alpha (with alpha itself the Regular net diverges at n_envs 16)
        return SARSA(
            "KWTAPolicy", venv, learning_rate=cfg["learning_rate"] / n_envs, seed=seed,
            policy_kwargs=dict(net=net, n_bins=cfg["n_bins"], n_hidden=cfg["n_hidden"], k=cfg["k"]),
        )
    from stable_baselines3 import DQN

    kwargs, env_kwargs, _ = dqn_settings(env_id)
    venv = make_vec_env(env_id, n_envs, seed=seed, env_kwargs=env_kwargs)
    return DQN("MlpPolicy", venv, seed=seed, **kwargs)


def warm_up(model, algo: str, n_steps: int) -> None:
    # DQN: past learning_starts, so every timed step includes its gradient steps
    extra = getattr(model, "learning_starts", 0) if algo == "dqn" else 0
    model.learn(n_steps + extra)


def timed_learn(model, n_steps: int) -> float:
    start = time.perf_counter()
    model.learn(n_steps, reset_num_timesteps=False)
    return n_steps / (time.perf_counter() - start)


def configurations(tasks: list[str]) -> list[dict[str, Any]]:
    configs = []
    for env_id in tasks:
        for net in NETS:
            for n_envs in (1, 16):
                configs.append(dict(kind="sarsa", env_id=env_id, net=net, n_envs=n_envs))
        configs.append(dict(kind="dqn", env_id=env_id, net="mlp", n_envs=1))
        for net in NETS:
            for backend in ("numpy", "torch"):
                configs.append(dict(kind=f"bare_{backend}", env_id=env_id, net=net, n_envs=1))
    return configs


def n_steps_of(config: dict[str, Any], args) -> int:
    if config["kind"] == "dqn":
        return args.dqn_steps
    if config["kind"].startswith("bare"):
        return args.bare_steps
    return args.steps * (4 if config["n_envs"] > 1 else 1)


def measure_speeds(configs, args) -> None:
    models = {}
    for rep in range(args.reps):
        for i, config in enumerate(configs):
            n = n_steps_of(config, args)
            if config["kind"].startswith("bare"):
                speed = bare_loop(config["kind"][5:], config["env_id"], config["net"], n, seed=rep)
            else:
                try:
                    if i not in models:
                        models[i] = make_model(config["kind"], config["env_id"], config["net"], config["n_envs"])
                        warm_up(models[i], config["kind"], max(200, n // 10))
                    speed = timed_learn(models[i], n)
                except DivergenceError as error:  # recorded, and a fresh model next repetition
                    speed = float("nan")
                    config.setdefault("errors", []).append(str(error))
                    models.pop(i, None)
            config.setdefault("steps_per_s_reps", []).append(speed)
            print(f"rep {rep} {config['kind']:11s} {config['env_id']:24s} {config['net']:7s} "
                  f"n_envs={config['n_envs']:2d} {speed:9.0f} steps/s", flush=True)
    for config in configs:
        finite = [v for v in config["steps_per_s_reps"] if v == v]
        config["steps_per_s"] = statistics.median(finite) if finite else float("nan")
        config["vec_steps_per_s"] = config["steps_per_s"] / config["n_envs"]  # VecEnv.step calls/s


def _status_mib(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024  # kB
    raise KeyError(field)


def memory_child(config: dict[str, Any], n_steps: int, threads: int) -> dict[str, float]:
    """Peak RSS of this process during one configuration's construction and a short run.

    Linux: writing 5 to /proc/self/clear_refs resets the peak (VmHWM) to the current RSS,
    so the import-time peak of torch does not mask the run's own.
    """
    th.set_num_threads(threads)
    Path("/proc/self/clear_refs").write_text("5")
    before = _status_mib("VmRSS")
    if config["kind"].startswith("bare"):
        bare_loop(config["kind"][5:], config["env_id"], config["net"], n_steps)
    else:
        model = make_model(config["kind"], config["env_id"], config["net"], config["n_envs"])
        warm_up(model, config["kind"], n_steps)
    peak = _status_mib("VmHWM")
    return dict(peak_rss_mib=peak, peak_rss_increase_mib=peak - before)


def measure_memory(configs, args) -> None:
    for config in configs:
        spec = json.dumps({k: config[k] for k in ("kind", "env_id", "net", "n_envs")})
        out = subprocess.run(
            [sys.executable, __file__, "--_memory-child", spec, "--memory-steps", str(args.memory_steps),
             "--torch-threads", str(args.torch_threads)],
            capture_output=True, text=True, check=True,
        )
        config.update(json.loads(out.stdout.strip().splitlines()[-1]))
        print(f"memory {config['kind']:11s} {config['env_id']:24s} {config['net']:7s} n_envs={config['n_envs']:2d} "
              f"+{config['peak_rss_increase_mib']:.1f} MiB", flush=True)


# ----------------------------------------------------------------------- time to solve
def time_to_solve(algo: str, seed: int, max_episodes: int, max_seconds: float, check_every: int) -> dict[str, Any]:
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from sb3_kwta.analysis.evaluation import evaluate_puddle_world
    from sb3_kwta.analysis.optimum import puddle_world_optimum
    from sb3_kwta.callbacks import PuddleWorldEpsilon

    env_id = "sb3_kwta/PuddleWorld-v0"
    model = make_model(algo, env_id, "kwta" if algo == "sarsa" else None, 1, seed=seed)
    optimum = puddle_world_optimum(gamma=model.gamma)

    class Solved(BaseCallback):
        def __init__(self):
            super().__init__()
            self.episodes, self.eval_seconds, self.result = 0, 0.0, None
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            self.episodes += int(np.sum(self.locals["dones"]))
            if self.episodes >= (self.n_checks + 1) * check_every:
                t = time.perf_counter()
                success = evaluate_puddle_world(self.model, optimum=optimum)["success_rate"]
                self.eval_seconds += time.perf_counter() - t
                train_seconds = time.perf_counter() - self.t0 - self.eval_seconds
                self.history.append((self.episodes, self.num_timesteps, round(train_seconds, 2), success))
                if success >= 0.99:
                    self.result = dict(episodes=self.episodes, env_steps=self.num_timesteps,
                                       train_seconds=train_seconds)
                    return False
            return self.episodes < max_episodes and time.perf_counter() - self.t0 - self.eval_seconds < max_seconds

        n_checks = property(lambda self: len(self.history))
        history: list

    solved = Solved()
    solved.history = []
    callbacks = [solved] + ([PuddleWorldEpsilon()] if algo == "sarsa" else [])
    model.learn(10**9, callback=CallbackList(callbacks))
    return dict(seed=seed, reached=solved.result is not None, **(solved.result or {}),
                checks=solved.history, episodes_run=solved.episodes)


def measure_time_to_solve(args) -> dict[str, Any]:
    results = {}
    for algo in ("sarsa", "dqn"):
        runs = []
        for seed in range(args.solve_seeds):
            run = time_to_solve(algo, seed, args.solve_max_episodes, args.solve_max_seconds, 1000)
            print(f"solve {algo} seed {seed}: {'reached' if run['reached'] else 'not reached'} "
                  f"{run.get('env_steps', '')} steps {run.get('train_seconds', '')} s", flush=True)
            runs.append(run)
        reached = [r for r in runs if r["reached"]]
        summary: dict[str, Any] = dict(runs=runs, n_reached=len(reached), n_seeds=len(runs))
        if len(reached) * 2 > len(runs):  # a median over all seeds exists only if most reached
            key = lambda r, k: r[k] if r["reached"] else float("inf")  # noqa: E731
            summary["median_env_steps"] = statistics.median(key(r, "env_steps") for r in runs)
            summary["median_train_seconds"] = statistics.median(key(r, "train_seconds") for r in runs)
        else:
            summary["median_env_steps"] = summary["median_train_seconds"] = "not reached within budget"
        results[algo] = summary
    results["budget"] = dict(max_episodes=args.solve_max_episodes, max_train_seconds=args.solve_max_seconds,
                             check_every_episodes=1000, success_threshold=0.99)
    return results


# ------------------------------------------------------------------------------ report
def ratios(configs) -> list[dict[str, Any]]:
    def get(kind, env_id, net, n_envs=1):
        return next(c["steps_per_s"] for c in configs
                    if (c["kind"], c["env_id"], c["net"], c["n_envs"]) == (kind, env_id, net, n_envs))

    rows = []
    for env_id in dict.fromkeys(c["env_id"] for c in configs):
        dqn = get("dqn", env_id, "mlp")
        for net in NETS:
            one, sixteen = get("sarsa", env_id, net, 1), get("sarsa", env_id, net, 16)
            bare = max(get("bare_numpy", env_id, net), get("bare_torch", env_id, net))
            rows.append(dict(
                env_id=env_id, net=net,
                sarsa_over_dqn=one / dqn,
                sarsa_over_bare=one / bare,
                agent_steps_16_over_1=sixteen / one,  # steps/s of n_envs 16 count the steps of all envs
            ))
    return rows


TARGETS = (
    # (ratio key, threshold, tasks it applies to, what it says)
    ("sarsa_over_dqn", 5.0, None, "SARSA (n_envs=1) >= 5x DQN's steps/s"),
    ("sarsa_over_bare", 0.5, None, "SARSA (n_envs=1) >= 0.5x the bare loop"),
    ("agent_steps_16_over_1", 6.0, ("sb3_kwta/PuddleWorld-v0",), "n_envs=16 >= 6x the agent-steps/s of n_envs=1"),
)

#: Where learn()'s time goes: cumulative time of these functions (by name), the rest is the loop itself.
PROFILE_PARTS = {
    "env step (VecEnv.step: dynamics, infos, episode stats)": ("step",),
    "forward pass (encode, hidden layer, Q head)": ("q_values_with_cache",),
    "weight update (closed form)": ("td_update",),
    "epsilon-greedy draws": ("_epsilon_greedy",),
    "callback hand-off (locals(), on_step)": ("update_locals", "on_step"),
    "episode-end bookkeeping (info buffer, logs)": ("_update_info_buffer", "dump_logs"),
}


def check_targets(ratio_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for key, threshold, tasks, text in TARGETS:
        for r in ratio_rows:
            if tasks is None or r["env_id"] in tasks:
                rows.append(dict(target=text, env_id=r["env_id"], net=r["net"], ratio=r[key],
                                 threshold=threshold, met=bool(r[key] >= threshold)))
    return rows


def profile_learn(env_id: str, net: str, n_steps: int) -> dict[str, Any]:
    """Split ``SARSA.learn(n_steps)`` (n_envs=1) into :data:`PROFILE_PARTS` with cProfile."""
    model = make_model("sarsa", env_id, net, 1)
    warm_up(model, "sarsa", max(200, n_steps // 10))
    profiler = cProfile.Profile()
    profiler.enable()
    model.learn(n_steps, reset_num_timesteps=False)
    profiler.disable()
    stats = pstats.Stats(profiler).stats  # (file, line, name) -> (cc, nc, tottime, cumtime, callers)

    def cumulative(names: tuple[str, ...], called_from_learn: bool = True) -> float:
        total = 0.0
        for (_, _, name), (_, _, _, cum, callers) in stats.items():
            if name in names and (not called_from_learn or any(c[2] == "learn" for c in callers)):
                total += cum
        return total

    learn = cumulative(("learn",), called_from_learn=False)
    parts = {part: cumulative(names) / learn for part, names in PROFILE_PARTS.items()}
    parts["the loop's own code (TD error, finite check, episode sums)"] = 1.0 - sum(parts.values())
    return dict(env_id=env_id, net=net, n_steps=n_steps, profiled_seconds=learn,
                shares={k: round(v, 3) for k, v in parts.items()},
                note="cProfile adds a similar cost to every Python call, so shares are indicative")


def explain(profile: dict[str, Any]) -> str:
    shares = profile["shares"]
    arithmetic = sum(v for k, v in shares.items() if k.startswith(("forward", "weight")))
    others = ", ".join(f"{k.split(' (')[0]} {v:.0%}" for k, v in shares.items() if not k.startswith(("forward", "weight")))
    return (f"forward pass + update {arithmetic:.0%} of learn(); {others}. The bare loop runs on pre-drawn "
            "observations, so the environment's own dynamics and SB3's VecEnv/info/callback contract are "
            "what it does not pay")


def add_targets_and_profiles(result: dict[str, Any], profile_steps: int) -> None:
    result["targets"] = check_targets(result["ratios"])
    missed = [t for t in result["targets"] if not t["met"] and "bare" in t["target"]]
    result["profiles"] = []
    for t in missed:
        prof = profile_learn(t["env_id"], t["net"], profile_steps)
        prof["explanation"] = explain(prof)
        t["explanation"] = prof["explanation"]
        result["profiles"].append(prof)
        print(f"profile {t['env_id']} {t['net']}: {prof['explanation']}", flush=True)
    for t in result["targets"]:
        if not t["met"] and "explanation" not in t:
            t["explanation"] = "not profiled: see benchmarks/README.md"


def machine(threads: int) -> dict[str, Any]:
    return dict(
        platform=platform.platform(), processor=platform.processor() or platform.machine(),
        python=platform.python_version(), cpu_count=os.cpu_count(),
        load_average_at_start=os.getloadavg(), torch=th.__version__, numpy=np.__version__,
        torch_threads=threads,
    )


def write_readme(result: dict[str, Any], path: Path) -> None:
    def fmt(v):
        return f"{v:,.0f}" if isinstance(v, float) else str(v)

    speeds = {(c["kind"], c["env_id"], c["net"], c["n_envs"]): c for c in result["measurements"]}
    lines = [
        "# Benchmarks", "",
        "Generated by `benchmarks/throughput.py` from `results/throughput.json`; do not edit by hand.", "",
        f"Command: `{result['command']}`  ", f"Machine: {result['machine']['platform']}, "
        f"{result['machine']['cpu_count']} CPUs, torch {result['machine']['torch']} "
        f"({result['machine']['torch_threads']} threads), numpy {result['machine']['numpy']}, "
        f"load average at start {tuple(round(x, 1) for x in result['machine']['load_average_at_start'])}.", "",
        "Env steps/s (median of repetitions, all measured round-robin in one process; "
        "n_envs 16 counts the steps of all envs). Peak memory: increase of the peak RSS of a "
        "subprocess per configuration during a short run.", "",
        "| task | net | SARSA n=1 | SARSA n=16 | bare numpy | bare torch | DQN | "
        "SARSA/DQN (>= 5) | SARSA/bare (>= 0.5) | n=16/n=1 (>= 6 puddle) | peak MiB SARSA n=1 / DQN |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in result["ratios"]:
        e, n = row["env_id"], row["net"]
        dqn = speeds[("dqn", e, "mlp", 1)]
        s1 = speeds[("sarsa", e, n, 1)]
        mem = f"{s1.get('peak_rss_increase_mib', float('nan')):.0f} / {dqn.get('peak_rss_increase_mib', float('nan')):.0f}"
        lines.append(
            f"| {e.split('/')[1]} | {n} | {fmt(s1['steps_per_s'])} | {fmt(speeds[('sarsa', e, n, 16)]['steps_per_s'])} "
            f"| {fmt(speeds[('bare_numpy', e, n, 1)]['steps_per_s'])} | {fmt(speeds[('bare_torch', e, n, 1)]['steps_per_s'])} "
            f"| {fmt(dqn['steps_per_s'])} | {row['sarsa_over_dqn']:.1f} | {row['sarsa_over_bare']:.2f} "
            f"| {row['agent_steps_16_over_1']:.1f} | {mem} |"
        )
    if result.get("targets"):
        lines += ["", "Targets (ratios measured in this one run):", "",
                  "| target | task | net | ratio | met | where the time goes (cProfile of learn(), n_envs=1) |",
                  "|---|---|---|---|---|---|"]
        for t in result["targets"]:
            lines.append(f"| {t['target']} | {t['env_id'].split('/')[1]} | {t['net']} | {t['ratio']:.2f} "
                         f"| {'yes' if t['met'] else '**no**'} | {t.get('explanation', '')} |")
    solve = result.get("time_to_solve")
    if solve:
        lines += ["", "Time to solve puddle world (greedy success >= 99 % of the non-puddle grid starts, "
                  "checked every 1000 episodes; median over seeds; training time excludes the checks):", "",
                  "| agent | reached | median env steps | median training seconds |", "|---|---|---|---|"]
        for algo, name in (("sarsa", "SARSA-kWTA"), ("dqn", "DQN MlpPolicy")):
            s = solve[algo]
            lines.append(f"| {name} | {s['n_reached']}/{s['n_seeds']} | {fmt(s['median_env_steps'])} "
                         f"| {s['median_train_seconds'] if isinstance(s['median_train_seconds'], str) else round(s['median_train_seconds'], 1)} |")
        b = solve["budget"]
        lines.append(f"\nBudget per run: {b['max_episodes']} episodes or {b['max_train_seconds']} s of training.")
    path.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="SARSA env steps per measurement (x4 for n_envs 16)")
    parser.add_argument("--dqn-steps", type=int, default=2000, help="DQN env steps per measurement")
    parser.add_argument("--bare-steps", type=int, default=5000, help="bare-loop steps per measurement")
    parser.add_argument("--reps", type=int, default=3, help="repetitions (median reported)")
    parser.add_argument("--memory-steps", type=int, default=2000, help="steps of each memory run")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch.set_num_threads for the whole run")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--solve-seeds", type=int, default=3)
    parser.add_argument("--solve-max-episodes", type=int, default=20000)
    parser.add_argument("--solve-max-seconds", type=float, default=120.0)
    parser.add_argument("--no-memory", action="store_true")
    parser.add_argument("--no-solve", action="store_true")
    parser.add_argument("--quick", action="store_true", help="small N, 3 reps, 1 solve seed with a small budget")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "throughput.json")
    parser.add_argument("--readme", type=Path, default=HERE / "README.md")
    parser.add_argument("--profile-steps", type=int, default=20000, help="steps of each profiled learn()")
    parser.add_argument("--targets-only", action="store_true",
                        help="keep the measurements of --out; only recheck the targets and re-profile the misses")
    parser.add_argument("--_memory-child", dest="memory_child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.memory_child:
        print(json.dumps(memory_child(json.loads(args.memory_child), args.memory_steps, args.torch_threads)))
        return
    if args.quick:
        args.steps, args.dqn_steps, args.bare_steps, args.reps = 1000, 400, 1000, 3
        args.memory_steps, args.solve_seeds = 500, 1
        args.solve_max_episodes, args.solve_max_seconds = 3000, 60.0
    th.set_num_threads(args.torch_threads)
    if args.targets_only:
        result = json.loads(args.out.read_text())
        add_targets_and_profiles(result, args.profile_steps)
        result["profiles_load_average"] = os.getloadavg()
        args.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
        write_readme(result, args.readme)
        print(f"wrote {args.out} and {args.readme}")
        return
    command = "python benchmarks/throughput.py " + " ".join(sys.argv[1:] if argv is None else argv)
    result: dict[str, Any] = dict(command=command.strip(), machine=machine(args.torch_threads),
                                  dqn_settings={e: dqn_settings(e) for e in args.tasks})
    configs = configurations(args.tasks)
    measure_speeds(configs, args)
    if not args.no_memory:
        measure_memory(configs, args)
    result["measurements"] = configs
    result["ratios"] = ratios(configs)
    result["memory_method"] = (
        "one subprocess per configuration: peak RSS (VmHWM, reset after the imports via /proc/self/clear_refs) "
        "minus RSS after the imports, over model construction and a --memory-steps run"
    )
    add_targets_and_profiles(result, args.profile_steps)
    if not args.no_solve:
        result["time_to_solve"] = measure_time_to_solve(args)
    result["machine"]["load_average_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
    write_readme(result, args.readme)
    print(f"wrote {args.out} and {args.readme}")


if __name__ == "__main__":
    main()
