"""The scores of a finished run folder of a study: the paper's evaluation of one run.

:func:`evaluate_run` is what :func:`sb3_kwta.paper.runner.run_one` computes after a study's run
trains (and ``sb3-kwta evaluate`` on any run folder); the ablation scores its runs with both
scorings and the representation measures (:func:`sb3_kwta.paper.ablation.score_run`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: Puddle-world scorings of :func:`evaluate_run`: the paper's text, the authors' code, both.
SCORINGS = ("paper", "authors", "both")


def evaluate_run(
    run_dir: Path, config: dict[str, Any], scoring: str = "paper", trust_pickle: bool = False
) -> dict[str, Any]:
    """The paper's evaluation of a finished run folder (writes ``evaluation_episodes.csv``).

    :param scoring: puddle world only: ``"paper"`` (default; the paper's text,
        :func:`~sb3_kwta.paper.evaluation.evaluate_puddle_world`), ``"authors"`` (the authors'
        code, :func:`~sb3_kwta.paper.evaluation.authors_scoring`, with a tabular-SARSA
        reference trained here, seed 0; writes ``authors_cells.csv``) or ``"both"``
    :param trust_pickle: load the model with SB3's loader (see :func:`sb3_kwta.paper.experiment.load_model`)
    """
    import gymnasium as gym

    from sb3_kwta.paper.evaluation import (
        authors_scoring,
        compare_mountain_car_values,
        evaluate_frozen,
        evaluate_puddle_world,
    )
    from sb3_kwta.paper.experiment import env_wrapper_of, load_model
    from sb3_kwta.paper.mountain_car_optimum import optimum_for

    if scoring not in SCORINGS:
        raise ValueError(f"scoring must be one of {SCORINGS}, got {scoring!r}")
    model = load_model(run_dir, trust_pickle=trust_pickle)
    env_kwargs = dict(config["hyperparams"].get("env_kwargs") or {})
    task = config["task"]
    if task == "puddle_world":
        result = evaluate_puddle_world(model, env_kwargs) if scoring != "authors" else {"episodes": None}
        if scoring != "paper":
            authors = authors_scoring(model, env_kwargs)
            authors.pop("authors_cells").to_csv(run_dir / "authors_cells.csv", index=False)
            result.update(authors)
        if result["episodes"] is None:
            result.pop("episodes")
            return result
    elif scoring != "paper":
        raise ValueError(f"scoring {scoring!r} is defined for puddle_world only, not {task}")
    else:
        wrap = env_wrapper_of(config["hyperparams"]) or (lambda env: env)  # Gymnasium's tasks: GoalInfo
        result = evaluate_frozen(
            model,
            lambda: wrap(gym.make(config["env_id"], **env_kwargs)),
            n_episodes=int(config["n_test_episodes"]),
            seed=config["seed"] + 20_000,
        )
        if task == "mountain_car":
            values = compare_mountain_car_values(model, optimum_for(env_kwargs, float(model.gamma)))
            result.update({k: values[k] for k in ("value_rmse", "value_mae", "value_corr")})
    result.pop("episodes").to_csv(run_dir / "evaluation_episodes.csv", index=False)
    return result
