"""Interference and locality of trained networks (sb3_kwta.paper.representation)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th

from sb3_kwta import SARSA
from sb3_kwta.paper.representation import interference, interference_matrix, locality


def model_of(net: str, **policy_kwargs) -> SARSA:
    env = gym.make("sb3_kwta/PuddleWorld-v0")
    return SARSA("KWTAPolicy", env, learning_rate=0.005, seed=0, policy_kwargs=dict(net=net, **policy_kwargs))


def test_linear_interference_is_the_input_code_overlap_plus_the_bias_term():
    model = model_of("linear")
    head = model.policy.head
    with th.no_grad():  # action 0 greedy everywhere, by a margin no update of 0.005 can close
        head.weight.zero_()
        head.bias.copy_(th.tensor([10.0, 0.0, 0.0, 0.0]))
    obs = np.array([[0.0, 0.0], [0.05, 0.0], [1.0, 1.0]])
    ratios = interference_matrix(model, obs)
    # dV(s') = alpha delta (x(s).x(s') + 1). Edge centre: sum_m exp(-m^2) = 1.38632 per pool;
    # x(0,0).x(0.05,0) = (2 e^-0.5 + e^-2.5 + e^-6.5) + 1.38632 = 2.68297; x(0,0).x(1,1) = 0
    self_overlap = 2 * sum(math.exp(-m * m) for m in range(21))
    assert self_overlap == pytest.approx(2.77264, abs=1e-5)
    assert ratios[0, 1] == pytest.approx((2.68297 + 1) / (2.77264 + 1), rel=1e-4)
    assert ratios[0, 2] == pytest.approx(1 / (2.77264 + 1), rel=1e-4)
    assert ratios[0, 0] == pytest.approx(1.0)


def test_interference_restores_the_weights():
    model = model_of("kwta", n_hidden=40)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    table, summary = interference(model)
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, before[key])
    assert set(summary) == {"interference_near", "interference_far", "interference_mean"}
    assert (table["pairs"] > 0).all() and table["pairs"].sum() == 441 * 440


def test_locality_of_a_code_where_the_same_units_always_win():
    model = model_of("kwta", n_hidden=40)  # k = 4
    hidden = model.policy.extractor.hidden
    with th.no_grad():
        hidden.bias.zero_()
        hidden.bias[:4] = 100.0  # units 0-3 win in every state
    table, summary = locality(model)
    assert summary["k"] == 4 and summary["majority_units"] == 4
    assert summary["shared_near"] == pytest.approx(1.0) and summary["shared_far"] == pytest.approx(1.0)


def test_locality_of_the_input_code_has_no_majority_units():
    _, summary = locality(model_of("linear"))  # 42 input units, k = 4
    assert summary["majority_units"] == 0
    assert summary["shared_near"] > summary["shared_far"]


def test_a_study_folders_saved_models_are_all_measured(tmp_path):
    from sb3_kwta.paper.experiment import train_run
    from sb3_kwta.paper.representation import representation_report
    from sb3_kwta.paper.run_config import resolve_config

    for agent, net in (("sarsa-linear", "linear"), ("sarsa-kwta", "kwta")):
        for seed in (0, 1):
            config = resolve_config(
                "sarsa",
                "puddle_world",
                net,
                seed=seed,
                n_episodes=3,
                hyperparams={"policy_kwargs": "dict(n_hidden=20)"} if net == "kwta" else None,
            )
            train_run(config, tmp_path / "runs" / "puddle_world" / agent / f"seed{seed}")
    (tmp_path / "runs" / "puddle_world" / "sarsa-kwta" / "seed1" / "model.zip").unlink()  # a run without a model
    figure = representation_report(tmp_path)
    runs = pd.read_csv(tmp_path / "interference_puddle_world.csv")
    assert sorted(zip(runs["agent"], runs["seed"])) == [("sarsa-kwta", 0), ("sarsa-linear", 0), ("sarsa-linear", 1)]
    assert (runs["interference_far"] > 0).all() and np.isfinite(runs["interference_far"]).all() and figure.exists()
    curves = pd.read_csv(tmp_path / "interference_curves_puddle_world.csv")
    assert set(curves["agent"]) == {"sarsa-linear", "sarsa-kwta"} and curves["distance"].max() > 1.0
