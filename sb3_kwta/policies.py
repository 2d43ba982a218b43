"""The paper's three Q networks and :class:`KWTAPolicy` (paper, Fig. "networks").

    Linear:  s --GaussianEncoder--> x ---------------------------------> q = W x + b
    Regular: s --GaussianEncoder--> x --> h = sigmoid(W1 x + b1) ------> q = W2 h + b2
    kWTA:    s --GaussianEncoder--> x --> h = KWTA(W1 x + b1) ---------> q = W2 h + b2

The encoder and the hidden layer form an SB3 features extractor; the linear Q head
is SB3's own ``QNetwork`` with ``net_arch=[]``. So :class:`KWTAPolicy` is a
:class:`~stable_baselines3.dqn.policies.DQNPolicy` and SB3's ``DQN`` can use it too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from numba import njit
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from sb3_kwta.encoding import CODES, encode_into, input_code, uses_one_hot
from sb3_kwta.errors import ConfigError
from sb3_kwta.kwta import KWTA, check_kwta_args, kwta_into, sigmoid_into

NETS = ("linear", "regular", "kwta")


class HiddenCache(NamedTuple):
    """What one forward pass leaves for the closed-form gradient: input code and hidden activity."""

    # torch tensors on the autograd path, float32 arrays on the closed-form path
    x: Any  # th.Tensor (autograd path) or float32 np.ndarray (closed-form path)
    h: Any  # the same, or None for the Linear network


class PopulationCodeExtractor(BaseFeaturesExtractor):
    """Gaussian population code, optionally followed by one fully connected hidden layer.

    :param observation_space: a 1-D ``Box`` (Gaussian code), or ``Discrete``, ``MultiDiscrete``,
        ``MultiBinary`` (one-hot code)
    :param n_bins: bins per state variable (``n_bins + 1`` input units each)
    :param low: explicit lower range per variable (default: the space's bounds)
    :param high: explicit upper range per variable (default: the space's bounds)
    :param n_hidden: hidden units; ``None`` for no hidden layer (Linear network)
    :param activation: the hidden layer's activation, ``None`` with no hidden layer
    :param bias: whether the hidden layer has a bias
    :param code: the input code, ``"auto"``, ``"gaussian"``, ``"one_hot"`` or ``"tile"``
        (:func:`~sb3_kwta.encoding.input_code`)
    :param tile_kwargs: the tile code's ``n_tilings``, ``n_tiles`` and ``tile_size``
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        n_bins: int | Sequence[int] = 20,
        low: Sequence[float] | np.ndarray | None = None,
        high: Sequence[float] | np.ndarray | None = None,
        n_hidden: int | None = None,
        activation: nn.Module | None = None,
        bias: bool = True,
        code: str = "auto",
        tile_kwargs: dict[str, int] | None = None,
    ) -> None:
        encoder = input_code(observation_space, code, n_bins, low, high, **(tile_kwargs or {}))
        super().__init__(observation_space, encoder.n_inputs if n_hidden is None else n_hidden)
        self.encoder = encoder
        self.hidden = None if n_hidden is None else nn.Linear(encoder.n_inputs, n_hidden, bias=bias)
        self.activation = activation

    def forward_cache(self, observations: th.Tensor) -> HiddenCache:
        x = self.encoder(observations)
        if self.hidden is None:
            return HiddenCache(x, None)
        return HiddenCache(x, self.activation(self.hidden(x)))  # type: ignore[misc]  # activation is set whenever hidden is

    def forward(self, observations: th.Tensor) -> th.Tensor:
        x, h = self.forward_cache(observations)
        return x if h is None else h


class LinearExtractor(PopulationCodeExtractor):
    """Linear network: the Q head sees the population code itself."""

    def __init__(
        self,
        observation_space: spaces.Space,
        n_bins: int | Sequence[int] = 20,
        low: Sequence[float] | np.ndarray | None = None,
        high: Sequence[float] | np.ndarray | None = None,
        code: str = "auto",
        tile_kwargs: dict[str, int] | None = None,
    ) -> None:
        super().__init__(observation_space, n_bins, low, high, code=code, tile_kwargs=tile_kwargs)


class RegularExtractor(PopulationCodeExtractor):
    """Regular backpropagation network: one logistic-sigmoid hidden layer."""

    def __init__(
        self,
        observation_space: spaces.Space,
        n_hidden: int = 220,
        n_bins: int | Sequence[int] = 20,
        low: Sequence[float] | np.ndarray | None = None,
        high: Sequence[float] | np.ndarray | None = None,
        bias: bool = True,
        code: str = "auto",
        tile_kwargs: dict[str, int] | None = None,
    ) -> None:
        super().__init__(observation_space, n_bins, low, high, n_hidden, nn.Sigmoid(), bias, code, tile_kwargs)


class KWTAExtractor(PopulationCodeExtractor):
    """kWTA network: the same hidden layer with the k-Winners-Take-All activation."""

    def __init__(
        self,
        observation_space: spaces.Space,
        n_hidden: int = 220,
        k: int = 22,
        q: float = 0.25,
        shunt: float = 1.0,
        zero_losers: bool = False,
        n_bins: int | Sequence[int] = 20,
        low: Sequence[float] | np.ndarray | None = None,
        high: Sequence[float] | np.ndarray | None = None,
        bias: bool = True,
        code: str = "auto",
        tile_kwargs: dict[str, int] | None = None,
    ) -> None:
        check_kwta_args(n_hidden, k, q)
        activation = KWTA(k, q, shunt, zero_losers)
        super().__init__(observation_space, n_bins, low, high, n_hidden, activation, bias, code, tile_kwargs)


class RawObservationQNetwork(QNetwork):
    """SB3's ``QNetwork``, handing the observation to the input code as it comes: SB3 would
    one-hot a ``Discrete`` observation first, which the one-hot code does itself (for a ``Box``
    both pass ``obs.float()``)."""

    def extract_features(self, obs: th.Tensor, features_extractor: BaseFeaturesExtractor) -> th.Tensor:  # type: ignore[override]
        return features_extractor(obs)


def _resolved_arguments(
    observation_space: spaces.Space,
    net: str | None,
    n_hidden: int,
    k: int | None,
    k_ratio: float,
    init_range: float,
    bias: bool | None,
    strict_arithmetic: bool,
    code: str,
    q_init: float | None,
) -> tuple[str, bool, int]:
    """:class:`KWTAPolicy`'s arguments checked (a :class:`~sb3_kwta.errors.ConfigError` naming the
    parameter and its allowed values), and its defaults that depend on the code resolved:
    ``(net, bias, k)``."""
    one_hot = uses_one_hot(observation_space, code)
    if net is None:
        net = "linear" if one_hot else "kwta"
    if bias is None:
        bias = not (one_hot and net == "linear")
    if net not in NETS:
        raise ConfigError(f"net must be one of {NETS}, got {net!r}")
    if not (isinstance(n_hidden, int) and n_hidden >= 1):
        raise ConfigError(f"n_hidden must be an integer >= 1, got {n_hidden!r}")
    if k is None:
        if not 0.0 < k_ratio < 1.0:
            raise ConfigError(f"k_ratio must lie in the open interval (0, 1), got {k_ratio!r}")
        k = max(1, round(k_ratio * n_hidden))
    if not init_range > 0:
        raise ConfigError(f"init_range must be > 0, got {init_range!r}")
    if not isinstance(bias, (bool, np.bool_)):
        raise ConfigError(f"bias must be True or False, got {bias!r}")
    if not isinstance(strict_arithmetic, (bool, np.bool_)):
        raise ConfigError(f"strict_arithmetic must be True or False, got {strict_arithmetic!r}")
    if code not in CODES:
        raise ConfigError(f"code must be one of {CODES}, got {code!r}")
    if q_init is not None:
        if not (isinstance(q_init, (int, float, np.floating, np.integer)) and np.isfinite(q_init)):
            raise ConfigError(f"q_init must be a finite number or None, got {q_init!r}")
        if not bias and net != "linear":
            raise ConfigError(
                f"q_init with bias=False needs net='linear' on a one-hot or tile code (got net={net!r}): the Regular "
                "and kWTA networks start level through a zeroed head and its bias (bias=True)"
            )
    return net, bool(bias), k


class KWTAPolicy(DQNPolicy):
    """Q-value policy with the paper's Linear, Regular or kWTA network.

    :param observation_space: a 1-D ``Box`` (bounded, or give ``low``/``high``; SARSA measures a
        range for infinite bounds), or a ``Discrete``, ``MultiDiscrete`` or ``MultiBinary`` one
    :param action_space: a ``Discrete`` space
    :param lr_schedule: learning-rate schedule (the algorithm passes it)
    :param net: ``"linear"``, ``"regular"`` or ``"kwta"``; ``None`` (default): ``"kwta"``, except on a
        one-hot code, ``"linear"`` (tabular SARSA: a one-hot code is already the sparsest code, one
        active unit per component, and a random hidden layer over it only adds overlap; measured in
        ``benchmarks/defaults.py``)
    :param n_hidden: hidden units of the Regular and kWTA networks
        (paper: 220 puddle world, 2604 mountain car, 8400 acrobot)
    :param k: number of kWTA winners; overrides ``k_ratio`` when given
    :param k_ratio: winners as a fraction of ``n_hidden`` (paper: 0.1), rounded
    :param n_bins: bins per state variable of the Gaussian code (paper: 20, 60, 20)
    :param q: kWTA bias placement (paper: 0.25)
    :param shunt: kWTA sigmoid offset (paper: 1)
    :param zero_losers: zero the losers' activity and gradient (authors' code variant)
    :param low: explicit lower range per observation variable for the code
    :param high: explicit upper range per observation variable for the code
    :param init_range: weights and biases start uniform on ``[-init_range, init_range]``
        (paper: 0.05)
    :param bias: whether the hidden layer and the Q head have biases; ``None`` (default): ``True``,
        except for the Linear network on a one-hot code (a bias is shared by every state, so it
        would break the table's locality: measured in ``benchmarks/defaults.py``). The
        authors' code zeroes the hidden and output biases of the Regular and kWTA networks
        after every update, i.e. ``bias=False``, while its Linear network learns its output bias)
    :param code: the input code: ``"gaussian"`` (the paper's population code, for a ``Box``),
        ``"one_hot"`` (one unit per value, for ``Discrete``, ``MultiDiscrete`` and ``MultiBinary``;
        the Linear network with ``bias=False`` is then tabular SARSA) or ``"auto"`` (default: by the
        observation space) or ``"tile"`` (the textbook's tile code of a ``Box``). See :mod:`sb3_kwta.encoding`
    :param n_tilings: the tile code's number of tilings (each gives one active feature)
    :param n_tiles: the tile code's tiles per variable across its range, in each tiling
    :param tile_size: the tile code's most features; more tiles are hashed into this many
    :param q_init: optimistic (or any) initial values: every Q value starts at ``q_init``, the
        textbook's exploration device (with ``exploration_initial_eps=0``). The Q head's weights
        start at 0 and its bias at ``q_init``; without a bias (``bias=False``), only the Linear
        network on a one-hot or tile code can start level, with every head weight at
        ``q_init / n_active`` (the components, or the tilings). ``None`` (default): the paper's uniform initialisation
    :param strict_arithmetic: the compiled forward pass adds in the source's order (no fastmath), so
        the same seed gives the same floats on any x86-64 CPU; the default lets the compiler
        vectorise the dot products (faster, but the sums' rounding then depends on the CPU's vector
        width). ``benchmarks/fastmath.py`` measures both
    :param optimizer_class: optimizer; plain SGD (default) is the paper's
        ``w += alpha delta grad q`` and lets SARSA use its closed-form update
    :param optimizer_kwargs: extra optimizer arguments, excluding the learning rate
    :param normalize_images: kept for SB3 compatibility; observations are not images
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net: str | None = None,
        n_hidden: int = 220,
        k: int | None = None,
        k_ratio: float = 0.1,
        n_bins: int | Sequence[int] = 20,
        q: float = 0.25,
        shunt: float = 1.0,
        zero_losers: bool = False,
        low: Sequence[float] | np.ndarray | None = None,
        high: Sequence[float] | np.ndarray | None = None,
        init_range: float = 0.05,
        bias: bool | None = None,
        code: str = "auto",
        n_tilings: int = 8,
        n_tiles: int = 8,
        tile_size: int = 4096,
        q_init: float | None = None,
        strict_arithmetic: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.SGD,
        optimizer_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
    ) -> None:
        if not isinstance(action_space, spaces.Discrete):
            raise ConfigError(f"KWTAPolicy needs a gymnasium.spaces.Discrete action space, got {action_space!r}")
        net, bias, k = _resolved_arguments(
            observation_space,
            net,
            n_hidden,
            k,
            k_ratio,
            init_range,
            bias,
            strict_arithmetic,
            code,
            q_init,
        )
        self.strict_arithmetic = bool(strict_arithmetic)
        self.code, self.q_init = code, None if q_init is None else float(q_init)
        self.n_tilings, self.n_tiles, self.tile_size = n_tilings, n_tiles, tile_size
        self.net, self.n_hidden, self.k, self.k_ratio = net, n_hidden, k, k_ratio
        self.n_bins, self.q, self.shunt, self.zero_losers = n_bins, q, shunt, zero_losers
        self.low = None if low is None else [float(v) for v in low]
        self.high = None if high is None else [float(v) for v in high]
        self.init_range = init_range
        self.bias = bool(bias)

        tile_kwargs = dict(n_tilings=n_tilings, n_tiles=n_tiles, tile_size=tile_size)
        extractor_kwargs: dict[str, Any] = dict(
            n_bins=n_bins, low=self.low, high=self.high, code=code, tile_kwargs=tile_kwargs
        )
        if net == "linear":
            extractor_class: type[PopulationCodeExtractor] = LinearExtractor
        elif net == "regular":
            extractor_class = RegularExtractor
            extractor_kwargs.update(n_hidden=n_hidden, bias=self.bias)
        else:
            extractor_class = KWTAExtractor
            extractor_kwargs.update(n_hidden=n_hidden, k=k, q=q, shunt=shunt, zero_losers=zero_losers, bias=self.bias)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[],
            features_extractor_class=extractor_class,
            features_extractor_kwargs=extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def make_q_net(self) -> QNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        q_net = RawObservationQNetwork(**net_args).to(self.device)
        if not self.bias:  # SB3's QNetwork always gives its head a bias
            head = q_net.q_net[0]
            q_net.q_net[0] = nn.Linear(head.in_features, head.out_features, bias=False)  # type: ignore[arg-type]  # a torch submodule or tensor attribute, typed by nn.Module.__getattr__
        return q_net

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        with th.no_grad():
            for param in self.q_net.parameters():
                param.uniform_(-self.init_range, self.init_range)
            if self.q_init is not None:
                self._start_level(self.q_init)
        self.q_net_target.load_state_dict(self.q_net.state_dict())

    def share_target_network(self) -> None:
        """Make ``q_net_target`` the online network itself (SARSA has no target network), so a
        saved model or checkpoint stores the weights once. DQN keeps its own target network."""
        self.q_net_target = self.q_net

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True, assign: bool = False) -> Any:
        """``nn.Module.load_state_dict``; with a shared target network (:meth:`share_target_network`)
        the file's ``q_net_target`` entries are ignored in favour of its ``q_net`` ones (files saved
        before the sharing hold a stale copy there, which must not overwrite the loaded weights)."""
        if self.q_net_target is self.q_net:
            state_dict = dict(state_dict)
            for key in [k for k in state_dict if k.startswith("q_net.")]:
                state_dict["q_net_target." + key[len("q_net.") :]] = state_dict[key]
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in ("net_arch", "activation_fn", "features_extractor_class", "features_extractor_kwargs"):
            data.pop(key, None)
        data.update(
            net=self.net,
            n_hidden=self.n_hidden,
            k=self.k,
            k_ratio=self.k_ratio,
            n_bins=self.n_bins,
            q=self.q,
            shunt=self.shunt,
            zero_losers=self.zero_losers,
            low=self.low,
            high=self.high,
            init_range=self.init_range,
            bias=self.bias,
            code=self.code,
            n_tilings=self.n_tilings,
            n_tiles=self.n_tiles,
            tile_size=self.tile_size,
            q_init=self.q_init,
            strict_arithmetic=self.strict_arithmetic,
        )
        return data

    def _start_level(self, value: float) -> None:
        """Every Q value ``value``: the head's weights 0 and its bias ``value``, or (no bias: the Linear
        network on a binary code) every weight ``value / n_active``, as exactly ``n_active`` units are
        active (one per one-hot component or per tiling; hashed tiles that collide make it approximate)."""
        head, encoder = self.head, self.extractor.encoder
        if head.bias is not None:
            head.weight.zero_()
            head.bias.fill_(value)
        elif encoder.active_units is not None:
            head.weight.fill_(value / encoder.active_units)
        else:
            raise ConfigError(
                "q_init with bias=False needs a binary code (one-hot for a Discrete, MultiDiscrete or MultiBinary "
                f"observation space, or code='tile'), got the {encoder.code} code"
            )

    # --- the closed-form SARSA step (used by sb3_kwta.SARSA with plain SGD) -------------

    @property
    def extractor(self) -> PopulationCodeExtractor:
        return self.q_net.features_extractor  # type: ignore[return-value]

    @property
    def head(self) -> nn.Linear:
        return self.q_net.q_net[0]  # type: ignore[return-value]

    def has_closed_form_update(self) -> bool:
        """True when ``w += lr * delta * grad q`` is exactly what the optimizer would do."""
        opt = self.optimizer
        if type(opt) is not th.optim.SGD or len(opt.param_groups) != 1:
            return False
        group = opt.param_groups[0]
        return group["momentum"] == 0 and group["weight_decay"] == 0 and not group.get("maximize", False)

    def closed_form_net(self) -> ClosedFormNet:
        """The network as numpy arrays that share memory with its parameters (SARSA's fast path)."""
        return ClosedFormNet(self)

    def q_values_with_cache(self, obs: th.Tensor) -> tuple[th.Tensor, HiddenCache]:
        """Q values of a batch of observations and the activity the update needs."""
        q, cache = self.closed_form_net().q_values_with_cache(obs.detach().cpu().numpy())
        return th.from_numpy(q), HiddenCache(*(None if a is None else th.from_numpy(a) for a in cache))

    def td_update(self, cache: HiddenCache, actions: th.Tensor, step: th.Tensor) -> None:
        """``w += sum_i step_i * grad_w q(s_i, a_i; w)`` in closed form (``step = alpha * delta``);
        see :meth:`ClosedFormNet.td_update`."""
        numpy_cache = HiddenCache(*(None if a is None else a.detach().cpu().numpy() for a in cache))
        self.closed_form_net().td_update(numpy_cache, actions.cpu().numpy(), step.detach().cpu().numpy())


#: Network codes of the compiled kernels.
LINEAR_NET, REGULAR_NET, KWTA_NET = 0, 1, 2
_NET_CODES = {"linear": LINEAR_NET, "regular": REGULAR_NET, "kwta": KWTA_NET}


@njit(cache=True, fastmath={"reassoc", "nsz", "contract"})
def _affine_row_fast(w: np.ndarray, b: np.ndarray, i: int, x: np.ndarray) -> np.float32:
    """``(w x + b)[i]`` in float32 (``b`` of length 0: no bias); fastmath lets the compiler reorder
    the sum into vector lanes of the CPU's width, so its rounding depends on the CPU."""
    acc = np.float32(0.0)
    for j in range(x.shape[0]):
        acc += w[i, j] * x[j]
    return acc + b[i] if b.shape[0] > 0 else acc


@njit(cache=True)
def _affine_row_strict(w: np.ndarray, b: np.ndarray, i: int, x: np.ndarray) -> np.float32:
    """The same sum left to right, as IEEE float32 on any CPU (no fastmath)."""
    acc = np.float32(0.0)
    for j in range(x.shape[0]):
        acc += w[i, j] * x[j]
    return acc + b[i] if b.shape[0] > 0 else acc


@njit(cache=True)
def _affine_row(w: np.ndarray, b: np.ndarray, i: int, x: np.ndarray, strict: bool) -> np.float32:
    """``(w x + b)[i]``: every forward pass computes its net inputs with this one function
    (``strict``: :func:`_affine_row_strict`, else :func:`_affine_row_fast`)."""
    return _affine_row_strict(w, b, i, x) if strict else _affine_row_fast(w, b, i, x)


@njit(cache=True)
def _affine_into(w: np.ndarray, b: np.ndarray, x: np.ndarray, out: np.ndarray, strict: bool) -> None:
    """``out = w x + b``."""
    for i in range(w.shape[0]):
        out[i] = _affine_row(w, b, i, x, strict)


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
def q_values_into(net, encoder, obs, x, h, q) -> None:
    """Forward pass of every row of ``obs``: code ``x``, hidden activity ``h``, Q values ``q``.

    ``net = (kind, w1, b1, w2, b2, k, q_kwta, shunt, zero_losers, strict)`` as :class:`ClosedFormNet`
    builds it and ``encoder`` the code's :attr:`~sb3_kwta.encoding.GaussianEncoder.arrays`.
    """
    kind, w1, b1, w2, b2 = net[0], net[1], net[2], net[3], net[4]
    for r in range(obs.shape[0]):
        encode_into(obs[r], encoder, x[r])
        if kind == LINEAR_NET:
            _affine_into(w2, b2, x[r], q[r], net[9])
        else:
            _affine_into(w1, b1, x[r], h[r], net[9])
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
def _update_hidden_row(w1, b1, j, hidden_err, x) -> None:
    """Row ``j`` of ``W1 += sum_r hidden_err[r] x[r]^T`` (and ``b1``)."""
    for r in range(hidden_err.shape[0]):
        e = hidden_err[r, j]
        if e != 0.0:
            for m in range(w1.shape[1]):
                w1[j, m] += e * x[r, m]
            if b1.shape[0] > 0:
                b1[j] += e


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
    (0 for zeroed losers). All hidden errors use W2 before its change.
    """
    kind, w1, b1, w2, b2 = net[0], net[1], net[2], net[3], net[4]
    if kind == LINEAR_NET:
        _update_head(w2, b2, x, actions, steps)
        return
    hidden_err = _hidden_errors(w2, h, actions, steps)
    for j in range(w1.shape[0]):
        _update_hidden_row(w1, b1, j, hidden_err, x)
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
    hidden_err = _hidden_errors(w2, h, actions, steps)
    for j in range(w1.shape[0]):
        _update_hidden_row(w1, b1, j, hidden_err, x)
        for r in range(x_next.shape[0]):
            h_next[r, j] = _affine_row(w1, b1, j, x_next[r], net[9])
    _update_head(w2, b2, h, actions, steps)
    for r in range(x_next.shape[0]):
        _hidden_and_head(net, h_next[r], q_next[r])


@njit(cache=True)
def gradient_norms_into(net, x, h, actions, out) -> None:
    """``out[r] = ||grad_w q(s_r, a_r)||^2`` over every weight, in float64 (compiled), for
    ``SARSA(normalize_step=True)``: for the Linear network ``||x||^2 (+ 1 for the bias)``; with a
    hidden layer ``||h||^2 (+ 1) + sum_j (w2[a, j] h_j (1 - h_j))^2 (||x||^2 (+ 1))``. 1 where it is 0."""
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
            total += back * x_norm
        out[r] = total if total > 0.0 else 1.0


@njit(cache=True)
def trace_update_into(net, traces, x, h, actions, steps, decay, replacing) -> None:
    """SARSA(lambda)'s update, in place (compiled): for each updated row ``r`` (its own traces)

        e_r <- decay * e_r + grad_w q(s_r, a_r)        (replacing: max(decay * e_r, grad), elementwise)
        w   <- w + steps_r * e_r                        (steps_r = alpha * delta_r)

    ``traces = (e1, eb1, e2, eb2)``: per-row traces of W1, b1, W2 (or the Linear network's head) and
    b2 (:meth:`ClosedFormNet.new_traces`); ``decay = gamma * lambda``. The gradient is
    :func:`td_update_into`'s (the hidden errors from W2 before any change, the kWTA bias held
    constant); ``replacing`` is only for the Linear network on a binary code, where it is the
    textbook's ``e = 1`` for the active features.
    """
    kind, w1, b1, w2, b2 = net[0], net[1], net[2], net[3], net[4]
    e1, eb1, e2, eb2 = traces
    n = steps.shape[0]
    features = x if kind == LINEAR_NET else h
    if kind != LINEAR_NET:
        grad_hidden = _hidden_errors(w2, h, actions, np.ones(n, dtype=np.float32))  # w2[a] h (1 - h)
        for r in range(n):
            step = steps[r]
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
        q = np.empty((n, self.n_actions), dtype=np.float32)
        q_values_into(self.arrays, self.encoder, obs, x, x if h is None else h, q)
        return q, HiddenCache(x, h)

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

    def td_update(self, cache: HiddenCache, actions: np.ndarray, step: np.ndarray) -> None:
        """``w += sum_i step_i * grad_w q(s_i, a_i; w)`` in closed form (``step = alpha * delta``).

        ``cache`` may hold more rows than ``step`` (SARSA passes s and s' in one batch);
        its first ``len(step)`` rows are the states that are updated.
        """
        h = cache.x if cache.h is None else cache.h
        td_update_into(self.arrays, cache.x, h, np.asarray(actions, dtype=np.int64), np.asarray(step, dtype=np.float32))


#: The arguments a policy's constructor gets from the algorithm, not from ``policy_kwargs``.
_POLICY_ARGS_FROM_THE_ALGORITHM = frozenset({"observation_space", "action_space", "lr_schedule"})


def check_policy_kwargs(
    algorithm: type, policy: Any, policy_kwargs: Mapping[str, Any], where: str, policy_where: str = "policy"
) -> None:
    """Refuse, in one line, a policy the algorithm does not have or a ``policy_kwargs`` key the policy's
    constructor does not take (``dict(n_hiden=10)``), before anything is built.

    :param algorithm: the algorithm class (``SARSA``, ``DQN``): its ``policy_aliases`` name its policies
    :param policy: the policy as a zoo entry gives it: an alias (``"KWTAPolicy"``, ``"MlpPolicy"``), a
        class, or a dotted class name (the user's own class: not checked); ``None``: not checked
    :param policy_kwargs: the keyword arguments for the policy
    :param where: what the message calls ``policy_kwargs`` (the option, or the file and entry)
    :param policy_where: what the message calls ``policy``
    :raises ConfigError: an unknown policy name, or keys the policy does not take (the message names
        them and the allowed ones)
    """
    import inspect

    name = policy if isinstance(policy, str) else getattr(policy, "__name__", repr(policy))
    if isinstance(policy, str) and "." not in policy:
        aliases: dict[str, type] = getattr(algorithm, "policy_aliases", {})
        if policy not in aliases:
            raise ConfigError(
                f"{policy_where}: {policy!r} is not a policy of {algorithm.__name__}; "
                f"allowed: {', '.join(sorted(aliases))}"
            )
        policy = aliases[policy]
    if not isinstance(policy, type):
        return
    parameters = inspect.signature(policy).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return  # the constructor takes any key
    allowed = sorted(set(parameters) - _POLICY_ARGS_FROM_THE_ALGORITHM)
    unknown = sorted(set(policy_kwargs) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)} for {name}; allowed: {', '.join(allowed)}")
