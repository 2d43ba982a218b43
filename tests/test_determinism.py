"""Determinism on CPU: the same seed gives the same run, bit for bit; another seed another run."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import sb3_kwta  # noqa: F401  (registers the env ids)
from sb3_kwta import SARSA
from sb3_kwta.callbacks import PuddleWorldEpsilon

N_STEPS = 400
ENVS = {
    "sb3_kwta/PuddleWorld-v0": dict(max_steps=20),
    "sb3_kwta/MountainCar-v0": dict(max_steps=30),
    "sb3_kwta/Acrobot-v0": dict(max_steps=30, start="gymnasium"),
}


def run(seed: int, net: str, n_envs: int, env_id: str = "sb3_kwta/PuddleWorld-v0", **kwargs):
    env = make_vec_env(env_id, n_envs=n_envs, env_kwargs=ENVS[env_id])
    model = SARSA(
        "KWTAPolicy",
        env,
        learning_rate=0.02,
        exploration_initial_eps=0.3,
        seed=seed,
        policy_kwargs=dict(net=net, n_hidden=24, n_bins=6),
        **kwargs,
    )
    initial = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(N_STEPS, callback=PuddleWorldEpsilon(initial_epsilon=0.3, td_threshold=100.0, decay=0.9))
    weights = [p.detach().clone() for p in model.policy.parameters()]
    returns = [(ep["r"], ep["l"]) for ep in model.ep_info_buffer]
    return initial, weights, returns, model


def bitwise_equal(a: list[th.Tensor], b: list[th.Tensor]) -> bool:
    return all(
        x.dtype == y.dtype and np.array_equal(x.detach().numpy().view(np.uint8), y.detach().numpy().view(np.uint8))
        for x, y in zip(a, b)
    )


@pytest.mark.parametrize("n_envs", [1, 4])
@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_same_seed_gives_bit_identical_weights_and_episode_returns(net, n_envs):
    init_a, weights_a, returns_a, model_a = run(3, net, n_envs)
    init_b, weights_b, returns_b, model_b = run(3, net, n_envs)
    assert bitwise_equal(init_a, init_b)
    assert bitwise_equal(weights_a, weights_b)
    assert len(returns_a) >= 10 and returns_a == returns_b
    assert list(model_a.ep_td_error_buffer) == list(model_b.ep_td_error_buffer)
    assert model_a.exploration_rate == model_b.exploration_rate
    assert model_a._rng.bit_generator.state == model_b._rng.bit_generator.state


@pytest.mark.parametrize("n_envs", [1, 4])
@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_different_seed_gives_different_weights_and_episode_returns(net, n_envs):
    init_a, weights_a, returns_a, _ = run(3, net, n_envs)
    init_b, weights_b, returns_b, _ = run(4, net, n_envs)
    assert not any(th.equal(x, y) for x, y in zip(init_a, init_b))
    assert not any(th.equal(x, y) for x, y in zip(weights_a, weights_b))
    assert returns_a != returns_b


@pytest.mark.parametrize("env_id", ["sb3_kwta/MountainCar-v0", "sb3_kwta/Acrobot-v0"])
def test_same_seed_is_bit_identical_on_the_other_tasks(env_id):
    _, weights_a, returns_a, _ = run(5, "kwta", 2, env_id)
    _, weights_b, returns_b, _ = run(5, "kwta", 2, env_id)
    assert bitwise_equal(weights_a, weights_b) and returns_a == returns_b and len(returns_a) > 0


def test_autograd_path_is_deterministic_too():
    _, weights_a, returns_a, _ = run(3, "kwta", 2, gradient="autograd")
    _, weights_b, returns_b, _ = run(3, "kwta", 2, gradient="autograd")
    assert bitwise_equal(weights_a, weights_b) and returns_a == returns_b


def test_predict_and_global_random_state_do_not_shift_the_training_draws():
    """Calling predict (global numpy RNG) between learn calls leaves the training run unchanged."""
    _, _, _, reference = run(3, "kwta", 1)
    env = make_vec_env("sb3_kwta/PuddleWorld-v0", n_envs=1, env_kwargs=ENVS["sb3_kwta/PuddleWorld-v0"])
    model = SARSA(
        "KWTAPolicy",
        env,
        learning_rate=0.02,
        exploration_initial_eps=0.3,
        seed=3,
        policy_kwargs=dict(net="kwta", n_hidden=24, n_bins=6),
    )
    callback = PuddleWorldEpsilon(initial_epsilon=0.3, td_threshold=100.0, decay=0.9)
    model.learn(N_STEPS // 2, callback=callback)
    np.random.seed(999)
    model.predict(np.zeros((5, 2), dtype=np.float32))
    model.learn(N_STEPS // 2, callback=callback, reset_num_timesteps=False)
    # not equal to one learn(N) call in general (the linear schedule's horizon differs), but the
    # epsilon callback overrides it, so the two runs agree exactly
    assert bitwise_equal(list(model.policy.parameters()), list(reference.policy.parameters()))
