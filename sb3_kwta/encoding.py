"""Input codes of the state (paper, section "Feedforward kWTA neural network").

**Gaussian population code** (the paper's, for a ``Box``): each state variable in
``[low, high]`` is presented by ``n_bins + 1`` input units with centres evenly spaced over the
range; unit ``j`` responds ``exp(-(x - c_j)^2 / (2 sigma^2))`` (peak 1) with ``sigma`` one bin
width ``(high - low) / n_bins``. The codes of all variables are concatenated. A value beyond
its range is coded as the range's nearest end (clipped).

**One-hot code** (beyond the paper, for ``Discrete``, ``MultiDiscrete`` and ``MultiBinary``):
one unit per value of each component. It is the same Gaussian arithmetic with a unit centred on
every integer value and ``1 / (2 sigma^2) = 64``: exactly 1 at its own value and exactly 0 at
every other integer (``exp(-64)`` is below :data:`CODE_CUTOFF`), so both SARSA engines use one
kernel for both codes, and the Linear network on a one-hot code is tabular SARSA.

**Tile code** (beyond the paper, for a ``Box``; Sutton & Barto, 2nd ed., sec. 9.5.4): the
textbook's fixed sparse code, the baseline a learned sparse code has to beat. ``n_tilings``
grids of ``n_tiles`` tiles per variable over its range, each displaced by Sutton's asymmetric
offsets (tiling ``t`` by ``t * (1, 3, 5, ...) / n_tilings`` of a tile); exactly one tile per tiling is
active (value 1). When the tiles outnumber ``tile_size``, they are hashed into ``tile_size``
features (two tiles may then share one).

**Ranges for infinite bounds**: :func:`observed_range` (SARSA calls it when a ``Box`` has an
infinite bound and no ``low``/``high`` is given).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from numba import njit
from torch import nn

from sb3_kwta.errors import ConfigError, SpaceError

#: Code values below this are set to 0 (beyond ~9.6 bin widths from a centre). Neither they
#: nor their products with TD errors can change a float32 weight or net input of the
#: network's scale, but those products would be float32 subnormals, on which x86
#: arithmetic is ~100x slower (measured: 15x for a whole SARSA step in puddle world).
CODE_CUTOFF = np.float32(1e-20)

#: ``1 / (2 sigma^2)`` of the one-hot code's units: neighbours one value apart get ``exp(-64)``,
#: about 1.6e-28, which the cutoff sets to 0.
ONE_HOT_SHARPNESS = 64.0

CODES = ("auto", "gaussian", "one_hot", "tile")
#: Observation spaces of the one-hot code.
DISCRETE_SPACES = (spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)

#: :func:`observed_range`: random-action steps, and how far the range is widened on each side
#: (a fraction of the observed span).
RANGE_WARMUP_STEPS = 1000
RANGE_MARGIN = 0.1


#: Code kinds of the kernels' encoder tuple (:attr:`GaussianEncoder.arrays`, :attr:`TileCoder.arrays`).
GAUSSIAN_CODE, TILE_CODE = 0, 1
_NO_TILES = (np.zeros((0, 0), np.float32), np.zeros(4, np.int64))


@njit(cache=True)
def _gaussian_into(obs, var_index, centres, inv_two_sigma2, low, high, out) -> None:
    for j in range(out.shape[0]):
        v = var_index[j]
        value = min(max(np.float32(obs[v]), low[v]), high[v])
        d = value - centres[j]
        code = np.exp((d * d) * -inv_two_sigma2[j])
        out[j] = code if code >= CODE_CUTOFF else np.float32(0.0)


@njit(cache=True)
def _tiles_into(obs, low, high, offsets, shape, out) -> None:
    n_tilings, n_tiles, size, hashed = shape[0], shape[1], shape[2], shape[3]
    out[:] = 0.0
    n_vars = low.shape[0]
    per_tiling = size // n_tilings
    for t in range(n_tilings):
        flat = np.int64(0)
        mix = np.uint64(t + 1)
        for i in range(n_vars):
            value = min(max(np.float32(obs[i]), low[i]), high[i])
            scaled = (value - low[i]) / (high[i] - low[i]) * np.float32(n_tiles)
            coord = np.int64(np.floor(scaled + offsets[t, i]))  # 0 .. n_tiles
            flat = flat * (n_tiles + 1) + coord
            mix = (mix ^ np.uint64(coord + 1)) * np.uint64(1099511628211)  # FNV-1a style
        if hashed:
            out[np.int64(mix % np.uint64(size))] = 1.0
        else:
            out[t * per_tiling + flat] = 1.0


@njit(cache=True)
def encode_into(obs: np.ndarray, encoder: tuple, out: np.ndarray) -> None:
    """The input code of one observation into the float32 row ``out`` (compiled).

    ``encoder = (kind, var_index, centres, inv_two_sigma2, low, high, tile_offsets, tile_shape)``
    (:attr:`GaussianEncoder.arrays` or :attr:`TileCoder.arrays`). Gaussian and one-hot codes:
    ``out[j] = exp(-(clip(obs[v]) - centres[j])^2 * inv_two_sigma2[j])`` with ``v = var_index[j]`` and
    the value clipped to ``[low[v], high[v]]``, zeroed below :data:`CODE_CUTOFF`
    (:meth:`GaussianEncoder.forward`'s arithmetic). Tile code: 1 at each tiling's active tile
    (:class:`TileCoder`), 0 elsewhere.
    """
    kind, var_index, centres, inv_two_sigma2, low, high, offsets, shape = encoder
    if kind == TILE_CODE:
        _tiles_into(obs, low, high, offsets, shape, out)
    else:
        _gaussian_into(obs, var_index, centres, inv_two_sigma2, low, high, out)


class GaussianEncoder(nn.Module):
    """Population code of an observation; has no trainable parameters.

    :param low: lower end of each variable's range, shape ``(n_vars,)``
    :param high: upper end of each variable's range, shape ``(n_vars,)``
    :param n_bins: bins per variable, an int or one per variable
        (paper: 20 for puddle world and acrobot, 60 for mountain car)
    """

    # buffers (register_buffer), declared as tensors for the type checker
    centres: th.Tensor
    inv_two_sigma2: th.Tensor
    var_index: th.Tensor
    clip_low: th.Tensor
    clip_high: th.Tensor
    _unit_low: th.Tensor
    _unit_high: th.Tensor

    def __init__(
        self, low: Sequence[float] | np.ndarray, high: Sequence[float] | np.ndarray, n_bins: int | Sequence[int] = 20
    ) -> None:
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
        self.code = "gaussian"
        centres = [np.linspace(lo, hi, b + 1) for lo, hi, b in zip(low_arr, high_arr, self.n_bins)]
        sigmas = [np.full(b + 1, (hi - lo) / b) for lo, hi, b in zip(low_arr, high_arr, self.n_bins)]
        self._set_units(np.concatenate(centres), 0.5 / np.concatenate(sigmas) ** 2)

    @classmethod
    def one_hot(cls, sizes: Sequence[int]) -> GaussianEncoder:
        """The one-hot code of integer components with ``sizes[i]`` values each (``0 .. sizes[i] - 1``)."""
        sizes = [int(n) for n in sizes]
        if not sizes or min(sizes) < 1:
            raise ConfigError(f"the one-hot code needs components with at least one value each, got sizes {sizes}")
        encoder = cls.__new__(cls)
        nn.Module.__init__(encoder)
        encoder.low = np.zeros(len(sizes))
        encoder.high = np.array(sizes, dtype=np.float64) - 1.0
        encoder.n_bins = [n - 1 for n in sizes]
        encoder.code = "one_hot"
        centres = np.concatenate([np.arange(n, dtype=np.float64) for n in sizes])
        encoder._set_units(centres, np.full(centres.size, ONE_HOT_SHARPNESS))
        return encoder

    def _set_units(self, centres: np.ndarray, inv_two_sigma2: np.ndarray) -> None:
        """Register the units' buffers: ``n_bins[i] + 1`` units per variable ``i``, in order."""
        # unit -> which state variable it codes, so one gather + one exp encodes a batch
        var_index = np.concatenate([np.full(b + 1, i) for i, b in enumerate(self.n_bins)])
        self.register_buffer("centres", th.as_tensor(centres, dtype=th.float32))
        self.register_buffer("inv_two_sigma2", th.as_tensor(inv_two_sigma2, dtype=th.float32))
        self.register_buffer("var_index", th.as_tensor(var_index, dtype=th.long))
        # the clipping range, per variable and per unit (float32, as the values are compared)
        # (not persistent: derived from the range, and files saved before clipping existed load as they are)
        self.register_buffer("clip_low", th.as_tensor(self.low, dtype=th.float32), persistent=False)
        self.register_buffer("clip_high", th.as_tensor(self.high, dtype=th.float32), persistent=False)
        self.register_buffer("_unit_low", self.clip_low[self.var_index], persistent=False)
        self.register_buffer("_unit_high", self.clip_high[self.var_index], persistent=False)
        self.n_inputs = int(var_index.size)
        #: numpy views of the buffers (shared memory): the compiled kernels' encoder (:func:`encode_into`)
        self.arrays = (
            GAUSSIAN_CODE,
            self.var_index.numpy(),
            self.centres.numpy(),
            self.inv_two_sigma2.numpy(),
            self.clip_low.numpy(),
            self.clip_high.numpy(),
            *_NO_TILES,
        )

    @classmethod
    def from_space(
        cls,
        observation_space: spaces.Space,
        n_bins: int | Sequence[int] = 20,
        low: Sequence[float] | np.ndarray | None = None,
        high: Sequence[float] | np.ndarray | None = None,
        code: str = "auto",
    ) -> GaussianEncoder:
        """The code of an observation space: ``"gaussian"`` for a 1-D ``Box`` (ranges from its
        bounds unless ``low``/``high`` are given), ``"one_hot"`` for ``Discrete``,
        ``MultiDiscrete`` (1-D) and ``MultiBinary`` (1-D); ``"auto"`` picks by the space."""
        if code not in CODES or code == "tile":
            raise ConfigError(f"code must be one of {CODES[:3]} here (input_code makes the tile code), got {code!r}")
        if isinstance(observation_space, DISCRETE_SPACES) and code in ("auto", "one_hot"):
            return cls.one_hot(discrete_sizes(observation_space))
        if code == "one_hot":
            raise SpaceError(
                "code='one_hot' needs a Discrete, MultiDiscrete or MultiBinary observation space, "
                f"got {observation_space!r}"
            )
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise SpaceError(
                "the Gaussian population code needs a 1-D gymnasium.spaces.Box observation space (and the "
                f"one-hot code a Discrete, MultiDiscrete or MultiBinary one), got {observation_space!r}"
                + _WRAP_HINTS.get(type(observation_space), "")
            )
        low = observation_space.low if low is None else low
        high = observation_space.high if high is None else high
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ConfigError(
                f"the observation space {observation_space} has infinite bounds: give explicit "
                "`low` and `high` ranges for the Gaussian population code (features_extractor "
                "kwargs / policy_kwargs `low=[...]`, `high=[...]`; SARSA measures them itself, "
                "see sb3_kwta.encoding.observed_range)"
            )
        if np.shape(low) != observation_space.shape or np.shape(high) != observation_space.shape:
            raise ConfigError(
                f"low and high must have shape {observation_space.shape}, got {np.shape(low)}, {np.shape(high)}"
            )
        return cls(low, high, n_bins)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        if self.code == "one_hot":  # raw integer observations: a Discrete one comes as a scalar per row
            obs = obs.reshape(obs.shape[0], -1)
        x = obs.float()[..., self.var_index]
        x = th.minimum(th.maximum(x, self._unit_low), self._unit_high)
        code = th.exp(-((x - self.centres) ** 2) * self.inv_two_sigma2)
        return code.masked_fill_(code < CODE_CUTOFF, 0.0)

    def encode_numpy(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`forward` for a numpy batch ``(batch, n_vars)``, in float32 (SARSA's fast path)."""
        obs = np.asarray(obs).reshape(len(obs), -1)
        x = np.empty((len(obs), self.n_inputs), dtype=np.float32)
        for row, out in zip(obs, x):
            encode_into(row, self.arrays, out)
        return x

    @property
    def active_units(self) -> int | None:
        """Units active (exactly 1) for any observation: one per component of a one-hot code;
        ``None`` for the Gaussian code, whose activity is graded."""
        return len(self.n_bins) if self.code == "one_hot" else None

    def extra_repr(self) -> str:
        if self.code == "one_hot":  # n_bins + 1 units per variable: say how many values each has
            return f"code='one_hot', sizes={[b + 1 for b in self.n_bins]}, n_inputs={self.n_inputs}"
        return f"code={self.code!r}, n_bins={self.n_bins}, n_inputs={self.n_inputs}"


class TileCoder(nn.Module):
    """Tile code of a 1-D ``Box`` observation (see the module's docstring); no trainable parameters.

    :param low: lower end of each variable's range
    :param high: upper end of each variable's range
    :param n_tilings: number of tilings (each contributes one active feature)
    :param n_tiles: tiles per variable across its range, in each tiling (one more covers the offsets)
    :param tile_size: most features; more tiles than this are hashed into this many
    """

    code = "tile"

    def __init__(
        self,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        n_tilings: int = 8,
        n_tiles: int = 8,
        tile_size: int = 4096,
    ) -> None:
        super().__init__()
        low_arr = np.asarray(low, dtype=np.float64).reshape(-1)
        high_arr = np.asarray(high, dtype=np.float64).reshape(-1)
        if low_arr.shape != high_arr.shape or not (np.all(np.isfinite(low_arr)) and np.all(np.isfinite(high_arr))):
            raise ConfigError(f"low and high must be finite and of one shape, got low={low_arr}, high={high_arr}")
        if np.any(high_arr <= low_arr):
            raise ConfigError(f"every high must exceed its low, got low={low_arr}, high={high_arr}")
        for name, value in (("n_tilings", n_tilings), ("n_tiles", n_tiles), ("tile_size", tile_size)):
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        if tile_size < n_tilings:
            raise ConfigError(f"tile_size must be at least n_tilings ({n_tilings}), got {tile_size}")
        self.low, self.high = low_arr, high_arr
        self.n_tilings, self.n_tiles = int(n_tilings), int(n_tiles)
        n_vars = low_arr.size
        exact = self.n_tilings * (self.n_tiles + 1) ** n_vars
        self.hashed = exact > tile_size
        self.n_inputs = int(tile_size if self.hashed else exact)
        t, i = np.arange(self.n_tilings)[:, None], np.arange(n_vars)[None, :]
        offsets = ((t * (2 * i + 1)) % self.n_tilings) / self.n_tilings
        shape = np.array([self.n_tilings, self.n_tiles, self.n_inputs, int(self.hashed)], np.int64)
        f32 = np.float32
        #: the compiled kernels' encoder (:func:`encode_into`)
        self.arrays = (
            TILE_CODE,
            np.zeros(0, np.int64),
            np.zeros(0, f32),
            np.zeros(0, f32),
            low_arr.astype(f32),
            high_arr.astype(f32),
            offsets.astype(f32),
            shape,
        )

    @property
    def active_units(self) -> int:
        """Features active for any observation (one per tiling; fewer when hashed tiles collide)."""
        return self.n_tilings

    def encode_numpy(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs).reshape(len(obs), -1)
        x = np.empty((len(obs), self.n_inputs), dtype=np.float32)
        for row, out in zip(obs, x):
            encode_into(row, self.arrays, out)
        return x

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return th.from_numpy(self.encode_numpy(obs.detach().cpu().numpy())).to(obs.device)

    def extra_repr(self) -> str:
        return f"n_tilings={self.n_tilings}, n_tiles={self.n_tiles}, n_inputs={self.n_inputs}, hashed={self.hashed}"


def input_code(
    observation_space: spaces.Space,
    code: str = "auto",
    n_bins: int | Sequence[int] = 20,
    low: Sequence[float] | np.ndarray | None = None,
    high: Sequence[float] | np.ndarray | None = None,
    n_tilings: int = 8,
    n_tiles: int = 8,
    tile_size: int = 4096,
) -> GaussianEncoder | TileCoder:
    """The input code of an observation space (``code``: see :data:`CODES`; ``"auto"``: one-hot for
    the discrete spaces, Gaussian for a ``Box``)."""
    if code != "tile":
        return GaussianEncoder.from_space(observation_space, n_bins, low, high, code)
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise SpaceError(f"code='tile' needs a 1-D gymnasium.spaces.Box observation space, got {observation_space!r}")
    low = observation_space.low if low is None else low
    high = observation_space.high if high is None else high
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ConfigError(
            f"the observation space {observation_space} has infinite bounds: give explicit `low` and `high` "
            "ranges for the tile code (policy_kwargs `low=[...]`, `high=[...]`; SARSA measures them itself)"
        )
    if np.shape(low) != observation_space.shape or np.shape(high) != observation_space.shape:
        raise ConfigError(
            f"low and high must have shape {observation_space.shape}, got {np.shape(low)}, {np.shape(high)}"
        )
    return TileCoder(low, high, n_tilings, n_tiles, tile_size)


#: What to do with an observation space no code takes: appended to the error
_WRAP_HINTS: dict[type, str] = {
    spaces.Tuple: (
        "; a Tuple of Discrete spaces (Blackjack-v1) can be given as one MultiDiscrete, which gets the "
        "one-hot code: see 'Can I use?' in docs/sarsa.md for a five-line ObservationWrapper"
    ),
    spaces.Dict: (
        "; flatten a Dict of Boxes to one Box (gymnasium.wrappers.FlattenObservation), or wrap a Dict "
        "of Discrete spaces as one MultiDiscrete (see 'Can I use?' in docs/sarsa.md)"
    ),
    spaces.Box: "; flatten an image or matrix to 1-D (gymnasium.wrappers.FlattenObservation)",
}


def discrete_sizes(space: spaces.Space) -> list[int]:
    """The number of values of each component of a ``Discrete``, ``MultiDiscrete`` or ``MultiBinary``
    space (a ``Discrete`` with ``start != 0`` is refused: its values are not ``0 .. n - 1``)."""
    if isinstance(space, spaces.Discrete):
        if int(space.start) != 0:
            raise SpaceError(f"the one-hot code needs a Discrete space starting at 0, got {space!r}")
        return [int(space.n)]
    if isinstance(space, spaces.MultiDiscrete):
        if space.nvec.ndim != 1 or np.any(np.asarray(getattr(space, "start", 0)) != 0):
            raise SpaceError(f"the one-hot code needs a 1-D MultiDiscrete space starting at 0, got {space!r}")
        return [int(n) for n in space.nvec]
    if isinstance(space, spaces.MultiBinary):
        if len(space.shape) != 1:
            raise SpaceError(f"the one-hot code needs a 1-D MultiBinary space, got {space!r}")
        return [2] * int(np.prod(space.shape))
    raise SpaceError(f"not a Discrete, MultiDiscrete or MultiBinary space: {space!r}")


def uses_one_hot(space: spaces.Space, code: str = "auto") -> bool:
    """Whether ``code`` on this observation space is the one-hot code."""
    return code == "one_hot" or (code == "auto" and isinstance(space, DISCRETE_SPACES))


def infinite_bounds(space: spaces.Space) -> bool:
    """Whether a ``Box`` has a bound the Gaussian code cannot take as its range."""
    return isinstance(space, spaces.Box) and not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)))


def observed_range(
    env: gym.Env, n_steps: int = RANGE_WARMUP_STEPS, seed: int | None = None
) -> tuple[list[float], list[float]]:
    """A range for each variable of a ``Box`` observation: its bounds where they are finite; for an
    infinite bound, the values ``n_steps`` steps of uniformly random actions visit (episodes reset as
    they end), widened by :data:`RANGE_MARGIN` of their span on each side.

    Values a trained policy reaches beyond this range are clipped to it by the code. Runs on
    ``env`` itself: pass a fresh copy (SARSA makes one with ``gymnasium.make(spec)``).

    :param env: a Gymnasium env with a 1-D ``Box`` observation space
    :param n_steps: random-action steps
    :param seed: seeds the env's first reset and the actions' generator
    :return: ``(low, high)`` lists of floats
    """
    space = env.observation_space
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise ConfigError(f"observed_range needs a 1-D Box observation space, got {space!r}")
    rng = np.random.default_rng(seed)
    env.action_space.seed(int(rng.integers(2**31)))
    obs, _ = env.reset(seed=seed)
    seen = [np.asarray(obs, dtype=np.float64)]
    for _ in range(n_steps):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        seen.append(np.asarray(obs, dtype=np.float64))
        if terminated or truncated:
            obs, _ = env.reset()
            seen.append(np.asarray(obs, dtype=np.float64))
    seen_arr = np.array(seen)
    lo, hi = seen_arr.min(axis=0), seen_arr.max(axis=0)
    margin = RANGE_MARGIN * np.maximum(hi - lo, 1e-6)
    low = np.where(np.isfinite(space.low), space.low, lo - margin)
    high = np.where(np.isfinite(space.high), space.high, hi + margin)
    return [float(v) for v in low], [float(v) for v in high]


def normalized_code_range(env: Any, observation_space: spaces.Space) -> tuple[list[float], list[float]] | None:
    """``[-clip_obs, clip_obs]`` per variable when SB3's ``VecNormalize`` normalizes the observations
    SARSA gets (the bounds it guarantees; the space's own bounds are the raw env's), else None."""
    from stable_baselines3.common.vec_env import unwrap_vec_normalize

    normalizer = unwrap_vec_normalize(env) if env is not None else None
    if normalizer is None or not normalizer.norm_obs or not isinstance(observation_space, spaces.Box):
        return None
    n = int(np.prod(observation_space.shape))
    clip = float(normalizer.clip_obs)
    return [-clip] * n, [clip] * n


def measured_code_range(
    env: Any, observation_space: spaces.Space, policy_kwargs: dict[str, Any], seed: int | None
) -> dict[str, Any] | None:
    """``policy_kwargs`` with the Gaussian code's ``low``/``high`` measured, for a ``Box`` with an
    infinite bound that ``policy_kwargs`` gives no range for (None when there is nothing to measure).
    Under SB3's ``VecNormalize`` (``norm_obs``) the range is ``[-clip_obs, clip_obs]``, bounded or not:
    the policy sees normalized observations, not the space's.

    The range comes from random-action steps in a fresh copy of the VecEnv ``env``'s first env (its
    registered spec and wrappers, less SB3's Monitor; :func:`observed_range`, seeded with ``seed``);
    a ``low`` or ``high`` the user gave is kept.

    :raises ConfigError: no registered spec to make the copy from, or the copy cannot be made
    """
    given = [key for key in ("low", "high") if policy_kwargs.get(key) is not None]
    if len(given) == 2 or policy_kwargs.get("code", "auto") not in ("auto", "gaussian", "tile"):
        return None  # the user's range, or a code without one (the policy says what is wrong)
    normalized = normalized_code_range(env, observation_space)
    if normalized is not None:
        low, high = normalized
        return {**policy_kwargs, "low": low, "high": high, **{k: policy_kwargs[k] for k in given}}
    if not infinite_bounds(observation_space):
        return None
    spec = env.get_attr("spec", [0])[0]
    if spec is None:
        raise ConfigError(
            f"the observation space {observation_space} has infinite bounds and the env has no "
            "registered spec to measure a range on: give policy_kwargs `low=[...]` and `high=[...]` "
            "(sb3_kwta.encoding.observed_range(env) measures them on a copy you make)"
        )
    # the same env and wrappers, less SB3's Monitor (which Gymnasium cannot recreate)
    wrappers = tuple(w for w in spec.additional_wrappers if w.name != "Monitor")
    try:
        copy = gym.make(dataclasses.replace(spec, additional_wrappers=wrappers))
    except Exception as error:
        raise ConfigError(
            f"the observation space {observation_space} has infinite bounds, and a copy of the env to "
            f"measure a range on could not be made ({error}): give policy_kwargs `low=[...]` and `high=[...]`"
        ) from error
    try:
        low, high = observed_range(copy, seed=seed)
    finally:
        copy.close()
    return {**policy_kwargs, "low": low, "high": high, **{k: policy_kwargs[k] for k in given}}
