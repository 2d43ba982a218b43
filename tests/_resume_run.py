"""One small training run, built the same way in every process, for the resume tests.

As a script it trains (or resumes) the run and writes its fingerprint as JSON:

    python _resume_run.py CHECKPOINT TOTAL OUT.json [--net kwta] [--n-envs 2] [--save-freq 50]
                          [--hang-in-save N]

``--hang-in-save N`` makes the N-th save write half of its temporary file and then
hang, as a crash in the middle of a save would leave it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_kwta  # noqa: F401  (registers the env ids)
from sb3_kwta import SARSA, checkpoint
from sb3_kwta.callbacks import FrozenTestCallback, MountainCarEpsilon, StopOnConvergence
from sb3_kwta.checkpoint import ResumableCheckpointCallback, load_checkpoint
from sb3_kwta.envs import PuddleWorldEnv

ENV_ID = "sb3_kwta/PuddleWorld-v0"
ENV_KWARGS = dict(max_steps=20)


def build_env(n_envs: int):
    return make_vec_env(ENV_ID, n_envs=n_envs, env_kwargs=ENV_KWARGS)


def build_model(env, net: str = "kwta", seed: int = 7, learning_rate: float = 0.02, **kwargs) -> SARSA:
    return SARSA(
        "KWTAPolicy",
        env,
        learning_rate=learning_rate,
        seed=seed,
        policy_kwargs=dict(net=net, n_hidden=24, n_bins=6),
        **kwargs,
    )


def build_callbacks() -> list[BaseCallback]:
    """An epsilon schedule that moves every episode, a stopping rule that never fires but
    counts, and a frozen test phase with its own (stateful) test env."""
    test_env = DummyVecEnv([lambda: PuddleWorldEnv(max_steps=10)])
    test_env.seed(123)
    return [
        MountainCarEpsilon(initial_epsilon=0.3, decay=0.95, floor=0.01),
        StopOnConvergence(td_threshold=1e-12, window=5, max_episodes=10**9),
        FrozenTestCallback(test_env, eval_every_episodes=6, n_test_episodes=2),
    ]


def fingerprint(model: SARSA, callbacks: list[BaseCallback]) -> dict:
    """Everything that must agree between an uninterrupted and a resumed run."""
    weights = hashlib.sha256()
    for name, tensor in model.policy.state_dict().items():
        weights.update(name.encode())
        weights.update(tensor.detach().cpu().numpy().tobytes())
    epsilon_cb, stop_cb, test_cb = callbacks
    env_rng = [json.dumps(e.unwrapped.np_random.bit_generator.state, default=str) for e in model.get_env().envs]
    return {
        "weights_sha256": weights.hexdigest(),
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num),
        "exploration_rate": float(model.exploration_rate),
        "rng": json.dumps(model._rng.bit_generator.state, default=str),
        "env_rng": env_rng,
        "ep_returns": [float(ep["r"]) for ep in model.ep_info_buffer],
        "ep_lengths": [int(ep["l"]) for ep in model.ep_info_buffer],
        "ep_td_errors": [float(x) for x in model.ep_td_error_buffer],
        "last_obs": np.asarray(model._last_obs).tolist(),
        "last_actions": np.asarray(model._last_actions).tolist(),
        "callback_epsilon": float(epsilon_cb.epsilon),
        "callback_episodes": [int(cb.n_episodes) for cb in callbacks],
        "stop_recent_abs_td": [float(x) for x in stop_cb.recent_abs_td],
        "stop_recent_success": [bool(x) for x in stop_cb.recent_success],
        "test_results": test_cb.results,
        "test_env_rng": json.dumps(test_cb.test_env.envs[0].unwrapped.np_random.bit_generator.state, default=str),
    }


def train(
    path: Path, total: int, net: str, n_envs: int, save_freq: int, extra: list[BaseCallback] = (), **model_kwargs
) -> tuple:
    """Train to ``total`` steps, resuming from the checkpoint at ``path`` if there is one
    (``model_kwargs``: more arguments of a new model's ``SARSA``)."""
    callbacks = build_callbacks()
    cb = ResumableCheckpointCallback(save_freq, path, callbacks)
    env = build_env(n_envs)
    model = load_checkpoint(path, env, callbacks=cb) if path.exists() else build_model(env, net, **model_kwargs)
    model.learn(total - model.num_timesteps, callback=[cb, *extra], reset_num_timesteps=False)
    return model, callbacks


def _hang_in_save(n: int, marker: Path) -> None:
    real_write = checkpoint._atomic_write
    calls = [0]

    def write(path: Path, payload: bytes) -> None:
        calls[0] += 1
        if calls[0] < n:
            return real_write(path, payload)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")  # the name a real save writes to
        tmp.write_bytes(payload[: len(payload) // 2])
        marker.write_text("in save")
        time.sleep(3600)

    checkpoint._atomic_write = write


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("total", type=int)
    parser.add_argument("out", type=Path)
    parser.add_argument("--net", default="kwta")
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--save-freq", type=int, default=50)
    parser.add_argument("--hang-in-save", type=int, default=0)
    args = parser.parse_args(argv)
    if args.hang_in_save:
        _hang_in_save(args.hang_in_save, args.out.with_suffix(".hanging"))
    model, callbacks = train(args.checkpoint, args.total, args.net, args.n_envs, args.save_freq)
    args.out.write_text(json.dumps(fingerprint(model, callbacks)))


if __name__ == "__main__":
    main(sys.argv[1:])
