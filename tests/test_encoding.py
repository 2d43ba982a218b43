"""Gaussian population code (paper, section 3.3)."""

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_kwta.encoding import GaussianEncoder


def test_puddle_world_code_has_21_units_per_coordinate_with_peak_one():
    enc = GaussianEncoder([0, 0], [1, 1], n_bins=20)
    code = enc(th.tensor([[0.35, 1.0]]))[0]
    assert code.shape == (42,)
    assert code[7].item() == pytest.approx(1.0)  # centre 0.35 of x
    assert code[41].item() == pytest.approx(1.0)  # centre 1.0 of y


def test_sigma_is_one_bin_width():
    enc = GaussianEncoder([0.0], [1.0], n_bins=20)
    code = enc(th.tensor([[0.5]]))[0]
    # neighbour one bin (= one sigma) away: exp(-1/2)
    assert code[11].item() == pytest.approx(math.exp(-0.5), rel=1e-5)
    assert code[12].item() == pytest.approx(math.exp(-2.0), rel=1e-5)


def test_each_variable_uses_its_own_range():
    enc = GaussianEncoder([-1.2, -0.07], [0.5, 0.07], n_bins=60)
    assert enc.n_inputs == 122
    code = enc(th.tensor([[-1.2, 0.07]]))[0]
    assert code[0].item() == pytest.approx(1.0) and code[121].item() == pytest.approx(1.0)


def test_batched_input_codes_each_row():
    enc = GaussianEncoder([0, 0], [1, 1], 20)
    obs = th.rand(7, 2)
    batch = enc(obs)
    assert th.allclose(batch[3], enc(obs[3:4])[0])


def test_range_from_a_bounded_box():
    space = spaces.Box(np.array([0.0, -2.0], np.float32), np.array([1.0, 2.0], np.float32))
    enc = GaussianEncoder.from_space(space, n_bins=4)
    assert enc.n_inputs == 10 and np.allclose(enc.high, [1.0, 2.0])


def test_unbounded_box_without_explicit_range_raises():
    space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
    with pytest.raises(ValueError, match="infinite bounds.*low.*high"):
        GaussianEncoder.from_space(space)
    enc = GaussianEncoder.from_space(space, low=[-1, -1], high=[1, 1])
    assert enc.n_inputs == 42


def test_not_a_box_or_a_discrete_space_raises():
    with pytest.raises(ValueError, match="Box.*Discrete"):
        GaussianEncoder.from_space(spaces.Dict({"a": spaces.Discrete(3)}))


@pytest.mark.parametrize("n_bins", [0, -3, 2.5])
def test_bad_n_bins_raises(n_bins):
    with pytest.raises(ValueError, match="n_bins"):
        GaussianEncoder([0], [1], n_bins)


def test_empty_range_raises():
    with pytest.raises(ValueError, match="high"):
        GaussianEncoder([1.0], [1.0])


def test_numpy_fast_path_equals_the_torch_encoder():
    enc = GaussianEncoder([-1.2, -0.07], [0.5, 0.07], n_bins=60)
    obs = np.random.default_rng(0).uniform([-1.2, -0.07], [0.5, 0.07], size=(9, 2)).astype(np.float32)
    np.testing.assert_allclose(enc.encode_numpy(obs), enc(th.as_tensor(obs)).numpy(), rtol=1e-6)


def test_far_tails_of_the_code_are_exactly_zero():
    # 0.0 is 20 bin widths from the centre 1.0: exp(-200) is a float32 subnormal or 0
    code = GaussianEncoder([0.0], [1.0], n_bins=20)(th.tensor([[0.0]]))[0]
    assert code[-1].item() == 0.0 and code[1].item() > 0.5
