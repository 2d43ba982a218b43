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
  iteration, :mod:`sb3_kwta.analysis.optimum`, with the agent's gamma);
- ``mse_discounted``: the same with discounted returns, for reference.

Mountain car and acrobot (:func:`evaluate_frozen`): test episodes with frozen
weights and no exploration; mean ``|delta|`` (SARSA's error with the greedy next
action) and steps to the goal, the paper's test rows. :func:`compare_mountain_car_values`
compares the learned ``max_a Q`` with the tabular optimum of
:mod:`sb3_kwta.analysis.mountain_car_optimum`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta.analysis.mountain_car_optimum import MountainCarOptimum, mountain_car_optimum
from sb3_kwta.analysis.optimum import PuddleOptimum, puddle_world_optimum
from sb3_kwta.callbacks import one_step_td_error
from sb3_kwta.envs.puddle_world import PuddleWorldEnv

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
    return [
        c for c in env.grid_cells() if not env.is_goal_cell(c) and not env.is_in_puddle(*env.position_of(c))
    ]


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
            delta = one_step_td_error(policy, obs, actions, rewards, new_obs, dones, infos, model.gamma, next_q_net=policy.q_net)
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
