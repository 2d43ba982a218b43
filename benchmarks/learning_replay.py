"""Does today's code remake the learning benchmark's SARSA runs? (issue 28)

The learning benchmark's 240 runs (``benchmarks/learning.py``) are not rerun for every change.
This replays seed 0 of every SARSA agent on each of Gymnasium's three tasks with today's code
and the committed run's own configuration, and compares the 20 evaluations (every episode's
return and length) with the committed ``runs/<task>/<agent>/seed0.json`` exactly. Writes
``benchmarks/results/learning/replay_check.csv``, with the CPU numba compiled for on each side
(the runs use the default fastmath arithmetic, whose floats depend on the CPU's vector width, so
a network with a hidden layer replays exactly only on a CPU of the same kind).

    python benchmarks/learning_replay.py
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from learning import AGENTS, GYM_TASKS, OUT, train_and_evaluate  # noqa: E402  (the benchmark's own module)


def main() -> None:
    rows = []
    for task in GYM_TASKS:
        for agent in (a for a, (algo, _, _) in AGENTS.items() if algo == "sarsa"):
            path = OUT / "runs" / task / agent / "seed0.json"
            if not path.exists():
                continue
            committed = json.loads(path.read_text())
            replay = train_and_evaluate(committed["config"], seed=0, budget=committed["budget"])
            same = [
                (a["returns"], a["lengths"]) == (b["returns"], b["lengths"])
                for a, b in zip(committed["evaluations"], replay["evaluations"])
            ]
            first_difference = next((i for i, s in enumerate(same) if not s), None)
            rows.append(
                dict(
                    task=task,
                    agent=agent,
                    evaluations=len(committed["evaluations"]),
                    identical=all(same) and len(same) == len(committed["evaluations"]),
                    first_different_evaluation=first_difference,
                    committed_final=committed["final_return"],
                    replay_final=replay["final_return"],
                    committed_cpu_s_train=committed["cpu_s_train"],
                    replay_cpu_s_train=replay["cpu_s_train"],
                    committed_cpu=committed["machine"].get("cpu", "not recorded"),
                    replay_cpu=replay["machine"]["cpu"],
                )
            )
            print(rows[-1], flush=True)
    out = OUT / "replay_check.csv"
    with open(out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"{sum(r['identical'] for r in rows)} of {len(rows)} runs identical; {out}")


if __name__ == "__main__":
    main()
