"""The ablation study of issue 11: which of the authors' code's choices explain the gap.

Puddle world, SARSA with the Regular and kWTA networks. Every difference between the
paper's text and the authors' 2015 Matlab code (:data:`sb3_kwta.paper.differences.DIFFERENCES`)
is switched on alone, all together (the ``authors2015`` preset) and all but one
(leave-one-out), each for 20 seeds, and every run is scored twice: by the paper's text
(:func:`~sb3_kwta.paper.evaluation.evaluate_puddle_world`) and by the authors' code
(:func:`~sb3_kwta.paper.evaluation.authors_scoring`). Three stages, one command
(``sb3-kwta ablation``), resumable (a run with a ``result.json`` is never rerun):

1. all :data:`SETTINGS` at 6,000 episodes, 20 seeds per network;
2. the default, the preset and the best single change of stage 1 at the paper's 44,100
   episodes, 20 seeds per network;
3. 10 more kWTA seeds of the preset at 44,100 episodes (30 in all), for the run-selection
   analysis (:func:`run_selection`): the authors' results script trains 30 kWTA runs and
   drops 10 by a fixed list before reporting 20.

A difference that does not change a network (``q_code`` and ``zero_losers`` for Regular)
is not run twice: runs live under the set of differences that is *effective* for their
network, ``runs/e<episodes>/<differences or default>/<net>/seed<k>/``, so Regular's
``q_code`` cell is its default runs.

Every run trains with the compiled kernels' strict arithmetic, as the main job does
(:data:`sb3_kwta.paper.budgets.STRICT`): the same floats on any x86-64 CPU, so the default
cells at 6,000 episodes are the main job's Regular and kWTA runs, and a rerun anywhere
regenerates the tables. Every run folder keeps ``episodes.csv``, ``authors_cells.csv``,
``evaluation_episodes.csv`` and ``result.json``: both scorings, the epsilon trace's summary
(first episode with epsilon <= 1e-3), interference and locality, all computed from the final
``model.zip`` when the run ends. The models stay on disk but are not committed
(``results/ablation/.gitignore``): no table reads them, and a run retrains in seconds.
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_kwta.paper.differences import DIFFERENCES, PRESETS, effective_differences
from sb3_kwta.paper.experiment import ConfigError
from sb3_kwta.strict_json import write_json

NETS = ("regular", "kwta")
SEEDS = 20
SHORT_EPISODES = 6000
PAPER_EPISODES = 44_100
#: The authors' results script drops these run numbers (1-based) of its 30 kWTA runs
#: (``Results_4_26_2015.m``: ``id = [2,5,8,9,10,11,13,22,24,29]``); run n is our seed n - 1.
AUTHORS_EXCLUDED_RUNS = (2, 5, 8, 9, 10, 11, 13, 22, 24, 29)
#: A run is "frozen" when its epsilon has reached this value (the code's floor) ...
FROZEN_EPSILON = 1e-3
#: ... within this many episodes. The issue asks for "before episode 2000", which the paper's
#: rule cannot meet (at most one x0.999 per episode: 0.1 * 0.999**2000 = 0.0135 > 1e-3); the
#: tables give the fraction within the 6,000 episodes of stage 1.
FROZEN_BY_EPISODE = SHORT_EPISODES
#: The tables also give the fraction of runs whose epsilon started to decay before this episode.
EARLY_DECAY_EPISODE = 2000

_PRESET = PRESETS["authors2015"]


def _settings() -> dict[str, tuple[str, ...]]:
    out: dict[str, tuple[str, ...]] = {"default": ()}
    for name in DIFFERENCES:
        out[name] = (name,)
    out["authors2015"] = _PRESET
    out["authors2015+zero_losers"] = (*_PRESET, "zero_losers")
    for name in _PRESET:
        out[f"authors2015-{name}"] = tuple(n for n in _PRESET if n != name)
    return out


#: setting name -> the differences it switches on (stage 1, in the tables' order)
SETTINGS: dict[str, tuple[str, ...]] = _settings()
SINGLE_SETTINGS = tuple(DIFFERENCES)


def combo_name(differences: tuple[str, ...]) -> str:
    return "+".join(differences) if differences else "default"


@dataclass(frozen=True)
class AblationRun:
    differences: tuple[str, ...]  #: effective for ``net`` (sorted as in DIFFERENCES)
    net: str
    seed: int
    n_episodes: int

    def folder(self, out: Path) -> Path:
        return Path(out) / "runs" / f"e{self.n_episodes}" / combo_name(self.differences) / self.net / f"seed{self.seed}"

    # what :func:`sb3_kwta.paper.runner.run_one` asks of a run
    #: the scores of a run whose network diverged (it reached no goal)
    failed_scores = {"success_rate": 0.0, "authors_success_rate": 0.0}

    def config(self) -> dict[str, Any]:
        from sb3_kwta.paper.budgets import STRICT
        from sb3_kwta.paper.run_config import resolve_config

        return resolve_config(
            "sarsa",
            "puddle_world",
            self.net,
            seed=self.seed,
            hyperparams=STRICT,
            differences=self.differences,
            n_episodes=self.n_episodes,
            eval_every=None,
        )

    def train_options(self, stop_at_episodes: int | None) -> dict[str, Any]:
        return {"save_model": True}  # the scores read the final model

    def record(self) -> dict[str, Any]:
        return {
            "differences": list(self.differences),
            "combo": combo_name(self.differences),
            "net": self.net,
            "seed": self.seed,
            "n_episodes": self.n_episodes,
        }

    def score(self, folder: Path, config: dict[str, Any], out: Path) -> dict[str, Any]:
        from sb3_kwta.paper.evaluation import TabularReference

        return score_run(folder, config, TabularReference.load(reference_path(out)))


def run_of(setting: str, net: str, seed: int, n_episodes: int) -> AblationRun:
    if setting not in SETTINGS:
        raise ConfigError(f"unknown setting {setting!r}; allowed: {', '.join(SETTINGS)}")
    return AblationRun(effective_differences(SETTINGS[setting], net), net, int(seed), int(n_episodes))


def plan_stage(
    stage: int,
    out: Path,
    seeds: int = SEEDS,
    n_episodes: int | None = None,
    best_single: str | None = None,
    settings: list[str] | tuple[str, ...] | None = None,
    stage1_episodes: int = SHORT_EPISODES,
) -> list[AblationRun]:
    """The runs of one stage (duplicates removed), see the module doc.

    :param stage: 1, 2 or 3
    :param out: the study folder (stage 2 reads stage 1's results there to find the best single change)
    :param seeds: seeds per network and setting (stage 3: the extra kWTA seeds start at ``seeds``)
    :param n_episodes: training episodes (default: 6,000 in stage 1, 44,100 in stages 2 and 3)
    :param best_single: stage 2's single change (default: :func:`~sb3_kwta.paper.ablation_report.best_single_change` of stage 1)
    :param settings: stage 1 only: a subset of :data:`SETTINGS` (default: all)
    :param stage1_episodes: the budget of stage 1 whose results choose stage 2's best single change
    """
    runs: list[AblationRun] = []
    if stage == 1:
        n = n_episodes or SHORT_EPISODES
        runs = [run_of(s, net, seed, n) for s in (settings or SETTINGS) for net in NETS for seed in range(seeds)]
    elif stage == 2:
        n = n_episodes or PAPER_EPISODES
        best = best_single or _best_single_change(out, stage1_episodes)
        runs = [
            run_of(s, net, seed, n) for s in ("default", "authors2015", best) for net in NETS for seed in range(seeds)
        ]
    elif stage == 3:
        n = n_episodes or PAPER_EPISODES
        runs = [run_of("authors2015", "kwta", seed, n) for seed in range(seeds, seeds + len(AUTHORS_EXCLUDED_RUNS))]
    else:
        raise ValueError(f"stage must be 1, 2 or 3, got {stage!r}")
    return list(dict.fromkeys(runs))


def runnable(run: AblationRun) -> bool:
    """False when this version lacks a policy argument one of the run's differences needs."""
    from sb3_kwta.paper.differences import difference_hyperparams

    try:
        difference_hyperparams(run.differences, run.net)
    except ConfigError:
        return False
    return True


# ------------------------------------------------------------------------- one run
def reference_path(out: Path) -> Path:
    return Path(out) / "reference_tabular_sarsa.npz"


def ensure_reference(out: Path, seed: int = 0):
    """The study's tabular-SARSA reference (trained once, saved in the study folder)."""
    from sb3_kwta.paper.evaluation import TabularReference, tabular_sarsa_reference

    path = reference_path(out)
    if path.exists():
        return TabularReference.load(path)
    reference = tabular_sarsa_reference(seed=seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    reference.save(path)
    return reference


def epsilon_summary(episodes: pd.DataFrame, frozen_epsilon: float = FROZEN_EPSILON) -> dict[str, Any]:
    """From a run's ``episodes.csv``: the first episode whose epsilon is <= ``frozen_epsilon``
    (NaN if none), the first with epsilon below its start (the decay onset), the last epsilon."""
    eps = episodes["epsilon"].to_numpy(dtype=float)
    ep = episodes["episode"].to_numpy()
    below = np.flatnonzero(eps <= frozen_epsilon * (1 + 1e-9))
    decayed = np.flatnonzero(eps < eps[0] * (1 - 1e-12)) if len(eps) else np.array([])
    return {
        "first_episode_eps_floor": float(ep[below[0]]) if below.size else float("nan"),
        "decay_onset_episode": float(ep[decayed[0]]) if decayed.size else float("nan"),
        "final_epsilon": float(eps[-1]) if len(eps) else float("nan"),
    }


@functools.lru_cache(maxsize=4)
def _optimum(env_items: tuple[tuple[str, Any], ...], gamma: float):
    """The exact optimum of the task, computed once per worker process."""
    from sb3_kwta.paper.optimum import puddle_world_optimum

    return puddle_world_optimum(dict(env_items), gamma=gamma)


def score_run(folder: Path, config: dict[str, Any], reference) -> dict[str, Any]:
    """Both scorings, the epsilon summary, interference and locality of a finished run folder."""
    from sb3_kwta.paper.evaluation import authors_scoring, evaluate_puddle_world
    from sb3_kwta.paper.experiment import load_model
    from sb3_kwta.paper.representation import interference, locality

    model = load_model(folder)
    env_kwargs = dict(config["hyperparams"].get("env_kwargs") or {})
    result: dict[str, Any] = {}
    optimum = _optimum(tuple(sorted(env_kwargs.items())), float(model.gamma))
    ours = evaluate_puddle_world(model, env_kwargs, optimum=optimum)
    ours.pop("episodes").to_csv(folder / "evaluation_episodes.csv", index=False)
    result.update(ours)
    authors = authors_scoring(model, env_kwargs, reference=reference, optimum=optimum)
    authors.pop("authors_cells").to_csv(folder / "authors_cells.csv", index=False)
    result.update(authors)
    result.update(epsilon_summary(pd.read_csv(folder / "episodes.csv")))
    table, summary = interference(model, env_kwargs)
    result.update(summary)
    result["interference_curve"] = table[["distance", "ratio"]].to_dict(orient="list")
    table, summary = locality(model, env_kwargs)
    result.update(summary)
    result["locality_curve"] = table[["distance", "shared_top_k"]].to_dict(orient="list")
    return result


def run_stage(
    stage: int,
    out: str | Path,
    workers: int = 1,
    seeds: int = SEEDS,
    n_episodes: int | None = None,
    best_single: str | None = None,
    progress: bool = True,
    settings: list[str] | tuple[str, ...] | None = None,
    stage1_episodes: int = SHORT_EPISODES,
) -> list[dict[str, Any]]:
    """Run every unfinished run of a stage on ``workers`` processes; skip (and list) runs this
    version cannot make (an option the policy lacks)."""
    from sb3_kwta.paper.runner import run_stages

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ensure_reference(out)
    runs = plan_stage(stage, out, seeds, n_episodes, best_single, settings, stage1_episodes)
    blocked = [r for r in runs if not runnable(r)]
    todo = [r for r in runs if r not in blocked and not (r.folder(out) / "result.json").exists()]
    print(
        f"stage {stage}: {len(runs)} runs, {len(runs) - len(todo) - len(blocked)} finished, {len(todo)} to run, "
        f"{len(blocked)} blocked (this version lacks an option they need: "
        f"{sorted({combo_name(r.differences) for r in blocked})})"
    )
    if not todo:
        return []
    started = time.time()
    results = run_stages([(0, run, None) for run in todo], out, workers=workers, progress=progress)
    _log_stage(out, stage, len(todo), time.time() - started, workers)
    return results


def _log_stage(out: Path, stage: int, n_runs: int, seconds: float, workers: int) -> None:
    """Append one call's elapsed wall time to ``stages.json`` (the report sums them)."""
    path = out / "stages.json"
    log = json.loads(path.read_text()) if path.exists() else []
    log.append(
        {
            "stage": stage,
            "runs": n_runs,
            "wall_time_s": seconds,
            "workers": workers,
            "finished": time.strftime("%Y-%m-%d %H:%M"),
        }
    )
    write_json(path, log)


def stage_counts(out: str | Path = Path("results/ablation"), seeds: int = SEEDS) -> dict[int, int]:
    """Runs per stage; stage 2 counted as if its best single change were one that changes both
    networks (``carry_forward``): a kWTA-only best change reuses Regular's default runs (20 fewer)."""
    out = Path(out)
    return {
        1: len(plan_stage(1, out, seeds)),
        2: len(plan_stage(2, out, seeds, best_single="carry_forward")),
        3: len(plan_stage(3, out, seeds)),
    }


def _best_single_change(out: Path, n_episodes: int) -> str:
    from sb3_kwta.paper.ablation_report import best_single_change

    return best_single_change(out, n_episodes)
