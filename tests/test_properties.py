"""Property-based tests (hypothesis): KWTA, the population code and the three environments."""

import math

import numpy as np
import torch as th
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sb3_kwta.encoding import GaussianEncoder
from sb3_kwta.envs import AcrobotEnv, MountainCarEnv, PuddleWorldEnv
from sb3_kwta.kwta import kwta, kwta_bias

_BIG = float(np.float32(1e38))
# derandomize: every run (and CI) checks the same examples; set it False locally to explore further
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])

# finite float32 values, from tiny to huge, with many repeats (ties)
FLOATS = st.one_of(
    st.floats(-1e6, 1e6, width=32),
    st.sampled_from([0.0, 1.0, -1.0, 0.5]),
    # up to 1e38: the difference of two net inputs must stay finite in float32 (see kwta's docstring)
    st.floats(-_BIG, _BIG, width=32),
)


@st.composite
def net_inputs(draw):
    batch = draw(st.lists(st.integers(1, 3), min_size=0, max_size=2))
    n = draw(st.integers(2, 40))
    eta = draw(arrays(np.float32, (*batch, n), elements=FLOATS))
    k = draw(st.integers(1, n - 1))
    q = draw(st.floats(0.01, 0.99))
    return th.as_tensor(eta), k, q


@SETTINGS
@given(net_inputs())
def test_kwta_bias_lies_between_the_k_th_and_the_k_plus_first_net_input(args):
    eta, k, q = args
    b = kwta_bias(eta, k, q)
    top = th.sort(eta, dim=-1, descending=True).values
    assert b.shape == (*eta.shape[:-1], 1)
    assert bool((top[..., k : k + 1] <= b).all()) and bool((b <= top[..., k - 1 : k]).all())


@SETTINGS
@given(net_inputs(), st.floats(0.0, 3.0), st.booleans())
def test_kwta_output_keeps_the_shape_lies_in_0_1_and_is_finite(args, shunt, zero_losers):
    eta, k, q = args
    h = kwta(eta, k, q, shunt, zero_losers)
    assert h.shape == eta.shape and h.dtype == eta.dtype
    assert bool(th.isfinite(h).all()) and bool((h >= 0).all()) and bool((h <= 1).all())


@SETTINGS
@given(net_inputs(), st.floats(0.0, 3.0))
def test_kwta_winners_are_above_and_losers_below_the_threshold(args, shunt):
    eta, k, q = args
    h = kwta(eta, k, q, shunt)
    threshold = th.sigmoid(th.tensor(-shunt, dtype=th.float32))
    kth = th.sort(eta, dim=-1, descending=True).values[..., k - 1 : k]
    k1th = th.sort(eta, dim=-1, descending=True).values[..., k : k + 1]
    ulp = 1e-6  # torch's vectorised and scalar sigmoid may differ in the last bit
    assert bool((h[eta >= kth.expand_as(eta)] >= threshold - ulp).all())
    assert bool((h[eta <= k1th.expand_as(eta)] <= threshold + ulp).all())


@SETTINGS
@given(net_inputs())
def test_kwta_preserves_the_order_of_the_net_inputs(args):
    eta, k, q = args
    h = kwta(eta, k, q)
    order = th.argsort(eta, dim=-1)
    sorted_h = th.gather(h, -1, order)
    # tied inputs may differ in the last bit: torch's vectorised sigmoid and its scalar tail round differently
    ulp = 1e-6
    assert bool((sorted_h[..., 1:] >= sorted_h[..., :-1] - ulp).all())


@SETTINGS
@given(st.integers(2, 30), st.data())
def test_kwta_with_distinct_inputs_has_exactly_k_winners(n, data):
    k = data.draw(st.integers(1, n - 1))
    values = data.draw(st.lists(st.integers(-1000, 1000), min_size=n, max_size=n, unique=True))
    eta = th.tensor(values, dtype=th.float32)
    h = kwta(eta, k, 0.25, zero_losers=True)
    assert int((h > 0).sum()) == k
    assert set(th.nonzero(h).flatten().tolist()) == set(th.topk(eta, k).indices.tolist())


@SETTINGS
@given(st.integers(3, 30), st.data())
def test_kwta_with_all_inputs_tied_gives_every_unit_the_same_activity(n, data):
    k = data.draw(st.integers(1, n - 1))
    value = data.draw(st.floats(-1e6, 1e6, width=32))
    h = kwta(th.full((n,), value), k)
    assert bool((h == h[0]).all()) and math.isfinite(float(h[0]))


@SETTINGS
@given(st.integers(3, 30), st.data())
def test_kwta_with_a_tie_across_the_boundary_keeps_only_the_units_strictly_above_it(n, data):
    k = data.draw(st.integers(1, n - 2))
    above = data.draw(st.integers(0, k - 1))  # units strictly above the tied value
    values = [2.0] * above + [1.0] * (n - above - 1) + [0.0]  # the k-th and (k+1)-th are both 1.0
    eta = th.tensor(values)[th.randperm(n)]
    h = kwta(eta, k, 0.25, zero_losers=True)
    assert float(kwta_bias(eta, k, 0.25)) == 1.0
    assert int((h > 0).sum()) == above


# --- the Gaussian population code -----------------------------------------------------------


@st.composite
def encoders(draw):
    n_vars = draw(st.integers(1, 4))
    low = np.array(draw(st.lists(st.floats(-1e4, 1e4), min_size=n_vars, max_size=n_vars)))
    width = np.array(draw(st.lists(st.floats(1e-2, 1e4), min_size=n_vars, max_size=n_vars)))
    assume(np.all(low + width > low))
    n_bins = draw(st.one_of(st.integers(1, 30), st.lists(st.integers(1, 30), min_size=n_vars, max_size=n_vars)))
    return GaussianEncoder(low, low + width, n_bins), low, low + width


@SETTINGS
@given(encoders(), st.data())
def test_encoder_output_has_one_unit_per_centre_and_lies_in_0_1(enc, data):
    encoder, low, high = enc
    batch = data.draw(st.integers(1, 5))
    obs = data.draw(
        arrays(np.float32, (batch, len(low)), elements=st.floats(width=32, allow_nan=False, allow_infinity=False))
    )
    x = encoder(th.as_tensor(obs))
    assert x.shape == (batch, sum(b + 1 for b in encoder.n_bins)) == (batch, encoder.n_inputs)
    assert bool(th.isfinite(x).all()) and bool((x >= 0).all()) and bool((x <= 1).all())


@SETTINGS
@given(encoders(), st.data())
def test_encoder_codes_every_state_inside_the_range_with_a_unit_near_its_peak(enc, data):
    encoder, low, high = enc
    fractions = data.draw(arrays(np.float64, (len(low),), elements=st.floats(0, 1)))
    obs = (low + fractions * (high - low)).astype(np.float32)
    x = encoder(th.as_tensor(obs)[None])[0].numpy()
    start = 0
    for i, b in enumerate(encoder.n_bins):
        block = x[start : start + b + 1]
        start += b + 1
        # the nearest centre is at most half a bin (sigma / 2) away: exp(-1/8) = 0.8825, give
        # or take the float32 rounding of the observation and the centres (in bin widths)
        rounding = 4 * np.finfo(np.float32).eps * max(abs(low[i]), abs(high[i])) / ((high[i] - low[i]) / b)
        assert block.max() >= math.exp(-0.5 * (0.5 + rounding) ** 2) - 1e-6


@SETTINGS
@given(encoders())
def test_encoder_gives_exactly_1_at_each_centre(enc):
    encoder, _, _ = enc
    centres = encoder.centres
    for j in range(0, len(centres), max(1, len(centres) // 5)):
        var = int(encoder.var_index[j])
        obs = th.zeros(1, len(encoder.n_bins))
        obs[0, var] = centres[j]
        assert float(encoder(obs)[0, j]) == 1.0


# --- the environments --------------------------------------------------------------------------

ACTIONS = st.lists(st.integers(0, 3), min_size=1, max_size=150)


def check_episode(env, seed, actions, reward_ok):
    obs, info = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    steps = 0
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a % env.action_space.n)
        steps += 1
        assert env.observation_space.contains(obs), obs
        assert isinstance(reward, float) and reward_ok(reward), reward
        assert info["is_success"] == terminated
        assert not (terminated and truncated)
        assert truncated == (not terminated and steps >= env.max_steps)
        if terminated:
            assert reward == 0.0
        if terminated or truncated:
            obs, _ = env.reset()
            steps = 0
            assert env.observation_space.contains(obs)


def puddle_reward_ok(r):
    # 0 goal, -1 step, -2 wall, min(-400 d, -1) in a puddle with depth d <= radius 0.1
    return r in (0.0, -1.0, -2.0) or -40.0 - 1e-9 <= r <= -1.0


@SETTINGS
@given(
    st.integers(0, 2**31),
    ACTIONS,
    st.sampled_from(["rafati2015", "sutton1996"]),
    st.sampled_from([0.0, 0.01, 0.2]),
    st.integers(1, 80),
)
def test_puddle_world_observations_stay_in_the_space_and_rewards_are_documented(
    seed, actions, layout, noise, max_steps
):
    env = PuddleWorldEnv(layout=layout, noise_std=noise, max_steps=max_steps)
    check_episode(env, seed, actions, puddle_reward_ok)


@SETTINGS
@given(st.integers(0, 2**31), ACTIONS, st.sampled_from(["uniform", "gymnasium"]), st.integers(1, 200))
def test_mountain_car_observations_stay_in_the_space_and_rewards_are_0_or_minus_1(seed, actions, start, max_steps):
    check_episode(MountainCarEnv(start=start, max_steps=max_steps), seed, actions, lambda r: r in (0.0, -1.0))


@SETTINGS
@given(
    st.integers(0, 2**31),
    ACTIONS,
    st.sampled_from(["sutton1996", "book"]),
    st.sampled_from(["euler", "rk4"]),
    st.sampled_from(["rest", "gymnasium"]),
)
def test_acrobot_observations_stay_in_the_space_and_rewards_are_0_or_minus_1(
    seed, actions, dynamics, integrator, start
):
    env = AcrobotEnv(dynamics=dynamics, integrator=integrator, start=start, max_steps=60)
    check_episode(env, seed, actions, lambda r: r in (0.0, -1.0))


@SETTINGS
@given(arrays(np.float64, (4,), elements=st.floats(-100, 100)), st.lists(st.integers(0, 2), min_size=1, max_size=40))
def test_acrobot_from_any_start_state_stays_in_its_space(state, actions):
    env = AcrobotEnv(max_steps=1000)
    env.reset(seed=0)
    try:
        obs, _ = env.reset(options={"state": state})
    except ValueError:
        return  # a goal state is refused as a start
    assert env.observation_space.contains(obs)
    for a in actions:
        obs, reward, terminated, _, _ = env.step(a)
        assert env.observation_space.contains(obs) and reward in (0.0, -1.0)
        if terminated:
            break
