"""Model files anyone can load safely: the weights with a plain-JSON description of the network.

:func:`save_model` writes ``model.save``'s zip with one more entry, ``sb3_kwta.json`` (the
policy's keyword arguments, the spaces, gamma, the learning and exploration rates), atomically;
:func:`load_weights` rebuilds a SARSA model from that JSON and the network's tensors
(``torch.load(weights_only=True)``) **without unpickling anything**, so it is the way to load a
file you do not trust. It also reads :func:`~sb3_kwta.checkpoint.save_checkpoint`'s files and,
given the env, a plain ``SARSA.save`` zip.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from sb3_kwta.atomic_file import atomic_write
from sb3_kwta.errors import DivergenceError
from sb3_kwta.model_file import POLICY_ENTRY, check_model_file
from sb3_kwta.sarsa import SARSA

__all__ = ["META_ENTRY", "load_weights", "save_model"]

#: Version of the files' layout (of ``sb3_kwta.json`` and of a checkpoint's resume entry).
FORMAT_VERSION = 1
META_ENTRY = "sb3_kwta.json"
_OPTIMIZERS = {cls.__name__: cls for cls in (th.optim.SGD, th.optim.Adam, th.optim.AdamW, th.optim.RMSprop)}


def _space_to_json(space: spaces.Space) -> dict[str, Any]:
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "low": space.low.tolist(),
            "high": space.high.tolist(),
            "shape": list(space.shape),
            "dtype": str(space.dtype),
        }
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    raise ValueError(f"cannot describe a {type(space).__name__} space in JSON (only Box and Discrete)")


def _space_from_json(d: dict[str, Any]) -> spaces.Space:
    if d.get("type") == "Box":
        return spaces.Box(np.array(d["low"], dtype=d["dtype"]), np.array(d["high"], dtype=d["dtype"]), dtype=d["dtype"])
    if d.get("type") == "Discrete":
        return spaces.Discrete(int(d["n"]), start=int(d.get("start", 0)))
    raise ValueError(f"unknown space description {d!r}")


def metadata(model: SARSA) -> dict[str, Any]:
    """Everything :func:`load_weights` needs, as plain JSON."""
    policy_kwargs = {
        k: v
        for k, v in model.policy._get_constructor_parameters().items()
        if k not in ("observation_space", "action_space", "lr_schedule")
    }
    optimizer = policy_kwargs.pop("optimizer_class")
    if optimizer.__name__ not in _OPTIMIZERS:
        raise ValueError(f"cannot describe optimizer {optimizer!r} in JSON (only {sorted(_OPTIMIZERS)})")
    policy_kwargs["optimizer_class"] = optimizer.__name__
    lr = model.learning_rate
    return {
        "format_version": FORMAT_VERSION,
        "algorithm": type(model).__name__,
        "policy_class": type(model.policy).__name__,
        "policy_kwargs": policy_kwargs,
        "observation_space": _space_to_json(model.observation_space),
        "action_space": _space_to_json(model.action_space),
        "learning_rate": float(lr) if isinstance(lr, (int, float)) else None,
        "gamma": float(model.gamma),
        "gradient": model.gradient,
        "exploration_rate": float(model.exploration_rate),
        "num_timesteps": int(model.num_timesteps),
        "seed": model.seed,
    }


def check_finite_weights(model: SARSA) -> None:
    """Raise :class:`~sb3_kwta.DivergenceError` if a weight is NaN or infinite (nothing is written then)."""
    for name, param in model.policy.state_dict().items():
        if param.is_floating_point() and not bool(th.isfinite(param).all()):
            bad = float(param[~th.isfinite(param)].flatten()[0])
            raise DivergenceError(
                f"{type(model).__name__} diverged by timestep {model.num_timesteps}: the weights {name!r} hold {bad} "
                "(NaN or infinite), so no checkpoint was written (the last one is kept). The learning rate "
                f"{model.lr_schedule(model._current_progress_remaining):g} is probably too large for this network; "
                "lower `learning_rate`."
            )


def model_zip(model: SARSA, extra: dict[str, bytes]) -> bytes:
    """``model.save``'s zip, in memory, with the ``extra`` entries added."""
    buffer = io.BytesIO()
    model.save(buffer)
    with zipfile.ZipFile(buffer, mode="a", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, payload in extra.items():
            archive.writestr(name, payload)
    return buffer.getvalue()


def save_model(model: SARSA, path: str | os.PathLike) -> Path:
    """``model.save`` plus the JSON :func:`load_weights` reads, written atomically.

    :param model: a trained SARSA model
    :param path: the ``.zip`` file to write
    :return: the path written
    """
    path = Path(path)
    check_finite_weights(model)
    meta = json.dumps(metadata(model), indent=1).encode()
    atomic_write(path, model_zip(model, {META_ENTRY: meta}))
    return path


def _read_plainly(path: Path, device: th.device | str) -> tuple[dict | None, dict | None, dict[str, th.Tensor]]:
    """A model file's ``sb3_kwta.json`` (or, without it, SB3's JSON ``data``) and its policy's
    tensors, with nothing unpickled."""
    with zipfile.ZipFile(path) as archive:
        meta = json.loads(archive.read(META_ENTRY)) if META_ENTRY in archive.namelist() else None
        data = json.loads(archive.read("data")) if meta is None else None
        with archive.open(POLICY_ENTRY) as f:
            try:
                weights = th.load(f, map_location=device, weights_only=True)
            except Exception as e:
                raise ValueError(f"{str(path)!r}: {POLICY_ENTRY!r} is not a plain tensor state dict ({e})") from e
    return meta, data, weights


def load_weights(
    path: str | os.PathLike,
    env: gym.Env | VecEnv | str | None = None,
    policy_kwargs: dict[str, Any] | None = None,
    device: th.device | str = "cpu",
) -> SARSA:
    """Build a SARSA model from a saved file's weights **without unpickling anything**.

    Safe for untrusted files: reads only the plain-JSON ``sb3_kwta.json`` entry (or,
    for a plain ``model.save`` zip, the JSON-native entries of SB3's ``data``) and the
    network's tensors with ``torch.load(weights_only=True)``. The model gets the
    saved weights, ``gamma``, learning rate and exploration rate; the optimizer state,
    episode statistics and random generators are not restored.

    :param path: a file of :func:`save_model`, :func:`save_checkpoint` (of SARSA) or ``SARSA.save``
    :param env: an environment for the model; required for a plain ``SARSA.save`` zip
        (whose spaces are stored only as pickles)
    :param policy_kwargs: the policy's arguments, for a plain zip whose ``data`` stores
        them as a pickle (e.g. with an ``optimizer_class``)
    :param device: torch device
    :raises FileNotFoundError, ValueError: missing file, not a model, or too little
        plain information to rebuild the network
    """
    path = check_model_file(path)
    meta, data, weights = _read_plainly(path, device)

    def plain(key: str) -> Any:
        value = data.get(key)  # type: ignore[union-attr]  # data is read above before plain() is called
        return None if isinstance(value, dict) and ":serialized:" in value else value

    if meta is not None:
        kwargs = dict(meta["policy_kwargs"])
        kwargs["optimizer_class"] = _OPTIMIZERS[kwargs["optimizer_class"]]
        obs_space, act_space = _space_from_json(meta["observation_space"]), _space_from_json(meta["action_space"])
        algo = {k: meta[k] for k in ("gamma", "gradient") if meta.get(k) is not None}
        lr, eps, n_timesteps = meta.get("learning_rate"), meta.get("exploration_rate"), meta.get("num_timesteps", 0)
    else:
        if env is None:
            raise ValueError(
                f"{str(path)!r} was saved by SARSA.save, which stores the spaces only as pickles: pass `env` "
                "(or save with sb3_kwta.checkpoint.save_model) to load its weights safely"
            )
        kwargs = policy_kwargs if policy_kwargs is not None else plain("policy_kwargs")
        if kwargs is None:
            raise ValueError(
                f"{str(path)!r} stores its policy_kwargs as a pickle: pass `policy_kwargs` to load its weights safely"
            )
        obs_space = act_space = None  # type: ignore[assignment]  # set below, before the model uses them
        algo = {k: plain(k) for k in ("gamma", "gradient") if plain(k) is not None}
        lr, eps, n_timesteps = plain("learning_rate"), plain("exploration_rate"), plain("num_timesteps") or 0
    if policy_kwargs is not None:
        kwargs = dict(policy_kwargs)
    if not isinstance(lr, (int, float)):
        lr = 0.005  # a schedule was saved; the weights do not depend on it

    if env is not None:
        model = SARSA("KWTAPolicy", env, learning_rate=lr, policy_kwargs=kwargs, device=device, **algo)
        if obs_space is not None and (model.observation_space != obs_space or model.action_space != act_space):
            raise ValueError(
                f"the env's spaces {model.observation_space}, {model.action_space} differ from the saved "
                f"{obs_space}, {act_space}"
            )
    else:
        model = SARSA(
            "KWTAPolicy", None, learning_rate=lr, policy_kwargs=kwargs, device=device, _init_setup_model=False, **algo
        )
        model.observation_space, model.action_space, model.n_envs = obs_space, act_space, 1  # type: ignore[assignment]  # set from the file above
        model._setup_model()
    try:
        model.policy.load_state_dict(weights, strict=True)
    except RuntimeError as e:
        raise ValueError(f"the weights in {str(path)!r} do not fit the network described with them: {e}") from e
    if isinstance(eps, (int, float)):
        model.exploration_rate = float(eps)
    model.num_timesteps = int(n_timesteps)
    return model
