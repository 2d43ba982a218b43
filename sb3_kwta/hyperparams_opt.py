"""Optuna search space of SARSA, in the form RL Baselines3 Zoo expects.

rl_zoo3 tunes an algorithm through two tables of ``rl_zoo3.hyperparams_opt``:
``HYPERPARAMS_SAMPLER[algo](trial, n_actions, n_envs, additional_args)`` returns the
keyword arguments of one trial's model, and ``HYPERPARAMS_CONVERTER[algo](params)``
turns a finished trial's raw ``trial.params`` back into the same arguments (for
``train --storage ... --study-name ... --trial-id N``). :mod:`sb3_kwta.zoo` adds
:func:`sample_sarsa_params` and :func:`convert_sarsa_params` to both.

The space covers what the paper fixes by hand per task: the step size alpha, gamma,
the Gaussian code's ``n_bins`` (section 3.3), the hidden layer's size ``n_hidden``
(Regular and kWTA), the kWTA layer's sparsity ``k_ratio`` and bias placement ``q``
(kWTA only), and the exploration schedule. The network is the paper's kWTA one unless
the env's entry chooses another (``policy_kwargs`` with ``net='regular'`` or
``'linear'``): the entry's ``policy_kwargs`` are the base that the sampled values
complete and override, so its ``low``/``high`` (needed for an unbounded observation
space such as CartPole's), ``net``, ``shunt`` etc. stay. :mod:`sb3_kwta.zoo` passes
them as ``policy_kwargs=`` (rl_zoo3's sampler signature has no place for them).

Beyond the paper (issue 23) it also searches what the textbook's Sarsa(lambda) uses: the trace
decay ``trace_lambda`` (0 to 0.95), a step normalised by the gradient's squared norm
(``normalize_step``, with its own alpha range 0.01-1), optimistic initial values (``q_init=0``)
and no exploration beyond them (epsilon 0). :mod:`sb3_kwta.zoo` scores a SARSA trial by the mean
of all its evaluations (the area under its learning curve), so a trial that learns part of the
task scores above one that never leaves the floor, and prunes on that running mean.

The exploration schedule tuned here is SARSA's own linear one (``exploration_*``,
task-independent); the paper's per-task schedules are callbacks in
``hyperparams/sarsa.yml`` and would overwrite it, so :mod:`sb3_kwta.zoo` drops the
YAML's callbacks while tuning SARSA and when replaying a trial.
"""

from __future__ import annotations

from typing import Any

__all__ = ["convert_dqn_kwta_params", "convert_sarsa_params", "sample_dqn_kwta_params", "sample_sarsa_params"]


#: The tuned network arguments of each net (the Gaussian code's bins for all).
TUNED_NET_ARGS = {
    "linear": ("n_bins",),
    "regular": ("n_hidden", "n_bins"),
    "kwta": ("n_hidden", "k_ratio", "q", "n_bins"),
}


def _net(sampled_params: dict[str, Any], policy_kwargs: dict[str, Any] | None) -> str:
    """The network of a trial: the entry's ``net``, else read off which arguments were tuned."""
    net = (policy_kwargs or {}).get("net")
    if net is None:
        net = "kwta" if "k_ratio" in sampled_params else "regular" if "n_hidden" in sampled_params else "linear"
        if not sampled_params.keys() & {"n_bins", "n_hidden"}:
            net = "kwta"
    if net not in TUNED_NET_ARGS:
        raise ValueError(f"policy_kwargs' net must be one of {sorted(TUNED_NET_ARGS)}, got {net!r}")
    return net


def convert_sarsa_params(sampled_params: dict[str, Any], policy_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    Turn raw sampled values into SARSA's keyword arguments.

    :param sampled_params: ``trial.params`` of a SARSA trial
    :param policy_kwargs: the env entry's ``policy_kwargs``, which the tuned network
        arguments complete and override (None: the kWTA network's defaults)
    :return: ``learning_rate``, ``gamma``, the three ``exploration_*`` arguments and
        ``policy_kwargs``
    """
    params = dict(sampled_params)
    net = _net(params, policy_kwargs)
    merged = {**(policy_kwargs or {}), "net": net}
    # beyond the paper: the step normalised by ||grad q||^2 (its own alpha range), traces,
    # optimistic initial values, no exploration beyond them
    if "normalized_learning_rate" in params:
        params["learning_rate"] = params.pop("normalized_learning_rate")
        params["normalize_step"] = True
    if params.pop("optimism", "none") == "zero":
        merged["q_init"] = 0.0
    if params.pop("hidden_layer", "learned") == "frozen":
        merged["hidden_lr_scale"] = 0.0  # the fixed random code stays local (benchmarks/kwta_locality.py)
    if params.pop("exploration", "epsilon") == "none":
        for name in ("exploration_initial_eps", "exploration_final_eps"):
            params[name] = 0.0
    if "k_ratio" in params:
        merged.pop("k", None)  # a fixed k would override the tuned k_ratio
    for name in TUNED_NET_ARGS[net]:
        if name in params:
            merged[name] = params.pop(name)
    # gamma is searched as 1 - gamma on a log scale, as rl_zoo3 does for DQN/PPO:
    # 0.9 and 0.99 are as far apart as 0.99 and 0.999.
    params["gamma"] = 1.0 - params.pop("one_minus_gamma")
    return {**params, "policy_kwargs": merged}


def sample_sarsa_params(
    trial: Any, n_actions: int, n_envs: int, additional_args: dict, policy_kwargs: dict[str, Any] | None = None
) -> dict[str, Any]:
    """
    Sample one SARSA configuration (rl_zoo3's sampler signature, plus the entry's ``policy_kwargs``).

    Ranges bracket the paper's settings of all three tasks (alpha 0.0001-0.005,
    gamma 0.99, 10 % winners, q 0.25, 20-60 bins). Beyond the paper: SARSA(lambda), the normalised
    step, optimism, no epsilon, and the hidden layer learned or frozen at its random initialisation
    (``hidden_lr_scale=0``: the fixed sparse code that reached the zoo's DQN scores in issue 23's
    pilot, with 2000 units and 1 % winners, inside the ranges 32-2048 units and 1-30 % winners).

    :param trial: the Optuna trial
    :param n_actions: unused (continuous-action noise only)
    :param n_envs: unused
    :param additional_args: unused (HER only)
    :param policy_kwargs: the env entry's ``policy_kwargs``: its ``net`` decides which network
        arguments are tuned, and its other keys are kept
    :return: keyword arguments of :class:`sb3_kwta.SARSA`
    """
    net = _net({}, policy_kwargs) if (policy_kwargs or {}).get("net") else "kwta"
    sampled: dict[str, Any] = {}
    if trial.suggest_categorical("normalize_step", [False, True]):
        # alpha as the fraction of the TD error one update removes (SARSA(normalize_step=True))
        sampled["normalized_learning_rate"] = trial.suggest_float("normalized_learning_rate", 0.01, 1.0, log=True)
    else:
        sampled["learning_rate"] = trial.suggest_float("learning_rate", 1e-5, 0.05, log=True)
    sampled["one_minus_gamma"] = trial.suggest_float("one_minus_gamma", 1e-4, 0.1, log=True)
    sampled["trace_lambda"] = trial.suggest_categorical("trace_lambda", [0.0, 0.5, 0.8, 0.9, 0.95])
    # optimism: every Q starts at 0 (optimistic under negative rewards, the textbook's device)
    sampled["optimism"] = trial.suggest_categorical("optimism", ["none", "zero"])
    if net != "linear":
        sampled["n_hidden"] = trial.suggest_int("n_hidden", 32, 2048, log=True)
        # the hidden layer learned (the paper) or frozen at its random initialisation
        sampled["hidden_layer"] = trial.suggest_categorical("hidden_layer", ["learned", "frozen"])
    if net == "kwta":
        sampled["k_ratio"] = trial.suggest_float("k_ratio", 0.01, 0.3, log=True)
        sampled["q"] = trial.suggest_float("q", 0.05, 0.95)
    sampled["n_bins"] = trial.suggest_int("n_bins", 5, 60)
    # epsilon-greedy, or none at all (greedy: optimism or ties must explore)
    sampled["exploration"] = trial.suggest_categorical("exploration", ["epsilon", "none"])
    sampled.update(
        # initial above 0.01 and final below it, so epsilon never grows
        exploration_initial_eps=trial.suggest_float("exploration_initial_eps", 0.01, 0.3, log=True),
        exploration_final_eps=trial.suggest_float("exploration_final_eps", 1e-4, 0.01, log=True),
        exploration_fraction=trial.suggest_float("exploration_fraction", 0.05, 1.0),
    )
    hyperparams = convert_sarsa_params(sampled, {**(policy_kwargs or {}), "net": net})
    trial.set_user_attr("gamma", hyperparams["gamma"])
    return hyperparams


# --- SB3's DQN with KWTAPolicy ----------------------------------------------------------
#: The kWTA network's sizes tuned in place of rl_zoo3's ``net_arch`` (KWTAPolicy takes no net_arch).
DQN_KWTA_SIZES = {"n_hidden": [110, 220, 440, 880], "k_ratio": [0.05, 0.1, 0.2]}


def sample_dqn_kwta_params(
    trial: Any, n_actions: int, n_envs: int, additional_args: dict, policy_kwargs: dict[str, Any] | None = None
) -> dict[str, Any]:
    """rl_zoo3's DQN sampler with the kWTA network's ``n_hidden`` and ``k_ratio`` in ``policy_kwargs``
    in place of its ``net_arch`` (which it still samples: a trial's parameters then replay with
    rl_zoo3's own conversion plus :func:`convert_dqn_kwta_params`)."""
    from rl_zoo3.hyperparams_opt import sample_dqn_params

    params = sample_dqn_params(trial, n_actions, n_envs, additional_args)
    sizes = {name: trial.suggest_categorical(name, choices) for name, choices in DQN_KWTA_SIZES.items()}
    params["policy_kwargs"] = {**dict(policy_kwargs or {}), **sizes}
    return params


def convert_dqn_kwta_params(params: dict[str, Any], policy_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """rl_zoo3's off-policy conversion, with ``policy_kwargs`` made for KWTAPolicy: the entry's
    ``policy_kwargs`` completed by the sampled ``n_hidden`` / ``k_ratio``, and no ``net_arch``."""
    from rl_zoo3.hyperparams_opt import convert_offpolicy_params

    params = dict(params)
    sizes = {name: params.pop(name) for name in DQN_KWTA_SIZES if name in params}
    converted = convert_offpolicy_params(params)
    converted["policy_kwargs"] = {**dict(policy_kwargs or {}), **sizes}
    return converted


def progress_trial_eval_callback() -> type:
    """rl_zoo3's ``TrialEvalCallback`` scored by the mean of all the trial's evaluations so far.

    rl_zoo3 scores a trial by its last evaluation and prunes on each evaluation's score. On a
    task where most settings never reach the goal (MountainCar-v0, Acrobot-v1: every episode
    scores the floor until the first success), that gives every trial the same value and the
    sampler nothing to follow. The running mean (the area under the learning curve, scaled)
    rises with any evaluation above the floor and still favours a trial that learns early and
    keeps it; it is what is reported for pruning and what the trial returns. The class acts
    every ``eval_freq`` calls and says so (``episode_level``, ``steps_to_next_call``), so SARSA
    keeps its compiled engine while tuning.
    """
    import numpy as np
    from rl_zoo3.callbacks import TrialEvalCallback
    from stable_baselines3.common.callbacks import EvalCallback

    class ProgressTrialEvalCallback(TrialEvalCallback):
        episode_level = True

        def steps_to_next_call(self) -> int:
            return self.eval_freq - self.n_calls % self.eval_freq

        def _on_step(self) -> bool:
            if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
                return True
            continue_training = EvalCallback._on_step(self)  # one evaluation: its mean in last_mean_reward
            self.eval_idx += 1
            self.evaluation_means = [*getattr(self, "evaluation_means", []), self.last_mean_reward]
            self.last_mean_reward = float(np.mean(self.evaluation_means))  # rl_zoo3 returns this
            self.trial.report(self.last_mean_reward, self.eval_idx)
            if self.trial.should_prune():
                self.is_pruned = True
                return False
            return continue_training

    return ProgressTrialEvalCallback
