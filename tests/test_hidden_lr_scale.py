"""``KWTAPolicy(hidden_lr_scale=...)``: the hidden layer's step as a fraction of alpha (0 freezes it)."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_kwta import SARSA
from sb3_kwta.envs import PuddleWorldEnv
from sb3_kwta.policies import KWTAPolicy


def _lr(_):
    return 0.1


def _model(net="kwta", engine="auto", **policy_kwargs):
    return SARSA(
        "KWTAPolicy",
        PuddleWorldEnv(max_steps=60),
        learning_rate=0.05,
        engine=engine,
        seed=4,
        policy_kwargs=dict(net=net, n_hidden=40, n_bins=8, **policy_kwargs),
    )


@pytest.mark.parametrize("engine", ["python", "compiled"])
@pytest.mark.parametrize("trace_lambda", [0.0, 0.8])
def test_scale_zero_freezes_the_hidden_layer_and_the_head_learns(engine, trace_lambda):
    model = _model(hidden_lr_scale=0.0, engine=engine)
    model.trace_lambda = trace_lambda
    hidden = [p.detach().clone() for p in model.policy.extractor.hidden.parameters()]
    head = model.policy.head.weight.detach().clone()
    model.learn(800)
    assert model.engine_used == engine
    for before, after in zip(hidden, model.policy.extractor.hidden.parameters()):
        np.testing.assert_array_equal(before.numpy(), after.detach().numpy())
    assert not np.array_equal(head.numpy(), model.policy.head.weight.detach().numpy())


@pytest.mark.parametrize("net", ["regular", "kwta"])
def test_closed_form_step_and_sgd_scale_the_hidden_layers_step(net):
    """One update of ``alpha delta`` = 0.2 at (s, a): the head moves by 0.2 grad q, the hidden layer by
    0.3 * 0.2 grad q (grad q from torch's autograd on an unscaled copy); the closed form and the
    policy's own SGD optimizer (a hook scales the hidden gradient) both do that."""
    scale, step, action = 0.3, 0.2, 2
    state = th.tensor([[0.3, 0.8]])
    box, acts = spaces.Box(0, 1, (2,)), spaces.Discrete(4)
    policy = KWTAPolicy(box, acts, lambda _: step, net=net, n_hidden=30, hidden_lr_scale=scale)
    plain = KWTAPolicy(box, acts, lambda _: step, net=net, n_hidden=30)
    plain.load_state_dict(policy.state_dict())
    plain.q_net(state)[0, action].backward()
    expected = {
        name: (p + (scale if "hidden" in name else 1.0) * step * p.grad).detach()
        for name, p in plain.q_net.named_parameters()
    }
    assert any("hidden" in name for name in expected)

    sgd = KWTAPolicy(box, acts, lambda _: step, net=net, n_hidden=30, hidden_lr_scale=scale)
    sgd.load_state_dict(policy.state_dict())
    sgd.optimizer.zero_grad()
    (-sgd.q_net(state)[0, action]).backward()  # SGD descends: minus q ascends q
    sgd.optimizer.step()

    cf = policy.closed_form_net()
    _, cache = cf.q_values_with_cache(state.numpy())
    cf.td_update(cache, [action], np.array([step], np.float32))
    for name, p in policy.q_net.named_parameters():
        np.testing.assert_allclose(p.detach().numpy(), expected[name].numpy(), rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(
            dict(sgd.q_net.named_parameters())[name].detach().numpy(), expected[name].numpy(), rtol=1e-5, atol=1e-7
        )


def test_gradient_norm_counts_the_hidden_layer_by_its_scale():
    """normalize_step divides by the first-order change of q(s, a) per unit of step."""
    scale, action = 0.25, 1
    state = np.array([[0.6, 0.1]], np.float32)
    policy = KWTAPolicy(spaces.Box(0, 1, (2,)), spaces.Discrete(3), _lr, net="kwta", n_hidden=30, hidden_lr_scale=scale)
    cf = policy.closed_form_net()
    q0, cache = cf.q_values_with_cache(state)
    norm = cf.gradient_norms(cache, [action])[0]
    step = 1e-3
    cf.td_update(cache, [action], np.array([step], np.float32))
    q1, _ = cf.q_values_with_cache(state)
    assert (q1[0, action] - q0[0, action]) / step == pytest.approx(norm, rel=1e-2)


@pytest.mark.parametrize("trace_lambda, normalize_step", [(0.0, False), (0.7, True)])
def test_both_engines_give_the_same_run_with_a_scaled_hidden_step(trace_lambda, normalize_step):
    def run(engine):
        model = _model(hidden_lr_scale=0.4, engine=engine)
        model.trace_lambda, model.normalize_step = trace_lambda, normalize_step
        return model.learn(1200)

    python, compiled = run("python"), run("compiled")
    assert (python.engine_used, compiled.engine_used) == ("python", "compiled")
    for a, b in zip(python.policy.state_dict().values(), compiled.policy.state_dict().values()):
        np.testing.assert_array_equal(a.numpy(), b.numpy())


def test_scale_is_saved_with_the_model(tmp_path):
    model = _model(hidden_lr_scale=0.0)
    model.save(tmp_path / "m.zip")
    assert SARSA.load(tmp_path / "m.zip").policy.hidden_lr_scale == 0.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(hidden_lr_scale=-0.1), r"hidden_lr_scale must be a finite number >= 0, got -0.1"),
        (dict(hidden_lr_scale="0"), r"hidden_lr_scale must be a finite number >= 0, got '0'"),
        (dict(net="linear", hidden_lr_scale=0.0), r"hidden_lr_scale=0.0 needs a hidden layer: net 'regular' or 'kwta'"),
        (dict(hidden_lr_scale=0.5, optimizer_class=th.optim.Adam), r"needs optimizer_class=torch.optim.SGD"),
    ],
)
def test_bad_hidden_lr_scale_is_refused_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KWTAPolicy(spaces.Box(0, 1, (2,)), spaces.Discrete(3), _lr, n_hidden=30, **{"net": "kwta", **kwargs})
