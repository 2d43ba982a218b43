"""What numba's ``fastmath`` buys in the compiled forward pass, and what it costs (issue 28).

Every forward pass and every update of W1 computes with the kernels of ``sb3_kwta.q_kernels``
(``_affine_into``, ``_update_rows``): by default their ``*_fast`` versions
(``fastmath={"reassoc", "nsz", "contract"}``: the compiler may reorder the float32 dot product
into vector lanes of the CPU's width and fuse multiply-adds), with
``KWTAPolicy(strict_arithmetic=True)`` their ``*_strict`` ones (the same sums left to right, no
fastmath). For each of the paper's tasks and networks (the paper's sizes and
learning rates, epsilon 0.1, one env, the compiled engine, one thread):

- speed: ``SARSA.learn()`` env steps per CPU second in both modes, measured round-robin in one
  process for ``--reps`` repetitions (median reported), and their ratio;
- floats: a fingerprint (sha256 of every weight) after ``--fingerprint-steps`` steps, in a
  subprocess compiled for this CPU and in one compiled with ``NUMBA_CPU_NAME=generic`` (numba then
  also drops the host's CPU features: the baseline x86-64 ISA, SSE2, no AVX, no FMA) with its own
  cache folder. A mode whose two fingerprints agree gives the same floats whatever vector width
  the machine has.

    python benchmarks/fastmath.py            # writes benchmarks/results/fastmath.json
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: task -> (env id, learning rate, the paper's network sizes)
TASKS = {
    "puddle_world": ("sb3_kwta/PuddleWorld-v0", 0.005, dict(n_hidden=220, n_bins=20)),
    "mountain_car": ("sb3_kwta/MountainCar-v0", 0.001, dict(n_hidden=2604, n_bins=60)),
    "acrobot": ("sb3_kwta/Acrobot-v0", 0.0001, dict(n_hidden=8400, n_bins=20)),
}
NETS = ("linear", "regular", "kwta")
#: env steps per timed learn(): about a second of CPU at each configuration's speed
SPEED_STEPS = {"linear": 100_000, "regular": 10_000, "kwta": 10_000}
TASK_SCALE = {"puddle_world": 1, "mountain_car": 8, "acrobot": 25}


def make_model(task: str, net: str, strict: bool):
    from sb3_kwta import SARSA
    from sb3_kwta.envs.vec_env import make_vec_env

    env_id, lr, sizes = TASKS[task]
    return SARSA(
        "KWTAPolicy",
        make_vec_env(env_id, n_envs=1, seed=0),
        learning_rate=lr,
        exploration_initial_eps=0.1,
        exploration_final_eps=0.1,
        seed=0,
        engine="compiled",
        policy_kwargs=dict(net=net, strict_arithmetic=strict, **sizes),
    )


def fingerprint(task: str, net: str, strict: bool, steps: int) -> str:
    model = make_model(task, net, strict)
    model.learn(steps)
    digest = hashlib.sha256()
    for value in model.policy.state_dict().values():
        digest.update(value.numpy().tobytes())
    return digest.hexdigest()[:16]


def fingerprint_in_child(task: str, net: str, strict: bool, steps: int, cache: Path | None) -> str:
    env = dict(os.environ)
    if cache is not None:
        env.update(NUMBA_CPU_NAME="generic", NUMBA_CACHE_DIR=str(cache))
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import fastmath; "
        "print(fastmath.fingerprint(sys.argv[2], sys.argv[3], sys.argv[4] == 'True', int(sys.argv[5])))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(HERE), task, net, str(strict), str(steps)],
        env=env,
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return out.strip().splitlines()[-1]


def speeds(task: str, net: str, reps: int) -> dict[bool, float]:
    steps = max(2000, SPEED_STEPS[net] // TASK_SCALE[task])
    models = {strict: make_model(task, net, strict) for strict in (False, True)}
    for model in models.values():
        model.learn(500)  # compile (or load the cache) and warm up
    measured: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(reps):  # round-robin: both modes share the machine's load
        for strict, model in models.items():
            start = time.process_time()
            model.learn(steps, reset_num_timesteps=False)
            measured[strict].append(steps / (time.process_time() - start))
    return {strict: statistics.median(v) for strict, v in measured.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--fingerprint-steps", type=int, default=5000)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "fastmath.json")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for task in TASKS:
            for net in NETS:
                speed = speeds(task, net, args.reps)
                row = {
                    "task": task,
                    "net": net,
                    "fast_steps_per_cpu_s": speed[False],
                    "strict_steps_per_cpu_s": speed[True],
                    "strict_over_fast": speed[True] / speed[False],
                }
                for strict, mode in ((False, "fast"), (True, "strict")):
                    steps = args.fingerprint_steps
                    host = fingerprint_in_child(task, net, strict, steps, None)
                    generic = fingerprint_in_child(task, net, strict, steps, Path(cache))
                    row[f"{mode}_same_floats_on_generic_x86_64"] = host == generic
                print(json.dumps(row), flush=True)
                rows.append(row)
    result = {
        "command": "python benchmarks/fastmath.py " + " ".join(argv if argv is not None else sys.argv[1:]),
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
