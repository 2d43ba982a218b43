"""Resumable checkpoints: resume equals the uninterrupted run, atomic saves, divergence, safe loading."""

import base64
import hashlib
import io
import json
import math
import os
import pickle
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import cloudpickle
import numpy as np
import pytest
import torch as th
from _resume_run import build_callbacks, build_env, build_model, fingerprint, train
from stable_baselines3.common.callbacks import BaseCallback

from sb3_kwta import SARSA, DivergenceError, checkpoint
from sb3_kwta.checkpoint import (
    META_ENTRY,
    RESUME_ENTRY,
    ResumableCheckpointCallback,
    load_checkpoint,
    load_weights,
    save_checkpoint,
    save_model,
)
from sb3_kwta.paper.cli import main

DRIVER = Path(__file__).with_name("_resume_run.py")
TOTAL, SAVE_FREQ = 480, 20  # SAVE_FREQ in vectorised steps (calls of on_step)


class Crash(BaseCallback):
    """Raise at call ``at``: a run that dies between two checkpoints."""

    def __init__(self, at: int):
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.n_calls == self.at:
            raise KeyboardInterrupt
        return True


def file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def checkpoint_timesteps(path: Path) -> int:
    with zipfile.ZipFile(path) as archive:
        return json.loads(archive.read(META_ENTRY))["num_timesteps"]


@pytest.mark.parametrize("n_envs", [1, 4])
@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_resume_from_checkpoint_equals_uninterrupted_run(tmp_path, net, n_envs):
    reference, ref_callbacks = train(tmp_path / "reference.zip", TOTAL, net, n_envs, SAVE_FREQ)
    path = tmp_path / "run.zip"
    crash_at = 2 * SAVE_FREQ + 7
    with pytest.raises(KeyboardInterrupt):
        train(path, TOTAL, net, n_envs, SAVE_FREQ, extra=[Crash(crash_at)])
    assert checkpoint_timesteps(path) == 2 * SAVE_FREQ * n_envs  # the last checkpoint before the crash

    resumed, callbacks = train(path, TOTAL, net, n_envs, SAVE_FREQ)
    expected, got = fingerprint(reference, ref_callbacks), fingerprint(resumed, callbacks)
    assert got == expected  # bitwise: weight hash, RNG states, every float compared with ==
    assert got["num_timesteps"] == TOTAL and got["episode_num"] > 10 and len(got["test_results"]) >= 2
    assert got["exploration_rate"] == got["callback_epsilon"] < 0.3  # the schedule did move


def test_plain_sb3_load_does_not_resume_exactly(tmp_path):
    """The control for the test above: SB3's save/load alone loses the run's state."""
    reference, _ = train(tmp_path / "reference.zip", TOTAL, "kwta", 1, SAVE_FREQ)
    model = build_model(build_env(1), "kwta")
    model.learn(TOTAL // 2, callback=build_callbacks())
    model.save(tmp_path / "plain.zip")
    loaded = SARSA.load(tmp_path / "plain.zip", env=build_env(1))
    loaded.learn(TOTAL - loaded.num_timesteps, callback=build_callbacks(), reset_num_timesteps=False)
    assert (
        fingerprint(loaded, build_callbacks())["weights_sha256"]
        != fingerprint(reference, build_callbacks())["weights_sha256"]
    )


def run_driver(*args, **popen_kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(DRIVER), *map(str, args)], **popen_kwargs)


def wait_for(predicate, timeout: float, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert process.poll() is None, f"the training process ended early (exit code {process.returncode})"
        assert time.monotonic() < deadline, "timed out waiting for the training process"
        time.sleep(0.02)


def test_sigkill_during_a_save_keeps_the_last_checkpoint_and_a_new_process_resumes_exactly(tmp_path):
    total, n_envs, net = 400, 2, "kwta"
    path, out = tmp_path / "run.zip", tmp_path / "out.json"
    args = (path, total, out, "--net", net, "--n-envs", n_envs, "--save-freq", SAVE_FREQ)
    process = run_driver(*args, "--hang-in-save", 3)  # the 3rd save hangs half written
    reference, ref_callbacks = train(tmp_path / "reference.zip", total, net, n_envs, SAVE_FREQ)  # while it starts
    expected = fingerprint(reference, ref_callbacks)
    wait_for(out.with_suffix(".hanging").exists, 120, process)
    process.send_signal(signal.SIGKILL)
    assert process.wait(10) == -signal.SIGKILL
    assert (tmp_path / f".run.zip.tmp-{process.pid}").exists() and not out.exists()
    assert checkpoint_timesteps(path) == 2 * SAVE_FREQ * n_envs  # still the 2nd checkpoint, whole

    resume = run_driver(*args)
    assert resume.wait(120) == 0
    assert json.loads(out.read_text()) == json.loads(json.dumps(expected))  # bitwise, across processes
    assert not list(tmp_path.glob(".run.zip.tmp-*"))  # the killed writer's half file is gone


def test_a_save_removes_the_temporary_files_of_killed_writers_only(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    path = tmp_path / "ckpt.zip"
    stale, live = tmp_path / f".ckpt.zip.tmp-{dead.pid}", tmp_path / f".ckpt.zip.tmp-{os.getppid()}"
    other = tmp_path / f".other.zip.tmp-{dead.pid}"
    for file in (stale, live, other):
        file.write_bytes(b"half a checkpoint")
    model = build_model(build_env(1))
    model.learn(20)
    save_checkpoint(model, path)
    assert not stale.exists() and live.exists() and other.exists()  # a running writer's and another file's stay
    stale.write_bytes(b"half a checkpoint")
    load_checkpoint(path, build_env(1))
    assert not stale.exists() and sorted(tmp_path.iterdir()) == sorted([path, live, other])


def test_a_failed_save_keeps_the_previous_checkpoint_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    model = build_model(build_env(1))
    model.learn(50)
    path = save_checkpoint(model, tmp_path / "ckpt.zip")
    before = file_hash(path)
    model.learn(50, reset_num_timesteps=False)

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(model, path)
    assert file_hash(path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt.zip"]


def test_a_checkpoint_is_an_ordinary_sb3_model_zip(tmp_path):
    model = build_model(build_env(2), "regular")
    model.learn(100)
    path = save_checkpoint(model, tmp_path / "ckpt.zip")
    with zipfile.ZipFile(path) as archive:
        assert {"data", "policy.pth", META_ENTRY, RESUME_ENTRY} <= set(archive.namelist())
    loaded = SARSA.load(path)
    obs = np.random.default_rng(0).uniform(0, 1, size=(16, 2)).astype(np.float32)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_callback_that_stops_training_is_checkpointed_with_the_stop(tmp_path):
    path = tmp_path / "ckpt.zip"

    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            return self.n_calls < 30

    cb = ResumableCheckpointCallback(10, path, [StopAt()])
    model = build_model(build_env(1))
    model.learn(1000, callback=cb)
    assert model.num_timesteps == 30 and checkpoint_timesteps(path) == 30
    fresh = ResumableCheckpointCallback(10, path, [StopAt()])
    loaded = load_checkpoint(path, build_env(1), callbacks=fresh)
    assert loaded._episode_num == model._episode_num and fresh.n_calls == 30 and fresh.callbacks[0].n_calls == 30


# --- divergence -----------------------------------------------------------------------------


class RecordingCheckpoint(ResumableCheckpointCallback):
    """Remembers the bytes of the checkpoint after each successful save."""

    saved: list[tuple[int, str]]

    def save(self, pending_episodes: int = 0):
        path = super().save(pending_episodes)
        self.saved = getattr(self, "saved", []) + [(self.model.num_timesteps, file_hash(path))]
        return path


def test_divergence_stops_training_and_keeps_the_last_good_checkpoint(tmp_path):
    path = tmp_path / "ckpt.zip"
    model = SARSA(
        "KWTAPolicy", build_env(1), learning_rate=1e4, seed=0, policy_kwargs=dict(net="regular", n_hidden=16, n_bins=6)
    )
    cb = RecordingCheckpoint(2, path)
    with pytest.raises(DivergenceError) as error:
        model.learn(5000, callback=cb)
    message = str(error.value)
    step = int(message.split("timestep ")[1].split(":")[0])
    assert "learning rate" in message and "too large" in message and ("nan" in message or "inf" in message)
    assert cb.saved, "no checkpoint was written before the divergence"
    last_step, last_hash = cb.saved[-1]
    assert last_step < step and file_hash(path) == last_hash  # untouched since its save

    loaded = load_checkpoint(path, build_env(1), callbacks=RecordingCheckpoint(2, path))
    assert loaded.num_timesteps == last_step
    assert all(bool(th.isfinite(p).all()) for p in loaded.policy.state_dict().values())


def test_a_checkpoint_with_non_finite_weights_is_refused_and_the_old_one_kept(tmp_path):
    model = build_model(build_env(1))
    model.learn(20)
    path = save_checkpoint(model, tmp_path / "ckpt.zip")
    before = file_hash(path)
    with th.no_grad():
        model.policy.head.weight[0, 0] = math.inf
    with pytest.raises(
        DivergenceError, match=r"timestep 20: the weights 'q_net\.q_net\.0\.weight' hold inf .*learning rate"
    ):
        save_checkpoint(model, path)
    assert file_hash(path) == before


# --- safe loading ---------------------------------------------------------------------------


def forbid_unpickling(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("load_weights unpickled something")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(cloudpickle, "loads", refuse)


@pytest.mark.parametrize("saver", ["save_model", "save_checkpoint"])
def test_load_weights_rebuilds_the_network_without_unpickling(tmp_path, monkeypatch, saver):
    model = build_model(build_env(1), "kwta")
    model.learn(100)
    path = getattr(checkpoint, saver)(model, tmp_path / "model.zip")
    with monkeypatch.context() as patch:  # only while reading the file: numba's own cache is a pickle
        forbid_unpickling(patch)
        loaded = load_weights(path)
    for (name, a), (_, b) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items()):
        assert th.equal(a, b), name
    assert loaded.policy.k == model.policy.k and loaded.gamma == model.gamma
    assert loaded.exploration_rate == model.exploration_rate and loaded.num_timesteps == 100
    obs = np.random.default_rng(1).uniform(0, 1, size=(32, 2)).astype(np.float32)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_load_weights_of_a_plain_sarsa_save_needs_the_env_and_unpickles_nothing(tmp_path, monkeypatch):
    model = build_model(build_env(1), "linear")
    model.learn(50)
    model.save(tmp_path / "plain.zip")
    forbid_unpickling(monkeypatch)
    with pytest.raises(ValueError, match="pass `env`"):
        load_weights(tmp_path / "plain.zip")
    loaded = load_weights(tmp_path / "plain.zip", env=build_env(1))
    assert th.equal(loaded.policy.head.weight, model.policy.head.weight)


class _Payload:
    """Unpickling this runs code: it writes a marker file (a stand-in for anything worse)."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (Path(self.marker).write_text, ("code from the model file ran",))


def test_a_malicious_model_file_runs_code_in_sb3_load_but_not_in_load_weights(tmp_path):
    model = build_model(build_env(1), "linear")
    path = save_model(model, tmp_path / "model.zip")
    marker = tmp_path / "pwned.txt"
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(evil, "w") as dst:
        for name in src.namelist():
            payload = src.read(name)
            if name == "data":
                data = json.loads(payload)
                data["exploration_schedule"][":serialized:"] = base64.b64encode(
                    cloudpickle.dumps(_Payload(str(marker)))
                ).decode()
                payload = json.dumps(data).encode()
            dst.writestr(name, payload)

    loaded = load_weights(evil)
    assert not marker.exists()
    assert th.equal(loaded.policy.head.weight, model.policy.head.weight)
    try:
        SARSA.load(evil)
    except Exception:
        pass
    assert marker.exists()  # SB3's load unpickled the payload: never use it on untrusted files


def test_load_weights_refuses_a_policy_file_holding_objects(tmp_path):
    model = build_model(build_env(1), "linear")
    path = save_model(model, tmp_path / "model.zip")
    rebuilt = tmp_path / "rebuilt.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(rebuilt, "w") as dst:
        for name in src.namelist():
            if name == "policy.pth":
                buffer = io.BytesIO()
                th.save({"weights": _Payload(str(tmp_path / "pwned.txt"))}, buffer)
                dst.writestr(name, buffer.getvalue())
            else:
                dst.writestr(name, src.read(name))
    with pytest.raises(ValueError, match="not a plain tensor state dict"):
        load_weights(rebuilt)
    assert not (tmp_path / "pwned.txt").exists()


# --- the command line ---------------------------------------------------------------------


CLI_ARGS = [
    "train",
    "--env",
    "puddle_world",
    "--net",
    "kwta",
    "-n",
    "4000",
    "--hyperparams",
    "n_envs:2",
    "--eval-every",
    "10",
    "--n-test-episodes",
    "2",
    "--checkpoint-every",
    "100",
    "--no-eval",
    "--no-progress",
]


def cli_train(out: Path, *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "sb3_kwta", *CLI_ARGS, "--out", str(out), *extra]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def policy_tensors(model_zip: Path) -> dict[str, th.Tensor]:
    with zipfile.ZipFile(model_zip) as archive, archive.open("policy.pth") as f:
        return th.load(f, weights_only=True)


def test_cli_train_resumes_a_sigkilled_run_exactly(tmp_path):
    reference, run = tmp_path / "reference", tmp_path / "run"
    victim = cli_train(run)
    ckpt = run / "checkpoint.zip"
    wait_for(lambda: ckpt.exists() and checkpoint_timesteps(ckpt) >= 400, 120, victim)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(10) == -signal.SIGKILL
    assert checkpoint_timesteps(ckpt) < 4000 and not (run / "summary.json").exists()

    resumed = cli_train(run, "--resume")
    main(CLI_ARGS + ["--out", str(reference)])  # the uninterrupted run, in this process meanwhile
    assert resumed.wait(120) == 0, resumed.stderr.read()
    for name in ("episodes.csv", "test.csv"):
        assert (run / name).read_text() == (reference / name).read_text(), name
    a, b = policy_tensors(run / "model.zip"), policy_tensors(reference / "model.zip")
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)
    summary, expected = (json.loads((d / "summary.json").read_text()) for d in (run, reference))
    assert {k: summary[k] for k in ("env_steps", "episodes", "stop_reason")} == {
        k: expected[k] for k in ("env_steps", "episodes", "stop_reason")
    }


def test_only_sarsa_and_dqn_can_be_checkpointed(tmp_path):
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32)
    with pytest.raises(ValueError, match="SARSA and DQN, got PPO"):
        checkpoint.save_checkpoint(model, tmp_path / "ppo.zip")
    assert not (tmp_path / "ppo.zip").exists()


def test_a_dqn_checkpoint_with_non_finite_weights_is_skipped_and_training_goes_on(tmp_path):
    from stable_baselines3 import DQN

    path = tmp_path / "dqn.zip"
    callback = ResumableCheckpointCallback(50, path)
    model = DQN("MlpPolicy", "CartPole-v1", learning_starts=10, policy_kwargs=dict(net_arch=[8]), seed=0)
    model.learn(60, callback=callback)
    before = file_hash(path)
    with th.no_grad():
        model.q_net.q_net[0].weight[0, 0] = float("nan")
    with pytest.warns(UserWarning, match="no checkpoint at timestep 60: DQN diverged"):
        callback.save()
    assert file_hash(path) == before  # the last good checkpoint is kept


def test_a_dqn_run_cannot_be_paused_at_an_episode_count(tmp_path):
    from sb3_kwta.paper.experiment import train_run
    from sb3_kwta.paper.run_config import resolve_config

    config = resolve_config("dqn", "puddle_world", "mlp", seed=0, n_timesteps=100)
    with pytest.raises(ValueError, match="stop_at_episodes pauses SARSA runs only, got algo='dqn'"):
        train_run(config, tmp_path / "run", checkpoint_every=50, stop_at_episodes=3)
    assert not (tmp_path / "run").exists()
