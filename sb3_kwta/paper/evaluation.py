"""The paper's evaluation of trained agents (section "Results and discussions").

Puddle world (:func:`evaluate_puddle_world`): "we froze the connection weights ... and
we sequentially produced an episode for each possible starting location, except for
locations inside of the puddles. The reward accumulated over each episode was
recorded, and, for each episode that ended at the goal location, we calculated the
sum squared deviation of these accumulated reward values from that produced by an
optimal agent". The greedy policy (no exploration) is followed from every grid start
outside the puddles and the goal, for at most T steps. Reported:

- ``success_rate``: fraction of those episodes that reach the goal;
- ``mse``: mean over successful episodes of ``(G - G*)^2``, where ``G`` is the
  episode's *undiscounted* return (the paper's "accumulated reward") and ``G*`` the
  undiscounted return of the exact optimal agent from the same start (value
  iteration, :mod:`sb3_kwta.paper.optimum`, with the agent's gamma);
- ``mse_discounted``: the same with discounted returns, for reference.

The authors' Matlab code scores differently (discounted returns, a tabular-SARSA reference,
the MSE over all 441 cells, 83 moves, a goal test that misses arrivals from below):
:func:`authors_scoring` reproduces it beside the paper's text, with
:func:`tabular_sarsa_reference` for its reference agent (see the comment above
:data:`AUTHORS_EVAL_MOVES`).

Mountain car and acrobot (:func:`evaluate_frozen`): test episodes with frozen
weights and no exploration; mean ``|delta|`` (SARSA's error with the greedy next
action) and steps to the goal, the paper's test rows. :func:`compare_mountain_car_values`
compares the learned ``max_a Q`` with the tabular optimum of
:mod:`sb3_kwta.paper.mountain_car_optimum`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta.callbacks import one_step_td_error
from sb3_kwta.envs.puddle_world import PuddleWorldEnv
from sb3_kwta.paper.mountain_car_optimum import (
    MountainCarOptimum,
    mountain_car_optimum,
)
from sb3_kwta.paper.optimum import PuddleOptimum, puddle_world_optimum

#: An agent: an SB3 model with ``policy.q_net`` or a function from observations
#: (N, obs_dim) to greedy actions (N,).
Agent = Any


def q_values(model: Any, obs: np.ndarray) -> np.ndarray:
    """Q values of a batch of observations under the model's frozen online network."""
    policy = model.policy
    was_training = policy.training
    policy.set_training_mode(False)
    try:
        with th.no_grad():
            return policy.q_net(th.as_tensor(np.asarray(obs, dtype=np.float32))).cpu().numpy()
    finally:
        policy.set_training_mode(was_training)


def greedy_actions(agent: Agent, obs: np.ndarray) -> np.ndarray:
    """Greedy actions of ``agent`` at a batch of observations (arg max Q, lowest index on ties)."""
    if callable(agent) and not hasattr(agent, "policy"):
        return np.asarray(agent(obs), dtype=np.int64).reshape(-1)
    return q_values(agent, obs).argmax(axis=1)


def optimal_puddle_agent(optimum: PuddleOptimum) -> Callable[[np.ndarray], np.ndarray]:
    """The exact optimal agent as an :data:`Agent`: the value-iteration policy at each grid cell."""
    env = optimum.env

    def act(obs: np.ndarray) -> np.ndarray:
        return np.array([optimum.policy[env.cell_of(float(x), float(y))] for x, y in obs], dtype=np.int64)

    return act


def puddle_world_starts(env: PuddleWorldEnv) -> list[tuple[int, int]]:
    """Every grid cell outside the goal and outside the puddles (the paper's test starts)."""
    return [c for c in env.grid_cells() if not env.is_goal_cell(c) and not env.is_in_puddle(*env.position_of(c))]


def evaluate_puddle_world(
    agent: Agent,
    env_kwargs: dict[str, Any] | None = None,
    gamma: float | None = None,
    optimum: PuddleOptimum | None = None,
) -> dict[str, Any]:
    """The paper's puddle-world evaluation of a frozen greedy agent (see the module doc).

    All starts are simulated together (one batched forward pass per step) with the
    environment's own noise-free :meth:`PuddleWorldEnv.transition`.

    :param agent: an SB3 model or a function ``obs -> actions``
    :param env_kwargs: the training env's arguments (layout, ``max_steps`` T, ...)
    :param gamma: discount of the optimum and of ``mse_discounted`` (default: the
        model's gamma, else 0.99)
    :param optimum: a precomputed optimum for the same env and gamma
    :return: ``success_rate``, ``mse``, ``rmse``, ``mse_discounted``, ``n_starts``,
        ``n_success``, ``mean_abs_deviation``, ``mean_return``, ``mean_optimal_return``
        and ``episodes`` (a DataFrame, one row per start)
    """
    env = PuddleWorldEnv(**dict(env_kwargs or {}))
    if gamma is None:
        gamma = float(getattr(agent, "gamma", 0.99))
    if optimum is None:
        optimum = puddle_world_optimum(env, gamma=gamma)
    starts = puddle_world_starts(env)
    n = len(starts)
    cells = list(starts)
    returns = np.zeros(n)
    disc_returns = np.zeros(n)
    steps = np.zeros(n, dtype=np.int64)
    success = np.zeros(n, dtype=bool)
    active = np.ones(n, dtype=bool)
    for t in range(env.max_steps):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        obs = np.array([env.position_of(cells[i]) for i in idx], dtype=np.float32)
        actions = greedy_actions(agent, obs)
        for i, a in zip(idx, actions):
            cells[i], reward, terminated = env.transition(cells[i], int(a))
            returns[i] += reward
            disc_returns[i] += gamma**t * reward
            steps[i] += 1
            if terminated:
                success[i], active[i] = True, False
    opt = [optimum.rollout(env.position_of(c)) for c in starts]
    opt_return = np.array([r.episode_return for r in opt])
    opt_disc = np.array([r.discounted_return for r in opt])
    dev = (returns - opt_return)[success]
    dev_disc = (disc_returns - opt_disc)[success]
    episodes = pd.DataFrame(
        {
            "x": [env.position_of(c)[0] for c in starts],
            "y": [env.position_of(c)[1] for c in starts],
            "success": success,
            "steps": steps,
            "return": returns,
            "optimal_return": opt_return,
            "optimal_steps": [r.length for r in opt],
            "discounted_return": disc_returns,
            "optimal_discounted_return": opt_disc,
        }
    )
    mse = float(np.mean(dev**2)) if dev.size else float("nan")
    return {
        "success_rate": float(success.mean()),
        "mse": mse,
        "rmse": float(np.sqrt(mse)),
        "mean_abs_deviation": float(np.mean(np.abs(dev))) if dev.size else float("nan"),
        "mse_discounted": float(np.mean(dev_disc**2)) if dev.size else float("nan"),
        "n_starts": n,
        "n_success": int(success.sum()),
        "mean_return": float(returns.mean()),
        "mean_optimal_return": float(opt_return.mean()),
        "gamma": float(gamma),
        "return_compared": "undiscounted",
        "episodes": episodes,
    }


def evaluate_frozen(
    model: Any,
    env_fn: Callable[[], Any],
    n_episodes: int = 10,
    seed: int = 12345,
) -> dict[str, Any]:
    """Test episodes with frozen weights and no exploration (the paper's test phase).

    ``n_episodes`` copies of the env run side by side, one episode each (each ends by
    itself at the goal or at the cap T). Returns the means of ``steps``, ``return``,
    ``success`` and ``mean_abs_td`` (SARSA's ``|r + gamma q(s', a') - q(s, a)|`` with
    the greedy ``a'``; ``r - q(s, a)`` at the goal), and the per-episode rows.
    """
    venv = DummyVecEnv([env_fn for _ in range(n_episodes)])
    venv.seed(seed)
    policy = model.policy
    was_training = policy.training
    policy.set_training_mode(False)
    obs = venv.reset()
    done = np.zeros(n_episodes, dtype=bool)
    steps = np.zeros(n_episodes, dtype=np.int64)
    returns = np.zeros(n_episodes)
    td_sum = np.zeros(n_episodes)
    success = np.zeros(n_episodes, dtype=bool)
    try:
        while not done.all():
            actions = greedy_actions(model, obs)
            new_obs, rewards, dones, infos = venv.step(actions)
            delta = one_step_td_error(
                policy, obs, actions, rewards, new_obs, dones, infos, model.gamma, next_q_net=policy.q_net
            )
            live = ~done
            steps[live] += 1
            returns[live] += rewards[live]
            td_sum[live] += np.abs(delta[live])
            for i in np.flatnonzero(dones & live):
                done[i] = True
                success[i] = bool(infos[i].get("is_success", False))
            obs = new_obs
    finally:
        policy.set_training_mode(was_training)
        venv.close()
    rows = pd.DataFrame({"steps": steps, "return": returns, "success": success, "mean_abs_td": td_sum / steps})
    return {
        "test_steps": float(steps.mean()),
        "test_return": float(returns.mean()),
        "test_success_rate": float(success.mean()),
        "test_td_error": float(rows["mean_abs_td"].mean()),
        "n_test_episodes": int(n_episodes),
        "episodes": rows,
    }


def compare_mountain_car_values(model: Any, optimum: MountainCarOptimum | None = None) -> dict[str, Any]:
    """Learned ``max_a Q`` against the tabular optimum on the optimum's grid.

    :return: ``value_rmse``, ``value_mae``, ``value_corr`` (Pearson), the grid's
        ``n_states`` and the learned and optimal value maps (arrays ``(n_x, n_v)``)
    """
    if optimum is None:
        optimum = mountain_car_optimum(gamma=float(model.gamma))
    states = optimum.grid_states()
    learned = q_values(model, states).max(axis=1).reshape(optimum.V.shape)
    diff = learned - optimum.V
    return {
        "value_rmse": float(np.sqrt(np.mean(diff**2))),
        "value_mae": float(np.mean(np.abs(diff))),
        "value_corr": float(np.corrcoef(learned.ravel(), optimum.V.ravel())[0, 1]),
        "n_states": int(states.shape[0]),
        "learned": learned,
        "optimal": optimum.V,
    }


# ------------------------------------------------------------ the authors' scoring
# The evaluation of the authors' 2015 Matlab code (``plotPath2Goal.m`` and
# ``Results_4_26_2015.m`` at commit a70aebe of root-master/td-sparse), next to the paper's
# text above. It differs in five ways, each reproduced here and named:
#
# 1. returns are discounted with gamma = 0.99 (``gamma**(t-1) * r`` summed);
# 2. the reference is not an optimal agent but one run of *tabular* SARSA trained with the
#    same loop (:func:`tabular_sarsa_reference`); :func:`authors_scoring` also scores
#    against the exact optimum, rolled out under the same rules;
# 3. the MSE is the mean over all 441 cells, with 0 for failed starts and for puddle cells
#    (``mse`` of the 21 x 21 error matrix), not the mean over successful starts;
# 4. an episode is capped by the loop ``while ts < 2 * (21 + 21)`` with ts from 1: at most
#    83 moves (the training cap is ``ts < 80``: 79 moves);
# 5. its goal test compares the *new* x with the *old* y (``sp1(1) == 1 && s(2) == 1``), so an
#    arrival at (1, 1) from below is missed (reward -1, the episode goes on) and a move from
#    (1, 1) that keeps x = 1 counts as reaching it. This bug exists only inside this scoring
#    (``goal_test="authors_bug"``); training always uses the true goal test.
#
# Starts: every cell outside the puddles by the code's own test, in which a point exactly on
# a puddle's edge is inside (73 puddle cells on the 21 x 21 grid; 368 starts, the goal cell
# included). Rewards are this package's environment's (the code computes the depth inside
# the puddles' rounded ends from 21 points on each semicircle; this is not reproduced).

#: Moves of one scored episode: ``ts < 2 * (21 + 21)`` with ts = 1, 2, ...
AUTHORS_EVAL_MOVES = 83
#: Moves of one training episode in the code: ``ts < 2 * (20 + 20)``.
AUTHORS_TRAIN_MOVES = 79
GOAL_TESTS = ("authors_bug", "correct")
REFERENCES = ("tabular_sarsa", "optimum")


def _check_authors_env(env: PuddleWorldEnv) -> None:
    if env.layout_name != "rafati2015" or env.grid_size != 21 or env.noise_std != 0.0:
        raise ValueError(
            "the authors' scoring is defined for their task: layout='rafati2015', step_size=0.05, noise_std=0; "
            f"got layout={env.layout_name!r}, grid_size={env.grid_size}, noise_std={env.noise_std}"
        )


def authors_puddle_cells(env: PuddleWorldEnv | None = None) -> np.ndarray:
    """(21, 21) bool, ``[i, j]`` = cell (i, j): inside a puddle by the code's own test
    (``CreatePuddle.m``: the rectangles and half-discs of the two capsules, edges included,
    in floating point on the grid ``i * 0.05``)."""
    env = env or PuddleWorldEnv()
    _check_authors_env(env)
    out = np.zeros((env.grid_size, env.grid_size), dtype=bool)
    # the code's constants and expressions, so that the float roundings at the edges agree
    radius = 0.1
    xh1, yh, xh2 = 0.3, 0.7, 0.65  # horizontal capsule: (0.3, 0.7)-(0.65, 0.7)
    xv, yv1, yv2 = 0.45, 0.4, 0.8  # vertical capsule: (0.45, 0.4)-(0.45, 0.8)
    for i, j in env.grid_cells():
        x, y = i * 0.05, j * 0.05
        horizontal = (
            (xh1 <= x <= xh2 and yh - radius <= y <= yh + radius)
            or ((x - xh1) ** 2 + (y - yh) ** 2 <= radius**2 and x < xh1)
            or ((x - xh2) ** 2 + (y - yh) ** 2 <= radius**2 and x > xh2)
        )
        vertical = (
            (xv - radius <= x <= xv + radius and yv1 <= y <= yv2)
            or ((x - xv) ** 2 + (y - yv1) ** 2 <= radius**2 and y < yv1)
            or ((x - xv) ** 2 + (y - yv2) ** 2 <= radius**2 and y > yv2)
        )
        out[i, j] = horizontal or vertical
    return out


def authors_rollouts(
    policy: Callable[[np.ndarray], np.ndarray],
    env: PuddleWorldEnv | None = None,
    gamma: float = 0.99,
    max_moves: int = AUTHORS_EVAL_MOVES,
    goal_test: str = "authors_bug",
) -> dict[str, np.ndarray]:
    """One greedy episode from every non-puddle cell (:func:`authors_puddle_cells`), scored as
    the authors' ``plotPath2Goal.m`` does (see the comment above this function).

    :param policy: observations ``(N, 2)`` -> actions ``(N,)``
    :param env: the task (default: the paper's); only its grid, moves and rewards are used
    :param gamma: discount of the returns (code: 0.99)
    :param max_moves: moves per episode (code: 83)
    :param goal_test: ``"authors_bug"`` (the code's: new x against old y) or ``"correct"``
    :return: ``(21, 21)`` arrays ``discounted_return``, ``reached``, ``moves`` and ``start``
        (True where a start was scored); puddle cells hold 0 / False
    """
    if goal_test not in GOAL_TESTS:
        raise ValueError(f"goal_test must be one of {GOAL_TESTS}, got {goal_test!r}")
    if isinstance(max_moves, bool) or not isinstance(max_moves, (int, np.integer)) or max_moves < 1:
        raise ValueError(f"max_moves must be an integer >= 1, got {max_moves!r}")
    env = env or PuddleWorldEnv()
    _check_authors_env(env)
    g = env.grid_size
    start = ~authors_puddle_cells(env)
    cells = [c for c in env.grid_cells() if start[c]]
    disc = np.zeros(len(cells))
    reached = np.zeros(len(cells), dtype=bool)
    moves = np.zeros(len(cells), dtype=np.int64)
    current = list(cells)
    goal = (g - 1, g - 1)
    for t in range(max_moves):
        idx = np.flatnonzero(~reached)
        if idx.size == 0:
            break
        obs = np.array([env.position_of(current[n]) for n in idx], dtype=np.float32)
        for n, a in zip(idx, np.asarray(policy(obs)).reshape(-1)):
            old = current[n]
            new, _, _ = env.transition(old, int(a))
            hit_wall = new == old
            if goal_test == "authors_bug":
                arrived = new[0] == g - 1 and old[1] == g - 1
            else:
                arrived = new == goal
            if arrived:
                reward = env.GOAL_REWARD
            elif new == goal:  # the missed arrival: (1, 1) is neither puddle nor goal to the code
                reward = env.WALL_REWARD if hit_wall else env.STEP_REWARD
            else:
                reward = env.reward_at(*env.position_of(new), hit_wall)
            disc[n] += gamma**t * reward
            moves[n] += 1
            reached[n] = arrived
            current[n] = new
    out = {
        k: np.zeros((g, g), dtype=v.dtype)
        for k, v in (("discounted_return", disc), ("reached", reached), ("moves", moves))
    }
    for n, c in enumerate(cells):
        out["discounted_return"][c], out["reached"][c], out["moves"][c] = disc[n], reached[n], moves[n]
    out["start"] = start
    return out


@dataclass
class TabularReference:
    """The authors' reference agent: a Q table trained by tabular SARSA with their loop."""

    Q: np.ndarray  #: (441, 4) action values, flat cell index ``i * 21 + j``
    episodes: int  #: training episodes run
    converged: bool  #: whether the code's convergence rule stopped training
    seed: int
    epsilon: float  #: epsilon at the end

    def policy(self, env: PuddleWorldEnv) -> Callable[[np.ndarray], np.ndarray]:
        """The greedy policy (first maximum, as Matlab's ``max``) as an observation -> action map."""
        g = env.grid_size

        def act(obs: np.ndarray) -> np.ndarray:
            flat = [i * g + j for i, j in (env.cell_of(float(x), float(y)) for x, y in obs)]
            return self.Q[flat].argmax(axis=1)

        return act

    def save(self, path: str | Path) -> None:
        np.savez(path, Q=self.Q, episodes=self.episodes, converged=self.converged, seed=self.seed, epsilon=self.epsilon)

    @classmethod
    def load(cls, path: str | Path) -> TabularReference:
        with np.load(path) as data:
            return cls(
                Q=data["Q"],
                episodes=int(data["episodes"]),
                converged=bool(data["converged"]),
                seed=int(data["seed"]),
                epsilon=float(data["epsilon"]),
            )


def tabular_sarsa_reference(
    env: PuddleWorldEnv | None = None,
    seed: int = 0,
    max_episodes: int = 44_100,
    alpha: float = 0.4,
    gamma: float = 0.99,
    max_moves: int = AUTHORS_TRAIN_MOVES,
) -> TabularReference:
    """Train the authors' reference: tabular SARSA with their loop (``sarsa_gridworld_kwta.m``
    with ``functionApproximator = 'Qtable'``).

    Their loop, step for step: a start uniform over all 441 cells (the goal included: such an
    episode has no move and keeps the previous episode's "goal reached"); epsilon-greedy with a
    random action also when ``Q(s, .)`` is all zero; ``delta = r + gamma Q(s', a') - Q(s, a)``
    (``r - Q(s, a)`` at the goal, left out of the list of deltas); ``Q(s, a) += alpha delta``
    with ``Q(s, .)`` read before the previous update; at most ``max_moves`` moves; epsilon by
    :class:`sb3_kwta.paper.callbacks.AuthorsPuddleWorldEpsilon`'s rule on the running signed mean of
    the deltas; stop when more than 441 consecutive episodes had ``|mean| < 0.1`` and reached
    the goal and ``|mean| < 0.05``, or after ``max_episodes - 1`` episodes (``ei < max``).

    :param env: the task (default: the paper's); its rewards and moves are used
    :param seed: seed of the generator of starts and epsilon-greedy draws
    :param max_episodes: the code's cap ``100 * 441``
    :param alpha: the table's learning rate (code: 0.4)
    :param gamma: discount (code: 0.99)
    :param max_moves: moves per training episode (code: 79)
    """
    from sb3_kwta.paper.optimum import transition_tables

    env = env or PuddleWorldEnv()
    _check_authors_env(env)
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must lie in (0, 1], got {alpha!r}")
    next_state, reward, terminated = transition_tables(env)
    next_state, reward, terminated = next_state.tolist(), reward.tolist(), terminated.tolist()
    n_states, n_actions = len(next_state), 4
    goal = n_states - 1  # cell (20, 20)
    rng = np.random.default_rng(seed)
    Q = [[0.0] * n_actions for _ in range(n_states)]
    eps = 0.1
    delta_sum, delta_count = 0.0, 0
    n_good, reached, converged = 0, False, False
    uniforms = rng.random(1 << 16).tolist()
    pos = 0

    def draw() -> float:
        nonlocal uniforms, pos
        if pos == len(uniforms):
            uniforms, pos = rng.random(1 << 16).tolist(), 0
        pos += 1
        return uniforms[pos - 1]

    def choose(q: list[float]) -> int:
        if draw() < eps or not any(q):
            return min(int(draw() * n_actions), n_actions - 1)
        return q.index(max(q))

    episode = 1
    while episode < max_episodes and not converged:
        s = min(int(draw() * n_states), n_states - 1)
        q_s = list(Q[s])
        a = choose(q_s)
        moves = 1
        while s != goal and moves < max_moves + 1:
            s1 = next_state[s][a]
            r = reward[s][a]
            reached = terminated[s][a]
            q_s1 = list(Q[s1])
            a1 = choose(q_s1)
            if not reached:
                delta = r + gamma * q_s1[a1] - q_s[a]
                delta_sum += delta
                delta_count += 1
                Q[s][a] += alpha * delta
            else:
                Q[s][a] += alpha * (r - q_s[a])
                break
            s, a, q_s = s1, a1, q_s1
            moves += 1
        mean = delta_sum / delta_count if delta_count else float("nan")
        good = abs(mean) < 0.2 and reached
        eps = min(max(eps * (0.999 if episode > 500 and good else 1.01), 0.001), 0.1)
        n_good = n_good + 1 if (abs(mean) < 0.1 and reached) else 0
        converged = abs(mean) < 0.05 and n_good > n_states
        episode += 1
    return TabularReference(Q=np.array(Q), episodes=episode - 1, converged=converged, seed=seed, epsilon=eps)


def authors_scoring(
    agent: Agent,
    env_kwargs: dict[str, Any] | None = None,
    reference: TabularReference | None = None,
    optimum: PuddleOptimum | None = None,
    gamma: float = 0.99,
    goal_test: str = "authors_bug",
    max_moves: int = AUTHORS_EVAL_MOVES,
) -> dict[str, Any]:
    """The authors' scoring of a frozen greedy agent (see the comment above :data:`AUTHORS_EVAL_MOVES`).

    For both references (the tabular-SARSA run and the exact optimum, each rolled out under
    the same rules as the agent): ``err[i, j] = G_agent - G_ref`` at non-puddle starts the
    agent finished, 0 elsewhere; ``mse = mean(err**2)`` over all 441 cells.

    :param agent: an SB3 model or a function ``obs -> actions``
    :param env_kwargs: the training env's arguments (must be the authors' task)
    :param reference: a trained :class:`TabularReference` (default: one trained here, seed 0)
    :param optimum: the exact optimum (default: value iteration with ``gamma``)
    :param gamma: discount of the scored returns (code: 0.99)
    :param goal_test: ``"authors_bug"`` (default, the code's) or ``"correct"``
    :param max_moves: moves per scored episode (code: 83)
    :return: ``authors_success_rate`` (finished / non-puddle starts), ``authors_mse`` (tabular
        reference), ``authors_mse_optimum``, ``authors_reference_success_rate``,
        ``authors_n_starts`` and the per-cell ``authors_cells`` DataFrame
    """
    env = PuddleWorldEnv(**dict(env_kwargs or {}))
    _check_authors_env(env)
    reference = reference or tabular_sarsa_reference(env, gamma=gamma)
    optimum = optimum or puddle_world_optimum(env, gamma=gamma)

    def optimal_policy(obs: np.ndarray) -> np.ndarray:
        # at the goal cell the optimum has no action; North keeps x = 1 (reached under either test)
        return np.maximum(optimal_puddle_agent(optimum)(obs), 0)

    kwargs = dict(env=env, gamma=gamma, max_moves=max_moves, goal_test=goal_test)
    mine = authors_rollouts(lambda obs: greedy_actions(agent, obs), **kwargs)
    ref = authors_rollouts(reference.policy(env), **kwargs)
    opt = authors_rollouts(optimal_policy, **kwargs)
    start, done = mine["start"], mine["reached"]
    err_ref = np.where(done, mine["discounted_return"] - ref["discounted_return"], 0.0)
    err_opt = np.where(done, mine["discounted_return"] - opt["discounted_return"], 0.0)
    cells = pd.DataFrame(
        {
            "i": np.repeat(np.arange(env.grid_size), env.grid_size),
            "j": np.tile(np.arange(env.grid_size), env.grid_size),
            "start": start.ravel(),
            "reached": done.ravel(),
            "moves": mine["moves"].ravel(),
            "discounted_return": mine["discounted_return"].ravel(),
            "reference_discounted_return": ref["discounted_return"].ravel(),
            "optimum_discounted_return": opt["discounted_return"].ravel(),
        }
    )
    return {
        "authors_success_rate": float(done[start].mean()),
        "authors_mse": float(np.mean(err_ref**2)),
        "authors_mse_optimum": float(np.mean(err_opt**2)),
        "authors_reference_success_rate": float(ref["reached"][start].mean()),
        "authors_n_starts": int(start.sum()),
        "authors_goal_test": goal_test,
        "authors_cells": cells,
    }
