"""The three networks and KWTAPolicy."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import ConstantSchedule

from sb3_kwta.policies import KWTAExtractor, KWTAPolicy, LinearExtractor, RegularExtractor

OBS = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
ACT = spaces.Discrete(4)
LR = ConstantSchedule(0.005)


def make(**kwargs) -> KWTAPolicy:
    return KWTAPolicy(OBS, ACT, LR, **kwargs)


@pytest.mark.parametrize(
    ("net", "extractor", "features"),
    [("linear", LinearExtractor, 42), ("regular", RegularExtractor, 220), ("kwta", KWTAExtractor, 220)],
)
def test_net_selects_the_papers_network(net, extractor, features):
    policy = make(net=net)
    assert isinstance(policy.extractor, extractor)
    assert policy.extractor.features_dim == features
    assert policy.head.in_features == features and policy.head.out_features == 4


def test_k_defaults_to_ten_percent_of_the_hidden_units():
    assert make(n_hidden=220).k == 22
    assert make(n_hidden=2604).k == 260
    assert make(n_hidden=8400, n_bins=20).k == 840
    assert make(n_hidden=100, k=7).k == 7


def test_kwta_policy_hidden_code_has_k_winners():
    policy = make(net="kwta")
    h = policy.extractor(th.rand(16, 2))
    assert ((h > 1 / (1 + np.e)).sum(dim=1) == 22).all()


def test_weights_start_uniform_in_plus_minus_init_range():
    policy = make(net="kwta", init_range=0.05)
    params = th.cat([p.flatten() for p in policy.q_net.parameters()])
    assert params.abs().max() <= 0.05 and params.std() > 0.02
    assert make(net="linear", init_range=0.5).head.weight.abs().max() > 0.1


def test_target_network_starts_equal_to_q_network():
    policy = make(net="regular")
    for p, t in zip(policy.q_net.parameters(), policy.q_net_target.parameters()):
        assert th.equal(p, t)


def test_default_optimizer_is_plain_sgd_with_the_schedule_rate():
    policy = make()
    assert type(policy.optimizer) is th.optim.SGD
    assert policy.optimizer.param_groups[0]["lr"] == 0.005
    assert policy.has_closed_form_update()
    assert not make(optimizer_kwargs=dict(momentum=0.9)).has_closed_form_update()
    assert not make(optimizer_class=th.optim.Adam).has_closed_form_update()


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_closed_form_update_equals_autograd_sgd_step(net):
    th.manual_seed(0)
    policy = make(net=net, init_range=0.3)
    reference = make(net=net)
    reference.load_state_dict(policy.state_dict())
    obs = th.rand(5, 2)
    actions = th.tensor([0, 3, 1, 1, 2])
    delta = th.randn(5)

    q, cache = policy.q_values_with_cache(th.cat([obs, th.rand(5, 2)]))
    policy.td_update(cache, actions, 0.1 * delta)

    opt = th.optim.SGD(reference.q_net.parameters(), lr=0.1)
    loss = -(delta * reference.q_net(obs).gather(1, actions[:, None]).squeeze(1)).sum()
    loss.backward()
    opt.step()
    for p, r in zip(policy.q_net.parameters(), reference.q_net.parameters()):
        assert th.allclose(p, r, atol=1e-6)


def test_constructor_arguments_round_trip_through_policy_save_load(tmp_path):
    policy = make(net="kwta", n_hidden=50, k=6, n_bins=10, q=0.4, shunt=0.5, zero_losers=True, init_range=0.1)
    policy.save(tmp_path / "policy.pt")
    loaded = KWTAPolicy.load(tmp_path / "policy.pt")
    for name in ("net", "n_hidden", "k", "n_bins", "q", "shunt", "zero_losers", "init_range", "low", "high"):
        assert getattr(loaded, name) == getattr(policy, name), name
    obs = th.rand(9, 2)
    assert th.equal(loaded.q_net(obs), policy.q_net(obs))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(net="deep"), "net must be one of"),
        (dict(n_hidden=0), "n_hidden"),
        (dict(k=0), "k must be"),
        (dict(k=220), "k must be"),
        (dict(k_ratio=1.2), "k_ratio"),
        (dict(k_ratio=0.0), "k_ratio"),
        (dict(q=1.0), "q must"),
        (dict(n_bins=0), "n_bins"),
        (dict(init_range=0.0), "init_range"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_non_discrete_action_space_raises():
    with pytest.raises(ValueError, match="Discrete"):
        KWTAPolicy(OBS, spaces.Box(-1, 1, shape=(1,)), LR)


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_bias_false_builds_networks_without_biases(net):
    policy = make(net=net, n_hidden=20, bias=False)
    assert all("bias" not in name for name, _ in policy.q_net.named_parameters())
    assert policy.head.bias is None
    assert policy._get_constructor_parameters()["bias"] is False


def test_bias_false_closed_form_update_matches_autograd():
    """With no biases the closed-form SARSA step is still exactly SGD on -delta q(s, a)."""
    th.manual_seed(0)
    policy = make(net="kwta", n_hidden=20, k=3, bias=False)
    obs = th.rand(3, 2)
    actions, step = th.tensor([0, 2, 1]), th.tensor([0.3, -0.2, 0.1])
    reference = {k: v.clone() for k, v in policy.q_net.state_dict().items()}
    q, cache = policy.q_values_with_cache(obs)
    policy.td_update(cache, actions, step)
    closed = {k: v.clone() for k, v in policy.q_net.state_dict().items()}

    policy.q_net.load_state_dict(reference)
    q_sa = policy.q_net(obs).gather(1, actions[:, None]).squeeze(1)
    policy.q_net.zero_grad()
    (-(step * q_sa).sum()).backward()
    with th.no_grad():
        for p in policy.q_net.parameters():
            p -= p.grad
    for name, value in policy.q_net.state_dict().items():
        th.testing.assert_close(closed[name], value, rtol=1e-5, atol=1e-7)


def test_bias_must_be_a_bool():
    with pytest.raises(ValueError, match="bias must be True or False"):
        make(bias="no")


def test_sarsa_stores_its_weights_once_and_loads_files_with_a_stale_target_copy(tmp_path):
    """SARSA has no target network: q_net_target is q_net. Older files hold a stale target copy,
    which must not overwrite the weights on load."""
    from sb3_kwta import SARSA

    model = SARSA("KWTAPolicy", "sb3_kwta/PuddleWorld-v0", seed=0, policy_kwargs=dict(n_hidden=30))
    model.learn(300)
    assert model.policy.q_net_target is model.policy.q_net
    state = model.policy.state_dict()
    old_style = {k: (v.clone() * 0 + 7.0 if k.startswith("q_net_target.") else v.clone()) for k, v in state.items()}
    fresh = SARSA("KWTAPolicy", "sb3_kwta/PuddleWorld-v0", seed=1, policy_kwargs=dict(n_hidden=30))
    fresh.policy.load_state_dict(old_style)
    for key, value in fresh.policy.q_net.state_dict().items():
        th.testing.assert_close(value, state["q_net." + key])
    model.save(tmp_path / "m.zip")
    loaded = SARSA.load(tmp_path / "m.zip")
    assert loaded.policy.q_net_target is loaded.policy.q_net
    for key, value in loaded.policy.q_net.state_dict().items():
        th.testing.assert_close(value, state["q_net." + key])


@pytest.mark.parametrize("bias", [True, False])
@pytest.mark.parametrize("net", ["regular", "kwta"])
def test_the_updates_carried_pass_is_the_forward_pass_at_the_new_weights(net, bias):
    """The engines' one sweep over W1 (engine.carries_pass): after the update at s, the net inputs
    of s' come from the rank-one identity, those of the state after it from the updated rows."""
    from sb3_kwta.q_kernels import heads_into, td_update_carrying

    th.manual_seed(1)
    policy = make(net=net, n_hidden=60, k=6, bias=bias, init_range=0.3, hidden_lr_scale=0.5)
    closed = policy.closed_form_net()
    s, s_next, s_after = (np.random.default_rng(i).random((3, 2), dtype=np.float32) for i in range(3))
    actions, steps = np.array([0, 3, 1]), np.array([0.4, -0.3, 0.2], dtype=np.float32)
    _, cache = closed.q_values_with_cache(s)
    _, next_cache = closed.q_values_with_cache(s_next)
    _, after = closed.q_values_with_cache(s_after)
    eta_next, eta_after = np.empty_like(next_cache.eta), np.empty_like(after.eta)
    td_update_carrying(
        closed.arrays, cache.x, cache.h, actions, steps, next_cache.x, next_cache.eta, eta_next, after.x, eta_after
    )
    q_next, fresh = closed.q_values_with_cache(s_next)  # a forward pass at the new weights
    np.testing.assert_allclose(eta_next, fresh.eta, rtol=1e-5, atol=1e-6)
    assert np.abs(eta_next - next_cache.eta).max() > 1e-3  # the update did move them
    np.testing.assert_array_equal(eta_after, closed.q_values_with_cache(s_after)[1].eta)  # the same floats
    h, q = np.empty_like(eta_next), np.empty_like(q_next)
    heads_into(closed.arrays, eta_next, h, q)  # kWTA's winners chosen on the carried net inputs
    np.testing.assert_allclose(q, q_next, rtol=1e-5, atol=1e-6)

    # the weights are td_update's, bit for bit
    th.manual_seed(1)
    reference = make(net=net, n_hidden=60, k=6, bias=bias, init_range=0.3, hidden_lr_scale=0.5)
    ref_net = reference.closed_form_net()
    ref_net.td_update(ref_net.q_values_with_cache(s)[1], actions, steps)
    for p, r in zip(policy.q_net.parameters(), reference.q_net.parameters()):
        assert th.equal(p, r)
