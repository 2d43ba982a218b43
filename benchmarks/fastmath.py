"""What numba's ``fastmath`` buys in the one function that uses it, and what it costs (issue 28).

Every forward pass computes its net inputs with ``sb3_kwta.policies._affine_row`` (a float32 dot
product). Three versions of it are measured, each in a copy of the package (``git archive`` of
HEAD with that one function replaced) run in its own subprocess:

- ``fastmath``: ``fastmath={"reassoc", "nsz", "contract"}``, a sequential loop the compiler may
  reorder into vector lanes of the CPU's width and fuse into FMAs;
- ``sequential``: the same loop without fastmath (one accumulator, left to right);
- ``lanes8``: eight accumulators in a fixed order, summed pairwise at the end, and no fastmath:
  vectorisable without reassociation, so the order of every addition is the source's.

For each version: ``SARSA.learn()`` env steps per CPU second on the paper's three tasks with its
three networks (epsilon 0.1, the paper's sizes; compiled engine, one thread), the versions
measured round-robin for ``--reps`` repetitions (median reported), and a fingerprint of the
weights after a fixed number of steps, computed twice: compiled for this CPU and compiled for
``NUMBA_CPU_NAME=generic`` (numba then also drops the host's CPU features: the baseline x86-64 ISA, SSE2, no AVX, no FMA). A version whose two
fingerprints agree gives the same floats whatever vector width the machine has.

    python benchmarks/fastmath.py            # writes benchmarks/results/fastmath.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

ORIGINAL = """@njit(cache=True, fastmath={"reassoc", "nsz", "contract"})
def _affine_row(w: np.ndarray, b: np.ndarray, i: int, x: np.ndarray) -> np.float32:"""

VERSIONS = {
    "fastmath": """@njit(cache=True, fastmath={"reassoc", "nsz", "contract"})
def _affine_row(w, b, i, x):
    acc = np.float32(0.0)
    for j in range(x.shape[0]):
        acc += w[i, j] * x[j]
    return acc + b[i] if b.shape[0] > 0 else acc
""",
    "sequential": """@njit(cache=True)
def _affine_row(w, b, i, x):
    acc = np.float32(0.0)
    for j in range(x.shape[0]):
        acc += w[i, j] * x[j]
    return acc + b[i] if b.shape[0] > 0 else acc
""",
    "lanes8": """@njit(cache=True)
def _affine_row(w, b, i, x):
    n = x.shape[0]
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = np.float32(0.0)
    m = n - n % 8
    for j in range(0, m, 8):
        a0 += w[i, j] * x[j]
        a1 += w[i, j + 1] * x[j + 1]
        a2 += w[i, j + 2] * x[j + 2]
        a3 += w[i, j + 3] * x[j + 3]
        a4 += w[i, j + 4] * x[j + 4]
        a5 += w[i, j + 5] * x[j + 5]
        a6 += w[i, j + 6] * x[j + 6]
        a7 += w[i, j + 7] * x[j + 7]
    acc = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))
    for j in range(m, n):
        acc += w[i, j] * x[j]
    return acc + b[i] if b.shape[0] > 0 else acc
""",
}

#: task -> (env id, learning rate, policy kwargs of the paper's kWTA/Regular networks)
TASKS = {
    "puddle_world": ("sb3_kwta/PuddleWorld-v0", 0.005, dict(n_hidden=220, n_bins=20)),
    "mountain_car": ("sb3_kwta/MountainCar-v0", 0.001, dict(n_hidden=2604, n_bins=60)),
    "acrobot": ("sb3_kwta/Acrobot-v0", 0.0001, dict(n_hidden=8400, n_bins=20)),
}
NETS = ("linear", "regular", "kwta")

CHILD = r"""
import hashlib, json, sys, time
import numpy as np
import sb3_kwta
from sb3_kwta import SARSA
from sb3_kwta.envs.vec_env import make_vec_env
env_id, lr, kwargs, net, steps, mode = json.loads(sys.argv[1])
model = SARSA("KWTAPolicy", make_vec_env(env_id, n_envs=1, seed=0), learning_rate=lr, exploration_initial_eps=0.1, exploration_final_eps=0.1,
              seed=0, engine="compiled", policy_kwargs=dict(net=net, **kwargs))
if mode == "speed":
    model.learn(500)  # compile or load the cache, warm up
    start = time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    print(json.dumps({"steps_per_cpu_s": steps / (time.process_time() - start)}))
else:
    model.learn(steps)
    digest = hashlib.sha256()
    for value in model.policy.state_dict().values():
        digest.update(value.numpy().tobytes())
    print(json.dumps({"fingerprint": digest.hexdigest()[:16], "package": sb3_kwta.__file__}))
"""


def package_copy(version: str, folder: Path) -> Path:
    """``git archive HEAD sb3_kwta`` into ``folder/version`` with ``_affine_row`` replaced."""
    target = folder / version
    archive = subprocess.run(["git", "archive", "HEAD", "sb3_kwta"], cwd=ROOT, check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(target, filter="data")
    source = target / "sb3_kwta" / "policies.py"
    text = source.read_text()
    start = text.index(ORIGINAL)
    end = text.index("\n\n\n", start)
    source.write_text(text[:start] + VERSIONS[version].rstrip("\n") + text[end:])
    return target


def child(path: Path, args: list, cpu_name: str | None = None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(path), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    if cpu_name:
        env["NUMBA_CPU_NAME"] = cpu_name
        env["NUMBA_CACHE_DIR"] = str(path / f"cache-{cpu_name}")  # never share machine code across targets
    # cwd = the copy: with ``-c`` the working directory comes first on sys.path, before PYTHONPATH
    out = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(args)], env=env, cwd=path, check=True, capture_output=True, text=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--fingerprint-steps", type=int, default=20_000)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "fastmath.json")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        copies = {v: package_copy(v, Path(tmp)) for v in VERSIONS}
        for task, (env_id, lr, kwargs) in TASKS.items():
            for net in NETS:
                speed_steps = {"linear": 200_000, "regular": 20_000, "kwta": 20_000}[net] // (
                    1 if task == "puddle_world" else (4 if task == "mountain_car" else 10)
                )
                speeds: dict[str, list[float]] = {v: [] for v in VERSIONS}
                for _ in range(args.reps):  # round-robin: the versions share the machine's load
                    for version, path in copies.items():
                        result = child(path, [env_id, lr, kwargs, net, max(speed_steps, 2000), "speed"])
                        speeds[version].append(result["steps_per_cpu_s"])
                row = {"task": task, "net": net}
                for version, path in copies.items():
                    fp = [env_id, lr, kwargs, net, args.fingerprint_steps, "fingerprint"]
                    host_run = child(path, fp)
                    assert host_run["package"].startswith(str(path)), host_run  # the copy, not the checkout
                    host = host_run["fingerprint"]
                    baseline = child(path, fp, cpu_name="generic")["fingerprint"]
                    row[f"{version}_steps_per_cpu_s"] = statistics.median(speeds[version])
                    row[f"{version}_same_floats_on_generic_x86-64"] = host == baseline
                    row[f"{version}_fingerprint"] = host
                for version in ("sequential", "lanes8"):
                    row[f"{version}_speed_ratio"] = row[f"{version}_steps_per_cpu_s"] / row["fastmath_steps_per_cpu_s"]
                print(json.dumps(row), flush=True)
                rows.append(row)
    result = {
        "command": "python benchmarks/fastmath.py " + " ".join(argv or sys.argv[1:]),
        "machine": platform.platform(),
        "processor": platform.processor(),
        "reps": args.reps,
        "fingerprint_steps": args.fingerprint_steps,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(args.out)


if __name__ == "__main__":
    main()
