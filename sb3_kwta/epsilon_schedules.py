"""The paper's epsilon schedules, one callback per task (section 4): :class:`PuddleWorldEpsilon`,
:class:`MountainCarEpsilon`, :class:`AcrobotEpsilon` (importable from :mod:`sb3_kwta.callbacks`
too, as the zoo files name them).
"""

from __future__ import annotations

from sb3_kwta.episode_stats import EpisodeStatsCallback, set_exploration_rate


class EpsilonScheduleCallback(EpisodeStatsCallback):
    """
    Base class of the paper's epsilon schedules.

    :attr:`epsilon` is the current value. It is written to the model at the start of
    every ``learn()`` (so the algorithm's own schedule, e.g. DQN's linear one, never
    acts) and whenever it changes, through :func:`set_exploration_rate`, and it is
    logged as ``rollout/exploration_rate``.

    :param initial_epsilon: epsilon at the start of training
    :param decay: factor applied at each decay event
    :param floor: lower bound of epsilon
    :param verbose: verbosity level
    """

    def __init__(self, initial_epsilon: float, decay: float, floor: float, verbose: int = 0):
        super().__init__(verbose=verbose)
        self.initial_epsilon = initial_epsilon
        self.decay = decay
        self.floor = floor
        self.epsilon = max(initial_epsilon, floor)

    def _on_training_start(self) -> None:
        set_exploration_rate(self.model, self.epsilon)
        self.logger.record("rollout/exploration_rate", self.epsilon)

    def _decay_epsilon(self) -> None:
        self.epsilon = max(self.epsilon * self.decay, self.floor)
        set_exploration_rate(self.model, self.epsilon)

    def _after_step(self) -> bool:
        self.logger.record("rollout/exploration_rate", self.epsilon)
        return True


class PuddleWorldEpsilon(EpsilonScheduleCallback):
    """
    Puddle world: "epsilon was set to ... 0.1, and it remained at this value for much of
    the learning process. Once the average magnitude of delta over an episode fell below
    0.2, the value of epsilon was reduced by 0.1% each time the goal location was reached."

    Choices where the paper is silent:

    - the decay phase, once entered, is permanent (:attr:`decay_started`);
    - the episode whose mean ``|delta|`` first falls below ``td_threshold`` already
      decays epsilon if it reached the goal (``decay_on_crossing_episode=True``).

    The authors' Matlab code differs (:class:`AuthorsPuddleWorldEpsilon`): after episode
    500 it multiplies by 0.999 when the running mean of the *signed* delta over all
    training steps so far is below 0.2 in magnitude and the episode reached the goal,
    by 1.01 otherwise, and bounds epsilon to ``[0.001, 0.1]``. ``floor=0.001`` gives the
    paper's rule with the code's lower bound (the ablation's ``epsilon_floor``).

    :param initial_epsilon: epsilon before the decay phase (paper: 0.1)
    :param td_threshold: mean ``|delta|`` of an episode that starts the decay phase (paper: 0.2)
    :param decay: factor per goal reached in the decay phase (paper: 0.999, "0.1%")
    :param floor: lower bound of epsilon (the paper names none)
    :param decay_on_crossing_episode: whether the episode that starts the decay phase
        counts as a goal reached in it
    :param verbose: verbosity level
    """

    def __init__(
        self,
        initial_epsilon: float = 0.1,
        td_threshold: float = 0.2,
        decay: float = 0.999,
        floor: float = 0.0,
        decay_on_crossing_episode: bool = True,
        verbose: int = 0,
    ):
        super().__init__(initial_epsilon=initial_epsilon, decay=decay, floor=floor, verbose=verbose)
        self.td_threshold = td_threshold
        self.decay_on_crossing_episode = decay_on_crossing_episode
        self.decay_started = False

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        crossing = False
        if not self.decay_started and mean_abs_td < self.td_threshold:
            self.decay_started = crossing = True
            if self.verbose >= 1:
                print(f"PuddleWorldEpsilon: decay phase starts at episode {self.n_episodes}")
        if self.decay_started and reached_goal and (self.decay_on_crossing_episode or not crossing):
            self._decay_epsilon()


class MountainCarEpsilon(EpsilonScheduleCallback):
    """
    Mountain car: "epsilon was initialized to 0.1 and it was decreased by 1% after each
    episode until reaching a value of 0.0001". Every episode counts, reached or not.

    :param initial_epsilon: epsilon at the start (paper: 0.1)
    :param decay: factor per episode (paper: 0.99)
    :param floor: lower bound (paper: 0.0001)
    :param verbose: verbosity level
    """

    uses_td_error = False

    def __init__(self, initial_epsilon: float = 0.1, decay: float = 0.99, floor: float = 1e-4, verbose: int = 0):
        super().__init__(initial_epsilon=initial_epsilon, decay=decay, floor=floor, verbose=verbose)

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        self._decay_epsilon()


class AcrobotEpsilon(EpsilonScheduleCallback):
    """
    Acrobot: "epsilon is set to ... 0.05. When the agent first reaches the goal, the value
    of epsilon starts to decrease, being reduced by 0.1% each time the goal location is
    reached ... approaches to lower bound of 0.0001".

    Choice where the paper is ambiguous: the first goal reached already decays epsilon
    ("reduced ... each time the goal location is reached" includes the first time), so
    after ``n`` successes epsilon is ``max(0.05 * 0.999**n, 0.0001)``. With
    ``decay_on_first_goal=False`` the first success only starts the decay and the
    second one is the first reduction. Failed episodes never change epsilon.

    :param initial_epsilon: epsilon until the goal is first reached (paper: 0.05)
    :param decay: factor per goal reached (paper: 0.999)
    :param floor: lower bound (paper: 0.0001)
    :param decay_on_first_goal: whether the first success itself decays epsilon
    :param verbose: verbosity level
    """

    uses_td_error = False

    def __init__(
        self,
        initial_epsilon: float = 0.05,
        decay: float = 0.999,
        floor: float = 1e-4,
        decay_on_first_goal: bool = True,
        verbose: int = 0,
    ):
        super().__init__(initial_epsilon=initial_epsilon, decay=decay, floor=floor, verbose=verbose)
        self.decay_on_first_goal = decay_on_first_goal
        self.n_goals_reached = 0

    def _on_episode_end(self, env_index: int, mean_abs_td: float, reached_goal: bool, length: int) -> None:
        if not reached_goal:
            return
        self.n_goals_reached += 1
        if self.decay_on_first_goal or self.n_goals_reached > 1:
            self._decay_epsilon()


#: The paper's epsilon schedule per task (defaults of each class are the paper's values).
PAPER_EPSILON: dict[str, type[EpsilonScheduleCallback]] = {
    "puddle_world": PuddleWorldEpsilon,
    "mountain_car": MountainCarEpsilon,
    "acrobot": AcrobotEpsilon,
}
