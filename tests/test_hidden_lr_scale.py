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
    """normalize_step divides by ||grad_head||^2 + s ||grad_hidden||^2: linear in the scale s
    (the head's weights made large, so the hidden term is not lost in the head's)."""
    state, action = np.array([[0.6, 0.1]], np.float32), 1
    box, acts = spaces.Box(0, 1, (2,)), spaces.Discrete(3)
    base = KWTAPolicy(box, acts, _lr, net="kwta", n_hidden=30)
    with th.no_grad():
        base.head.weight.uniform_(-5.0, 5.0)

    def norm(scale):
        policy = KWTAPolicy(box, acts, _lr, net="kwta", n_hidden=30, hidden_lr_scale=scale)
        policy.load_state_dict(base.state_dict())
        cf = policy.closed_form_net()
        _, cache = cf.q_values_with_cache(state)
        return cf.gradient_norms(cache, [action])[0]

    head_only, full = norm(0.0), norm(1.0)
    assert full - head_only > 0.1 * head_only  # the hidden term is a real part of the norm here
    assert norm(0.25) - head_only == pytest.approx(0.25 * (full - head_only), rel=1e-9)


def test_one_trace_step_from_zero_traces_is_the_scaled_update():
    scale, step, action = 0.4, np.array([0.2], np.float32), [2]
    state = np.array([[0.3, 0.8]], np.float32)
    box, acts = spaces.Box(0, 1, (2,)), spaces.Discrete(4)
    a = KWTAPolicy(box, acts, _lr, net="kwta", n_hidden=30, hidden_lr_scale=scale)
    b = KWTAPolicy(box, acts, _lr, net="kwta", n_hidden=30, hidden_lr_scale=scale)
    b.load_state_dict(a.state_dict())
    cf_a, cf_b = a.closed_form_net(), b.closed_form_net()
    _, cache = cf_a.q_values_with_cache(state)
    cf_a.td_update(cache, action, step)
    _, cache = cf_b.q_values_with_cache(state)
    cf_b.trace_update(cf_b.new_traces(1), cache, action, step, 0.0)
    for pa, pb in zip(a.state_dict().values(), b.state_dict().values()):
        np.testing.assert_allclose(pb.numpy(), pa.numpy(), rtol=1e-6, atol=1e-8)


def test_a_copied_policy_keeps_its_scaled_gradient():
    import copy
    import pickle

    box, acts, state = spaces.Box(0, 1, (2,)), spaces.Discrete(3), th.tensor([[0.2, 0.7]])
    policy = KWTAPolicy(box, acts, _lr, net="kwta", n_hidden=30, hidden_lr_scale=0.3)
    plain = KWTAPolicy(box, acts, _lr, net="kwta", n_hidden=30)
    plain.load_state_dict(policy.state_dict())
    plain.q_net(state)[0, 1].backward()
    expected = 0.3 * plain.extractor.hidden.weight.grad
    for copied in (policy, copy.deepcopy(policy), pickle.loads(pickle.dumps(policy))):
        copied.zero_grad()
        copied.q_net(state)[0, 1].backward()
        th.testing.assert_close(copied.extractor.hidden.weight.grad, expected)


@pytest.mark.parametrize(
    "trace_lambda, normalize_step, carry_forward, zero_losers",
    [(0.0, False, False, False), (0.7, True, False, False), (0.0, False, True, True), (0.0, True, True, False)],
)
def test_both_engines_give_the_same_run_with_a_scaled_hidden_step(
    trace_lambda, normalize_step, carry_forward, zero_losers
):
    def run(engine):
        model = _model(hidden_lr_scale=0.4, engine=engine, zero_losers=zero_losers)
        model.trace_lambda, model.normalize_step, model.carry_forward = trace_lambda, normalize_step, carry_forward
        return model.learn(1200)

    python, compiled = run("python"), run("compiled")
    assert (python.engine_used, compiled.engine_used) == ("python", "compiled")
    for a, b in zip(python.policy.state_dict().values(), compiled.policy.state_dict().values()):
        np.testing.assert_array_equal(a.numpy(), b.numpy())


def test_scale_is_saved_with_the_model_and_a_loaded_model_stays_frozen(tmp_path):
    model = _model(hidden_lr_scale=0.0)
    model.save(tmp_path / "m.zip")
    loaded = SARSA.load(tmp_path / "m.zip", env=PuddleWorldEnv(max_steps=60))
    assert loaded.policy.hidden_lr_scale == 0.0
    hidden = [p.detach().clone() for p in loaded.policy.extractor.hidden.parameters()]
    loaded.learn(300)
    for before, after in zip(hidden, loaded.policy.extractor.hidden.parameters()):
        np.testing.assert_array_equal(before.numpy(), after.detach().numpy())


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(hidden_lr_scale=-0.1), r"hidden_lr_scale must be a finite number >= 0, got -0.1"),
        (dict(hidden_lr_scale="0"), r"hidden_lr_scale must be a finite number >= 0, got '0'"),
        (dict(net="linear", hidden_lr_scale=0.0), r"needs a hidden layer: net 'regular' or 'kwta' \(got net='linear'"),
        (dict(hidden_lr_scale=0.5, optimizer_class=th.optim.Adam), r"needs optimizer_class=torch.optim.SGD"),
        (dict(hidden_lr_scale=True), r"hidden_lr_scale must be a finite number >= 0, got True"),
        (
            dict(hidden_lr_scale=0.0, optimizer_kwargs=dict(weight_decay=0.1)),
            r"needs optimizer_kwargs without weight_decay",
        ),
    ],
)
def test_bad_hidden_lr_scale_is_refused_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KWTAPolicy(spaces.Box(0, 1, (2,)), spaces.Discrete(3), _lr, n_hidden=30, **{"net": "kwta", **kwargs})
