"""Bad input fails at construction (or load) time, with a message naming the parameter and what is allowed."""

import re
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import yaml
from _chain import ChainEnv
from gymnasium import spaces

import sb3_kwta  # noqa: F401  (registers the env ids)
from sb3_kwta import SARSA, KWTAPolicy, SpaceError
from sb3_kwta.checkpoint import check_model_file, load_checkpoint, load_weights, save_model
from sb3_kwta.encoding import GaussianEncoder
from sb3_kwta.kwta import KWTA


def sarsa(env=None, **kwargs):
    policy_kwargs = kwargs.pop("policy_kwargs", {})
    return SARSA("KWTAPolicy", env or ChainEnv(), policy_kwargs={"n_hidden": 20, **policy_kwargs}, **kwargs)


class SpacesEnv(ChainEnv):
    def __init__(self, observation_space=None, action_space=None):
        super().__init__()
        self.observation_space = observation_space or self.observation_space
        self.action_space = action_space or self.action_space


BOX = "Box(-1.0, 1.0, (1,), float32)"

# (description, constructor, exception, exact message)
CONSTRUCTION = [
    (
        "Box action space",
        lambda: sarsa(SpacesEnv(action_space=spaces.Box(-1, 1, (1,)))),
        ValueError,
        f"SARSA needs a gymnasium.spaces.Discrete action space, got {BOX}",
    ),
    (
        "Dict observation space",
        lambda: sarsa(SpacesEnv(observation_space=spaces.Dict({"a": spaces.Discrete(5)}))),
        SpaceError,
        "the Gaussian population code needs a 1-D gymnasium.spaces.Box observation space (and the one-hot code a "
        "Discrete, MultiDiscrete or MultiBinary one), got Dict('a': Discrete(5)); flatten a Dict of Boxes to one "
        "Box (gymnasium.wrappers.FlattenObservation), or wrap a Dict of Discrete spaces as one MultiDiscrete "
        "(see 'Can I use?' in docs/sarsa.md)",
    ),
    (
        "Tuple observation space (Blackjack-v1's)",
        lambda: sarsa(SpacesEnv(observation_space=spaces.Tuple((spaces.Discrete(32), spaces.Discrete(2))))),
        SpaceError,
        "the Gaussian population code needs a 1-D gymnasium.spaces.Box observation space (and the one-hot code a "
        "Discrete, MultiDiscrete or MultiBinary one), got Tuple(Discrete(32), Discrete(2)); a Tuple of Discrete "
        "spaces (Blackjack-v1) can be given as one MultiDiscrete, which gets the one-hot code: see 'Can I use?' in "
        "docs/sarsa.md for a five-line ObservationWrapper",
    ),
    (
        "one-hot code of a Box",
        lambda: sarsa(policy_kwargs=dict(code="one_hot")),
        SpaceError,
        "code='one_hot' needs a Discrete, MultiDiscrete or MultiBinary observation space, got Box(0.0, 1.0, (1,), float32)",
    ),
    (
        "misspelt policy_kwargs key",
        lambda: sarsa(policy_kwargs=dict(n_hiden=100)),
        ValueError,
        "policy_kwargs: unknown key(s) n_hiden for KWTAPolicy; allowed: bias, code, hidden_lr_scale, high, init_range, "
        "k, k_ratio, low, n_bins, n_hidden, n_tiles, n_tilings, net, normalize_images, optimizer_class, "
        "optimizer_kwargs, q, q_init, shunt, strict_arithmetic, tile_size, zero_losers",
    ),
    (
        "unknown code",
        lambda: sarsa(policy_kwargs=dict(code="tiles")),
        ValueError,
        "code must be one of ('auto', 'gaussian', 'one_hot', 'tile'), got 'tiles'",
    ),
    (
        "q_init on a hidden layer without bias",
        lambda: sarsa(policy_kwargs=dict(net="kwta", bias=False, q_init=1.0)),
        ValueError,
        "q_init=1.0 with bias=False needs net='linear' on a one-hot or tile code (got net='kwta'): the Regular and "
        "kWTA networks start level through a zeroed head and its bias (bias=True), or at q_init=0 through a zeroed "
        "head alone",
    ),
    (
        "2-D Box observation space",
        lambda: sarsa(SpacesEnv(observation_space=spaces.Box(0, 1, (2, 2)))),
        SpaceError,
        "the Gaussian population code needs a 1-D gymnasium.spaces.Box observation space (and the one-hot code a "
        "Discrete, MultiDiscrete or MultiBinary one), got Box(0.0, 1.0, (2, 2), float32); flatten an image or "
        "matrix to 1-D (gymnasium.wrappers.FlattenObservation)",
    ),
    (
        "unbounded observation space",
        lambda: sarsa(SpacesEnv(observation_space=spaces.Box(-np.inf, np.inf, (1,)))),
        ValueError,
        "the observation space Box(-inf, inf, (1,), float32) has infinite bounds and the env has no registered spec "
        "to measure a range on: give policy_kwargs `low=[...]` and `high=[...]` "
        "(sb3_kwta.encoding.observed_range(env) measures them on a copy you make)",
    ),
    (
        "explicit ranges of the wrong length",
        lambda: sarsa(policy_kwargs=dict(low=[0, 0], high=[1, 1])),
        ValueError,
        "low and high must have shape (1,), got (2,), (2,)",
    ),
    (
        "k = 0",
        lambda: sarsa(policy_kwargs=dict(k=0)),
        ValueError,
        "k must be an integer with 1 <= k < n_hidden=20, got 0",
    ),
    (
        "k = n_hidden",
        lambda: sarsa(policy_kwargs=dict(k=20)),
        ValueError,
        "k must be an integer with 1 <= k < n_hidden=20, got 20",
    ),
    (
        "k > n_hidden",
        lambda: sarsa(policy_kwargs=dict(k=25)),
        ValueError,
        "k must be an integer with 1 <= k < n_hidden=20, got 25",
    ),
    (
        "k not an integer",
        lambda: sarsa(policy_kwargs=dict(k=2.5)),
        ValueError,
        "k must be an integer with 1 <= k < n_hidden=20, got 2.5",
    ),
    (
        "k_ratio = 0",
        lambda: sarsa(policy_kwargs=dict(k_ratio=0.0)),
        ValueError,
        "k_ratio must lie in the open interval (0, 1), got 0.0",
    ),
    (
        "k_ratio = 1",
        lambda: sarsa(policy_kwargs=dict(k_ratio=1.0)),
        ValueError,
        "k_ratio must lie in the open interval (0, 1), got 1.0",
    ),
    (
        "k_ratio < 0",
        lambda: sarsa(policy_kwargs=dict(k_ratio=-0.1)),
        ValueError,
        "k_ratio must lie in the open interval (0, 1), got -0.1",
    ),
    ("q = 0", lambda: sarsa(policy_kwargs=dict(q=0.0)), ValueError, "q must lie in the open interval (0, 1), got 0.0"),
    ("q = 1", lambda: sarsa(policy_kwargs=dict(q=1.0)), ValueError, "q must lie in the open interval (0, 1), got 1.0"),
    ("q > 1", lambda: sarsa(policy_kwargs=dict(q=1.5)), ValueError, "q must lie in the open interval (0, 1), got 1.5"),
    (
        "n_hidden = 0",
        lambda: sarsa(policy_kwargs=dict(n_hidden=0)),
        ValueError,
        "n_hidden must be an integer >= 1, got 0",
    ),
    (
        "n_hidden < 0",
        lambda: sarsa(policy_kwargs=dict(n_hidden=-3, net="regular")),
        ValueError,
        "n_hidden must be an integer >= 1, got -3",
    ),
    (
        "n_hidden not an integer",
        lambda: sarsa(policy_kwargs=dict(n_hidden=2.5, net="regular")),
        ValueError,
        "n_hidden must be an integer >= 1, got 2.5",
    ),
    (
        "n_hidden = 1 for kWTA",
        lambda: sarsa(policy_kwargs=dict(n_hidden=1)),
        ValueError,
        "n_hidden must be an integer >= 2 for a kWTA layer, got 1",
    ),
    (
        "n_bins = 0",
        lambda: sarsa(policy_kwargs=dict(n_bins=0)),
        ValueError,
        "n_bins must be a positive integer (or one per variable), got 0",
    ),
    (
        "n_bins < 0",
        lambda: sarsa(policy_kwargs=dict(n_bins=-2, net="linear")),
        ValueError,
        "n_bins must be a positive integer (or one per variable), got -2",
    ),
    (
        "n_bins not an integer",
        lambda: sarsa(policy_kwargs=dict(n_bins=2.5)),
        ValueError,
        "n_bins must be a positive integer (or one per variable), got 2.5",
    ),
    (
        "learning_rate = 0",
        lambda: sarsa(learning_rate=0.0),
        ValueError,
        "learning_rate must be a float > 0 or a schedule, got 0.0",
    ),
    (
        "learning_rate < 0",
        lambda: sarsa(learning_rate=-1e-3),
        ValueError,
        "learning_rate must be a float > 0 or a schedule, got -0.001",
    ),
    (
        "learning_rate NaN",
        lambda: sarsa(learning_rate=float("nan")),
        ValueError,
        "learning_rate must be a float > 0 or a schedule, got nan",
    ),
    (
        "learning_rate a string",
        lambda: sarsa(learning_rate="fast"),
        ValueError,
        "learning_rate must be a float > 0 or a schedule, got 'fast'",
    ),
    ("gamma < 0", lambda: sarsa(gamma=-0.1), ValueError, "gamma must lie in [0, 1], got -0.1"),
    ("gamma > 1", lambda: sarsa(gamma=1.5), ValueError, "gamma must lie in [0, 1], got 1.5"),
    ("gamma NaN", lambda: sarsa(gamma=float("nan")), ValueError, "gamma must lie in [0, 1], got nan"),
    ("gamma a list", lambda: sarsa(gamma=[0.9]), ValueError, "gamma must be a number in [0, 1], got [0.9]"),
    (
        "epsilon a string",
        lambda: sarsa(exploration_initial_eps="0.1"),
        ValueError,
        "exploration_initial_eps must be a number in [0, 1], got '0.1'",
    ),
    (
        "unknown net",
        lambda: sarsa(policy_kwargs=dict(net="cnn")),
        ValueError,
        "net must be one of ('linear', 'regular', 'kwta'), got 'cnn'",
    ),
    ("KWTA module k = 0", lambda: KWTA(0), ValueError, "k must be an integer >= 1, got 0"),
    (
        "encoder high <= low",
        lambda: GaussianEncoder([0.0], [0.0]),
        ValueError,
        "every high must exceed its low, got low=[0.], high=[0.]",
    ),
    (
        "encoder infinite range",
        lambda: GaussianEncoder([0.0], [np.inf]),
        ValueError,
        "low and high must be finite, got low=[0.], high=[inf]",
    ),
    (
        "puddle world layout",
        lambda: gym.make("sb3_kwta/PuddleWorld-v0", layout="moon"),
        ValueError,
        "layout must be one of ['rafati2015', 'sutton1996'], got 'moon'",
    ),
    (
        "puddle world max_steps = 0",
        lambda: gym.make("sb3_kwta/PuddleWorld-v0", max_steps=0),
        ValueError,
        "max_steps must be an integer >= 1, got 0",
    ),
    (
        "puddle world negative noise",
        lambda: gym.make("sb3_kwta/PuddleWorld-v0", noise_std=-1.0),
        ValueError,
        "noise_std must be a finite number >= 0, got -1.0",
    ),
    (
        "puddle world unknown argument",
        lambda: gym.make("sb3_kwta/PuddleWorld-v0", colour="red"),
        TypeError,
        "PuddleWorldEnv.__init__() got an unexpected keyword argument 'colour' was raised from the environment "
        "creator for sb3_kwta/PuddleWorld-v0 with kwargs ({'colour': 'red'})",
    ),
    (
        "mountain car force <= 0",
        lambda: gym.make("sb3_kwta/MountainCar-v0", force=0.0),
        ValueError,
        "force must be a finite number > 0, got 0.0",
    ),
    (
        "mountain car start",
        lambda: gym.make("sb3_kwta/MountainCar-v0", start="top"),
        ValueError,
        "start must be one of ['uniform', 'gymnasium', 'grid'], got 'top'",
    ),
    (
        "acrobot dynamics",
        lambda: gym.make("sb3_kwta/Acrobot-v0", dynamics="nips"),
        ValueError,
        "dynamics must be one of ['sutton1996', 'book'], got 'nips'",
    ),
    (
        "acrobot integrator",
        lambda: gym.make("sb3_kwta/Acrobot-v0", integrator="verlet"),
        ValueError,
        "integrator must be one of ['euler', 'rk4'], got 'verlet'",
    ),
]


@pytest.mark.parametrize(("what", "build", "error", "message"), CONSTRUCTION, ids=[c[0] for c in CONSTRUCTION])
def test_bad_argument_raises_naming_it_and_what_is_allowed(what, build, error, message):
    with pytest.raises(error, match=f"^{re.escape(message)}$"):
        build()


def test_kwta_policy_rejects_a_box_action_space_by_itself():
    with pytest.raises(ValueError, match=r"^KWTAPolicy needs a gymnasium\.spaces\.Discrete action space"):
        KWTAPolicy(spaces.Box(0, 1, (1,)), spaces.Box(-1, 1, (1,)), lambda _: 0.01)


def test_explicit_ranges_make_an_unbounded_space_codable():
    env = SpacesEnv(observation_space=spaces.Box(-np.inf, np.inf, (1,)))
    model = sarsa(env, policy_kwargs=dict(low=[0.0], high=[1.0]))
    assert model.policy.extractor.encoder.n_inputs == 21


# --- model files ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("files")
    model = sarsa(policy_kwargs=dict(net="linear"))
    save_model(model, d / "model.zip")
    model.save(d / "plain.zip")
    payload = (d / "model.zip").read_bytes()
    (d / "truncated.zip").write_bytes(payload[: len(payload) // 2])
    (d / "text.zip").write_text("not a zip at all")
    with zipfile.ZipFile(d / "other.zip", "w") as z:
        z.writestr("readme.txt", "a zip, but no model")
    corrupt = bytearray(payload)
    with zipfile.ZipFile(d / "model.zip") as z:
        info = z.getinfo("policy.pth")
    middle = info.header_offset + info.file_size // 2
    corrupt[middle : middle + 8] = bytes(b ^ 0xFF for b in corrupt[middle : middle + 8])  # inside policy.pth
    (d / "corrupt.zip").write_bytes(bytes(corrupt))
    (d / "folder.zip").mkdir()
    return d


FILE_ERRORS = [
    ("missing.zip", FileNotFoundError, "no model file at '{d}/missing.zip'"),
    ("folder.zip", ValueError, "'{d}/folder.zip' is not a file (a model is one .zip file)"),
    (
        "truncated.zip",
        ValueError,
        "'{d}/truncated.zip' is not a model file: truncated or damaged (the file does not end with a zip end-of-archive record)",
    ),
    (
        "text.zip",
        ValueError,
        "'{d}/text.zip' is not a model file: not a valid zip archive (truncated or damaged?): File is not a zip file",
    ),
    (
        "other.zip",
        ValueError,
        "'{d}/other.zip' is a zip archive but not a saved model: it lacks ['data', 'policy.pth'] (a model saved by SARSA.save / save_model / save_checkpoint has 'data' and 'policy.pth')",
    ),
    ("corrupt.zip", ValueError, "'{d}/corrupt.zip' is damaged: the entry 'policy.pth' fails its CRC check"),
]


@pytest.mark.parametrize("loader", ["SARSA.load", "load_weights", "load_checkpoint", "check_model_file"])
@pytest.mark.parametrize(("name", "error", "message"), FILE_ERRORS, ids=[f[0] for f in FILE_ERRORS])
def test_a_bad_model_file_raises_a_clear_error_naming_it(files, loader, name, error, message):
    load = {
        "SARSA.load": SARSA.load,
        "load_weights": load_weights,
        "load_checkpoint": load_checkpoint,
        "check_model_file": check_model_file,
    }[loader]
    with pytest.raises(error, match=f"^{re.escape(message.format(d=files))}$"):
        load(files / name)


def test_a_model_that_is_not_a_checkpoint_cannot_be_resumed(files):
    with pytest.raises(ValueError, match=r"is a model but not a resumable checkpoint \(no 'sb3_kwta_resume\.pkl'\)"):
        load_checkpoint(files / "model.zip")


def test_a_checkpoint_with_another_env_or_other_callbacks_is_refused(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_kwta.callbacks import MountainCarEpsilon, StopOnConvergence
    from sb3_kwta.checkpoint import save_checkpoint

    model = sarsa(DummyVecEnv([ChainEnv, ChainEnv]))
    model.learn(10)
    path = save_checkpoint(model, tmp_path / "ckpt.zip", callbacks=[MountainCarEpsilon()])
    with pytest.raises(ValueError, match=r"^the checkpoint has 2 envs, the given VecEnv has 1$"):
        load_checkpoint(path, DummyVecEnv([ChainEnv]), callbacks=[MountainCarEpsilon()])
    with pytest.raises(
        ValueError,
        match=r"^the checkpoint holds a MountainCarEpsilon where the given callbacks have a StopOnConvergence$",
    ):
        load_checkpoint(path, DummyVecEnv([ChainEnv, ChainEnv]), callbacks=[StopOnConvergence(0.1)])
    with pytest.raises(
        ValueError,
        match=r"^the checkpoint holds the state of 1 callbacks \(\['MountainCarEpsilon'\]\), 0 were given \(\[\]\)$",
    ):
        load_checkpoint(path, DummyVecEnv([ChainEnv, ChainEnv]))


# --- the zoo-format YAML (sb3_kwta.paper.experiment, used by `sb3-kwta train`) ---------------------

ENTRY = {"n_timesteps": 100, "policy": "KWTAPolicy", "policy_kwargs": "dict(net='kwta', n_hidden=20)", "n_envs": 1}

YAML_ERRORS = [
    (
        {"learnin_rate": 0.01},
        "unknown key(s) 'learnin_rate' in the sb3_kwta/PuddleWorld-v0 entry of sarsa.yml; allowed: ",
    ),
    ({"learning_rate": -1}, "bad hyperparameters for sarsa: learning_rate must be a float > 0 or a schedule, got -1"),
    ({"gamma": 2.0}, "bad hyperparameters for sarsa: gamma must lie in [0, 1], got 2.0"),
    (
        {"policy_kwargs": "dict(net='kwta', n_hidden=20, k=20)"},
        "bad hyperparameters for sarsa: k must be an integer with 1 <= k < n_hidden=20, got 20",
    ),
    (
        {"policy_kwargs": "dict(net='kwta', n_hidden=20, q=1.0)"},
        "bad hyperparameters for sarsa: q must lie in the open interval (0, 1), got 1.0",
    ),
    (
        {"policy_kwargs": "dict(net='kwta', n_hidden=20, bogus=1)"},
        "policy_kwargs of the sb3_kwta/PuddleWorld-v0 entry of sarsa.yml: unknown key(s) bogus for KWTAPolicy; "
        "allowed: bias, code, hidden_lr_scale, high, ",
    ),
    (
        {"env_kwargs": {"max_steps": 0}},
        "bad env_kwargs for sb3_kwta/PuddleWorld-v0: max_steps must be an integer >= 1, got 0",
    ),
    (
        {"env_kwargs": {"colour": "red"}},
        "bad env_kwargs for sb3_kwta/PuddleWorld-v0: PuddleWorldEnv.__init__() got an unexpected keyword argument 'colour'",
    ),
    ({"n_envs": 0}, "n_envs must be an integer >= 1, got 0"),
    ({"n_timesteps": -5}, "n_timesteps must be a number >= 1, got -5"),
    (
        {"callback": ["sb3_kwta.callbacks.Nope"]},
        "cannot import callback 'sb3_kwta.callbacks.Nope': module 'sb3_kwta.callbacks' has no attribute 'Nope'",
    ),
    (
        {"callback": [{"sb3_kwta.callbacks.MountainCarEpsilon": {"decai": 0.9}}]},
        "bad arguments for callback sb3_kwta.callbacks.MountainCarEpsilon: MountainCarEpsilon.__init__() got an unexpected keyword argument 'decai'",
    ),
]


@pytest.mark.parametrize(("change", "message"), YAML_ERRORS, ids=[next(iter(c)) for c, _ in YAML_ERRORS])
def test_a_bad_yaml_entry_gives_a_one_line_error_from_the_cli(tmp_path, capsys, change, message):
    from sb3_kwta.paper.cli import main

    (tmp_path / "sarsa.yml").write_text(yaml.safe_dump({"sb3_kwta/PuddleWorld-v0": {**ENTRY, **change}}))
    argv = ["train", "--hyperparams-dir", str(tmp_path), "--out", str(tmp_path / "run"), "--no-eval", "--no-progress"]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sb3-kwta: error: {message}") and "Traceback" not in err


@pytest.mark.parametrize("log_interval", [0, -1, 2.5, "10", True])
def test_a_bad_log_interval_is_refused_before_any_step(log_interval):
    model = sarsa()
    with pytest.raises(ValueError, match=r"^log_interval must be an integer >= 1 \(episodes\) or None \(never\), got "):
        model.learn(10, log_interval=log_interval)
    assert model.num_timesteps == 0
    model.learn(10, log_interval=None)  # None: never write the logs
    assert model.num_timesteps == 10
