"""The three networks' forward pass and closed-form TD update, compiled (numba), and
:class:`ClosedFormNet`, the numpy view of a :class:`~sb3_kwta.policies.KWTAPolicy` that runs them.

These kernels are what SARSA's compiled engine and its closed-form Python path call: the affine
rows (fast, with ``fastmath`` reassociation, or strict: the same floats on any x86-64 CPU),
the hidden layer and head, the TD update of the taken action's output, the fused update and next
forward pass, gradient norms, and the eligibility-trace update.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import torch as th
from numba import njit

from sb3_kwta.encoding import encode_into
from sb3_kwta.errors import ConfigError
from sb3_kwta.kwta import KWTA, kwta_into, sigmoid_into

if TYPE_CHECKING:
    from sb3_kwta.policies import KWTAPolicy


class HiddenCache(NamedTuple):
    """What one forward pass leaves for the closed-form gradient: input code and hidden activity."""

    # torch tensors on the autograd path, float32 arrays on the closed-form path
    x: Any  # th.Tensor (autograd path) or float32 np.ndarray (closed-form path)
    h: Any  # the same, or None for the Linear network
    eta: Any = None  # the hidden layer's net inputs before the activation (closed-form forward passes; else None)


#: Network codes of the compiled kernels.
LINEAR_NET, REGULAR_NET, KWTA_NET = 0, 1, 2
_NET_CODES = {"linear": LINEAR_NET, "regular": REGULAR_NET, "kwta": KWTA_NET}


#: numba's fastmath flags of the default arithmetic: the compiler may reorder a sum into vector
#: lanes of the CPU's width (and fuse multiply-adds), so its rounding depends on the CPU.
FASTMATH = {"reassoc", "nsz", "contract"}


@njit(inline="always")
def _affine_row(w: np.ndarray, b: np.ndarray, i: int, x: np.ndarray) -> np.float32:
    """``(w x + b)[i]`` in float32 (``b`` of length 0: no bias). Inlined by numba, so it takes the
    arithmetic of the loop it is written into: fastmath in the ``*_fast`` kernels, IEEE float32
    left to right in the ``*_strict`` ones (the same floats on any x86-64 CPU)."""
    acc = np.float32(0.0)
    for j in range(x.shape[0]):
        acc += w[i, j] * x[j]
    return acc + b[i] if b.shape[0] > 0 else acc


@njit(inline="always")
def _update_row(w1: np.ndarray, b1: np.ndarray, j: int, hidden_err: np.ndarray, x: np.ndarray) -> None:
    """Row ``j`` of ``W1 += sum_r hidden_err[r] x[r]^T`` (and ``b1``); inlined as :func:`_affine_row`."""
    row = w1[j]
    for r in range(hidden_err.shape[0]):
        e = hidden_err[r, j]
        if e != 0.0:
            xr = x[r]
            for m in range(row.shape[0]):
                row[m] += e * xr[m]
            if b1.shape[0] > 0:
                b1[j] += e


# Each sweep is written twice on purpose, once per arithmetic: numba's fastmath flags belong to a
# compiled function, and the inlined row helpers take the flags of the function they are written
# into. (One Python function compiled twice would share one cache entry name; keep them apart.)
@njit(cache=True, fastmath=FASTMATH)
def _affine_into_fast(w, b, x, out) -> None:
    for i in range(w.shape[0]):
        out[i] = _affine_row(w, b, i, x)


@njit(cache=True)
def _affine_into_strict(w, b, x, out) -> None:
    for i in range(w.shape[0]):
        out[i] = _affine_row(w, b, i, x)


@njit(cache=True)
def _affine_into(w: np.ndarray, b: np.ndarray, x: np.ndarray, out: np.ndarray, strict: bool) -> None:
    """``out = w x + b``: the forward passes compute their net inputs with this function
    (``strict``: IEEE float32 left to right; else fastmath); :func:`_update_rows` writes the same
    row sum for the states ahead."""
    if strict:
        _affine_into_strict(w, b, x, out)
    else:
        _affine_into_fast(w, b, x, out)


@njit(cache=True, fastmath=FASTMATH)
def _update_rows_fast(w1, b1, hidden_err, x, x_ahead, eta_ahead) -> None:
    for j in range(w1.shape[0]):
        _update_row(w1, b1, j, hidden_err, x)
        for i in range(x_ahead.shape[0]):
            eta_ahead[i, j] = _affine_row(w1, b1, j, x_ahead[i])


@njit(cache=True)
def _update_rows_strict(w1, b1, hidden_err, x, x_ahead, eta_ahead) -> None:
    for j in range(w1.shape[0]):
        _update_row(w1, b1, j, hidden_err, x)
        for i in range(x_ahead.shape[0]):
            eta_ahead[i, j] = _affine_row(w1, b1, j, x_ahead[i])


@njit(cache=True)
def _update_rows(w1, b1, hidden_err, x, x_ahead, eta_ahead, strict: bool) -> None:
    """The hidden layer's update ``W1 += sum_r hidden_err[r] x[r]^T`` (and ``b1``) in one pass over
    W1, each row followed by the net inputs of the codes ``x_ahead`` on that updated row (0 rows:
    none), with :func:`_affine_into`'s arithmetic (so the same floats as a forward pass after the
    update). Every update of W1 but the traces' goes through here."""
    if strict:
        _update_rows_strict(w1, b1, hidden_err, x, x_ahead, eta_ahead)
    else:
        _update_rows_fast(w1, b1, hidden_err, x, x_ahead, eta_ahead)


@njit(cache=True)
def _hidden_and_head(net, h, q) -> None:
    """From the hidden net inputs ``h`` (in place: the activity) to the Q values ``q``."""
    kind, w2, b2, k, q_kwta, shunt, zero_losers = net[0], net[3], net[4], net[5], net[6], net[7], net[8]
    if kind == KWTA_NET:
        kwta_into(h, k, q_kwta, shunt, zero_losers)
    else:
        sigmoid_into(h)
    _affine_into(w2, b2, h, q, net[9])


@njit(cache=True)
def forward_into(net, encoder, obs, x, eta, h, q) -> None:
    """Forward pass of every row of ``obs``: code ``x``, the hidden layer's net inputs ``eta``,
    its activity ``h``, Q values ``q`` (``eta`` may be ``h`` itself: then the net inputs are not kept).

    ``net = (kind, w1, b1, w2, b2, k, q_kwta, shunt, zero_losers, strict, hidden_lr_scale)`` as :class:`ClosedFormNet`
    builds it and ``encoder`` the code's :attr:`~sb3_kwta.encoding.GaussianEncoder.arrays`.
    """
    kind, w1, b1, w2, b2 = net[0], net[1], net[2], net[3], net[4]
    for r in range(obs.shape[0]):
        encode_into(obs[r], encoder, x[r])
        if kind == LINEAR_NET:
            _affine_into(w2, b2, x[r], q[r], net[9])
        else:
            _affine_into(w1, b1, x[r], eta[r], net[9])
            h[r, :] = eta[r]
            _hidden_and_head(net, h[r], q[r])


@njit(cache=True)
def q_values_into(net, encoder, obs, x, h, q) -> None:
    """:func:`forward_into` without keeping the net inputs."""
    forward_into(net, encoder, obs, x, h, h, q)


@njit(cache=True)
def heads_into(net, eta, h, q) -> None:
    """From the hidden layer's net inputs ``eta`` to its activity ``h`` and the Q values ``q``, row by row."""
    for r in range(eta.shape[0]):
        h[r, :] = eta[r]
        _hidden_and_head(net, h[r], q[r])


@njit(cache=True)
def _hidden_errors(w2, h, actions, steps):
    """Backpropagated errors of the hidden units, ``step * w2[a] * h (1 - h)``, with W2 before its change."""
    n, n_hidden = steps.shape[0], w2.shape[1]
    hidden_err = np.empty((n, n_hidden), dtype=np.float32)
    for r in range(n):
        for j in range(n_hidden):
            hidden_err[r, j] = (steps[r] * w2[actions[r], j]) * (h[r, j] * (np.float32(1.0) - h[r, j]))
    return hidden_err


@njit(cache=True)
def _update_head(w2, b2, features, actions, steps) -> None:
    """``W2[a] += step * features`` (and ``b2[a]``) for each updated row."""
    for r in range(steps.shape[0]):
        a = actions[r]
        for j in range(w2.shape[1]):
            w2[a, j] += steps[r] * features[r, j]
        if b2.shape[0] > 0:
            b2[a] += steps[r]


@njit(cache=True)
def td_update_into(net, x, h, actions, steps) -> None:
    """``w += sum_i steps_i * grad_w q(s_i, a_i; w)`` in closed form, in place (compiled).

    Rows ``i < len(steps)`` of ``x``/``h`` are the updated states. Only the taken action's
    output gets an error; backpropagation through the hidden layer holds the kWTA bias
    constant (paper, section 3), so the derivative of ``h = sigmoid(.)`` is ``h (1 - h)``
    (0 for zeroed losers). All hidden errors use W2 before its change; the hidden layer's steps
    are ``steps`` times its scale ``net[10]`` (``KWTAPolicy(hidden_lr_scale=...)``).
    """
    kind, w1, b1, w2, b2 = net[0], net[1], net[2], net[3], net[4]
    if kind == LINEAR_NET:
        _update_head(w2, b2, x, actions, steps)
        return
    hidden_err = _hidden_errors(w2, h, actions, steps * net[10])
    _update_rows(w1, b1, hidden_err, x, x[:0], h[:0], net[9])
    _update_head(w2, b2, h, actions, steps)


@njit(cache=True)
def td_update_then_forward(net, x, h, actions, steps, x_next, h_next, q_next) -> None:
    """:func:`td_update_into`, then the forward pass of the codes ``x_next`` at the new weights
    into ``h_next`` and ``q_next``, in one pass over W1: each row's net input is computed right
    after that row's update, with the same arithmetic as :func:`q_values_into` (so the same floats).
    """
    kind, w1, b1, w2, b2 = net[0], net[1], net[2], net[3], net[4]
    if kind == LINEAR_NET:
        _update_head(w2, b2, x, actions, steps)
        for r in range(x_next.shape[0]):
            _affine_into(w2, b2, x_next[r], q_next[r], net[9])
        return
    hidden_err = _hidden_errors(w2, h, actions, steps * net[10])
    _update_rows(w1, b1, hidden_err, x, x_next, h_next, net[9])
    _update_head(w2, b2, h, actions, steps)
    for r in range(x_next.shape[0]):
        _hidden_and_head(net, h_next[r], q_next[r])


@njit(cache=True)
def _code_products(x, x_next, bias):
    """``x[r] . x_next[i]`` (+ 1 with a bias), float32 summed left to right: how much a unit step
    of the hidden errors of row ``r`` moves a hidden net input at ``x_next[i]``."""
    out = np.empty((x.shape[0], x_next.shape[0]), dtype=np.float32)
    for r in range(x.shape[0]):
        for i in range(x_next.shape[0]):
            acc = np.float32(0.0)
            for m in range(x.shape[1]):
                acc += x[r, m] * x_next[i, m]
            out[r, i] = acc + np.float32(1.0) if bias else acc
    return out


@njit(cache=True)
def td_update_carrying(net, x, h, actions, steps, x_next, eta_next, eta_next_new, x_ahead, eta_ahead) -> None:
    """:func:`td_update_into` for a network with a hidden layer, in one pass over W1 that also
    gives the hidden net inputs of the next states at the new weights without reading W1 again:

    - ``eta_next_new``: those of the codes ``x_next`` (s', whose net inputs at the old weights are
      ``eta_next``), by the identity of a rank-one update: row ``j`` of W1 (and ``b1``) moves by
      ``e_j x(s)`` (and ``e_j``), so ``eta_j(s')`` moves by ``e_j (x(s) . x(s') + 1)``;
    - ``eta_ahead``: those of the codes ``x_ahead`` (the states after s', when the env has already
      stepped with a'; 0 rows: none), each row's net input right after that row's update, with the
      arithmetic of :func:`forward_into` (so the same floats as a forward pass after the update).
      It may be ``eta_next`` itself: ``eta_next`` is read whole before W1 changes.

    In real arithmetic ``eta_next_new`` is what a forward pass at the new weights gives; in
    float32 it can differ from it in the last bits (so on a near tie kWTA may choose other
    winners than ``predict()`` would at that state). Both engines use it, so they agree exactly.
    ``eta_ahead`` equals a forward pass bit for bit with strict arithmetic; with fastmath it relies
    on the compiler vectorising the same inlined row sum alike in :func:`_affine_into` and
    :func:`_update_rows` (tested on the machine that runs the tests).
    """
    w1, b1, w2, b2 = net[1], net[2], net[3], net[4]
    hidden_err = _hidden_errors(w2, h, actions, steps * net[10])
    products = _code_products(x[: steps.shape[0]], x_next, b1.shape[0] > 0)
    for i in range(x_next.shape[0]):  # eta_new(s'_i) = eta(s'_i) + sum_r e_r (x_r . x'_i + 1), r in order
        new_row = eta_next_new[i]
        new_row[:] = eta_next[i]
        for r in range(hidden_err.shape[0]):
            err, product = hidden_err[r], products[r, i]
            for j in range(new_row.shape[0]):
                new_row[j] += err[j] * product
    _update_rows(w1, b1, hidden_err, x, x_ahead, eta_ahead, net[9])
    _update_head(w2, b2, h, actions, steps)


@njit(cache=True)
def gradient_norms_into(net, x, h, actions, out) -> None:
    """``out[r] = ||grad_w q(s_r, a_r)||^2`` over every weight, in float64 (compiled), for
    ``SARSA(normalize_step=True)``: for the Linear network ``||x||^2 (+ 1 for the bias)``; with a
    hidden layer ``||h||^2 (+ 1) + s sum_j (w2[a, j] h_j (1 - h_j))^2 (||x||^2 (+ 1))``, where ``s`` is the
    hidden layer's step scale (``KWTAPolicy(hidden_lr_scale=...)``, 1 by default), so that the norm is
    the first-order change of ``q(s, a)`` per unit of step. 1 where it is 0."""
    kind, b1, w2, b2 = net[0], net[2], net[3], net[4]
    for r in range(out.shape[0]):
        x_norm = 1.0 if (kind == LINEAR_NET and b2.shape[0] > 0) or (kind != LINEAR_NET and b1.shape[0] > 0) else 0.0
        for m in range(x.shape[1]):
            x_norm += np.float64(x[r, m]) * np.float64(x[r, m])
        if kind == LINEAR_NET:
            total = x_norm
        else:
            total = 1.0 if b2.shape[0] > 0 else 0.0
            back = 0.0
            for j in range(h.shape[1]):
                hj = np.float64(h[r, j])
                g = np.float64(w2[actions[r], j]) * hj * (1.0 - hj)
                total += hj * hj
                back += g * g
            total += np.float64(net[10]) * (back * x_norm)
        out[r] = total if total > 0.0 else 1.0


@njit(cache=True)
def trace_update_into(net, traces, x, h, actions, steps, decay, replacing) -> None:
    """SARSA(lambda)'s update, in place (compiled): for each updated row ``r`` (its own traces)

        e_r <- decay * e_r + grad_w q(s_r, a_r)        (replacing: max(decay * e_r, grad), elementwise)
        w   <- w + steps_r * e_r                        (steps_r = alpha * delta_r)

    ``traces = (e1, eb1, e2, eb2)``: per-row traces of W1, b1, W2 (or the Linear network's head) and
    b2 (:meth:`ClosedFormNet.new_traces`); ``decay = gamma * lambda``. The hidden layer's step is
    ``steps_r`` times its scale ``net[10]``. The gradient is
    :func:`td_update_into`'s (the hidden errors from W2 before any change, the kWTA bias held
    constant); ``replacing`` is only for the Linear network on a binary code, where it is the
    textbook's ``e = 1`` for the active features.
    """
    kind, w1, b1, w2, b2 = net[0], net[1], net[2], net[3], net[4]
    e1, eb1, e2, eb2 = traces
    n = steps.shape[0]
    features = x if kind == LINEAR_NET else h
    if kind != LINEAR_NET and net[10] != 0.0:  # a frozen hidden layer (scale 0) keeps its traces at 0
        grad_hidden = _hidden_errors(w2, h, actions, np.ones(n, dtype=np.float32))  # w2[a] h (1 - h)
        for r in range(n):
            step = steps[r] * net[10]
            for j in range(w1.shape[0]):
                g = grad_hidden[r, j]
                for m in range(w1.shape[1]):
                    e = decay * e1[r, j, m] + g * x[r, m]
                    e1[r, j, m] = e
                    w1[j, m] += step * e
                if b1.shape[0] > 0:
                    e = decay * eb1[r, j] + g
                    eb1[r, j] = e
                    b1[j] += step * e
    for r in range(n):
        step, taken = steps[r], actions[r]
        for a in range(w2.shape[0]):
            for j in range(w2.shape[1]):
                e = decay * e2[r, a, j]
                if a == taken:
                    e = max(e, features[r, j]) if replacing else e + features[r, j]
                e2[r, a, j] = e
                w2[a, j] += step * e
            if b2.shape[0] > 0:
                e = decay * eb2[r, a]
                if a == taken:
                    e = max(e, np.float32(1.0)) if replacing else e + np.float32(1.0)
                eb2[r, a] = e
                b2[a] += step * e


_NO_BIAS = np.zeros(0, dtype=np.float32)


class ClosedFormNet:
    """The policy's Q network and its closed-form SARSA update, compiled, on float32 arrays.

    The arrays are views of the policy's (CPU) parameters: ``Tensor.numpy()`` shares
    memory, so the in-place updates change the torch parameters themselves. The
    arithmetic is the torch modules' (:class:`GaussianEncoder`, ``nn.Linear``,
    :func:`~sb3_kwta.kwta.kwta`) through the compiled :func:`q_values_into` and
    :func:`td_update_into`, which SARSA's compiled engine (:mod:`sb3_kwta.engine`) calls too.
    Build one per ``learn()`` call; it stays valid while the parameter tensors are
    updated in place (optimizer steps, ``load_state_dict``).
    """

    w1: np.ndarray | None  # the hidden layer (None for the Linear network)
    b1: np.ndarray | None

    def __init__(self, policy: KWTAPolicy) -> None:
        extractor, head = policy.extractor, policy.head
        if head.weight.device.type != "cpu":
            raise ConfigError("the closed-form fast path runs on the CPU")

        def array(param: th.Tensor | None) -> np.ndarray:
            return _NO_BIAS if param is None else param.detach().numpy()

        w2, b2 = array(head.weight), array(head.bias)
        hidden = extractor.hidden
        w1 = np.zeros((1, 1), dtype=np.float32) if hidden is None else array(hidden.weight)
        b1 = _NO_BIAS if hidden is None else array(hidden.bias)
        kwta = extractor.activation if isinstance(extractor.activation, KWTA) else None
        self.kind = _NET_CODES[policy.net]
        self.w2, self.b2 = w2, b2
        self.w1, self.b1 = (None, None) if hidden is None else (w1, b1)
        #: the kernels' view of the network and of the input code (shared memory)
        self.arrays = (
            self.kind,
            w1,
            b1,
            w2,
            b2,
            0 if kwta is None else kwta.k,
            np.float32(0.0 if kwta is None else kwta.q),
            np.float32(0.0 if kwta is None else kwta.shunt),
            False if kwta is None else kwta.zero_losers,
            bool(getattr(policy, "strict_arithmetic", False)),
            np.float32(getattr(policy, "hidden_lr_scale", 1.0)),
        )
        self.encoder = extractor.encoder.arrays
        self.n_inputs = extractor.encoder.n_inputs
        self.n_hidden = 0 if hidden is None else w1.shape[0]
        self.n_actions = w2.shape[0]

    def q_values_with_cache(self, obs: np.ndarray) -> tuple[np.ndarray, HiddenCache]:
        """Q values of a batch of observations and the activity the update needs."""
        n = len(obs)
        obs = np.asarray(obs).reshape(n, -1)  # a Discrete observation is one integer per row
        x = np.empty((n, self.n_inputs), dtype=np.float32)
        h = None if self.kind == LINEAR_NET else np.empty((n, self.n_hidden), dtype=np.float32)
        eta = None if h is None else np.empty_like(h)
        q = np.empty((n, self.n_actions), dtype=np.float32)
        forward_into(self.arrays, self.encoder, obs, x, x if eta is None else eta, x if h is None else h, q)
        return q, HiddenCache(x, h, eta)

    def new_traces(self, n_envs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Zero eligibility traces for :func:`trace_update_into`, one set per env:
        ``(e1, eb1, e2, eb2)`` shaped as W1, b1, W2, b2 with a leading env axis (empty where the
        network has no such parameter)."""
        f32 = np.float32
        n_in = 0 if self.w1 is None else self.w1.shape[1]
        return (
            np.zeros((n_envs, self.n_hidden, n_in), f32),
            np.zeros((n_envs, 0 if self.b1 is None else self.b1.shape[0]), f32),
            np.zeros((n_envs, *self.w2.shape), f32),
            np.zeros((n_envs, self.b2.shape[0]), f32),
        )

    def trace_update(
        self,
        traces: tuple[np.ndarray, ...],
        cache: HiddenCache,
        actions: np.ndarray,
        step: np.ndarray,
        decay: float,
        replacing: bool = False,
    ) -> None:
        """SARSA(lambda)'s ``e <- decay e + grad q(s, a); w += step e`` (:func:`trace_update_into`)."""
        h = cache.x if cache.h is None else cache.h
        trace_update_into(
            self.arrays,
            traces,
            cache.x,
            h,
            np.asarray(actions, dtype=np.int64),
            np.asarray(step, dtype=np.float32),
            np.float32(decay),
            bool(replacing),
        )

    def gradient_norms(self, cache: HiddenCache, actions: np.ndarray) -> np.ndarray:
        """``||grad_w q(s, a)||^2`` of the first ``len(actions)`` rows of ``cache`` (:func:`gradient_norms_into`)."""
        actions = np.asarray(actions, dtype=np.int64)
        out = np.empty(len(actions))
        gradient_norms_into(self.arrays, cache.x, cache.x if cache.h is None else cache.h, actions, out)
        return out

    def td_update_carrying(
        self, cache: HiddenCache, actions: np.ndarray, step: np.ndarray, next_cache: HiddenCache
    ) -> tuple[np.ndarray, HiddenCache]:
        """:meth:`td_update`, and the pass on the next states ``next_cache`` (their code and net
        inputs at the old weights) at the new weights: their Q values and activity, from
        :func:`td_update_carrying`'s rank-one identity (a network with a hidden layer)."""
        eta_new = np.empty_like(next_cache.eta)
        td_update_carrying(
            self.arrays,
            cache.x,
            cache.h,
            np.asarray(actions, dtype=np.int64),
            np.asarray(step, dtype=np.float32),
            next_cache.x,
            next_cache.eta,
            eta_new,
            next_cache.x[:0],
            eta_new[:0],
        )
        h_new = np.empty_like(eta_new)
        q_new = np.empty((len(eta_new), self.n_actions), dtype=np.float32)
        heads_into(self.arrays, eta_new, h_new, q_new)
        return q_new, HiddenCache(next_cache.x, h_new)

    def td_update(self, cache: HiddenCache, actions: np.ndarray, step: np.ndarray) -> None:
        """``w += sum_i step_i * grad_w q(s_i, a_i; w)`` in closed form (``step = alpha * delta``).

        ``cache`` may hold more rows than ``step`` (SARSA passes s and s' in one batch);
        its first ``len(step)`` rows are the states that are updated.
        """
        h = cache.x if cache.h is None else cache.h
        td_update_into(self.arrays, cache.x, h, np.asarray(actions, dtype=np.int64), np.asarray(step, dtype=np.float32))


#: The arguments a policy's constructor gets from the algorithm, not from ``policy_kwargs``.
