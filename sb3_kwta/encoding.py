"""Gaussian population code of the state (paper, section "Feedforward kWTA neural network").

Each state variable in ``[low, high]`` is presented by ``n_bins + 1`` input units with
centres evenly spaced over the range; unit ``j`` responds
``exp(-(x - c_j)^2 / (2 sigma^2))`` (peak 1) with ``sigma`` one bin width
``(high - low) / n_bins``. The codes of all variables are concatenated.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from numba import njit
from torch import nn

from sb3_kwta.errors import ConfigError

#: Code values below this are set to 0 (beyond ~9.6 bin widths from a centre). Neither they
#: nor their products with TD errors can change a float32 weight or net input of the
#: network's scale, but those products would be float32 subnormals, on which x86
#: arithmetic is ~100x slower (measured: 15x for a whole SARSA step in puddle world).
CODE_CUTOFF = np.float32(1e-20)


@njit(cache=True)
def encode_into(
    obs: np.ndarray, var_index: np.ndarray, centres: np.ndarray, inv_two_sigma2: np.ndarray, out: np.ndarray
) -> None:
    """The population code of one observation into the float32 row ``out`` (compiled).

    ``out[j] = exp(-(obs[var_index[j]] - centres[j])^2 * inv_two_sigma2[j])``, zeroed below
    :data:`CODE_CUTOFF`: :meth:`GaussianEncoder.forward`'s arithmetic, for the closed-form
    update and the compiled SARSA engine.
    """
    for j in range(out.shape[0]):
        d = np.float32(obs[var_index[j]]) - centres[j]
        code = np.exp((d * d) * -inv_two_sigma2[j])
        out[j] = code if code >= CODE_CUTOFF else np.float32(0.0)


class GaussianEncoder(nn.Module):
    """Population code of a ``Box`` observation; has no trainable parameters.

    :param low: lower end of each variable's range, shape ``(n_vars,)``
    :param high: upper end of each variable's range, shape ``(n_vars,)``
    :param n_bins: bins per variable, an int or one per variable
        (paper: 20 for puddle world and acrobot, 60 for mountain car)
    """

    def __init__(self, low: Sequence[float], high: Sequence[float], n_bins: int | Sequence[int] = 20) -> None:
        super().__init__()
        low_arr = np.asarray(low, dtype=np.float64).reshape(-1)
        high_arr = np.asarray(high, dtype=np.float64).reshape(-1)
        if low_arr.shape != high_arr.shape:
            raise ConfigError(f"low and high must have the same shape, got {low_arr.shape} and {high_arr.shape}")
        if not (np.all(np.isfinite(low_arr)) and np.all(np.isfinite(high_arr))):
            raise ConfigError(f"low and high must be finite, got low={low_arr}, high={high_arr}")
        if np.any(high_arr <= low_arr):
            raise ConfigError(f"every high must exceed its low, got low={low_arr}, high={high_arr}")
        bins = np.broadcast_to(np.asarray(n_bins), low_arr.shape)
        if np.any(bins < 1) or not np.all(np.equal(np.mod(bins, 1), 0)):
            raise ConfigError(f"n_bins must be a positive integer (or one per variable), got {n_bins!r}")
        self.low, self.high = low_arr, high_arr
        self.n_bins = [int(b) for b in bins]
        centres = [np.linspace(lo, hi, b + 1) for lo, hi, b in zip(low_arr, high_arr, self.n_bins)]
        sigmas = [np.full(b + 1, (hi - lo) / b) for lo, hi, b in zip(low_arr, high_arr, self.n_bins)]
        # unit -> which state variable it codes, so one gather + one exp encodes a batch
        var_index = np.concatenate([np.full(b + 1, i) for i, b in enumerate(self.n_bins)])
        self.register_buffer("centres", th.as_tensor(np.concatenate(centres), dtype=th.float32))
        self.register_buffer("inv_two_sigma2", th.as_tensor(0.5 / np.concatenate(sigmas) ** 2, dtype=th.float32))
        self.register_buffer("var_index", th.as_tensor(var_index, dtype=th.long))
        self.n_inputs = int(var_index.size)
        # numpy views of the buffers (shared memory) for encode_numpy's hot path
        self._numpy = (self.var_index.numpy(), self.centres.numpy(), self.inv_two_sigma2.numpy())

    @classmethod
    def from_space(
        cls,
        observation_space: spaces.Space,
        n_bins: int | Sequence[int] = 20,
        low: Sequence[float] | None = None,
        high: Sequence[float] | None = None,
    ) -> GaussianEncoder:
        """Take the ranges from a ``Box``'s bounds unless ``low``/``high`` are given."""
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ConfigError(
                "the Gaussian population code needs a 1-D gymnasium.spaces.Box observation space, "
                f"got {observation_space!r}"
            )
        low = observation_space.low if low is None else low
        high = observation_space.high if high is None else high
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ConfigError(
                f"the observation space {observation_space} has infinite bounds: give explicit "
                "`low` and `high` ranges for the Gaussian population code (features_extractor "
                "kwargs / policy_kwargs `low=[...]`, `high=[...]`)"
            )
        if np.shape(low) != observation_space.shape or np.shape(high) != observation_space.shape:
            raise ConfigError(
                f"low and high must have shape {observation_space.shape}, got {np.shape(low)}, {np.shape(high)}"
            )
        return cls(low, high, n_bins)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        x = obs.float()[..., self.var_index]
        code = th.exp(-((x - self.centres) ** 2) * self.inv_two_sigma2)
        return code.masked_fill_(code < CODE_CUTOFF, 0.0)

    def encode_numpy(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`forward` for a numpy batch ``(batch, n_vars)``, in float32 (SARSA's fast path)."""
        x = np.empty((len(obs), self.n_inputs), dtype=np.float32)
        for row, out in zip(obs, x):
            encode_into(row, *self._numpy, out)
        return x

    def extra_repr(self) -> str:
        return f"n_bins={self.n_bins}, n_inputs={self.n_inputs}"
