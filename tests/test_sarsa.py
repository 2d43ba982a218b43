"""SARSA (paper, Algorithm 1) on a chain whose every update can be computed by hand."""

import math

import numpy as np
import pytest
import torch as th
from _chain import ChainEnv
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta import SARSA, KWTAPolicy

GAMMA, ALPHA = 0.9, 0.1


def linear_sarsa(env, **kwargs) -> SARSA:
    """Linear network over a 2-unit code (centres 0 and 1, sigma 1), greedy, no schedule."""
    kwargs.setdefault("policy_kwargs", dict(net="linear", n_bins=1))
    model = SARSA("KWTAPolicy", env, learning_rate=ALPHA, gamma=GAMMA, exploration_initial_eps=0.0, seed=0, **kwargs)
    model.exploration_schedule = None  # keep epsilon at 0
    model.exploration_rate = 0.0
    return model


def code(x: float) -> np.ndarray:
    return np.exp(-0.5 * (x - np.array([0.0, 1.0])) ** 2)


def set_weights(model: SARSA, weight: np.ndarray, bias: np.ndarray) -> None:
    with th.no_grad():
        model.policy.head.weight.copy_(th.as_tensor(weight, dtype=th.float32))
        model.policy.head.bias.copy_(th.as_tensor(bias, dtype=th.float32))


def weights(model: SARSA) -> tuple[np.ndarray, np.ndarray]:
    return model.policy.head.weight.detach().numpy().copy(), model.policy.head.bias.detach().numpy().copy()


W0 = np.array([[0.1, -0.2], [0.3, 0.05]])  # action 1 (right) is greedy everywhere on [0, 1]
B0 = np.array([0.0, 0.02])


def q(w, b, x):
    return w @ code(x) + b


def test_one_update_equals_the_papers_formula_by_hand():
    model = linear_sarsa(ChainEnv(n=6, start=0))
    set_weights(model, W0, B0)
    model.learn(1)
    # s = 0, a = right (greedy), s' = 0.2, r = -1, a' = right
    s, sp, a = 0.0, 0.2, 1
    delta = -1.0 + GAMMA * q(W0, B0, sp)[a] - q(W0, B0, s)[a]
    w, b = W0.copy(), B0.copy()
    w[a] += ALPHA * delta * code(s)
    b[a] += ALPHA * delta
    got_w, got_b = weights(model)
    np.testing.assert_allclose(got_w, w, rtol=1e-5)
    np.testing.assert_allclose(got_b, b, rtol=1e-5)
    assert model._n_updates == 1


def test_one_update_with_two_envs_sums_both_errors():
    venv = DummyVecEnv([lambda: ChainEnv(n=6, start=0), lambda: ChainEnv(n=6, start=2)])
    model = linear_sarsa(venv)
    set_weights(model, W0, B0)
    model.learn(2)
    w, b = W0.copy(), B0.copy()
    for s, sp in ((0.0, 0.2), (0.4, 0.6)):
        delta = -1.0 + GAMMA * q(W0, B0, sp)[1] - q(W0, B0, s)[1]
        w[1] += ALPHA * delta * code(s)
        b[1] += ALPHA * delta
    got_w, got_b = weights(model)
    np.testing.assert_allclose(got_w, w, rtol=1e-5)
    np.testing.assert_allclose(got_b, b, rtol=1e-5)
    assert model.num_timesteps == 2 and model._n_updates == 1


def test_terminal_step_uses_no_bootstrap():
    model = linear_sarsa(ChainEnv(n=3, start=1))  # one step right reaches the goal
    set_weights(model, W0, B0)
    model.learn(1)
    delta = 0.0 - q(W0, B0, 0.5)[1]
    w, b = W0.copy(), B0.copy()
    w[1] += ALPHA * delta * code(0.5)
    b[1] += ALPHA * delta
    np.testing.assert_allclose(weights(model)[0], w, rtol=1e-5)
    np.testing.assert_allclose(weights(model)[1], b, rtol=1e-5)


def test_truncated_step_bootstraps_from_the_true_final_observation():
    model = linear_sarsa(ChainEnv(n=6, start=1, max_steps=1))  # truncated after one step
    set_weights(model, W0, B0)
    model.learn(1)
    # the final observation is 0.4 (cell 2), not the reset observation 0.2
    delta = -1.0 + GAMMA * q(W0, B0, 0.4)[1] - q(W0, B0, 0.2)[1]
    w = W0.copy()
    w[1] += ALPHA * delta * code(0.2)
    np.testing.assert_allclose(weights(model)[0], w, rtol=1e-5)


def test_epsilon_greedy_draw_is_independent_per_env():
    venv = DummyVecEnv([lambda: ChainEnv(n=6, start=0)] * 32)
    model = SARSA("KWTAPolicy", venv, policy_kwargs=dict(net="linear"), seed=3)
    model.exploration_rate = 0.5
    actions = model._epsilon_greedy(np.tile([[0.0, 1.0]], (32, 1)))
    assert set(actions) == {0, 1}  # some envs explored, others did not
    model.exploration_rate = 0.0
    assert (model._epsilon_greedy(np.tile([[0.0, 1.0]], (32, 1))) == 1).all()


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_closed_form_path_equals_autograd_reference_over_many_steps(net):
    runs = {}
    for gradient in ("closed_form", "autograd"):
        venv = DummyVecEnv([lambda: ChainEnv(n=8, start=None, max_steps=20)] * 2)
        model = SARSA(
            "KWTAPolicy",
            venv,
            learning_rate=0.05,
            gradient=gradient,
            seed=11,
            policy_kwargs=dict(net=net, n_hidden=40, n_bins=7, init_range=0.3),
        )
        model.learn(300)
        runs[gradient] = th.cat([p.detach().flatten() for p in model.policy.q_net.parameters()])
    assert th.allclose(runs["closed_form"], runs["autograd"], atol=1e-5)


def test_learns_the_chain_to_its_optimum():
    env = ChainEnv(n=8, start=None, max_steps=30)
    model = SARSA(
        "KWTAPolicy",
        env,
        learning_rate=0.05,
        gamma=0.95,
        exploration_initial_eps=0.2,
        exploration_final_eps=0.01,
        seed=0,
        policy_kwargs=dict(net="kwta", n_hidden=40, n_bins=7),
    )
    model.learn(3000)
    obs = np.linspace(0, 6 / 7, 7, dtype=np.float32)[:, None]
    actions, _ = model.predict(obs, deterministic=True)
    assert (actions == 1).all()
    values = model.policy.q_net(th.as_tensor(obs)).max(dim=1).values.detach().numpy()
    optimal = np.array([-sum(0.95**t for t in range(7 - i - 1)) for i in range(7)])
    np.testing.assert_allclose(values, optimal, atol=0.5)


def test_save_load_gives_identical_predict_and_identical_further_learning(tmp_path):
    def fresh_env():
        venv = DummyVecEnv([lambda: ChainEnv(n=8, start=None, max_steps=20)])
        venv.seed(5)
        return venv

    model = SARSA("KWTAPolicy", fresh_env(), seed=1, policy_kwargs=dict(net="kwta", n_hidden=30, n_bins=7))
    model.learn(200)
    model.save(tmp_path / "sarsa.zip")
    loaded = SARSA.load(tmp_path / "sarsa.zip")
    obs = np.linspace(0, 1, 11, dtype=np.float32)[:, None]
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert loaded.policy.k == 3 and loaded.policy.n_hidden == 30

    for m in (model, loaded):
        m.set_env(fresh_env())
        m.learn(200, reset_num_timesteps=False)
    for p, r in zip(model.policy.q_net.parameters(), loaded.policy.q_net.parameters()):
        assert th.equal(p, r)
    assert model.exploration_rate == loaded.exploration_rate


class RecordEpsilon(BaseCallback):
    def __init__(self, value):
        super().__init__()
        self.value, self.seen = value, []

    def _on_step(self) -> bool:
        self.seen.append(self.model.exploration_rate)
        self.model.exploration_schedule = None
        self.model.exploration_rate = self.value
        return True


def test_exploration_rate_set_by_a_callback_is_respected():
    model = SARSA("KWTAPolicy", ChainEnv(), policy_kwargs=dict(net="linear"), seed=0)
    cb = RecordEpsilon(0.37)
    model.learn(20, callback=cb)
    assert cb.seen[1:] == [0.37] * 19
    assert model.exploration_rate == 0.37


def test_logs_the_sb3_keys_and_td_error(tmp_path):
    from stable_baselines3.common.logger import configure

    model = SARSA("KWTAPolicy", ChainEnv(n=4, start=None), policy_kwargs=dict(net="linear"), seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(300, log_interval=1)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in (
        "rollout/ep_rew_mean",
        "rollout/ep_len_mean",
        "rollout/success_rate",
        "rollout/exploration_rate",
        "train/td_error",
        "train/learning_rate",
        "train/n_updates",
        "time/fps",
    ):
        assert key in header, key


def test_dqn_learns_with_kwta_policy_by_name_and_class():
    for policy in ("KWTAPolicy", KWTAPolicy):
        model = DQN(
            policy, ChainEnv(start=None), learning_starts=50, policy_kwargs=dict(net="kwta", n_hidden=30), seed=0
        )
        model.learn(300)
        assert isinstance(model.policy, KWTAPolicy)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(learning_rate=0.0), "learning_rate"),
        (dict(learning_rate=-1e-3), "learning_rate"),
        (dict(gamma=1.5), "gamma"),
        (dict(exploration_initial_eps=2.0), "exploration_initial_eps"),
        (dict(gradient="numeric"), "gradient"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SARSA("KWTAPolicy", ChainEnv(), **kwargs)


def test_non_discrete_action_space_raises():
    class BoxActions(ChainEnv):
        def __init__(self):
            super().__init__()
            self.action_space = spaces.Box(-1, 1, shape=(1,))

    with pytest.raises(ValueError, match="Discrete"):
        SARSA("KWTAPolicy", BoxActions())


def test_closed_form_with_momentum_optimizer_is_refused():
    with pytest.raises(ValueError, match="closed_form"):
        SARSA(
            "KWTAPolicy",
            ChainEnv(),
            gradient="closed_form",
            policy_kwargs=dict(optimizer_kwargs=dict(momentum=0.9)),
        )


def test_divergence_stops_training_with_a_clear_error():
    from sb3_kwta import DivergenceError

    model = SARSA("KWTAPolicy", ChainEnv(start=None), learning_rate=1e6, policy_kwargs=dict(net="regular"), seed=0)
    with pytest.raises(DivergenceError, match="learning rate"):
        model.learn(5000)
    assert not math.isnan(model.exploration_rate)


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
@pytest.mark.parametrize("n_envs", [1, 4])
@pytest.mark.parametrize("env_id", ["sb3_kwta/PuddleWorld-v0", "sb3_kwta/MountainCar-v0", "sb3_kwta/Acrobot-v0"])
def test_closed_form_fast_path_equals_autograd_on_the_real_tasks(env_id, n_envs, net):
    from sb3_kwta.envs.vec_env import make_vec_env

    runs = {}
    for gradient in ("closed_form", "autograd"):
        venv = make_vec_env(env_id, n_envs=n_envs, seed=4, env_kwargs=dict(max_steps=60))
        model = SARSA(
            "KWTAPolicy",
            venv,
            learning_rate=0.01 / n_envs,
            gradient=gradient,
            seed=4,
            policy_kwargs=dict(net=net, n_hidden=50, k=5, n_bins=8),
        )
        model.learn(400)
        runs[gradient] = (
            th.cat([p.detach().flatten() for p in model.policy.q_net.parameters()]),
            model._episode_num,
        )
    assert runs["closed_form"][1] == runs["autograd"][1]
    assert th.allclose(runs["closed_form"][0], runs["autograd"][0], atol=1e-5)


def test_closed_form_net_arrays_are_the_policys_parameters():
    model = SARSA("KWTAPolicy", ChainEnv(n=6), policy_kwargs=dict(net="kwta", n_hidden=10, k=2, n_bins=3))
    net = model.policy.closed_form_net()
    net.w1[0, 0] += 1.0
    net.b2[1] = 7.0
    assert model.policy.extractor.hidden.weight[0, 0].item() == pytest.approx(net.w1[0, 0])
    assert model.policy.head.bias[1].item() == 7.0


def test_a_task_env_from_gymnasium_make_is_stepped_by_its_array_vec_env_with_identical_learning():
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    from sb3_kwta.envs.vec_env import ArrayVecEnv

    fast = SARSA(
        "KWTAPolicy",
        gym.make("sb3_kwta/MountainCar-v0", max_steps=50),
        seed=4,
        policy_kwargs=dict(net="kwta", n_hidden=40, n_bins=10),
    )
    sb3_stack = DummyVecEnv([lambda: Monitor(gym.make("sb3_kwta/MountainCar-v0", max_steps=50))])
    reference = SARSA("KWTAPolicy", sb3_stack, seed=4, policy_kwargs=dict(net="kwta", n_hidden=40, n_bins=10))
    assert isinstance(fast.env, ArrayVecEnv) and not isinstance(reference.env, ArrayVecEnv)
    fast.learn(600)
    reference.learn(600)
    for p, r in zip(fast.policy.q_net.parameters(), reference.policy.q_net.parameters()):
        assert th.equal(p, r)
    assert [ep["r"] for ep in fast.ep_info_buffer] == [ep["r"] for ep in reference.ep_info_buffer]


def test_a_user_wrapper_keeps_sb3_s_own_env_stack():
    import gymnasium as gym

    from sb3_kwta.envs.vec_env import ArrayVecEnv

    wrapped = gym.wrappers.TransformReward(gym.make("sb3_kwta/PuddleWorld-v0"), lambda r: 2 * r)
    model = SARSA("KWTAPolicy", wrapped, seed=0, policy_kwargs=dict(net="linear"))
    assert not isinstance(model.env, ArrayVecEnv)


def test_carry_forward_uses_the_pass_before_the_last_update_as_the_authors_loop():
    model = linear_sarsa(ChainEnv(n=6, start=0), carry_forward=True)
    set_weights(model, W0, B0)
    model.learn(2)
    # step 1 (s=0 -> 0.2) as without carrying; step 2 (s=0.2 -> 0.4) uses q(0.2, a) of the
    # pass made at W0, before step 1's update, and that pass's input code
    w1, b1 = W0.copy(), B0.copy()
    delta1 = -1.0 + GAMMA * q(W0, B0, 0.2)[1] - q(W0, B0, 0.0)[1]
    w1[1] += ALPHA * delta1 * code(0.0)
    b1[1] += ALPHA * delta1
    delta2 = -1.0 + GAMMA * q(w1, b1, 0.4)[1] - q(W0, B0, 0.2)[1]
    w2, b2 = w1.copy(), b1.copy()
    w2[1] += ALPHA * delta2 * code(0.2)
    b2[1] += ALPHA * delta2
    np.testing.assert_allclose(weights(model)[0], w2, rtol=1e-5)
    np.testing.assert_allclose(weights(model)[1], b2, rtol=1e-5)

    fresh = linear_sarsa(ChainEnv(n=6, start=0))
    set_weights(fresh, W0, B0)
    fresh.learn(2)
    assert not np.allclose(weights(fresh)[1], b2, rtol=1e-7)


@pytest.mark.parametrize("net", ["regular", "kwta"])
def test_carry_forward_learns_and_survives_episode_ends_and_save_load(net, tmp_path):
    venv = DummyVecEnv([lambda: ChainEnv(n=6, start=None, max_steps=8)] * 3)
    model = SARSA(
        "KWTAPolicy",
        venv,
        carry_forward=True,
        seed=0,
        learning_rate=0.05,
        policy_kwargs=dict(net=net, n_hidden=30, n_bins=5),
    )
    model.learn(600)
    assert model._carried is not None and model._episode_num > 10
    model.save(tmp_path / "m.zip")
    assert SARSA.load(tmp_path / "m.zip").carry_forward


def test_carry_forward_needs_the_closed_form():
    with pytest.raises(ValueError, match="carry_forward"):
        SARSA("KWTAPolicy", ChainEnv(), carry_forward=True, gradient="autograd")


def test_load_keeps_the_exploration_rate_schedule_and_random_generator(tmp_path):
    from sb3_kwta.callbacks import set_exploration_rate

    model = SARSA("KWTAPolicy", ChainEnv(start=None), seed=2, policy_kwargs=dict(net="linear"))
    model.learn(300)
    set_exploration_rate(model, 0.0123)
    model.save(tmp_path / "m.zip")
    loaded = SARSA.load(tmp_path / "m.zip")
    assert loaded.exploration_rate == 0.0123
    assert loaded.exploration_schedule(0.5) == 0.0123
    assert loaded._rng.bit_generator.state == model._rng.bit_generator.state
