"""KWTA (paper, Algorithm 2)."""

import math

import numpy as np
import pytest
import torch as th

from sb3_kwta.kwta import KWTA, kwta, kwta_bias, kwta_numpy

SIGMOID_OFFSET = 1.0 / (1.0 + math.exp(1.0))  # sigmoid(-1): the winner/loser boundary


def test_exactly_k_units_above_sigmoid_minus_shunt_without_ties():
    eta = th.randn(64, 220, generator=th.Generator().manual_seed(0))
    h = kwta(eta, k=22)
    assert ((h > SIGMOID_OFFSET).sum(dim=1) == 22).all()


def test_winners_are_the_k_largest_net_inputs():
    eta = th.randn(8, 50, generator=th.Generator().manual_seed(1))
    h = kwta(eta, k=5)
    winners = h > SIGMOID_OFFSET
    top5 = th.zeros_like(winners).scatter_(1, eta.topk(5, dim=1).indices, True)
    assert th.equal(winners, top5)


def test_hand_computed_example():
    eta = th.tensor([[3.0, 1.0, 2.0, 0.0]])
    # k = 2: eta'_2 = 2, eta'_3 = 1, b = 2 - 0.25 * (2 - 1) = 1.75
    assert kwta_bias(eta, k=2).item() == pytest.approx(1.75)
    expected = th.sigmoid(eta - 1.75 - 1.0)
    assert th.allclose(kwta(eta, k=2), expected)


@pytest.mark.parametrize("dtype", [th.float32, th.float64])
@pytest.mark.parametrize("shape", [(7,), (3, 40), (2, 5, 600), (128, 2604)])
def test_the_bias_on_the_cpu_is_exactly_the_one_from_torch_topk(shape, dtype):
    """kwta_bias selects with the compiled top_k_pair on the CPU (rows of 512 or more take its
    sampled-threshold path); torch.topk is the definition it must match."""
    gen = th.Generator().manual_seed(sum(shape))
    eta = th.randn(*shape, generator=gen, dtype=dtype)
    eta[..., : shape[-1] // 3] = th.round(eta[..., : shape[-1] // 3], decimals=1)  # ties
    if len(shape) > 1:
        eta[0] = 2.5  # a constant row
        eta[-1, ..., :4] = th.tensor([float("inf"), -float("inf"), float("nan"), float("nan")], dtype=dtype)
    for values in (eta, eta.transpose(0, -1).contiguous().transpose(0, -1), -eta.neg()):  # strided, negative bit
        for k in {1, 2, max(1, shape[-1] // 10), shape[-1] - 1}:  # with 2 NaNs: fewer, as many, more
            top = th.topk(values, k + 1, dim=-1).values
            want = top[..., k - 1 : k] - 0.3 * (top[..., k - 1 : k] - top[..., k : k + 1])
            got = kwta_bias(values.detach().requires_grad_(), k, 0.3)
            assert got.dtype == dtype and not got.requires_grad
            assert th.equal(got.isnan(), want.isnan()) and th.equal(got.nan_to_num(), want.nan_to_num())


@pytest.mark.parametrize("k", [0, 7, 8])
def test_the_bias_needs_k_between_1_and_the_units_minus_1(k):
    with pytest.raises(ValueError, match=f"1 <= k < n_hidden=7, got {k}"):
        kwta_bias(th.zeros(2, 7), k)


def test_invariant_to_adding_a_constant_to_eta():
    eta = th.randn(4, 30, generator=th.Generator().manual_seed(2), dtype=th.float64)
    assert th.allclose(kwta(eta, 3), kwta(eta + 17.5, 3))


def test_ties_at_the_kth_value_do_not_break_it():
    eta = th.tensor([[1.0, 1.0, 1.0, 0.0, -1.0]])
    h = kwta(eta, k=2)
    assert th.isfinite(h).all()
    # b = 1 - q * (1 - 1) = 1: the tied units sit exactly at sigmoid(-shunt)
    assert th.allclose(h[0, :3], th.full((3,), SIGMOID_OFFSET))
    assert (h[0, 3:] < SIGMOID_OFFSET).all()


def test_zero_losers_zeroes_activity_and_gradient_of_losers():
    eta = th.randn(3, 20, generator=th.Generator().manual_seed(3), requires_grad=True)
    h = kwta(eta, k=4, zero_losers=True)
    assert ((h > 0).sum(dim=1) == 4).all()
    h.sum().backward()
    assert ((eta.grad != 0).sum(dim=1) == 4).all()


def test_gradient_holds_the_bias_constant():
    eta = th.randn(2, 12, dtype=th.float64, generator=th.Generator().manual_seed(4), requires_grad=True)
    h = kwta(eta, k=3)
    weights = th.randn(12, dtype=th.float64, generator=th.Generator().manual_seed(5))
    (h * weights).sum().backward()
    h_const = h.detach()
    assert th.allclose(eta.grad, weights * h_const * (1 - h_const))


def test_gradient_check_of_the_rest_of_the_network_with_constant_bias():
    gen = th.Generator().manual_seed(6)
    w1 = th.randn(10, 6, dtype=th.float64, generator=gen, requires_grad=True)
    x = th.randn(4, 6, dtype=th.float64, generator=gen)

    def net(w):
        eta = x @ w.T
        b = kwta_bias(eta, 2)  # detached inside: constant in the backward pass
        return th.sigmoid(eta - b - 1.0).sum()

    b_fixed = kwta_bias(x @ w1.T, 2)

    def net_fixed_bias(w):
        return th.sigmoid(x @ w.T - b_fixed - 1.0).sum()

    assert th.autograd.gradcheck(net_fixed_bias, (w1,))
    (g,) = th.autograd.grad(net(w1), w1)
    (g_fixed,) = th.autograd.grad(net_fixed_bias(w1), w1)
    assert th.allclose(g, g_fixed)


def test_module_matches_function_and_validates_k():
    eta = th.randn(5, 40)
    assert th.equal(KWTA(4, q=0.3, shunt=0.5)(eta), kwta(eta, 4, q=0.3, shunt=0.5))
    with pytest.raises(ValueError, match="k"):
        KWTA(0)
    with pytest.raises(ValueError, match="q"):
        KWTA(3, q=1.5)
    with pytest.raises(ValueError, match="k=4"):
        KWTA(4)(th.randn(2, 4))


@pytest.mark.parametrize("zero_losers", [False, True])
def test_numpy_fast_path_equals_the_torch_function(zero_losers):
    eta = th.randn(16, 220, generator=th.Generator().manual_seed(7)) * 3
    expected = kwta(eta, 22, q=0.3, shunt=1.0, zero_losers=zero_losers).numpy()
    got = kwta_numpy(eta.numpy().copy(), 22, q=0.3, shunt=1.0, zero_losers=zero_losers)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
