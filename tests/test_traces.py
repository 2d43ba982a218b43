"""SARSA(lambda): eligibility traces over every weight, in both engines, across checkpoints."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from _resume_run import fingerprint, train
from gymnasium import spaces

from sb3_kwta import SARSA
from sb3_kwta.envs import PuddleWorldEnv


class TwoStateLoop(gym.Env):
    """State 0 -> reward 1 -> state 1 -> reward 2 -> state 0 ..., whatever the action; never ends."""

    observation_space = spaces.Discrete(2)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = 0
        return self.state, {}

    def step(self, action):
        reward = 1.0 if self.state == 0 else 2.0
        self.state = 1 - self.state
        return self.state, reward, False, False, {}


def test_two_steps_of_sarsa_lambda_by_hand():
    # Linear network on the one-hot code, no bias, all Q values 0; alpha 0.5, gamma 0.5, lambda 0.5
    model = SARSA(
        "KWTAPolicy",
        TwoStateLoop(),
        learning_rate=0.5,
        gamma=0.5,
        trace_lambda=0.5,
        exploration_initial_eps=0.0,
        exploration_final_eps=0.0,
        policy_kwargs=dict(net="linear", bias=False, q_init=0.0),
    )
    model.learn(2)
    # step 1: s=0, a=0 (ties go to action 0), r=1, s'=1, a'=0: delta = 1
    #         e[0, 0] = 1;  w[0, 0] = 0.5 * 1 * 1 = 0.5
    # step 2: s=1, a=0, r=2, s'=0, a'=argmax(0.5, 0)=0: delta = 2 + 0.5 * 0.5 - 0 = 2.25
    #         e = 0.25 e + grad: e[0, 0] = 0.25, e[0, 1] = 1
    #         w[0, 0] = 0.5 + 0.5 * 2.25 * 0.25 = 0.78125;  w[0, 1] = 0.5 * 2.25 * 1 = 1.125
    np.testing.assert_array_equal(model.policy.head.weight.detach().numpy(), [[0.78125, 1.125], [0.0, 0.0]])
    np.testing.assert_array_equal(model._traces[2][0], [[0.25, 1.0], [0.0, 0.0]])


@pytest.mark.parametrize("net", ["regular", "kwta"])
def test_hidden_layer_traces_accumulate_the_gradient_of_q(net):
    """Two updates by the kernel against torch's autograd: e = decay * grad_1 + grad_2 and
    w_2 = w_0 + step_1 grad_1 + step_2 (decay grad_1 + grad_2), grad_t at the weights of step t."""
    model = SARSA("KWTAPolicy", PuddleWorldEnv(), policy_kwargs=dict(net=net, n_hidden=30, n_bins=5), seed=2)
    policy, cf = model.policy, model.policy.closed_form_net()
    traces, decay = cf.new_traces(1), 0.6
    params = [policy.extractor.hidden.weight, policy.extractor.hidden.bias, policy.head.weight, policy.head.bias]
    states, actions, steps = np.array([[0.2, 0.3], [0.7, 0.6]], np.float32), [1, 3], [0.05, -0.08]
    expected_w = [p.detach().double().clone() for p in params]
    expected_e = [th.zeros_like(w) for w in expected_w]
    for s, a, step in zip(states, actions, steps):
        policy.zero_grad()
        policy.q_net(th.as_tensor(s[None]))[0, a].backward()
        for w, e, p in zip(expected_w, expected_e, params):
            e.mul_(decay).add_(p.grad.double())
            w.add_(step * e)
        _, cache = cf.q_values_with_cache(s[None])
        cf.trace_update(traces, cache, [a], [step], decay)
    got_e = [traces[0][0], traces[1][0], traces[2][0], traces[3][0]]
    for w, e, p, ge in zip(expected_w, expected_e, params, got_e):
        np.testing.assert_allclose(ge, e.numpy(), rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(p.detach().numpy(), w.numpy(), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("trace_type", ["accumulating", "replacing"])
def test_replacing_traces_set_the_active_features_to_one(trace_type):
    model = SARSA(
        "KWTAPolicy",
        TwoStateLoop(),
        learning_rate=0.1,
        gamma=1.0,
        trace_lambda=1.0,
        trace_type=trace_type,
        exploration_initial_eps=0.0,
        exploration_final_eps=0.0,
        policy_kwargs=dict(net="linear", bias=True, q_init=0.0),
    )
    model.learn(4)  # states 0, 1, 0, 1 with action 0: each state's feature seen twice
    e_head, e_bias = model._traces[2][0], model._traces[3][0]
    if trace_type == "replacing":
        np.testing.assert_array_equal(e_head[0], [1.0, 1.0])
        assert e_bias[0] == 1.0
    else:
        np.testing.assert_array_equal(e_head[0], [2.0, 2.0])
        assert e_bias[0] == 4.0


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_compiled_engine_equals_the_python_engine_with_traces(net):
    def run(engine):
        model = SARSA(
            "KWTAPolicy",
            PuddleWorldEnv(max_steps=60),
            learning_rate=0.01,
            trace_lambda=0.9,
            engine=engine,
            seed=5,
            policy_kwargs=dict(net=net, n_hidden=40, n_bins=8),
        )
        model.learn(1500)
        return model

    python, compiled = run("python"), run("compiled")
    assert compiled.engine_used == "compiled" and python.engine_used == "python"
    assert python._episode_num > 5  # the traces were zeroed at episode ends on the way
    for a, b in zip(python.policy.state_dict().values(), compiled.policy.state_dict().values()):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    for a, b in zip(python._traces, compiled._traces):
        np.testing.assert_array_equal(a, b)


def test_traces_end_with_their_episode():
    model = SARSA(
        "KWTAPolicy", PuddleWorldEnv(max_steps=10), trace_lambda=0.9, seed=0, policy_kwargs=dict(net="linear")
    )
    model.learn(10)  # one episode, truncated at its 10th step
    assert model._episode_num == 1
    assert all(not np.any(trace) for trace in model._traces)
    model.learn(3, reset_num_timesteps=False)
    assert np.any(model._traces[2])


def test_traces_change_learning_and_lambda_zero_is_one_step_sarsa():
    def weights(**kwargs):
        model = SARSA("KWTAPolicy", PuddleWorldEnv(max_steps=50), seed=4, policy_kwargs=dict(net="linear"), **kwargs)
        model.learn(400)
        return model.policy.head.weight.detach().numpy().copy(), model._traces

    one_step, no_traces = weights()
    zero, zero_traces = weights(trace_lambda=0.0)
    with_traces, _ = weights(trace_lambda=0.8)
    np.testing.assert_array_equal(one_step, zero)
    assert no_traces is None and zero_traces is None  # lambda 0 runs Algorithm 1's update itself
    assert not np.array_equal(one_step, with_traces)


def test_resume_from_checkpoint_with_traces_equals_uninterrupted_run(tmp_path):
    from test_checkpoint import Crash

    kwargs = dict(trace_lambda=0.8)
    reference, ref_callbacks = train(tmp_path / "reference.zip", 240, "regular", 2, 20, **kwargs)
    path = tmp_path / "run.zip"
    with pytest.raises(KeyboardInterrupt):
        train(path, 240, "regular", 2, 20, extra=[Crash(47)], **kwargs)
    resumed, callbacks = train(path, 240, "regular", 2, 20, **kwargs)
    assert resumed.trace_lambda == 0.8
    assert fingerprint(resumed, callbacks) == fingerprint(reference, ref_callbacks)
    for a, b in zip(resumed._traces, reference._traces):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(trace_lambda=1.5), r"trace_lambda must lie in \[0, 1\], got 1.5"),
        (dict(trace_lambda=0.5, trace_type="dutch"), "trace_type must be one of"),
        (dict(trace_lambda=0.5, gradient="autograd"), "trace_lambda > 0 needs the closed-form update"),
        (dict(trace_lambda=0.5, carry_forward=True), "cannot be combined with carry_forward"),
        (dict(normalize_step=True, gradient="autograd"), "normalize_step=True needs the closed-form update"),
        (
            dict(trace_lambda=0.5, trace_type="replacing"),
            "trace_type=.replacing. needs net=.linear. on a one-hot or tile",
        ),
    ],
)
def test_bad_trace_settings_are_refused_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SARSA("KWTAPolicy", PuddleWorldEnv(), **kwargs)


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_gradient_norm_of_normalize_step_is_the_squared_norm_of_grad_q(net):
    model = SARSA("KWTAPolicy", PuddleWorldEnv(), policy_kwargs=dict(net=net, n_hidden=30, n_bins=5), seed=3)
    policy, cf = model.policy, model.policy.closed_form_net()
    states, actions = np.array([[0.2, 0.3], [0.9, 0.1]], np.float32), [2, 0]
    _, cache = cf.q_values_with_cache(states)
    norms = cf.gradient_norms(cache, actions)
    for r, a in enumerate(actions):
        policy.zero_grad()
        policy.q_net(th.as_tensor(states[r : r + 1]))[0, a].backward()
        expected = sum(float((p.grad.double() ** 2).sum()) for p in policy.q_net.parameters() if p.grad is not None)
        assert norms[r] == pytest.approx(expected, rel=1e-5)


def test_normalize_step_on_the_linear_network_removes_alpha_of_the_td_error():
    model = SARSA("KWTAPolicy", PuddleWorldEnv(), policy_kwargs=dict(net="linear"), seed=0)
    cf = model.policy.closed_form_net()
    state, action, delta, alpha = np.array([[0.4, 0.6]], np.float32), [1], 2.0, 0.25
    q_before, cache = cf.q_values_with_cache(state)
    cf.td_update(cache, action, alpha * delta / cf.gradient_norms(cache, action))
    q_after, _ = cf.q_values_with_cache(state)
    assert q_after[0, 1] - q_before[0, 1] == pytest.approx(alpha * delta, rel=1e-5)


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_compiled_engine_equals_the_python_engine_with_normalize_step(net):
    def run(engine):
        kwargs = dict(net=net, n_hidden=40, n_bins=8)
        model = SARSA(
            "KWTAPolicy",
            PuddleWorldEnv(max_steps=60),
            learning_rate=0.3,
            normalize_step=True,
            trace_lambda=0.5 if net == "regular" else 0.0,
            engine=engine,
            seed=6,
            policy_kwargs=kwargs,
        )
        return model.learn(1200)

    python, compiled = run("python"), run("compiled")
    assert compiled.engine_used == "compiled"
    for a, b in zip(python.policy.state_dict().values(), compiled.policy.state_dict().values()):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
