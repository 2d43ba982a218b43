"""The paper's three Q networks and :class:`KWTAPolicy` (paper, Fig. "networks").

    Linear:  s --GaussianEncoder--> x ---------------------------------> q = W x + b
    Regular: s --GaussianEncoder--> x --> h = sigmoid(W1 x + b1) ------> q = W2 h + b2
    kWTA:    s --GaussianEncoder--> x --> h = KWTA(W1 x + b1) ---------> q = W2 h + b2

The encoder and the hidden layer form an SB3 features extractor; the linear Q head
is SB3's own ``QNetwork`` with ``net_arch=[]``. So :class:`KWTAPolicy` is a
:class:`~stable_baselines3.dqn.policies.DQNPolicy` and SB3's ``DQN`` can use it too.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.dqn.policies import DQNPolicy
from torch import nn

from sb3_kwta.encoding import GaussianEncoder
from sb3_kwta.kwta import KWTA, check_kwta_args, kwta_numpy, sigmoid_numpy

NETS = ("linear", "regular", "kwta")


class HiddenCache(NamedTuple):
    """What one forward pass leaves for the closed-form gradient: input code and hidden activity."""

    x: th.Tensor
    h: th.Tensor | None


class PopulationCodeExtractor(BaseFeaturesExtractor):
    """Gaussian population code, optionally followed by one fully connected hidden layer.

    :param observation_space: a 1-D ``Box``
    :param n_bins: bins per state variable (``n_bins + 1`` input units each)
    :param low: explicit lower range per variable (default: the space's bounds)
    :param high: explicit upper range per variable (default: the space's bounds)
    :param n_hidden: hidden units; ``None`` for no hidden layer (Linear network)
    :param activation: the hidden layer's activation, ``None`` with no hidden layer
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        n_bins: int | Sequence[int] = 20,
        low: Sequence[float] | None = None,
        high: Sequence[float] | None = None,
        n_hidden: int | None = None,
        activation: nn.Module | None = None,
    ) -> None:
        encoder = GaussianEncoder.from_space(observation_space, n_bins, low, high)
        super().__init__(observation_space, encoder.n_inputs if n_hidden is None else n_hidden)
        self.encoder = encoder
        self.hidden = None if n_hidden is None else nn.Linear(encoder.n_inputs, n_hidden)
        self.activation = activation

    def forward_cache(self, observations: th.Tensor) -> HiddenCache:
        x = self.encoder(observations)
        if self.hidden is None:
            return HiddenCache(x, None)
        return HiddenCache(x, self.activation(self.hidden(x)))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        x, h = self.forward_cache(observations)
        return x if h is None else h


class LinearExtractor(PopulationCodeExtractor):
    """Linear network: the Q head sees the population code itself."""

    def __init__(self, observation_space: spaces.Box, n_bins: int | Sequence[int] = 20, low=None, high=None) -> None:
        super().__init__(observation_space, n_bins, low, high)


class RegularExtractor(PopulationCodeExtractor):
    """Regular backpropagation network: one logistic-sigmoid hidden layer."""

    def __init__(
        self, observation_space: spaces.Box, n_hidden: int = 220, n_bins: int | Sequence[int] = 20, low=None, high=None
    ) -> None:
        super().__init__(observation_space, n_bins, low, high, n_hidden, nn.Sigmoid())


class KWTAExtractor(PopulationCodeExtractor):
    """kWTA network: the same hidden layer with the k-Winners-Take-All activation."""

    def __init__(
        self,
        observation_space: spaces.Box,
        n_hidden: int = 220,
        k: int = 22,
        q: float = 0.25,
        shunt: float = 1.0,
        zero_losers: bool = False,
        n_bins: int | Sequence[int] = 20,
        low=None,
        high=None,
    ) -> None:
        check_kwta_args(n_hidden, k, q)
        super().__init__(observation_space, n_bins, low, high, n_hidden, KWTA(k, q, shunt, zero_losers))


class KWTAPolicy(DQNPolicy):
    """Q-value policy with the paper's Linear, Regular or kWTA network.

    :param observation_space: a 1-D ``Box`` (bounded, or give ``low``/``high``)
    :param action_space: a ``Discrete`` space
    :param lr_schedule: learning-rate schedule (the algorithm passes it)
    :param net: ``"linear"``, ``"regular"`` or ``"kwta"``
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
        net: str = "kwta",
        n_hidden: int = 220,
        k: int | None = None,
        k_ratio: float = 0.1,
        n_bins: int | Sequence[int] = 20,
        q: float = 0.25,
        shunt: float = 1.0,
        zero_losers: bool = False,
        low: Sequence[float] | None = None,
        high: Sequence[float] | None = None,
        init_range: float = 0.05,
        optimizer_class: type[th.optim.Optimizer] = th.optim.SGD,
        optimizer_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
    ) -> None:
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"KWTAPolicy needs a gymnasium.spaces.Discrete action space, got {action_space!r}")
        if net not in NETS:
            raise ValueError(f"net must be one of {NETS}, got {net!r}")
        if not (isinstance(n_hidden, int) and n_hidden >= 1):
            raise ValueError(f"n_hidden must be an integer >= 1, got {n_hidden!r}")
        if k is None:
            if not 0.0 < k_ratio < 1.0:
                raise ValueError(f"k_ratio must lie in the open interval (0, 1), got {k_ratio!r}")
            k = max(1, round(k_ratio * n_hidden))
        if not init_range > 0:
            raise ValueError(f"init_range must be > 0, got {init_range!r}")
        self.net, self.n_hidden, self.k, self.k_ratio = net, n_hidden, k, k_ratio
        self.n_bins, self.q, self.shunt, self.zero_losers = n_bins, q, shunt, zero_losers
        self.low = None if low is None else [float(v) for v in low]
        self.high = None if high is None else [float(v) for v in high]
        self.init_range = init_range

        extractor_kwargs: dict[str, Any] = dict(n_bins=n_bins, low=self.low, high=self.high)
        if net == "linear":
            extractor_class: type[PopulationCodeExtractor] = LinearExtractor
        elif net == "regular":
            extractor_class, extractor_kwargs["n_hidden"] = RegularExtractor, n_hidden
        else:
            extractor_class = KWTAExtractor
            extractor_kwargs.update(n_hidden=n_hidden, k=k, q=q, shunt=shunt, zero_losers=zero_losers)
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

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        with th.no_grad():
            for param in self.q_net.parameters():
                param.uniform_(-self.init_range, self.init_range)
        self.q_net_target.load_state_dict(self.q_net.state_dict())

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
        )
        return data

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


# Above this many weights the hidden layer's matrix products go through torch (MKL, one pass,
# in place), below it numpy's call overhead is lower (benchmarks/throughput.py).
_TORCH_MATMUL_MIN_WEIGHTS = 50_000


class ClosedFormNet:
    """The policy's Q network and its closed-form SARSA update, in float32 numpy.

    The arrays are views of the policy's (CPU) parameters: ``Tensor.numpy()`` shares
    memory, so the in-place updates below change the torch parameters themselves. The
    arithmetic is the torch modules' (:class:`GaussianEncoder`, ``nn.Linear``,
    :func:`~sb3_kwta.kwta.kwta`) with a few microseconds of call overhead instead of tens.
    Build one per ``learn()`` call; it stays valid while the parameter tensors are
    updated in place (optimizer steps, ``load_state_dict``).
    """

    def __init__(self, policy: KWTAPolicy) -> None:
        extractor, head = policy.extractor, policy.head
        if head.weight.device.type != "cpu":
            raise ValueError("the closed-form fast path runs on the CPU")
        self.encode = extractor.encoder.encode_numpy
        self.w2, self.b2 = head.weight.detach().numpy(), head.bias.detach().numpy()
        self.w1 = self.b1 = None
        self.kwta: KWTA | None = None
        if extractor.hidden is not None:
            self.w1_t = extractor.hidden.weight.detach()
            self.w1, self.b1 = self.w1_t.numpy(), extractor.hidden.bias.detach().numpy()
            self.kwta = extractor.activation if isinstance(extractor.activation, KWTA) else None
            self.torch_matmul = self.w1.size >= _TORCH_MATMUL_MIN_WEIGHTS
        self.n_actions = self.w2.shape[0]
        self._row_index = np.arange(1)

    def hidden(self, x: np.ndarray) -> np.ndarray:
        """Hidden activity: ``sigmoid(W1 x + b1)`` or ``KWTA(W1 x + b1)``."""
        if self.torch_matmul:
            eta = th.addmm(th.from_numpy(self.b1), th.from_numpy(x), self.w1_t.T).numpy()
        else:
            eta = x @ self.w1.T
            eta += self.b1
        if self.kwta is None:
            return sigmoid_numpy(eta)
        return kwta_numpy(eta, self.kwta.k, self.kwta.q, self.kwta.shunt, self.kwta.zero_losers)

    def q_values_with_cache(self, obs: np.ndarray) -> tuple[np.ndarray, HiddenCache]:
        """Q values of a batch of observations and the activity the update needs."""
        x = self.encode(obs)
        h = None if self.w1 is None else self.hidden(x)
        q = (x if h is None else h) @ self.w2.T
        q += self.b2
        return q, HiddenCache(x, h)

    def td_update(self, cache: HiddenCache, actions: np.ndarray, step: np.ndarray) -> None:
        """``w += sum_i step_i * grad_w q(s_i, a_i; w)`` in closed form (``step = alpha * delta``).

        ``cache`` may hold more rows than ``step`` (SARSA passes s and s' in one batch);
        its first ``len(step)`` rows are the states that are updated.

        Only the taken action's output gets an error; backpropagation through the
        hidden layer treats the kWTA bias as a constant (paper, section 3), so the
        derivative of ``h = sigmoid(.)`` is ``h (1 - h)`` (and 0 for zeroed losers).
        """
        n = len(step)
        x, h = cache.x[:n], None if cache.h is None else cache.h[:n]
        out_err = np.zeros((n, self.n_actions), dtype=np.float32)
        out_err[self._rows(n), actions] = step
        if h is not None:
            hidden_err = out_err @ self.w2  # with W2 before its change
            hidden_err *= h * (1.0 - h)
            self.w1_t.addmm_(th.from_numpy(hidden_err.T), th.from_numpy(x))  # W1 += hidden_err^T x
            self.b1 += hidden_err.sum(axis=0) if n > 1 else hidden_err[0]
        self.w2 += out_err.T @ (x if h is None else h)
        self.b2 += out_err.sum(axis=0) if n > 1 else out_err[0]

    def _rows(self, n: int) -> np.ndarray:
        if len(self._row_index) != n:
            self._row_index = np.arange(n)
        return self._row_index
