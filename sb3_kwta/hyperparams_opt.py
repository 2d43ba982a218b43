"""Optuna search space of SARSA, in the form RL Baselines3 Zoo expects.

rl_zoo3 tunes an algorithm through two tables of ``rl_zoo3.hyperparams_opt``:
``HYPERPARAMS_SAMPLER[algo](trial, n_actions, n_envs, additional_args)`` returns the
keyword arguments of one trial's model, and ``HYPERPARAMS_CONVERTER[algo](params)``
turns a finished trial's raw ``trial.params`` back into the same arguments (for
``train --storage ... --study-name ... --trial-id N``). :mod:`sb3_kwta.zoo` adds
:func:`sample_sarsa_params` and :func:`convert_sarsa_params` to both.

The space covers what the paper fixes by hand per task: the step size alpha, gamma,
the kWTA network's size ``n_hidden``, its sparsity ``k_ratio`` and bias placement
``q``, the Gaussian code's ``n_bins`` (section 3.3), and the exploration schedule.
The network is always the paper's kWTA one (the Linear and Regular networks are what
it is compared with, not a hyperparameter).

The exploration schedule tuned here is SARSA's own linear one (``exploration_*``,
task-independent); the paper's per-task schedules are callbacks in
``hyperparams/sarsa.yml`` and would overwrite it, so :mod:`sb3_kwta.zoo` drops the
YAML's callbacks while tuning SARSA.
"""

from __future__ import annotations

from typing import Any

__all__ = ["convert_sarsa_params", "sample_sarsa_params"]


def convert_sarsa_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    Turn raw sampled values into SARSA's keyword arguments.

    :param sampled_params: ``trial.params`` of a SARSA trial
    :return: ``learning_rate``, ``gamma``, the three ``exploration_*`` arguments and
        ``policy_kwargs`` (a kWTA network)
    """
    params = dict(sampled_params)
    policy_kwargs = {"net": "kwta"}
    for name in ("n_hidden", "k_ratio", "q", "n_bins"):
        policy_kwargs[name] = params.pop(name)
    # gamma is searched as 1 - gamma on a log scale, as rl_zoo3 does for DQN/PPO:
    # 0.9 and 0.99 are as far apart as 0.99 and 0.999.
    params["gamma"] = 1.0 - params.pop("one_minus_gamma")
    return {**params, "policy_kwargs": policy_kwargs}


def sample_sarsa_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sample one SARSA configuration (rl_zoo3's sampler signature).

    Ranges bracket the paper's settings of all three tasks (alpha 0.0001-0.005,
    gamma 0.99, 10 % winners, q 0.25, 20-60 bins).

    :param trial: the Optuna trial
    :param n_actions: unused (continuous-action noise only)
    :param n_envs: unused
    :param additional_args: unused (HER only)
    :return: keyword arguments of :class:`sb3_kwta.SARSA`
    """
    sampled = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 0.05, log=True),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 1e-3, 0.1, log=True),
        "n_hidden": trial.suggest_int("n_hidden", 32, 1024, log=True),
        "k_ratio": trial.suggest_float("k_ratio", 0.02, 0.3),
        "q": trial.suggest_float("q", 0.05, 0.95),
        "n_bins": trial.suggest_int("n_bins", 5, 60),
        # initial above 0.01 and final below it, so epsilon never grows
        "exploration_initial_eps": trial.suggest_float("exploration_initial_eps", 0.01, 0.3, log=True),
        "exploration_final_eps": trial.suggest_float("exploration_final_eps", 1e-4, 0.01, log=True),
        "exploration_fraction": trial.suggest_float("exploration_fraction", 0.05, 1.0),
    }
    hyperparams = convert_sarsa_params(sampled)
    trial.set_user_attr("gamma", hyperparams["gamma"])
    return hyperparams
