"""Throughput of SARSA.learn() on both engines, against the learn() of a past commit, SB3's DQN
and bare loops of the same arithmetic (issues 5 and 12).

For each task (puddle world, mountain car, acrobot) with the paper's network sizes and epsilon 0.1:

- ``sarsa_python`` / ``sarsa_compiled``: ``SARSA(..., engine=...).learn(N)``, nets linear/regular/kwta,
  n_envs 1 and 16 (on :func:`sb3_kwta.envs.vec_env.make_vec_env`);
- ``baseline``: ``SARSA.learn(N)`` of the package as it was at ``--baseline-ref`` (default: the
  commit before the compiled engine), exported with ``git archive`` and run in a subprocess in
  each repetition, so "today's learn()" of issue 12 is measured in the same run;
- ``dqn``: SB3 ``DQN("MlpPolicy")`` with the zoo-derived settings of ``hyperparams/dqn.yml``;
- ``bare_compiled``: the engine's compiled stretch (:func:`sb3_kwta.engine_loops.run_steps`) as one
  call through every episode end (the kernel resets the envs and draws the first actions
  itself), no Python at all: the machine's limit for this arithmetic; ``bare_numpy`` /
  ``bare_torch``: the same arithmetic in plain numpy / torch on
  pre-drawn observations.

Speeds are env steps per second of the process's CPU time (``time.process_time``; wall-clock
steps/s are recorded too): on a shared machine the CPU time of a single-threaded loop moves far
less with the load than wall time. All in-process measurements run round-robin over the
configurations for ``--reps`` repetitions; the median is reported. BLAS and OpenMP are limited to
one thread (``OPENBLAS_NUM_THREADS=1`` etc., set before numpy loads): with OpenBLAS's default of
one thread per core, the bare numpy loop's small matrix products ran 9x slower on this 2-core
machine (threads spinning against each other and against other processes). That, and two slow
numpy idioms (``np.outer`` + ``+=`` for the rank-one update, a 2-row ``x @ W1.T``; see
:class:`BareNumpy`), is why the numpy reference once read slower than ``learn()`` itself.

Peak memory: one subprocess per configuration, the process's peak resident set size (Linux
``VmHWM``, reset after the imports) minus its size after the imports. Time to solve (puddle
world): env steps and training time until the greedy policy first succeeds from >= 99 % of the
non-puddle grid starts, checked every 1000 episodes, SARSA-kWTA and DQN, median over seeds.

Targets (issue 12): the compiled engine >= 5x today's learn() (baseline) on puddle world for kWTA and
Regular, >= 20x for Linear; >= 1.6x on mountain car and acrobot for Regular and kWTA; >= 0.8x the
bare compiled loop everywhere. (Issue 5: SARSA >= 5x DQN.) Each miss is profiled (cProfile of
``learn()``): the JSON's ``targets`` and ``profiles``.

Writes ``benchmarks/results/throughput.json`` and the throughput section of ``benchmarks/README.md``.

    python benchmarks/throughput.py            # full run
    python benchmarks/throughput.py --quick    # a few minutes
    python benchmarks/throughput.py --targets-only   # re-profile the misses of the existing JSON
"""

from __future__ import annotations

import os

# One BLAS/OpenMP thread, before numpy loads (see the module docstring).
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import cProfile
import json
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
from numba import typed
from scipy.linalg.blas import sger

import sb3_kwta  # noqa: F401  (registers the envs)
from sb3_kwta import SARSA, DivergenceError
from sb3_kwta.engine_loops import DIVERGED, N_EPISODE_COLUMNS, run_steps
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
    learning_rate=4e-3,
    batch_size=128,
    buffer_size=10000,
    learning_starts=1000,
    gamma=0.98,
    target_update_interval=600,
    train_freq=16,
    gradient_steps=8,
    exploration_fraction=0.2,
    exploration_final_eps=0.07,
    policy_kwargs=dict(net_arch=[256, 256]),
)
_ZOO_ACROBOT = dict(
    learning_rate=6.3e-4,
    batch_size=128,
    buffer_size=50000,
    learning_starts=0,
    gamma=0.99,
    target_update_interval=250,
    train_freq=4,
    gradient_steps=-1,
    exploration_fraction=0.12,
    exploration_final_eps=0.1,
    policy_kwargs=dict(net_arch=[256, 256]),
)
_DQN_FALLBACK = {
    "sb3_kwta/PuddleWorld-v0": _ZOO_MOUNTAIN_CAR,
    "sb3_kwta/MountainCar-v0": _ZOO_MOUNTAIN_CAR,
    "sb3_kwta/Acrobot-v0": _ZOO_ACROBOT,
}
_DQN_KEYS = (
    "learning_rate",
    "batch_size",
    "buffer_size",
    "learning_starts",
    "gamma",
    "target_update_interval",
    "train_freq",
    "gradient_steps",
    "exploration_fraction",
    "exploration_final_eps",
    "policy_kwargs",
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
        # one matrix-vector product per row: OpenBLAS's sgemm with a 2-row operand (x @ W1.T) ran
        # 3-4x slower here than two sgemv on the paper's networks
        eta = np.stack([self.W1 @ row for row in x]) + self.b1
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
            # in place, one pass over W1 (BLAS ger, as torch's addr_): W1.T is Fortran-ordered, so
            # sger updates W1's own memory. np.outer + += allocated W1's size and passed over it twice.
            updated = sger(1.0, x[0], err_h, a=self.W1.T, overwrite_a=True)
            assert np.shares_memory(updated, self.W1), "sger updates W1 in place only for float32 C-ordered W1"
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
    """Env steps per CPU second of the bare SARSA arithmetic on ``n_steps`` pre-drawn observations."""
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
    start = time.process_time()
    for t in range(n_steps):
        i = t % 4095
        x, h, q = model.forward(states[i : i + 2])  # [s; s'], one pass
        a_next = int(rng.integers(n_actions)) if rng.random() < eps else int(q[1].argmax())
        delta = -1.0 + gamma * q[1, a_next] - q[0, a]
        model.update(x, h, a, cfg["learning_rate"] * delta)
        a = a_next
    return n_steps / (time.process_time() - start)


def bare_compiled_loop(env_id: str, net: str, n_steps: int, warm_up_steps: int, seed: int = 0) -> tuple[float, float]:
    """(env steps per CPU second, steps per episode) of SARSA entirely in compiled code (one env,
    epsilon 0.1), from the network of a model trained ``warm_up_steps`` as the engine's is."""
    from sb3_kwta.engine import _NO_SCHEDULE, carries_pass
    from sb3_kwta.engine_loops import Buffers

    model = make_model("sarsa_compiled", env_id, net, 1, seed=seed)
    warm_up(model, "sarsa_compiled", warm_up_steps)
    venv, cf = model.env, model.policy.closed_form_net()
    b = Buffers.allocate(1, venv.observation_space.shape[0], cf.n_inputs, cf.n_hidden, cf.n_actions)
    b.obs[:] = venv.reset()
    counters = np.zeros(6)
    counters[1] = 0.1
    settings = (
        0.99,
        (0, TASKS[env_id]["learning_rate"], 0.0, 1.0),
        _NO_SCHEDULE,
        False,
        float(2**62),
        False,
        np.float32(0.0),
        False,
        False,
        carries_pass(model, cf),  # Regular and kWTA: one pass over W1 per step, as learn()'s
    )
    episodes = (venv.elapsed_steps, venv.max_steps.astype(np.int64), venv.episode_returns)
    # the kernel takes the agent's and the envs' generators as numba typed lists (made once here,
    # outside the timed call, as CompiledEngine keeps them)
    generators = typed.List([np.random.default_rng(seed)])
    starts, env_generators = venv.engine_resets()
    args = (venv.engine_arrays(), episodes, starts, typed.List(env_generators), cf.arrays, cf.encoder, b)
    args += (cf.new_traces(0), generators, settings, counters)

    def stretch(n: int) -> tuple[int, int, int]:
        # one stretch through every episode end: the kernel resets the envs and draws first actions
        return run_steps(*args, n, np.zeros((n + 1, N_EPISODE_COLUMNS)), n)

    stretch(100)  # compile (cached) and warm up
    start = time.process_time()
    done, why, ended = stretch(n_steps)
    seconds = time.process_time() - start
    return (done / seconds if why != DIVERGED else float("nan")), done / max(ended, 1)


_BASELINE_CHILD = r"""
import json, sys, time
import numpy as np, torch as th
th.set_num_threads(int(sys.argv[3]))
import sb3_kwta
from sb3_kwta import SARSA
from sb3_kwta.envs.vec_env import make_vec_env
assert sb3_kwta.__file__.startswith(sys.argv[1]), sb3_kwta.__file__
out = []
for cfg in json.loads(sys.argv[2]):
    model = SARSA("KWTAPolicy", make_vec_env(cfg["env_id"], 1, seed=0), learning_rate=cfg["learning_rate"], seed=0,
                  exploration_initial_eps=0.1, exploration_final_eps=0.1,
                  policy_kwargs=dict(net=cfg["net"], n_bins=cfg["n_bins"], n_hidden=cfg["n_hidden"], k=cfg["k"]))
    model.learn(max(200, cfg["n_steps"] // 10))
    cpu, wall = time.process_time(), time.perf_counter()
    model.learn(cfg["n_steps"], reset_num_timesteps=False)
    out.append([cfg["n_steps"] / (time.process_time() - cpu), cfg["n_steps"] / (time.perf_counter() - wall)])
print(json.dumps(out))
"""


def export_baseline(ref: str, folder: Path) -> Path:
    """The package as it was at git ``ref``, exported to ``folder`` (no checkout of the repository)."""
    folder.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "sb3_kwta"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive.stdout, check=True)
    return folder


def measure_baseline(configs: list[dict[str, Any]], folder: Path, threads: int) -> list[tuple[float, float]]:
    """(CPU, wall) steps/s of the baseline's ``learn()`` for each config, in one subprocess."""
    spec = [dict(env_id=c["env_id"], net=c["net"], n_steps=c["n_steps"], **TASKS[c["env_id"]]) for c in configs]
    env = {**os.environ, "PYTHONPATH": str(folder)}
    out = subprocess.run(
        [sys.executable, "-c", _BASELINE_CHILD, str(folder), json.dumps(spec), str(threads)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        cwd=folder,
    )
    return [tuple(v) for v in json.loads(out.stdout.strip().splitlines()[-1])]


# ------------------------------------------------------------------------ SB3 configs
def make_model(algo: str, env_id: str, net: str | None, n_envs: int, seed: int = 0):
    """``algo``: ``sarsa_python``, ``sarsa_compiled`` (SARSA on that engine, epsilon 0.1) or ``dqn``."""
    if algo.startswith("sarsa"):
        cfg = TASKS[env_id]
        venv = make_vec_env(env_id, n_envs, seed=seed)
        # one update sums the errors of all envs (Algorithm 1 with n_envs > 1): alpha / n_envs keeps
        # the step of the paper's alpha (with alpha itself the Regular net diverges at n_envs 16)
        return SARSA(
            "KWTAPolicy",
            venv,
            learning_rate=cfg["learning_rate"] / n_envs,
            seed=seed,
            engine=algo.split("_")[1],
            exploration_initial_eps=0.1,
            exploration_final_eps=0.1,
            policy_kwargs=dict(net=net, n_bins=cfg["n_bins"], n_hidden=cfg["n_hidden"], k=cfg["k"]),
        )
    from stable_baselines3 import DQN

    kwargs, env_kwargs, _ = dqn_settings(env_id)
    venv = make_vec_env(env_id, n_envs, seed=seed, env_kwargs=env_kwargs)
    return DQN("MlpPolicy", venv, seed=seed, **kwargs)


def warm_up(model, algo: str, n_steps: int) -> None:
    # DQN: past learning_starts, so every timed step includes its gradient steps; SARSA compiles (cached)
    extra = getattr(model, "learning_starts", 0) if algo == "dqn" else 0
    model.learn(n_steps + extra)


def timed_learn(model, n_steps: int) -> tuple[float, float]:
    """(CPU, wall) env steps/s of ``learn(n_steps)``."""
    cpu, wall = time.process_time(), time.perf_counter()
    model.learn(n_steps, reset_num_timesteps=False)
    return n_steps / (time.process_time() - cpu), n_steps / (time.perf_counter() - wall)


def configurations(tasks: list[str]) -> list[dict[str, Any]]:
    configs = []
    for env_id in tasks:
        for net in NETS:
            for engine in ("python", "compiled"):
                for n_envs in (1, 16):
                    configs.append(dict(kind=f"sarsa_{engine}", env_id=env_id, net=net, n_envs=n_envs))
            configs.append(dict(kind="baseline", env_id=env_id, net=net, n_envs=1))
        configs.append(dict(kind="dqn", env_id=env_id, net="mlp", n_envs=1))
        for net in NETS:
            for backend in ("compiled", "numpy", "torch"):
                configs.append(dict(kind=f"bare_{backend}", env_id=env_id, net=net, n_envs=1))
    return configs


#: Relative cost of a step per task, so each measurement takes a similar time.
_TASK_COST = {"sb3_kwta/PuddleWorld-v0": 1, "sb3_kwta/MountainCar-v0": 8, "sb3_kwta/Acrobot-v0": 20}


def n_steps_of(config: dict[str, Any], args) -> int:
    if config["kind"] == "dqn":
        return args.dqn_steps
    n = args.steps * (4 if config["n_envs"] > 1 else 1)
    if config["kind"] in ("sarsa_compiled", "bare_compiled"):
        n *= 5  # fast: more steps for a stable reading
    if config["net"] != "linear":
        n //= _TASK_COST[config["env_id"]]
    return max(n, 200)


def measure_speeds(configs, args) -> None:
    models = {}
    baseline = [c for c in configs if c["kind"] == "baseline"]
    folder = None if not baseline else export_baseline(args.baseline_ref, Path(args.baseline_dir))
    for rep in range(args.reps):
        if baseline:  # today's learn(): one subprocess per repetition
            for config in baseline:
                config["n_steps"] = n_steps_of(config, args)
            for config, (cpu, wall) in zip(baseline, measure_baseline(baseline, folder, args.torch_threads)):
                config.setdefault("steps_per_s_reps", []).append(cpu)
                config.setdefault("wall_steps_per_s_reps", []).append(wall)
        for i, config in enumerate(configs):
            if config["kind"] == "baseline":
                continue
            n = n_steps_of(config, args)
            wall = float("nan")
            if config["kind"] == "bare_compiled":
                speed, per_episode = bare_compiled_loop(config["env_id"], config["net"], n, max(200, n // 10), seed=rep)
                config.setdefault("steps_per_episode_reps", []).append(per_episode)
            elif config["kind"].startswith("bare"):
                speed = bare_loop(config["kind"][5:], config["env_id"], config["net"], n, seed=rep)
            else:
                try:
                    if i not in models:
                        models[i] = make_model(config["kind"], config["env_id"], config["net"], config["n_envs"])
                        warm_up(models[i], config["kind"], max(200, n // 10))
                    episodes = models[i]._episode_num if config["kind"].startswith("sarsa") else 0
                    speed, wall = timed_learn(models[i], n)
                    if config["kind"].startswith("sarsa"):
                        ended = models[i]._episode_num - episodes
                        config.setdefault("steps_per_episode_reps", []).append(n / max(ended, 1))
                except DivergenceError as error:  # recorded, and a fresh model next repetition
                    speed = float("nan")
                    config.setdefault("errors", []).append(str(error))
                    models.pop(i, None)
            config.setdefault("steps_per_s_reps", []).append(speed)
            config.setdefault("wall_steps_per_s_reps", []).append(wall)
        for config in configs:
            print(
                f"rep {rep} {config['kind']:14s} {config['env_id']:24s} {config['net']:7s} "
                f"n_envs={config['n_envs']:2d} {config['steps_per_s_reps'][-1]:11.0f} steps/CPU-s",
                flush=True,
            )
    for config in configs:
        for key in ("steps_per_s", "wall_steps_per_s", "steps_per_episode"):
            finite = [v for v in config.get(f"{key}_reps", []) if v == v]
            config[key] = statistics.median(finite) if finite else float("nan")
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
    if config["kind"].startswith("bare_"):
        bare_loop(config["kind"][5:], config["env_id"], config["net"], n_steps)
    else:
        model = make_model(config["kind"], config["env_id"], config["net"], config["n_envs"])
        warm_up(model, config["kind"], n_steps)
    peak = _status_mib("VmHWM")
    return dict(peak_rss_mib=peak, peak_rss_increase_mib=peak - before)


def measure_memory(configs, args) -> None:
    for config in configs:
        if config["kind"] in ("baseline", "bare_compiled"):
            continue
        spec = json.dumps({k: config[k] for k in ("kind", "env_id", "net", "n_envs")})
        out = subprocess.run(
            [
                sys.executable,
                __file__,
                "--_memory-child",
                spec,
                "--memory-steps",
                str(args.memory_steps),
                "--torch-threads",
                str(args.torch_threads),
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        config.update(json.loads(out.stdout.strip().splitlines()[-1]))
        print(
            f"memory {config['kind']:11s} {config['env_id']:24s} {config['net']:7s} n_envs={config['n_envs']:2d} "
            f"+{config['peak_rss_increase_mib']:.1f} MiB",
            flush=True,
        )


# ----------------------------------------------------------------------- time to solve
def time_to_solve(algo: str, seed: int, max_episodes: int, max_seconds: float, check_every: int) -> dict[str, Any]:
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from sb3_kwta.callbacks import PuddleWorldEpsilon
    from sb3_kwta.paper.evaluation import evaluate_puddle_world
    from sb3_kwta.paper.optimum import puddle_world_optimum

    env_id = "sb3_kwta/PuddleWorld-v0"
    model = make_model(
        "sarsa_compiled" if algo == "sarsa" else algo, env_id, "kwta" if algo == "sarsa" else None, 1, seed=seed
    )
    optimum = puddle_world_optimum(gamma=model.gamma)

    class Solved(BaseCallback):
        episode_level = True  # counts episodes: the compiled engine may run

        def __init__(self):
            super().__init__()
            self.episodes, self.eval_seconds, self.result = 0, 0.0, None
            self.t0 = time.process_time()

        def _on_step(self) -> bool:
            self.episodes += int(np.sum(self.locals["dones"]))
            if self.episodes >= (self.n_checks + 1) * check_every:
                t = time.process_time()
                success = evaluate_puddle_world(self.model, optimum=optimum)["success_rate"]
                self.eval_seconds += time.process_time() - t
                train_seconds = time.process_time() - self.t0 - self.eval_seconds
                self.history.append((self.episodes, self.num_timesteps, round(train_seconds, 2), success))
                if success >= 0.99:
                    self.result = dict(
                        episodes=self.episodes, env_steps=self.num_timesteps, train_seconds=train_seconds
                    )
                    return False
            return self.episodes < max_episodes and time.process_time() - self.t0 - self.eval_seconds < max_seconds

        n_checks = property(lambda self: len(self.history))
        history: list

    solved = Solved()
    solved.history = []
    callbacks = [solved] + ([PuddleWorldEpsilon()] if algo == "sarsa" else [])
    model.learn(10**9, callback=CallbackList(callbacks))
    return dict(
        seed=seed,
        reached=solved.result is not None,
        **(solved.result or {}),
        checks=solved.history,
        episodes_run=solved.episodes,
    )


def measure_time_to_solve(args) -> dict[str, Any]:
    results = {}
    for algo in ("sarsa", "dqn"):
        runs = []
        for seed in range(args.solve_seeds):
            run = time_to_solve(algo, seed, args.solve_max_episodes, args.solve_max_seconds, 1000)
            print(
                f"solve {algo} seed {seed}: {'reached' if run['reached'] else 'not reached'} "
                f"{run.get('env_steps', '')} steps {run.get('train_seconds', '')} s",
                flush=True,
            )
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
    results["budget"] = dict(
        max_episodes=args.solve_max_episodes,
        max_train_seconds=args.solve_max_seconds,
        check_every_episodes=1000,
        success_threshold=0.99,
    )
    return results


# ------------------------------------------------------------------------------ report
def ratios(configs) -> list[dict[str, Any]]:
    def get(kind, env_id, net, n_envs=1):
        return next(
            c["steps_per_s"]
            for c in configs
            if (c["kind"], c["env_id"], c["net"], c["n_envs"]) == (kind, env_id, net, n_envs)
        )

    rows = []
    for env_id in dict.fromkeys(c["env_id"] for c in configs):
        dqn = get("dqn", env_id, "mlp")
        for net in NETS:
            compiled, python = get("sarsa_compiled", env_id, net), get("sarsa_python", env_id, net)
            rows.append(
                dict(
                    env_id=env_id,
                    net=net,
                    compiled_over_baseline=compiled / get("baseline", env_id, net),
                    compiled_over_python=compiled / python,
                    compiled_over_bare_compiled=compiled / get("bare_compiled", env_id, net),
                    compiled_over_dqn=compiled / dqn,
                    python_over_baseline=python / get("baseline", env_id, net),
                    # steps/s of n_envs 16 count the steps of all envs
                    agent_steps_16_over_1=get("sarsa_compiled", env_id, net, 16) / compiled,
                )
            )
    return rows


_LINEAR_PUDDLE = (("sb3_kwta/PuddleWorld-v0",), ("linear",))
TARGETS = (
    # (ratio key, threshold, tasks, nets it applies to (None: all), what it says)
    ("compiled_over_baseline", 20.0, *_LINEAR_PUDDLE, "compiled engine >= 20x today's learn()"),
    (
        "compiled_over_baseline",
        5.0,
        ("sb3_kwta/PuddleWorld-v0",),
        ("regular", "kwta"),
        "compiled engine >= 5x today's learn()",
    ),
    (
        "compiled_over_baseline",
        1.6,
        ("sb3_kwta/MountainCar-v0", "sb3_kwta/Acrobot-v0"),
        ("regular", "kwta"),
        "compiled engine >= 1.6x today's learn()",
    ),
    ("compiled_over_bare_compiled", 0.8, None, None, "compiled engine >= 0.8x the bare compiled loop"),
    ("compiled_over_dqn", 5.0, None, None, "SARSA (compiled, n_envs=1) >= 5x DQN's steps/s"),
)

#: Where learn()'s time goes: cumulative time of these functions (by name), the rest is the loop itself.
PROFILE_PARTS = {
    "compiled stretches and their hand-over (CompiledEngine.run without the VecEnv part)": ("run",),
    "the last step's VecEnv part (infos, resets)": ("complete_step",),
    "booking the episodes a stretch went through (Monitor, info buffers)": ("_book_passed_episodes",),
    "first actions of new episodes (forward pass, epsilon-greedy)": ("_q_values", "_epsilon_greedy"),
    "callback hand-off (locals(), on_step)": ("update_locals", "on_step"),
    "episode-end bookkeeping (info buffer, logs)": ("_update_info_buffer", "dump_logs"),
}


#: learn() and the functions of its loop (a profiled call counts when one of these made it).
_LOOP_FUNCTIONS = {"learn", "_finish_step", "run"}


def check_targets(ratio_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for key, threshold, tasks, nets, text in TARGETS:
        for r in ratio_rows:
            if (tasks is None or r["env_id"] in tasks) and (nets is None or r["net"] in nets):
                rows.append(
                    dict(
                        target=text,
                        env_id=r["env_id"],
                        net=r["net"],
                        ratio=r[key],
                        threshold=threshold,
                        met=bool(r[key] >= threshold),
                    )
                )
    return rows


def split_learn(model, n_steps: int) -> dict[str, float]:
    """CPU time of ``model.learn(n_steps)`` inside and outside the compiled stretches, no profiler:
    the kernel's time per step (numba's argument unboxing included) and the Python time per episode."""
    from sb3_kwta import engine

    kernel, inside = engine.run_steps, [0.0]

    def timed(*args):
        start = time.process_time()
        out = kernel(*args)
        inside[0] += time.process_time() - start
        return out

    episodes = model._episode_num
    engine.run_steps = timed
    try:
        start = time.process_time()
        model.learn(n_steps, reset_num_timesteps=False)
        total = time.process_time() - start
    finally:
        engine.run_steps = kernel
    episodes = model._episode_num - episodes
    if episodes == 0:
        raise ValueError(f"--profile-steps {n_steps} ended no episode: give more steps")
    return dict(
        kernel_us_per_step=1e6 * inside[0] / n_steps,
        python_us_per_episode=1e6 * (total - inside[0]) / episodes,
        python_share=(total - inside[0]) / total,
        mean_episode_steps=n_steps / episodes,
    )


def profile_learn(env_id: str, net: str, n_steps: int) -> dict[str, Any]:
    """Split ``SARSA.learn(n_steps)`` (compiled engine, n_envs=1) into :data:`PROFILE_PARTS` with cProfile,
    after :func:`split_learn` timed it without the profiler."""
    model = make_model("sarsa_compiled", env_id, net, 1)
    warm_up(model, "sarsa_compiled", max(200, n_steps // 10))
    split = split_learn(model, n_steps)
    profiler = cProfile.Profile()
    profiler.enable()
    model.learn(n_steps, reset_num_timesteps=False)
    profiler.disable()
    stats = pstats.Stats(profiler).stats  # (file, line, name) -> (cc, nc, tottime, cumtime, callers)

    def cumulative(names: tuple[str, ...], called_from_learn: bool = True) -> float:
        """Cumulative time of ``names`` called from learn()'s own functions (not nested twice)."""
        total = 0.0
        for (_, _, name), (_, _, _, cum, callers) in stats.items():
            if name in names and (not called_from_learn or any(c[2] in _LOOP_FUNCTIONS for c in callers)):
                total += cum
        return total

    learn = cumulative(("learn",), called_from_learn=False)
    parts = {part: cumulative(names) / learn for part, names in PROFILE_PARTS.items()}
    first = next(iter(PROFILE_PARTS))
    # run() calls complete_step and the booking
    parts[first] -= parts["the last step's VecEnv part (infos, resets)"]
    parts[first] -= parts["booking the episodes a stretch went through (Monitor, info buffers)"]
    parts["learn()'s own Python (state in and out of the engine, episode ends)"] = 1.0 - sum(parts.values())
    return dict(
        env_id=env_id,
        net=net,
        n_steps=n_steps,
        profiled_seconds=learn,
        split=split,
        shares={k: round(v, 3) for k, v in parts.items()},
        note="cProfile adds a similar cost to every Python call, so shares are indicative",
    )


def explain(profile: dict[str, Any], bare_us_per_step: float | None = None) -> str:
    shares = profile["shares"]
    compiled = next(v for k, v in shares.items() if k.startswith("compiled"))
    others = ", ".join(f"{k.split(' (')[0]} {v:.0%}" for k, v in shares.items() if not k.startswith("compiled"))
    text = f"cProfile: compiled stretches {compiled:.0%} of learn(); Python between the stretches: {others}"
    split = profile.get("split")
    if split:
        text += (
            f". Unprofiled: {split['python_us_per_episode']:.0f} us of Python per episode (of "
            f"{split['mean_episode_steps']:.0f} steps; a stretch goes on through up to 9 of every 10 "
            f"episode ends) ({split['python_share']:.0%} of learn()), and "
            f"{split['kernel_us_per_step']:.1f} us per step in the kernel"
        )
        if bare_us_per_step:
            text += f" against the bare loop's {bare_us_per_step:.1f}"
    return text + ". The bare compiled loop pays none of the Python part"


def add_targets_and_profiles(result: dict[str, Any], profile_steps: int) -> None:
    result["targets"] = check_targets(result["ratios"])
    missed = [t for t in result["targets"] if not t["met"] and "bare" in t["target"]]
    missed += [
        t
        for t in result["targets"]
        if not t["met"]
        and "today" in t["target"]
        and (t["env_id"], t["net"]) not in {(m["env_id"], m["net"]) for m in missed}
    ]
    result["profiles"] = []
    bare = {
        (m["env_id"], m["net"]): 1e6 / m["steps_per_s"]
        for m in result.get("measurements", [])
        if m["kind"] == "bare_compiled" and m.get("n_envs", 1) == 1 and m.get("steps_per_s")
    }
    for t in missed:
        prof = profile_learn(t["env_id"], t["net"], profile_steps)
        prof["explanation"] = explain(prof, bare.get((t["env_id"], t["net"])))
        t["explanation"] = prof["explanation"]
        result["profiles"].append(prof)
        print(f"profile {t['env_id']} {t['net']}: {prof['explanation']}", flush=True)
    explained = {(p["env_id"], p["net"]): p["explanation"] for p in result["profiles"]}
    for t in result["targets"]:
        if not t["met"]:  # one profile per configuration explains all of its misses
            t["explanation"] = explained.get((t["env_id"], t["net"]), "not profiled")


def machine(threads: int) -> dict[str, Any]:
    return dict(
        platform=platform.platform(),
        processor=platform.processor() or platform.machine(),
        python=platform.python_version(),
        cpu_count=os.cpu_count(),
        load_average_at_start=os.getloadavg(),
        torch=th.__version__,
        numpy=np.__version__,
        torch_threads=threads,
        blas_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
    )


README_START, README_END = "<!-- throughput: start -->", "<!-- throughput: end -->"


def write_readme(result: dict[str, Any], path: Path) -> None:
    """Replace the throughput section of ``path`` (between its markers), keeping the rest."""

    def fmt(v):
        return f"{v:,.0f}" if isinstance(v, float) else str(v)

    speeds = {(c["kind"], c["env_id"], c["net"], c["n_envs"]): c for c in result["measurements"]}
    m = result["machine"]
    lines = [
        README_START,
        "## Throughput",
        "",
        "Generated by `benchmarks/throughput.py` from `results/throughput.json`; do not edit by hand.",
        "",
        f"Command: `{result['command']}`  ",
        f"Machine: {m['platform']}, {m['cpu_count']} CPUs, torch {m['torch']} "
        f"({m['torch_threads']} threads), numpy {m['numpy']}, BLAS threads {m.get('blas_threads', '?')}, load average "
        f"{tuple(round(x, 1) for x in m['load_average_at_start'])} at the start, "
        f"{tuple(round(x, 1) for x in m.get('load_average_at_end', ()))} at the end. "
        f'Baseline ("today\'s learn()"): the package at `{result.get("baseline_ref", "?")}`.',
        "",
        "Env steps per CPU second of the process (median of repetitions, measured round-robin in one run; "
        "n_envs 16 counts the steps of all envs; epsilon 0.1; the paper's network sizes). Wall-clock steps/s "
        "are in the JSON.",
        "",
        "| task | net | compiled | compiled n=16 | python engine | baseline | bare compiled | bare numpy "
        "| bare torch | DQN | compiled / baseline | compiled / bare compiled | compiled / DQN | peak MiB compiled / DQN |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in result["ratios"]:
        e, n = row["env_id"], row["net"]
        dqn = speeds[("dqn", e, "mlp", 1)]
        s1 = speeds[("sarsa_compiled", e, n, 1)]
        mem = f"{s1.get('peak_rss_increase_mib', float('nan')):.0f} / {dqn.get('peak_rss_increase_mib', float('nan')):.0f}"
        lines.append(
            f"| {e.split('/')[1]} | {n} | {fmt(s1['steps_per_s'])} | {fmt(speeds[('sarsa_compiled', e, n, 16)]['steps_per_s'])} "
            f"| {fmt(speeds[('sarsa_python', e, n, 1)]['steps_per_s'])} | {fmt(speeds[('baseline', e, n, 1)]['steps_per_s'])} "
            f"| {fmt(speeds[('bare_compiled', e, n, 1)]['steps_per_s'])} | {fmt(speeds[('bare_numpy', e, n, 1)]['steps_per_s'])} "
            f"| {fmt(speeds[('bare_torch', e, n, 1)]['steps_per_s'])} | {fmt(dqn['steps_per_s'])} "
            f"| {row['compiled_over_baseline']:.1f} | {row['compiled_over_bare_compiled']:.2f} "
            f"| {row['compiled_over_dqn']:.1f} | {mem} |"
        )
    if result.get("compile_seconds"):
        lines += [
            "",
            "First call of the compiled engine in a fresh process with an empty numba cache (compile "
            "time, once per machine; later processes load the cache): "
            + ", ".join(f"{k} {v:.1f} s" for k, v in result["compile_seconds"].items())
            + ".",
        ]
    if result.get("targets"):
        lines += [
            "",
            "Targets (ratios measured in this one run):",
            "",
            "| target | task | net | ratio | met | where the time goes (cProfile of learn(), n_envs=1) |",
            "|---|---|---|---|---|---|",
        ]
        for t in result["targets"]:
            lines.append(
                f"| {t['target']} | {t['env_id'].split('/')[1]} | {t['net']} | {t['ratio']:.2f} "
                f"| {'yes' if t['met'] else '**no**'} | {t.get('explanation', '')} |"
            )
    if result.get("study_times"):
        lines += [
            "",
            "Studies timed end to end (`--studies`, with `--study-seeds N` in place of the study's own 20 "
            "(medium) or 10 (paper budget) seeds per network: the seeds each row ran are in its arguments; "
            "each run on the engine named, the study's worker processes included; wall time depends on the "
            "machine's load, CPU time much less):",
            "",
            "| study | engine | wall s | CPU s | load average |",
            "|---|---|---|---|---|",
        ]
        for r in result["study_times"]:
            lines.append(
                f"| {r['study']} (`{' '.join(r['args'])}`) | {r['engine']} | {r['wall_seconds']:.0f} "
                f"| {r['cpu_seconds']:.0f} | {r['load_average'][0]:.1f} |"
            )
    solve = result.get("time_to_solve")
    if solve:
        lines += [
            "",
            "Time to solve puddle world (greedy success >= 99 % of the non-puddle grid starts, "
            "checked every 1000 episodes; median over seeds; training CPU time excludes the checks):",
            "",
            "| agent | reached | median env steps | median training CPU seconds |",
            "|---|---|---|---|",
        ]
        for algo, name in (("sarsa", "SARSA-kWTA (compiled)"), ("dqn", "DQN MlpPolicy")):
            s_ = solve[algo]
            lines.append(
                f"| {name} | {s_['n_reached']}/{s_['n_seeds']} | {fmt(s_['median_env_steps'])} "
                f"| {s_['median_train_seconds'] if isinstance(s_['median_train_seconds'], str) else round(s_['median_train_seconds'], 1)} |"
            )
        b = solve["budget"]
        lines.append(f"\nBudget per run: {b['max_episodes']} episodes or {b['max_train_seconds']} s of training.")
    lines.append(README_END)
    section = "\n".join(lines)
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    if README_START in text and README_END in text:
        head, rest = text.split(README_START, 1)
        text = head + section + rest.split(README_END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    path.write_text(text)


#: The studies timed by ``--studies``: (name, arguments of ``sb3-kwta reproduce``).
STUDIES = {
    "main job (./run: reproduce --quick)": ["--quick"],
    "medium puddle study": [
        "--budget",
        "medium",
        "--tasks",
        "puddle_world",
        "--agents",
        "sarsa-linear",
        "sarsa-regular",
        "sarsa-kwta",
        "--seeds",
        "20",
    ],
    "paper-budget puddle study": [
        "--budget",
        "full",
        "--tasks",
        "puddle_world",
        "--agents",
        "sarsa-linear",
        "sarsa-regular",
        "sarsa-kwta",
        "--seeds",
        "10",
    ],
}


def time_studies(names: list[str], engines: list[str], seeds: int | None, folder: Path) -> list[dict[str, Any]]:
    """Wall and CPU seconds (all worker processes) of each study on each engine, run one after
    another (``--seeds`` replaces the study's seed count when given)."""
    import resource
    import shutil

    rows = []
    for name in names:
        for engine in engines:
            argv = list(STUDIES[name])
            if seeds is not None and "--seeds" in argv:
                argv[argv.index("--seeds") + 1] = str(seeds)
            out = folder / f"{abs(hash(name)) % 10**6}_{engine}"
            shutil.rmtree(out, ignore_errors=True)
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            wall = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "sb3_kwta",
                    "reproduce",
                    *argv,
                    "--engine",
                    engine,
                    "--out",
                    str(out),
                    "--no-progress",
                ],
                check=True,
                capture_output=True,
                cwd=ROOT,
            )
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            rows.append(
                dict(
                    study=name,
                    engine=engine,
                    args=argv,
                    wall_seconds=time.perf_counter() - wall,
                    cpu_seconds=(after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
                    load_average=os.getloadavg(),
                )
            )
            print(
                f"study {name} engine={engine}: {rows[-1]['wall_seconds']:.0f} s wall, "
                f"{rows[-1]['cpu_seconds']:.0f} s CPU",
                flush=True,
            )
    return rows


def compile_seconds(tasks: list[str]) -> dict[str, float]:
    """Seconds of the first compiled learn() in a fresh process with an empty numba cache."""
    import tempfile

    out = {}
    for env_id in tasks:
        code = (
            "import time, sb3_kwta; from sb3_kwta import SARSA; t = time.perf_counter(); "
            f"SARSA('KWTAPolicy', {env_id!r}, engine='compiled').learn(10); print(time.perf_counter() - t)"
        )
        with tempfile.TemporaryDirectory() as cache:
            run = subprocess.run(
                [sys.executable, "-c", code],
                capture_output=True,
                text=True,
                check=True,
                env={**os.environ, "NUMBA_CACHE_DIR": cache},
            )
        out[env_id.split("/")[1]] = float(run.stdout.strip().splitlines()[-1])
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="SARSA env steps per measurement (x4 for n_envs 16)")
    parser.add_argument("--dqn-steps", type=int, default=2000, help="DQN env steps per measurement")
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
    parser.add_argument(
        "--baseline-ref",
        default="666f9c8",
        help="git ref of today's learn() (default: the last commit before the compiled engine)",
    )
    parser.add_argument("--baseline-dir", default="/tmp/sb3_kwta_baseline", help="where the baseline is exported")
    parser.add_argument(
        "--targets-only",
        action="store_true",
        help="keep the measurements of --out; only recheck the targets and re-profile the misses",
    )
    parser.add_argument(
        "--studies",
        nargs="*",
        default=None,
        choices=list(STUDIES),
        metavar="STUDY",
        help="only time these studies on each engine (all if none named), into --out's study_times",
    )
    parser.add_argument("--study-engines", nargs="+", default=["python", "compiled"], choices=["python", "compiled"])
    parser.add_argument("--study-seeds", type=int, default=None, help="seeds per agent of the timed studies")
    parser.add_argument("--_memory-child", dest="memory_child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.memory_child:
        print(json.dumps(memory_child(json.loads(args.memory_child), args.memory_steps, args.torch_threads)))
        return
    if args.quick:
        args.steps, args.dqn_steps, args.reps = 1000, 400, 3
        args.memory_steps, args.solve_seeds = 500, 1
        args.solve_max_episodes, args.solve_max_seconds = 3000, 60.0
    th.set_num_threads(args.torch_threads)
    if args.studies is not None:
        result = json.loads(args.out.read_text()) if args.out.exists() else {}
        rows = time_studies(
            args.studies or list(STUDIES),
            args.study_engines,
            args.study_seeds,
            Path(args.baseline_dir).with_name("sb3_kwta_study_times"),
        )
        done = {(r["study"], r["engine"]) for r in rows}
        result["study_times"] = [
            r for r in result.get("study_times", []) if (r["study"], r["engine"]) not in done
        ] + rows
        args.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
        if "measurements" in result:
            write_readme(result, args.readme)
        print(f"wrote {args.out}")
        return
    if args.targets_only:
        result = json.loads(args.out.read_text())
        add_targets_and_profiles(result, args.profile_steps)
        result["profiles_load_average"] = os.getloadavg()
        args.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
        write_readme(result, args.readme)
        print(f"wrote {args.out} and {args.readme}")
        return
    command = "python benchmarks/throughput.py " + " ".join(sys.argv[1:] if argv is None else argv)
    result: dict[str, Any] = dict(
        command=command.strip(),
        machine=machine(args.torch_threads),
        baseline_ref=args.baseline_ref,
        dqn_settings={e: dqn_settings(e) for e in args.tasks},
    )
    result["compile_seconds"] = compile_seconds(args.tasks)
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
    if args.out.exists():  # keep the studies timed by an earlier --studies run
        result.setdefault("study_times", json.loads(args.out.read_text()).get("study_times", []))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
    write_readme(result, args.readme)
    print(f"wrote {args.out} and {args.readme}")


if __name__ == "__main__":
    main()
