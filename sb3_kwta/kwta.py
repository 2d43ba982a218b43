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

from sb3_kwta.errors import ConfigError


def kwta_bias(eta: th.Tensor, k: int, q: float = 0.25) -> th.Tensor:
    """The kWTA bias ``b`` of Algorithm 2, one value per row of ``eta``.

    Only the k-th and (k+1)-th largest values are needed: on the CPU the compiled
    selection :func:`top_k_pair` finds them row by row, 2.4 times faster than ``torch.topk``
    with one torch thread on DQN's batches of 128 x 2604
    (``benchmarks/results/kwta_selection.json``); other devices and dtypes use
    ``torch.topk``. Both select the same values (NaN ranks above every number in both). The
    bias is returned detached: the paper holds it constant in the backward pass, so it is
    not traced by ``torch.jit.trace``.

    :param eta: net input, shape ``(..., n_hidden)``
    :param k: number of winners, ``1 <= k < n_hidden``
    :param q: where ``b`` lies between the k-th and the (k+1)-th value, ``0 < q < 1``
    :return: bias of shape ``(..., 1)``
    """
    if not 1 <= k < eta.shape[-1]:
        raise ConfigError(f"k must satisfy 1 <= k < n_hidden={eta.shape[-1]}, got {k!r}")
    eta = eta.detach()
    if eta.device.type == "cpu" and eta.dtype in (th.float32, th.float64):
        rows = eta.reshape(-1, eta.shape[-1]).resolve_neg().contiguous().numpy()
        pairs = np.empty((rows.shape[0], 2), dtype=rows.dtype)
        top_k_pairs_into(rows, k, pairs)
        pair = th.from_numpy(pairs).reshape(*eta.shape[:-1], 2)
        eta_k, eta_k1 = pair[..., 0:1], pair[..., 1:2]
    else:
        top = th.topk(eta, k + 1, dim=-1, sorted=True).values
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


# Cephes' single-precision exp: exp(x) = 2^n exp(r), |r| <= ln(2)/2, a degree-6 polynomial
# for exp(r), 2^n built from its bits. Within 2 ulp of exp, and unlike libm's expf it is
# plain arithmetic, so the compiler vectorises the sigmoid of a whole layer.
_LOG2E = np.float32(1.4426950408889634)
_LN2_HI, _LN2_LO = np.float32(0.693359375), np.float32(-2.12194440e-4)
_EXP_MAX = np.float32(87.0)  # exp(87) is a normal float32 far from overflow
_P0, _P1, _P2 = np.float32(1.9875691500e-4), np.float32(1.3981999507e-3), np.float32(8.3334519073e-3)
_P3, _P4, _P5 = np.float32(4.1665795894e-2), np.float32(1.6666665459e-1), np.float32(5.0000001201e-1)


@njit(cache=True)
def sigmoid_into(z: np.ndarray) -> None:
    """Logistic sigmoid ``1 / (1 + exp(-z))`` of a float32 row, in place (compiled).

    The exponent is clamped to [-87, 87], so no overflow and no subnormal results.
    """
    one = np.float32(1.0)
    powers = np.empty(z.shape[0], dtype=np.int32)
    for j in range(z.shape[0]):
        x = min(max(-z[j], -_EXP_MAX), _EXP_MAX)
        n = np.floor(x * _LOG2E + np.float32(0.5))
        r = x - n * _LN2_HI - n * _LN2_LO
        p = ((((_P0 * r + _P1) * r + _P2) * r + _P3) * r + _P4) * r + _P5
        z[j] = p * r * r + r + one  # exp(r)
        powers[j] = (np.int32(n) + np.int32(127)) << 23  # the bits of 2^n
    scale = powers.view(np.float32)
    for j in range(z.shape[0]):
        z[j] = one / (one + z[j] * scale[j])


@njit(cache=True)
def _select(a: np.ndarray, p: int) -> np.float32:
    """``a[p]`` of ``a`` in ascending order, reordering ``a`` so that ``a[p + 1:] >= a[p]`` (quickselect)."""
    lo, hi = 0, a.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) >> 1  # median of three as the pivot
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        pivot = a[mid]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while pivot < a[j]:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if p <= j:
            hi = j
        elif p >= i:
            lo = i
        else:
            break
    return a[p]


@njit(cache=True)
def top_k_pair(eta: np.ndarray, k: int) -> tuple[np.float32, np.float32]:
    """``(eta'_{k+1}, eta'_k)``: the (k+1)-th and k-th largest values of a row (exact).

    A threshold from every 8th value keeps only the values likely to be among the top
    ~1.5 (k + 1); quickselect then runs on those few. If fewer than k + 1 values pass the
    threshold, it runs on all of them instead, so the result never depends on the sample.
    """
    n = eta.shape[0]
    work = np.empty(n, dtype=eta.dtype)
    m = n // 8
    count = n
    if m >= 64:
        for j in range(m):
            work[j] = eta[8 * j]
        rank = min(int(1.5 * (k + 1) * m / n) + 8, m - 1)  # from the top of the sample
        threshold = _select(work[:m], m - 1 - rank)
        count = 0
        for j in range(n):
            work[count] = eta[j]
            count += eta[j] >= threshold
        if count < k + 1:
            count = n
    if count == n:
        work[:] = eta
    candidates = work[:count]
    p = count - k - 1
    eta_k1 = _select(candidates, p)
    eta_k = candidates[p + 1]
    for j in range(p + 2, count):
        eta_k = min(eta_k, candidates[j])
    return eta_k1, eta_k


@njit(cache=True)
def top_k_pairs_into(rows: np.ndarray, k: int, out: np.ndarray) -> None:
    """:func:`top_k_pair` of every row: ``out[i] = (eta'_k, eta'_{k+1})`` of ``rows[i]``, with
    NaN ranked above every number, as ``torch.topk`` ranks it."""
    for i in range(rows.shape[0]):
        row = rows[i]
        n_nan = 0
        for x in row:  # no temporary array: this runs on every row of every batch
            n_nan += np.isnan(x)
        if n_nan == 0:
            out[i, 1], out[i, 0] = top_k_pair(row, k)
        elif n_nan > k:
            out[i, 0] = out[i, 1] = np.nan
        elif n_nan == k:
            out[i, 0], out[i, 1] = np.nan, row[~np.isnan(row)].max()
        else:
            out[i, 1], out[i, 0] = top_k_pair(row[~np.isnan(row)], k - n_nan)


@njit(cache=True)
def kwta_into(eta: np.ndarray, k: int, q: np.float32, shunt: np.float32, zero_losers: bool) -> None:
    """:func:`kwta` of one float32 row of net inputs, in place (``eta`` becomes ``h``).

    Algorithm 2 needs only the k-th and (k+1)-th largest net inputs (:func:`top_k_pair`,
    a partial selection, not a sort). ``q`` and ``shunt`` are float32.
    """
    eta_k1, eta_k = top_k_pair(eta, k)
    b = eta_k - q * (eta_k - eta_k1)
    winners = eta > b
    for j in range(eta.shape[0]):
        eta[j] = eta[j] - b - shunt
    sigmoid_into(eta)
    if zero_losers:
        for j in range(eta.shape[0]):
            if not winners[j]:
                eta[j] = 0.0


def kwta_numpy(eta: np.ndarray, k: int, q: float = 0.25, shunt: float = 1.0, zero_losers: bool = False) -> np.ndarray:
    """:func:`kwta` for a float32 numpy array of shape ``(batch, n_hidden)``, in place (:func:`kwta_into`)."""
    for row in eta:
        kwta_into(row, k, np.float32(q), np.float32(shunt), zero_losers)
    return eta


def check_kwta_args(n_hidden: int, k: int, q: float) -> None:
    """Raise ``ValueError`` for a kWTA configuration that Algorithm 2 cannot run."""
    if not isinstance(n_hidden, int) or n_hidden < 2:
        raise ConfigError(f"n_hidden must be an integer >= 2 for a kWTA layer, got {n_hidden!r}")
    if not isinstance(k, int) or not 1 <= k < n_hidden:
        raise ConfigError(f"k must be an integer with 1 <= k < n_hidden={n_hidden}, got {k!r}")
    if not 0.0 < q < 1.0:
        raise ConfigError(f"q must lie in the open interval (0, 1), got {q!r}")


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
            raise ConfigError(f"k must be an integer >= 1, got {k!r}")
        if not 0.0 < q < 1.0:
            raise ConfigError(f"q must lie in the open interval (0, 1), got {q!r}")
        self.k, self.q, self.shunt, self.zero_losers = k, q, float(shunt), bool(zero_losers)
        # compile (or load from numba's cache) the CPU selection now, not inside a training clock
        top_k_pairs_into(np.zeros((1, k + 1), dtype=np.float32), k, np.empty((1, 2), dtype=np.float32))

    def forward(self, eta: th.Tensor) -> th.Tensor:
        if eta.shape[-1] <= self.k:
            raise ConfigError(f"KWTA with k={self.k} needs more than k units, got {eta.shape[-1]}")
        return kwta(eta, self.k, self.q, self.shunt, self.zero_losers)

    def extra_repr(self) -> str:
        return f"k={self.k}, q={self.q}, shunt={self.shunt}, zero_losers={self.zero_losers}"
