"""Specification of the paper's training protocol callbacks (section 4).

The epsilon schedules and the stopping rule are driven with scripted episodes on a
minimal stand-in for a model; the interplay with a real algorithm is checked on SB3's
DQN with a three-cell corridor.
"""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import ConstantSchedule

from sb3_kwta.callbacks import (
    PAPER_EPSILON,
    PAPER_STOPPING,
    AcrobotEpsilon,
    EpisodeStatsCallback,
    FrozenTestCallback,
    MountainCarEpsilon,
    PuddleWorldEpsilon,
    StopOnConvergence,
    one_step_td_error,
    set_exploration_rate,
)
from sb3_kwta.paper.callbacks import AuthorsPuddleWorldEpsilon


class Corridor(gym.Env):
    """Cells 0..length; action 1 moves right, 0 left; the right end is the goal."""

    def __init__(self, length: int = 3, max_steps: int = 6):
        self.length = length
        self.max_steps = max_steps
        self.observation_space = gym.spaces.Box(0.0, float(length), shape=(1,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)

    def _obs(self) -> np.ndarray:
        return np.array([self.position], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.position, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        self.position = max(0, self.position + (1 if int(action) == 1 else -1))
        self.t += 1
        terminated = self.position == self.length
        truncated = not terminated and self.t >= self.max_steps
        info = {"is_success": terminated} if terminated or truncated else {}
        return self._obs(), 0.0 if terminated else -1.0, terminated, truncated, info


class CarelessCorridor(Corridor):
    """A corridor whose reset draws from NumPy's global random state."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        np.random.rand()
        return super().reset(seed=seed, options=options)


def small_dqn(**kwargs) -> DQN:
    defaults = dict(
        learning_starts=20, train_freq=4, target_update_interval=50, policy_kwargs=dict(net_arch=[16]), seed=0
    )
    return DQN("MlpPolicy", Corridor(), **{**defaults, **kwargs})


def start(callback, n_envs: int = 1) -> SimpleNamespace:
    """A stand-in model with what callbacks read, the callback initialised on it."""
    model = SimpleNamespace(
        exploration_rate=1.0,
        exploration_schedule=None,
        n_envs=n_envs,
        num_timesteps=0,
        logger=Logger(folder=None, output_formats=[]),
        get_env=lambda: None,
    )
    callback.init_callback(model)
    callback.on_training_start({}, {})
    return model


def step(callback, model, dones, infos, td_errors) -> bool:
    """One step of a scripted SARSA stream: SARSA sums the TD errors of each env's episode and
    puts the episode's statistics into the info of the step that ends it."""
    model.num_timesteps += len(dones)
    sums = model.__dict__.setdefault("td_sums", {})
    for i, (done, delta) in enumerate(zip(dones, td_errors)):
        abs_sum, signed_sum, n = sums.get(i, (0.0, 0.0, 0))
        sums[i] = (abs_sum + abs(delta), signed_sum + delta, n + 1)
        if done:
            abs_sum, signed_sum, n = sums.pop(i)
            infos[i] = {**infos[i], "td_error": abs_sum / n, "td_error_signed": signed_sum / n, "td_error_steps": n}
    callback.update_locals({"dones": np.array(dones), "infos": infos, "td_errors": np.array(td_errors, dtype=float)})
    return callback.on_step()


def episode(callback, model, mean_abs_td: float = 0.5, success: bool = False, length: int = 4) -> bool:
    """One episode of a single env whose |delta| is mean_abs_td at every step (signs alternate)."""
    for t in range(length):
        done = t == length - 1
        info = {"is_success": success} if done else {}
        keep_going = step(callback, model, [done], [info], [mean_abs_td * (-1) ** t])
    return keep_going


# --- set_exploration_rate -------------------------------------------------------------


def test_set_exploration_rate_sets_rate_and_a_constant_schedule():
    model = SimpleNamespace(exploration_rate=1.0, exploration_schedule=None)
    set_exploration_rate(model, 0.25)
    assert model.exploration_rate == 0.25
    assert isinstance(model.exploration_schedule, ConstantSchedule)
    assert model.exploration_schedule(0.0) == model.exploration_schedule(1.0) == 0.25


# --- EpisodeStatsCallback -------------------------------------------------------------


class Recorder(EpisodeStatsCallback):
    def __init__(self):
        super().__init__()
        self.ended = []

    def _on_episode_end(self, env_index, mean_abs_td, reached_goal, length):
        self.ended.append((env_index, mean_abs_td, reached_goal, length))


def test_episode_stats_are_kept_per_env_and_restart_after_each_episode():
    recorder = Recorder()
    model = start(recorder, n_envs=2)
    step(recorder, model, [False, False], [{}, {}], [1.0, -0.2])
    step(recorder, model, [True, False], [{"is_success": True}, {}], [-3.0, 0.4])
    step(recorder, model, [True, True], [{}, {"is_success": False}], [0.5, -0.6])
    assert recorder.ended == [
        (0, pytest.approx(2.0), True, 2),
        (0, pytest.approx(0.5), False, 1),
        (1, pytest.approx(0.4), False, 3),
    ]
    assert recorder.n_episodes == 3


def test_episode_stats_with_sarsa_need_only_the_steps_that_end_episodes():
    """SARSA's compiled engine calls episode-level callbacks only when an episode ends."""
    recorder = Recorder()
    start(recorder)
    info = {"is_success": True, "td_error": 0.7, "td_error_signed": -0.1, "td_error_steps": 9}
    recorder.update_locals({"dones": np.array([True]), "infos": [info], "td_errors": np.array([0.3])})
    recorder.on_step()
    assert recorder.ended == [(0, pytest.approx(0.7), True, 9)]
    assert EpisodeStatsCallback.episode_level


# --- PuddleWorldEpsilon ---------------------------------------------------------------


def test_puddle_world_epsilon_stays_at_0_1_while_episodes_have_mean_td_above_0_2():
    schedule = PuddleWorldEpsilon()
    model = start(schedule)
    for _ in range(5):
        episode(schedule, model, mean_abs_td=0.5, success=True)
    assert schedule.epsilon == model.exploration_rate == 0.1
    assert not schedule.decay_started


def test_puddle_world_epsilon_decays_from_the_crossing_episode_on_each_goal_reached():
    schedule = PuddleWorldEpsilon()
    model = start(schedule)
    for _ in range(5):
        episode(schedule, model, mean_abs_td=0.5, success=True)
    episode(schedule, model, mean_abs_td=0.15, success=True)
    assert model.exploration_rate == pytest.approx(0.1 * 0.999)
    for _ in range(10):
        episode(schedule, model, mean_abs_td=0.15, success=True)
    assert model.exploration_rate == pytest.approx(0.1 * 0.999**11)


def test_puddle_world_decay_phase_is_permanent_and_only_goals_decay():
    schedule = PuddleWorldEpsilon()
    model = start(schedule)
    episode(schedule, model, mean_abs_td=0.1, success=False)
    assert schedule.decay_started and model.exploration_rate == 0.1
    episode(schedule, model, mean_abs_td=0.9, success=True)
    episode(schedule, model, mean_abs_td=0.9, success=False)
    assert model.exploration_rate == pytest.approx(0.1 * 0.999)


def test_puddle_world_crossing_episode_does_not_decay_when_told_so():
    schedule = PuddleWorldEpsilon(decay_on_crossing_episode=False)
    model = start(schedule)
    episode(schedule, model, mean_abs_td=0.1, success=True)
    assert model.exploration_rate == 0.1
    episode(schedule, model, mean_abs_td=0.1, success=True)
    assert model.exploration_rate == pytest.approx(0.1 * 0.999)


# --- MountainCarEpsilon ---------------------------------------------------------------


@pytest.mark.parametrize("n_episodes", [1, 100, 1000])
def test_mountain_car_epsilon_after_n_episodes_is_0_1_times_0_99_to_the_n_down_to_1e_4(n_episodes):
    schedule = MountainCarEpsilon()
    model = start(schedule)
    for i in range(n_episodes):
        episode(schedule, model, success=i % 2 == 0, length=1)
    assert model.exploration_rate == pytest.approx(max(0.1 * 0.99**n_episodes, 1e-4))


def test_two_envs_ending_on_the_same_step_are_two_episodes():
    schedule = MountainCarEpsilon()
    model = start(schedule, n_envs=2)
    step(schedule, model, [True, True], [{}, {}], [0.0, 0.0])
    assert schedule.n_episodes == 2
    assert model.exploration_rate == pytest.approx(0.1 * 0.99**2)


# --- AcrobotEpsilon -------------------------------------------------------------------


def test_acrobot_epsilon_stays_at_0_05_until_the_goal_is_reached():
    schedule = AcrobotEpsilon()
    model = start(schedule)
    for _ in range(20):
        episode(schedule, model, success=False)
    assert model.exploration_rate == 0.05


def test_acrobot_epsilon_decays_at_each_goal_reached_including_the_first():
    schedule = AcrobotEpsilon()
    model = start(schedule)
    outcomes = [False, True, False, False, True, True]
    for success in outcomes:
        episode(schedule, model, success=success)
    assert model.exploration_rate == pytest.approx(0.05 * 0.999**3)


def test_acrobot_first_goal_only_starts_the_decay_when_told_so():
    schedule = AcrobotEpsilon(decay_on_first_goal=False)
    model = start(schedule)
    for _ in range(3):
        episode(schedule, model, success=True)
    assert model.exploration_rate == pytest.approx(0.05 * 0.999**2)


def test_acrobot_epsilon_stops_at_the_floor_1e_4():
    schedule = AcrobotEpsilon(decay=0.5)
    model = start(schedule)
    for _ in range(20):
        episode(schedule, model, success=True, length=1)
    assert model.exploration_rate == 1e-4


# --- all schedules --------------------------------------------------------------------


@pytest.mark.parametrize("task", sorted(PAPER_EPSILON))
def test_schedule_sets_its_epsilon_on_the_model_at_training_start_and_logs_it(task):
    schedule = PAPER_EPSILON[task]()
    model = start(schedule)
    assert model.exploration_rate == schedule.initial_epsilon
    assert model.exploration_schedule(0.5) == schedule.initial_epsilon
    assert model.logger.name_to_value["rollout/exploration_rate"] == schedule.initial_epsilon


def test_mountain_car_epsilon_overrides_dqn_linear_schedule_in_learn():
    schedule = MountainCarEpsilon()
    model = small_dqn().learn(200, callback=schedule)
    assert schedule.n_episodes > 0
    assert model.exploration_rate == schedule.epsilon == pytest.approx(0.1 * 0.99**schedule.n_episodes)
    assert model.exploration_schedule(0.0) == schedule.epsilon


# --- StopOnConvergence ----------------------------------------------------------------


def test_stop_on_convergence_stops_on_the_episode_that_completes_the_rule_and_not_before():
    stop = StopOnConvergence(td_threshold=0.05, window=3)
    model = start(stop)
    assert episode(stop, model, mean_abs_td=0.5, success=True)
    assert episode(stop, model, mean_abs_td=0.01, success=True)
    assert episode(stop, model, mean_abs_td=0.01, success=True)  # window mean 0.173
    assert episode(stop, model, mean_abs_td=0.01, success=False)  # mean 0.01, one failure
    assert episode(stop, model, mean_abs_td=0.01, success=True)
    assert episode(stop, model, mean_abs_td=0.01, success=True)
    assert not episode(stop, model, mean_abs_td=0.01, success=True)
    assert stop.converged and stop.n_episodes == 7


def test_stop_on_convergence_accepts_a_fraction_of_failures_with_min_success_rate():
    stop = StopOnConvergence(td_threshold=0.05, window=4, min_success_rate=0.75)
    model = start(stop)
    for success in [True, False, True]:
        assert episode(stop, model, mean_abs_td=0.01, success=success)
    assert not episode(stop, model, mean_abs_td=0.01, success=True)


def test_stop_on_convergence_stops_after_max_episodes_over_all_envs():
    stop = StopOnConvergence(td_threshold=0.0, max_episodes=5)
    model = start(stop, n_envs=2)
    assert step(stop, model, [True, True], [{}, {}], [1.0, 1.0])
    assert step(stop, model, [True, True], [{}, {}], [1.0, 1.0])
    assert not step(stop, model, [True, True], [{}, {}], [1.0, 1.0])
    assert stop.stop_reason == "max_episodes" and not stop.converged


def test_stop_on_convergence_paper_presets():
    assert PAPER_STOPPING["puddle_world"] == {"td_threshold": 0.01, "max_episodes": 44_100}
    acrobot = StopOnConvergence.paper("acrobot", window=10)
    assert (acrobot.td_threshold, acrobot.max_episodes, acrobot.window) == (0.05, 200_000, 10)
    assert StopOnConvergence.paper("mountain_car").max_episodes == 200_000


def test_stop_on_convergence_stops_dqn_from_its_recomputed_td_errors():
    stop = StopOnConvergence(td_threshold=np.inf, window=1, min_success_rate=0.0)
    model = small_dqn().learn(500, callback=stop)
    assert stop.n_episodes == 1 and stop.converged
    assert model.num_timesteps <= 6


# --- one_step_td_error (DQN) ----------------------------------------------------------


def q_values(model: DQN, network, position: float) -> np.ndarray:
    with th.no_grad():
        return network(th.tensor([[position]], dtype=th.float32))[0].numpy()


def test_dqn_td_error_does_not_bootstrap_at_a_termination():
    model = small_dqn(gamma=0.9)
    infos = [{"terminal_observation": np.array([3.0], np.float32), "TimeLimit.truncated": False}]
    delta = one_step_td_error(
        model.policy, np.array([[2.0]]), np.array([1]), np.array([0.0]), np.array([[0.0]]), np.array([True]), infos, 0.9
    )
    assert delta[0] == pytest.approx(0.0 - q_values(model, model.q_net, 2.0)[1], abs=1e-6)


def test_dqn_td_error_bootstraps_from_the_terminal_observation_after_a_truncation():
    model = small_dqn(gamma=0.9)
    infos = [{"terminal_observation": np.array([1.0], np.float32), "TimeLimit.truncated": True}]
    delta = one_step_td_error(
        model.policy,
        np.array([[2.0]]),
        np.array([0]),
        np.array([-1.0]),
        np.array([[0.0]]),
        np.array([True]),
        infos,
        0.9,
        next_q_net=model.q_net_target,
    )
    expected = -1.0 + 0.9 * q_values(model, model.q_net_target, 1.0).max() - q_values(model, model.q_net, 2.0)[0]
    assert delta[0] == pytest.approx(expected, abs=1e-6)


# --- FrozenTestCallback ---------------------------------------------------------------


def test_frozen_test_phase_leaves_weights_and_random_states_bitwise_unchanged():
    model = small_dqn().learn(100)
    tester = FrozenTestCallback(CarelessCorridor(), n_test_episodes=3)
    tester.init_callback(model)
    weights = {name: value.clone() for name, value in model.policy.state_dict().items()}
    np_state, torch_state = np.random.get_state(), th.get_rng_state()
    rows = tester.run_test_phase()
    assert len(rows) == 3
    assert all(th.equal(value, weights[name]) for name, value in model.policy.state_dict().items())
    assert all(a is b or np.array_equal(a, b) for a, b in zip(np.random.get_state(), np_state))
    assert th.equal(th.get_rng_state(), torch_state)


def test_frozen_test_records_n_test_episodes_every_eval_every_episodes():
    tester = FrozenTestCallback(Corridor(), eval_every_episodes=2, n_test_episodes=3)
    small_dqn().learn(150, callback=tester)
    assert tester.n_episodes >= 4
    assert len(tester.results) == 3 * (tester.n_episodes // 2)
    assert [row["episodes"] for row in tester.results[::3]] == list(range(2, tester.n_episodes + 1, 2))
    assert set(tester.results[0]) == {"episodes", "timesteps", "mean_abs_td", "steps", "return", "success"}


def test_frozen_test_phases_do_not_change_the_training_run_even_if_the_test_env_draws_global_randomness():
    plain = small_dqn().learn(150)
    tester = FrozenTestCallback(CarelessCorridor(), eval_every_episodes=2, n_test_episodes=2)
    tested = small_dqn().learn(150, callback=tester)
    assert tester.results
    assert all(th.equal(a, b) for a, b in zip(plain.policy.state_dict().values(), tested.policy.state_dict().values()))


def test_frozen_test_row_matches_a_greedy_episode_and_its_sarsa_error():
    model = small_dqn().learn(100)
    tester = FrozenTestCallback(Corridor(max_steps=4))
    tester.init_callback(model)
    (row,) = tester.run_test_phase()
    env, position, deltas, rewards = Corridor(max_steps=4), 0.0, [], []
    env.reset()
    for _ in range(4):
        q = q_values(model, model.q_net, position)
        action = int(q.argmax())
        obs, reward, terminated, truncated, _ = env.step(action)
        bootstrap = 0.0 if terminated else model.gamma * q_values(model, model.q_net, float(obs[0])).max()
        deltas.append(abs(reward + bootstrap - q[action]))
        rewards.append(reward)
        position = float(obs[0])
        if terminated or truncated:
            break
    assert row["steps"] == len(deltas) and row["return"] == sum(rewards)
    assert row["mean_abs_td"] == pytest.approx(np.mean(deltas), abs=1e-5)
    assert row["success"] == terminated
    assert model.logger.name_to_value["test/ep_len_mean"] == len(deltas)


# --- with sb3_kwta.SARSA ----------------------------------------------------------------


def test_paper_callbacks_run_together_with_sarsa_on_two_puddle_world_envs():
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_kwta.envs import PuddleWorldEnv
    from sb3_kwta.sarsa import SARSA

    env = make_vec_env(PuddleWorldEnv, n_envs=2, seed=0, env_kwargs=dict(max_steps=10))
    model = SARSA("KWTAPolicy", env, policy_kwargs=dict(n_hidden=20, n_bins=4), seed=0)
    schedule = PuddleWorldEpsilon(td_threshold=np.inf)  # decay phase from the first episode
    stop = StopOnConvergence(td_threshold=0.0, max_episodes=9)
    tester = FrozenTestCallback(PuddleWorldEnv(max_steps=10), eval_every_episodes=4, n_test_episodes=2)
    model.learn(1000, callback=CallbackList([schedule, stop, tester]))
    assert stop.stop_reason == "max_episodes" and 9 <= stop.n_episodes <= 10
    assert model.exploration_rate == schedule.epsilon
    assert schedule.epsilon == pytest.approx(0.1 * 0.999 ** sum(model.ep_success_buffer))
    assert len(tester.results) == 2 * (tester.n_episodes // 4)


# --- AuthorsPuddleWorldEpsilon (the authors' Matlab rule) -----------------------------


def scripted_episode(callback, model, deltas, success: bool, info_extra: dict | None = None) -> bool:
    """One single-env episode whose per-step TD errors are ``deltas`` (signed)."""
    for t, delta in enumerate(deltas):
        done = t == len(deltas) - 1
        info = {"is_success": success, **(info_extra or {})} if done else {}
        keep_going = step(callback, model, [done], [info], [delta])
    return keep_going


def test_authors_epsilon_uses_the_signed_running_mean_over_all_steps_so_far():
    schedule = AuthorsPuddleWorldEpsilon(start_after=1)
    model = start(schedule)
    # n=1: not after episode 1 -> x1.01, clipped to the ceiling 0.1
    scripted_episode(schedule, model, [-1.0, -0.5], success=True)
    assert model.exploration_rate == 0.1
    # n=2: m = (-1.5 + 0.6) / 4 = -0.225, |m| >= 0.2 -> x1.01 -> 0.1
    scripted_episode(schedule, model, [0.3, 0.3], success=True)
    assert schedule.running_mean_td == pytest.approx(-0.225)
    assert model.exploration_rate == 0.1
    # n=3: m = (-0.9 + 0.8) / 5 = -0.02 -> x0.999, although this episode's mean |delta| is 0.8
    scripted_episode(schedule, model, [0.8], success=True)
    assert schedule.running_mean_td == pytest.approx(-0.02)
    assert model.exploration_rate == pytest.approx(0.0999)
    # n=4: goal missed -> x1.01: 0.0999 * 1.01 = 0.100899, clipped to 0.1
    scripted_episode(schedule, model, [0.0], success=False)
    assert model.exploration_rate == 0.1
    # n=5: m = -0.1 / 7 -> x0.999
    scripted_episode(schedule, model, [0.0], success=True)
    assert schedule.running_mean_td == pytest.approx(-0.1 / 7)
    assert model.exploration_rate == pytest.approx(0.0999)
    assert schedule.n_decays == 2


def test_authors_epsilon_never_decays_until_after_episode_500():
    schedule = AuthorsPuddleWorldEpsilon()
    model = start(schedule)
    for _ in range(500):
        scripted_episode(schedule, model, [0.0], success=True)
    assert model.exploration_rate == 0.1 and schedule.n_decays == 0
    scripted_episode(schedule, model, [0.0], success=True)  # episode 501
    assert model.exploration_rate == pytest.approx(0.0999)


def test_authors_epsilon_rises_by_1_percent_per_failure_up_to_0_1():
    schedule = AuthorsPuddleWorldEpsilon(start_after=0)
    model = start(schedule)
    for _ in range(20):
        scripted_episode(schedule, model, [0.0], success=True)
    assert model.exploration_rate == pytest.approx(0.1 * 0.999**20)  # 0.09802
    scripted_episode(schedule, model, [0.0], success=False)
    assert model.exploration_rate == pytest.approx(0.1 * 0.999**20 * 1.01)  # 0.09900
    scripted_episode(schedule, model, [0.0], success=False)
    assert model.exploration_rate == pytest.approx(0.1 * 0.999**20 * 1.01**2)  # 0.099989
    scripted_episode(schedule, model, [0.0], success=False)
    assert model.exploration_rate == 0.1  # 0.099989 * 1.01 > 0.1: clipped


def test_authors_epsilon_is_bounded_below_by_0_001():
    schedule = AuthorsPuddleWorldEpsilon(start_after=0)
    model = start(schedule)
    # 0.1 * 0.999**5000 = 6.7e-4 < 0.001
    for _ in range(5000):
        scripted_episode(schedule, model, [0.0], success=True)
    assert model.exploration_rate == 0.001


def test_authors_epsilon_sums_the_signed_errors_itself_with_dqn():
    recorder, schedule = Recorder(), AuthorsPuddleWorldEpsilon(start_after=0)
    model = small_dqn()
    model.learn(300, callback=[recorder, schedule])
    assert recorder.ended and schedule.n_td_steps == sum(length for *_, length in recorder.ended)
    assert np.isfinite(schedule.running_mean_td)
    assert schedule.n_episodes == len(recorder.ended)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"floor": 0.2, "ceiling": 0.1}, "floor"),
        ({"decay": 1.5}, "decay"),
        ({"growth": 0.9}, "growth"),
        ({"start_after": -1}, "start_after"),
        ({"ceiling": 2.0}, "ceiling"),
        ({"td_threshold": 0.0}, "td_threshold"),
    ],
)
def test_authors_epsilon_rejects_bad_arguments_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        AuthorsPuddleWorldEpsilon(**kwargs)


def test_paper_puddle_world_epsilon_with_a_floor_stops_at_it():
    schedule = PuddleWorldEpsilon(floor=0.001)
    model = start(schedule)
    # decay starts at the first episode (|delta| 0.1 < 0.2); 0.1 * 0.999**4700 = 9.1e-4 < 0.001
    for _ in range(4700):
        episode(schedule, model, mean_abs_td=0.1, success=True, length=1)
    assert model.exploration_rate == 0.001


def test_authors_epsilon_running_mean_is_the_mean_of_every_training_steps_delta_with_sarsa():
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_kwta import SARSA

    class Capture(BaseCallback):
        def __init__(self):
            super().__init__()
            self.episode, self.finished = [], []

        def _on_step(self) -> bool:
            self.episode.extend(np.asarray(self.locals["td_errors"]).tolist())
            if self.locals["dones"][0]:
                self.finished.extend(self.episode)
                self.episode = []
            return True

    capture, schedule = Capture(), AuthorsPuddleWorldEpsilon()
    model = SARSA(
        "KWTAPolicy", gym.make("sb3_kwta/PuddleWorld-v0"), policy_kwargs=dict(net="kwta", n_hidden=20), seed=0
    )
    model.learn(1500, callback=[capture, schedule])
    assert schedule.n_td_steps == len(capture.finished) > 0
    assert schedule.signed_td_sum == pytest.approx(sum(capture.finished), rel=1e-6)
