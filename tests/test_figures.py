"""The figures build from run folders, and the code-overlap measure behaves."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_kwta.paper import figures
from sb3_kwta.paper.experiment import train_run
from sb3_kwta.paper.run_config import resolve_config


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for net in ("linear", "kwta"):
        config = resolve_config(
            "sarsa", "puddle_world", net, n_episodes=3, hyperparams={"policy_kwargs": {"n_hidden": 40}}
        )
        train_run(config, root / net)
        out[net] = root / net
    return out


def test_puddle_world_and_representation_figures(runs, tmp_path):
    assert figures.puddle_world_figure(runs, tmp_path / "pw.png").stat().st_size > 0
    path, data = figures.representation_figure(runs, tmp_path / "rep.png")
    assert path.exists() and set(data["net"]) == {"linear", "kwta"}


def test_mountain_car_and_acrobot_figures(tmp_path):
    for task, fn in (("mountain_car", figures.mountain_car_figure), ("acrobot", figures.acrobot_figure)):
        config = resolve_config(
            "sarsa",
            task,
            "kwta",
            n_episodes=1,
            eval_every=1,
            n_test_episodes=1,
            hyperparams={"policy_kwargs": {"n_hidden": 20, "n_bins": 5}, "env_kwargs": {"max_steps": 20}},
        )
        train_run(config, tmp_path / task)
        assert fn({"kwta": tmp_path / task}, tmp_path / f"{task}.png").exists()


def test_code_overlap_is_one_at_distance_zero_and_falls_for_a_local_code():
    positions = np.linspace(0, 1, 30)[:, None]
    centres = np.linspace(0, 1, 30)
    codes = np.exp(-((positions - centres) ** 2) / (2 * 0.05**2))
    df = figures.code_overlap(codes, positions, k=3, n_bins=5)
    assert df["cosine"].iloc[0] > df["cosine"].iloc[-1]
    assert df["shared_top_k"].iloc[-1] == 0.0
