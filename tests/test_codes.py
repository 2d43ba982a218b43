"""Input codes beyond the paper's: one-hot codes of discrete observations, clipping, measured
ranges for infinite bounds, and optimistic initial values."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_kwta import SARSA, KWTAPolicy
from sb3_kwta.encoding import RANGE_WARMUP_STEPS, GaussianEncoder, TileCoder, observed_range


def _lr(_):
    return 0.01


@pytest.mark.parametrize(
    ("space", "obs", "hot", "n_units"),
    [
        (spaces.Discrete(5), [3], [3], 5),
        (spaces.MultiDiscrete([3, 4]), [2, 0], [2, 3], 7),
        (spaces.MultiBinary(3), [1, 0, 1], [1, 2, 5], 6),
    ],
)
def test_one_hot_code_is_exactly_one_at_the_value_and_zero_elsewhere(space, obs, hot, n_units):
    enc = GaussianEncoder.from_space(space)
    assert enc.code == "one_hot" and enc.n_inputs == n_units
    expected = np.zeros(enc.n_inputs, np.float32)
    expected[hot] = 1.0
    batch = np.array([obs])
    np.testing.assert_array_equal(enc(th.as_tensor(batch)).numpy()[0], expected)
    np.testing.assert_array_equal(enc.encode_numpy(batch)[0], expected)


def test_a_discrete_observation_comes_as_one_integer_per_row():
    enc = GaussianEncoder.from_space(spaces.Discrete(4))
    np.testing.assert_array_equal(enc(th.tensor([2, 0])).numpy(), np.eye(4, dtype=np.float32)[[2, 0]])
    np.testing.assert_array_equal(enc.encode_numpy(np.array([2, 0])), np.eye(4, dtype=np.float32)[[2, 0]])


def test_values_beyond_the_range_are_coded_as_its_nearest_end():
    enc = GaussianEncoder([0.0, -1.0], [1.0, 1.0], n_bins=4)
    beyond = np.array([[1.7, -3.0]], np.float32)
    at_ends = np.array([[1.0, -1.0]], np.float32)
    np.testing.assert_array_equal(enc(th.as_tensor(beyond)).numpy(), enc(th.as_tensor(at_ends)).numpy())
    np.testing.assert_array_equal(enc.encode_numpy(beyond), enc.encode_numpy(at_ends))


def test_models_saved_before_clipping_load_their_encoder_buffers():
    # the clipping range is derived, not stored: an old state dict (no clip_* keys) loads strictly
    policy = KWTAPolicy(spaces.Box(0, 1, (2,)), spaces.Discrete(3), _lr, net="linear")
    state = policy.state_dict()
    assert not any("clip" in key or "_unit_" in key for key in state)
    policy.load_state_dict(state)


def _tabular_sarsa(env_id, seed, n_steps, alpha, gamma, epsilon, table):
    """Tabular SARSA written out, with SARSA's random draws (one uniform, then an action if it explores)."""
    rng = np.random.default_rng(seed)
    env = gym.make(env_id)
    n_actions = env.action_space.n

    def choose(s):
        a = int(np.argmax(table[s]))
        if rng.random(1)[0] < epsilon:
            a = int(rng.integers(n_actions, size=1)[0])
        return a

    s, _ = env.reset(seed=seed)
    a = choose(s)
    for _ in range(n_steps):
        s2, r, terminated, truncated, _ = env.step(a)
        a2 = choose(s2)
        delta = float(r) + gamma * (not terminated) * float(table[s2, a2]) - float(table[s, a])
        table[s, a] += np.float32(alpha * delta)
        s, a = s2, a2
        if terminated or truncated:
            s, _ = env.reset()
            a = choose(s)
    return table


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "CliffWalking-v1"])
def test_linear_network_on_a_one_hot_code_without_bias_is_tabular_sarsa(env_id):
    kwargs = dict(learning_rate=0.1, gamma=0.95, exploration_initial_eps=0.2, exploration_final_eps=0.2)
    model = SARSA("KWTAPolicy", env_id, seed=3, policy_kwargs=dict(net="linear", bias=False), **kwargs)
    table = model.policy.head.weight.detach().numpy().T.copy()  # (states, actions)
    model.learn(3000)
    expected = _tabular_sarsa(env_id, 3, 3000, 0.1, 0.95, 0.2, table)
    np.testing.assert_array_equal(model.policy.head.weight.detach().numpy().T, expected)
    assert np.any(expected != 0.0)


def test_sarsa_predicts_from_a_single_discrete_observation():
    model = SARSA("KWTAPolicy", "FrozenLake-v1", seed=0)
    action, _ = model.predict(np.int64(5), deterministic=True)
    assert action.shape == () and 0 <= int(action) < 4
    actions, _ = model.predict(np.array([0, 5, 14]), deterministic=True)
    assert actions.shape == (3,)


def test_infinite_bounds_take_a_measured_range_and_the_saved_model_keeps_it(tmp_path):
    model = SARSA("KWTAPolicy", "CartPole-v1", seed=1, policy_kwargs=dict(net="linear"))
    low, high = model.policy_kwargs["low"], model.policy_kwargs["high"]
    space = model.observation_space
    finite = np.isfinite(space.high)
    np.testing.assert_allclose(np.array(high)[finite], space.high[finite])  # finite bounds are kept
    assert all(lo < 0 < hi for lo, hi in zip(low, high))
    assert (low, high) == observed_range(gym.make("CartPole-v1"), RANGE_WARMUP_STEPS, seed=1)
    # the training env is not stepped: its first observation is a plain seeded reset's
    model.learn(10)
    model.save(tmp_path / "m.zip")
    loaded = SARSA.load(tmp_path / "m.zip")
    assert loaded.policy.extractor.encoder.low.tolist() == pytest.approx(low)


@pytest.mark.parametrize("env_id", ["CartPole-v1", "MountainCar-v0"])  # unbounded and bounded Boxes
def test_under_vec_normalize_the_code_spans_what_the_policy_sees_not_the_raw_space(env_id):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(make_vec_env(env_id, n_envs=2, seed=0), norm_reward=False, clip_obs=5.0)
    model = SARSA("KWTAPolicy", env, seed=0, policy_kwargs=dict(net="linear"))
    n = env.observation_space.shape[0]
    assert (model.policy_kwargs["low"], model.policy_kwargs["high"]) == ([-5.0] * n, [5.0] * n)
    assert model.policy.extractor.encoder.low.tolist() == [-5.0] * n
    given = SARSA("KWTAPolicy", env, policy_kwargs=dict(net="linear", low=[-2.0] * n, high=[2.0] * n))
    assert given.policy.extractor.encoder.high.tolist() == [2.0] * n  # the user's range still wins
    raw = VecNormalize(make_vec_env(env_id, n_envs=1, seed=0), norm_obs=False)
    raw_low = SARSA("KWTAPolicy", raw, seed=0).policy.extractor.encoder.low  # not normalized: the raw range
    space = raw.observation_space
    expected = np.where(np.isfinite(space.low), space.low, observed_range(gym.make(env_id), seed=0)[0])
    np.testing.assert_allclose(raw_low, expected)


def test_a_model_keeps_its_code_when_loaded_or_given_a_vec_normalize_env(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    def normalized():
        return VecNormalize(make_vec_env("MountainCar-v0", n_envs=1, seed=0), norm_reward=False, clip_obs=5.0)

    made_raw = SARSA("KWTAPolicy", "MountainCar-v0", seed=0, policy_kwargs=dict(net="linear"))
    made_raw.save(tmp_path / "raw.zip")
    obs = np.array([[-0.5, 0.01], [0.3, -0.05]], np.float32)
    before = made_raw.policy.q_net(th.as_tensor(obs)).detach().numpy()
    with pytest.warns(UserWarning, match=r"VecNormalize, clip_obs=5.*chosen when it was made"):
        loaded = SARSA.load(tmp_path / "raw.zip", env=normalized())
    np.testing.assert_array_equal(loaded.policy.q_net(th.as_tensor(obs)).detach().numpy(), before)
    assert loaded.policy.extractor.encoder.low.tolist() == pytest.approx([-1.2, -0.07])
    with pytest.warns(UserWarning, match="chosen when it was made"):
        made_raw.set_env(normalized())
    made_normalized = SARSA("KWTAPolicy", normalized(), seed=0, policy_kwargs=dict(net="linear"))
    made_normalized.save(tmp_path / "normalized.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # its own kind of env: nothing to warn about
        again = SARSA.load(tmp_path / "normalized.zip", env=normalized())
    assert again.policy.extractor.encoder.low.tolist() == [-5.0, -5.0]


def test_explicit_ranges_win_over_the_measured_one():
    model = SARSA("KWTAPolicy", "CartPole-v1", policy_kwargs=dict(net="linear", low=[-1] * 4, high=[1] * 4))
    assert model.policy.extractor.encoder.low.tolist() == [-1] * 4


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_q_init_starts_every_q_value_level(net):
    policy = KWTAPolicy(spaces.Box(0, 1, (2,)), spaces.Discrete(3), _lr, net=net, n_hidden=30, q_init=5.0)
    q = policy.q_net(th.rand(8, 2)).detach().numpy()
    np.testing.assert_array_equal(q, np.full((8, 3), 5.0, np.float32))


def test_q_init_without_bias_on_a_one_hot_code():
    space = spaces.MultiDiscrete([4, 3])
    policy = KWTAPolicy(space, spaces.Discrete(2), _lr, net="linear", bias=False, q_init=1.0)
    q = policy.q_net(th.tensor([[0, 2], [3, 1]])).detach().numpy()
    np.testing.assert_array_equal(q, np.ones((2, 2), np.float32))
    with pytest.raises(ValueError, match="needs a binary code"):
        KWTAPolicy(spaces.Box(0, 1, (2,)), spaces.Discrete(2), _lr, net="linear", bias=False, q_init=1.0)


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_q_init_zero_without_bias_zeroes_the_head_of_any_network(net):
    # no bias anywhere (no value shared by every state) and still level: the head starts at 0
    policy = KWTAPolicy(spaces.Box(0, 1, (2,)), spaces.Discrete(3), _lr, net=net, n_hidden=30, bias=False, q_init=0)
    assert policy.head.bias is None
    q = policy.q_net(th.rand(8, 2)).detach().numpy()
    np.testing.assert_array_equal(q, np.zeros((8, 3), np.float32))


def test_tile_code_has_one_active_tile_per_tiling():
    enc = TileCoder([0.0, 0.0], [1.0, 1.0], n_tilings=4, n_tiles=5, tile_size=10_000)
    assert not enc.hashed and enc.n_inputs == 4 * 6 * 6
    x = enc.encode_numpy(np.random.default_rng(0).uniform(0, 1, (50, 2)))
    assert set(np.unique(x)) == {0.0, 1.0}
    per_tiling = x.reshape(50, 4, 36).sum(axis=2)
    np.testing.assert_array_equal(per_tiling, np.ones((50, 4)))
    point = np.array([[0.3, 0.9]], np.float32)
    np.testing.assert_array_equal(enc(th.as_tensor(point)).numpy(), enc.encode_numpy(point))


def test_tile_code_generalises_locally_with_asymmetric_offsets():
    enc = TileCoder([0.0, 0.0], [1.0, 1.0], n_tilings=8, n_tiles=8)
    offsets = enc.arrays[6]  # tiling t is displaced by t * (1, 3) / 8 of a tile
    np.testing.assert_allclose(offsets[:, 0], np.arange(8) / 8)
    np.testing.assert_allclose(offsets[:, 1], (3 * np.arange(8) % 8) / 8)
    here = enc.encode_numpy(np.array([[0.5, 0.5]]))[0]

    def shared(point):
        return int((here * enc.encode_numpy(np.array([point]))[0]).sum())

    assert shared([0.5, 0.5]) == 8
    assert shared([0.52, 0.5]) == 7 and shared([0.5, 0.52]) == 7  # 0.02 crosses one tiling's boundary
    assert shared([0.57, 0.5]) == 4  # a little over half a tile: half the tilings
    assert shared([0.5 + 1 / 8, 0.5]) == 0 and shared([0.9, 0.1]) == 0  # a tile away: nothing shared


def test_many_tiles_are_hashed_into_tile_size_features():
    enc = TileCoder([-1.0] * 6, [1.0] * 6, n_tilings=12, n_tiles=6, tile_size=2048)
    assert enc.hashed and enc.n_inputs == 2048
    x = enc.encode_numpy(np.random.default_rng(1).uniform(-1, 1, (20, 6)))
    assert np.all((x.sum(axis=1) >= 10) & (x.sum(axis=1) <= 12))


@pytest.mark.parametrize("net", ["linear", "kwta"])
def test_compiled_engine_equals_the_python_engine_on_the_tile_code(net):
    from sb3_kwta.envs import PuddleWorldEnv

    def run(engine):
        kwargs = dict(net=net, code="tile", n_tilings=4, n_tiles=6, n_hidden=30)
        model = SARSA(
            "KWTAPolicy",
            PuddleWorldEnv(max_steps=50),
            engine=engine,
            seed=2,
            trace_lambda=0.5,
            learning_rate=0.05,
            policy_kwargs=kwargs,
        )
        return model.learn(800)

    python, compiled = run("python"), run("compiled")
    assert compiled.engine_used == "compiled"
    for a, b in zip(python.policy.state_dict().values(), compiled.policy.state_dict().values()):
        np.testing.assert_array_equal(a.numpy(), b.numpy())


def test_tile_code_on_an_unbounded_box_takes_the_measured_range():
    model = SARSA("KWTAPolicy", "CartPole-v1", seed=0, policy_kwargs=dict(net="linear", code="tile"))
    encoder = model.policy.extractor.encoder
    assert encoder.code == "tile" and encoder.hashed and np.all(np.isfinite(encoder.high))
    model.learn(200)


def test_the_one_hot_codes_repr_names_each_components_number_of_values():
    assert (
        repr(GaussianEncoder.one_hot([32, 11, 2])) == "GaussianEncoder(code='one_hot', sizes=[32, 11, 2], n_inputs=45)"
    )
