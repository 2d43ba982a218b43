"""Does today's code still make a committed run? Replay its first episodes and compare.

    python results/scripts/replay_check.py RUN_FOLDER [RUN_FOLDER ...] [--episodes 20]
    python results/scripts/replay_check.py --control      # seed 0 of each SARSA network of the control study

For each run folder (one holding the ``config.yml`` and ``episodes.csv`` a study wrote), train the
same configuration with the code checked out now, stopped after ``--episodes`` episodes, and
compare its per-episode log (steps, return, mean |delta|, epsilon) with the first rows of the
committed ``episodes.csv``: ``same`` when every value is equal as written (7 significant
digits), else the first episode that differs. A study too long to rerun (the control study:
23 CPU hours) is checked this way; the puddle-world studies are rerun whole (``tests/test_drift.py``).
The table goes to stdout and, with ``--out``, to a CSV file.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from pathlib import Path

import pandas as pd

from sb3_kwta.paper.experiment import load_config, set_max_episodes, train_run
from sb3_kwta.paper.study import markdown_table

ROOT = Path(__file__).resolve().parents[2]
CONTROL = ROOT / "results" / "control" / "study" / "runs"
COLUMNS = ["steps", "return", "td_error", "epsilon"]


def replay(run: Path, episodes: int) -> dict[str, object]:
    config = copy.deepcopy(load_config(run))
    set_max_episodes(config["hyperparams"], episodes)
    committed = pd.read_csv(run / "episodes.csv").head(episodes)
    with tempfile.TemporaryDirectory() as tmp:
        train_run(config, Path(tmp) / "run", save_model=False)
        today = pd.read_csv(Path(tmp) / "run" / "episodes.csv").head(episodes)
    columns = [c for c in COLUMNS if c in committed and c in today]
    differs = (committed[columns].to_numpy() != today[columns].to_numpy()).any(axis=1)
    first = int(committed["episode"].iloc[differs.argmax()]) if differs.any() else None
    return {
        "run": str(run.relative_to(ROOT) if run.is_relative_to(ROOT) else run),
        "episodes": len(committed),
        "result": "same" if first is None else f"differs from episode {first}",
        "steps (committed / today)": f"{int(committed['steps'].sum())} / {int(today['steps'].sum())}",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--control", action="store_true", help="seed 0 of the control study's SARSA networks")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    runs = list(args.runs)
    if args.control:
        runs += sorted(CONTROL.glob("*/sarsa-*/seed0"))
    if not runs or args.episodes < 1:
        parser.error("give run folders or --control, and --episodes >= 1")
    table = pd.DataFrame([replay(run.resolve(), args.episodes) for run in runs])
    print(markdown_table(table))
    if args.out:
        table.to_csv(args.out, index=False)


if __name__ == "__main__":
    main()
