"""The paper's three Q networks and :class:`KWTAPolicy` (paper, Fig. "networks").

    Linear:  s --GaussianEncoder--> x ---------------------------------> q = W x + b
    Regular: s --GaussianEncoder--> x --> h = sigmoid(W1 x + b1) ------> q = W2 h + b2
    kWTA:    s --GaussianEncoder--> x --> h = KWTA(W1 x + b1) ---------> q = W2 h + b2

The encoder and the hidden layer form an SB3 features extractor; the linear Q head
is SB3's own ``QNetwork`` with ``net_arch=[]``. So :class:`KWTAPolicy` is a
:class:`~stable_baselines3.dqn.policies.DQNPolicy` and SB3's ``DQN`` can use it too.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from sb3_kwta.encoding import CODES, input_code, uses_one_hot
from sb3_kwta.errors import ConfigError
from sb3_kwta.kwta import KWTA, check_kwta_args
from sb3_kwta.q_kernels import ClosedFormNet, HiddenCache

NETS = ("linear", "regular", "kwta")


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
        x, h, _ = self.forward_cache(observations)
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
    hidden_lr_scale: float = 1.0,
    optimizer_class: type | None = None,
    optimizer_kwargs: dict[str, Any] | None = None,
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
        if not bias and net != "linear" and q_init != 0:
            raise ConfigError(
                f"q_init={q_init!r} with bias=False needs net='linear' on a one-hot or tile code (got net={net!r}): "
                "the Regular and kWTA networks start level through a zeroed head and its bias (bias=True), "
                "or at q_init=0 through a zeroed head alone"
            )
    if isinstance(hidden_lr_scale, (bool, np.bool_)) or not (
        isinstance(hidden_lr_scale, (int, float, np.floating, np.integer)) and 0 <= hidden_lr_scale < np.inf
    ):
        raise ConfigError(f"hidden_lr_scale must be a finite number >= 0, got {hidden_lr_scale!r}")
    if hidden_lr_scale != 1:
        if net == "linear":
            raise ConfigError(
                f"hidden_lr_scale={hidden_lr_scale!r} needs a hidden layer: net 'regular' or 'kwta' (got net={net!r}; "
                "the Linear network is the default on a one-hot code)"
            )
        if optimizer_class is not None and optimizer_class is not th.optim.SGD:
            raise ConfigError(
                f"hidden_lr_scale={hidden_lr_scale!r} needs optimizer_class=torch.optim.SGD (a scaled gradient is a "
                f"scaled step only for plain SGD), got {optimizer_class!r}"
            )
        if (optimizer_kwargs or {}).get("weight_decay", 0):
            raise ConfigError(
                f"hidden_lr_scale={hidden_lr_scale!r} needs optimizer_kwargs without weight_decay (SGD's decay would "
                f"move the hidden layer whatever its scale), got weight_decay={optimizer_kwargs['weight_decay']!r}"  # type: ignore[index]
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
        start at 0 and its bias at ``q_init``; without a bias (``bias=False``), every network starts
        level at ``q_init=0`` (a zeroed head), and at any other value only the Linear network on a
        one-hot or tile code, with every head weight at ``q_init / n_active`` (the components, or
        the tilings). ``None`` (default): the paper's uniform initialisation
    :param hidden_lr_scale: the hidden layer's step as a fraction of the head's (default 1, the
        paper's single alpha); 0 freezes the hidden layer at its random initialisation, so the kWTA
        code stays the fixed sparse code of a random projection while the head learns (measured in
        ``benchmarks/kwta_locality.py``). Applied by SARSA's closed-form update (both engines, traces
        and ``normalize_step`` included) and, for a torch optimizer, by scaling the hidden layer's
        gradient, which scales plain SGD's step (so it needs ``optimizer_class=torch.optim.SGD`` without
        ``weight_decay``; the hooks are made again on a copied or unpickled policy)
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
        hidden_lr_scale: float = 1.0,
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
            hidden_lr_scale,
            optimizer_class,
            optimizer_kwargs,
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
        self._hidden_lr_scale = float(hidden_lr_scale)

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
        self._scale_hidden_gradient(q_net)
        return q_net

    @property
    def hidden_lr_scale(self) -> float:
        """The hidden layer's step as a fraction of alpha (read-only: the gradient hooks are made with it)."""
        return self._hidden_lr_scale

    def _scale_hidden_gradient(self, q_net: nn.Module) -> None:
        """A torch optimizer's step with the scale: hooks that scale the hidden layer's gradient
        (plain SGD, so a scaled step). Tensor hooks are not copied by ``copy.deepcopy`` or pickle,
        hence :meth:`__setstate__` makes them again; the closed-form update reads the scale itself."""
        hidden = getattr(q_net.features_extractor, "hidden", None)
        if self._hidden_lr_scale != 1 and isinstance(hidden, nn.Linear):
            for param in hidden.parameters():
                param.register_hook(functools.partial(th.mul, other=self._hidden_lr_scale))

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        if "q_net" in self._modules:  # a copied or unpickled policy: its parameters are new tensors
            self._scale_hidden_gradient(self.q_net)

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
            hidden_lr_scale=self.hidden_lr_scale,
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
        elif value == 0:  # a zeroed head is level at 0 whatever it sees
            head.weight.zero_()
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
