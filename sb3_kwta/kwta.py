"""k-Winners-Take-All (paper, Algorithm 2).

Given the net input ``eta`` of a hidden layer, the k most active units are pushed
above and all others below a common threshold by subtracting one bias per sample,

    b = eta'_k - q (eta'_k - eta'_{k+1}),      (eta' = eta sorted descending)
    h = sigmoid(eta - b - shunt),              (paper: gain 1, offset -1)

so winners end above ``sigmoid(-shunt)`` (0.269 for shunt = 1) and losers below.

:func:`kwta` works on torch tensors (autograd, SB3's DQN); :func:`kwta_into` is the
same arithmetic compiled (numba) on one float32 row, in place, for SARSA's closed-form
update and its compiled engine; :func:`kwta_numpy` applies it to a batch.
"""

from __future__ import annotations

import numpy as np
import torch as th
from numba import njit
from torch import nn


def kwta_bias(eta: th.Tensor, k: int, q: float = 0.25) -> th.Tensor:
    """The kWTA bias ``b`` of Algorithm 2, one value per row of ``eta``.

    Only the top ``k + 1`` values are needed (``torch.topk``, a partial sort). The
    bias is returned detached: the paper holds it constant in the backward pass.

    :param eta: net input, shape ``(..., n_hidden)``
    :param k: number of winners, ``1 <= k < n_hidden``
    :param q: where ``b`` lies between the k-th and the (k+1)-th value, ``0 < q < 1``
    :return: bias of shape ``(..., 1)``
    """
    top = th.topk(eta.detach(), k + 1, dim=-1, sorted=True).values
    eta_k, eta_k1 = top[..., k - 1 : k], top[..., k : k + 1]
    return eta_k - q * (eta_k - eta_k1)


def kwta(
    eta: th.Tensor,
    k: int,
    q: float = 0.25,
    shunt: float = 1.0,
    zero_losers: bool = False,
) -> th.Tensor:
    """Sparse hidden activity ``sigmoid(eta - b - shunt)`` with the kWTA bias ``b``.

    :param eta: net input, shape ``(..., n_hidden)``
    :param k: number of winners
    :param q: bias placement between the k-th and (k+1)-th net input (paper: 0.25)
    :param shunt: sigmoid offset (paper: 1)
    :param zero_losers: set the losers' activity, and so their gradient, to zero
        (the variant of the authors' Matlab code ``kwta_NN_forward`` and of Numenta's
        KWinners). The paper's default keeps the graded activity of all units.
        A unit is a winner when ``eta > b``: with a tie across the boundary
        (``eta'_k == eta'_{k+1}``) the bias equals the tied value and the tied units
        are losers, so fewer than k units stay active. Net inputs must differ by less
        than float32's largest value (about 3.4e38), else ``b`` overflows.
    """
    b = kwta_bias(eta, k, q)
    h = th.sigmoid(eta - b - shunt)
    if zero_losers:
        h = h * (eta > b)
    return h


@njit(cache=True)
def sigmoid_into(z: np.ndarray) -> None:
    """Logistic sigmoid of a float32 row in place, as ``(tanh(z / 2) + 1) / 2`` (no overflow)."""
    half = np.float32(0.5)
    for j in range(z.shape[0]):
        z[j] = (np.tanh(z[j] * half) + np.float32(1.0)) * half


@njit(cache=True)
def kwta_into(eta: np.ndarray, k: int, q: np.float32, shunt: np.float32, zero_losers: bool) -> None:
    """:func:`kwta` of one float32 row of net inputs, in place (``eta`` becomes ``h``).

    Algorithm 2 needs only the k-th and (k+1)-th largest net inputs: one partial sort
    (``np.partition``, O(n)) puts the (k+1)-th at index ``n - k - 1`` and the k larger
    ones after it, so ``eta'_k`` is the smallest of those. ``q`` and ``shunt`` are float32.
    """
    n = eta.shape[0]
    top = np.partition(eta, n - k - 1)
    eta_k1, eta_k = top[n - k - 1], top[n - k:].min()
    b = eta_k - q * (eta_k - eta_k1)
    half, one = np.float32(0.5), np.float32(1.0)
    for j in range(n):
        if zero_losers and not eta[j] > b:
            eta[j] = 0.0
        else:
            eta[j] = (np.tanh((eta[j] - b - shunt) * half) + one) * half


def kwta_numpy(
    eta: np.ndarray, k: int, q: float = 0.25, shunt: float = 1.0, zero_losers: bool = False
) -> np.ndarray:
    """:func:`kwta` for a float32 numpy array of shape ``(batch, n_hidden)``, in place (:func:`kwta_into`)."""
    for row in eta:
        kwta_into(row, k, np.float32(q), np.float32(shunt), zero_losers)
    return eta


def check_kwta_args(n_hidden: int, k: int, q: float) -> None:
    """Raise ``ValueError`` for a kWTA configuration that Algorithm 2 cannot run."""
    if not isinstance(n_hidden, int) or n_hidden < 2:
        raise ValueError(f"n_hidden must be an integer >= 2 for a kWTA layer, got {n_hidden!r}")
    if not isinstance(k, int) or not 1 <= k < n_hidden:
        raise ValueError(f"k must be an integer with 1 <= k < n_hidden={n_hidden}, got {k!r}")
    if not 0.0 < q < 1.0:
        raise ValueError(f"q must lie in the open interval (0, 1), got {q!r}")


class KWTA(nn.Module):
    """The kWTA activation as a module: ``KWTA(k)(eta)`` equals :func:`kwta`.

    :param k: number of winners (paper: 10 % of the hidden units)
    :param q: bias placement between the k-th and (k+1)-th net input (paper: 0.25;
        the authors' code uses ``b = eta_{k+1} + 0.25 (eta_k - eta_{k+1})``, which is
        ``q = 0.75`` here)
    :param shunt: sigmoid offset (paper: 1)
    :param zero_losers: zero the losers' activity and gradient (authors' code variant)
    """

    def __init__(self, k: int, q: float = 0.25, shunt: float = 1.0, zero_losers: bool = False) -> None:
        super().__init__()
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        if not 0.0 < q < 1.0:
            raise ValueError(f"q must lie in the open interval (0, 1), got {q!r}")
        self.k, self.q, self.shunt, self.zero_losers = k, q, float(shunt), bool(zero_losers)

    def forward(self, eta: th.Tensor) -> th.Tensor:
        if eta.shape[-1] <= self.k:
            raise ValueError(f"KWTA with k={self.k} needs more than k units, got {eta.shape[-1]}")
        return kwta(eta, self.k, self.q, self.shunt, self.zero_losers)

    def extra_repr(self) -> str:
        return f"k={self.k}, q={self.q}, shunt={self.shunt}, zero_losers={self.zero_losers}"
