"""The exact puddle-world optimum against independent brute-force computations."""

import heapq
import itertools

import numpy as np
import pytest

from sb3_kwta.envs import PuddleWorldEnv
from sb3_kwta.paper.optimum import puddle_world_optimum


def mdp(env):
    """(cells, index, successor, reward, terminal) read from the env's transition, cell by cell."""
    cells = env.grid_cells()
    index = {c: k for k, c in enumerate(cells)}
    succ = np.zeros((len(cells), 4), dtype=int)
    rew = np.zeros((len(cells), 4))
    term = np.zeros((len(cells), 4), dtype=bool)
    for k, c in enumerate(cells):
        for a in range(4):
            nxt, r, t = env.transition(c, a)
            succ[k, a], rew[k, a], term[k, a] = index[nxt], r, t
    goal = np.array([env.is_goal_cell(c) for c in cells])
    return cells, succ, rew, term, goal


def dijkstra_values(env):
    """-(cheapest cost to the goal), costs = -reward >= 0, by Dijkstra backwards from the goal."""
    cells, succ, rew, term, goal = mdp(env)
    into = [[] for _ in cells]  # into[s'] = [(s, cost)]
    for s, a in itertools.product(range(len(cells)), range(4)):
        if not goal[s]:
            into[succ[s, a]].append((s, -rew[s, a]))
    dist = np.full(len(cells), np.inf)
    heap = []
    for s in np.flatnonzero(goal):
        dist[s] = 0.0
        heap.append((0.0, int(s)))
    heapq.heapify(heap)
    while heap:
        d, s = heapq.heappop(heap)
        if d > dist[s]:
            continue
        for p, cost in into[s]:
            if d + cost < dist[p]:
                dist[p] = d + cost
                heapq.heappush(heap, (d + cost, p))
    return -dist.reshape(env.grid_size, env.grid_size)


def policy_values(succ, rew, term, goal, policies, gamma):
    """Exact values of a batch of deterministic policies (k, n), solving (I - gamma P) V = r."""
    policies = np.asarray(policies)
    k, n = policies.shape
    rows = np.arange(n)
    live = ~goal & ~term[rows, policies]  # (k, n): the successor's value counts
    system = np.broadcast_to(np.eye(n), (k, n, n)).copy()
    batch, state = np.nonzero(live)
    system[batch, state, succ[state, policies[batch, state]]] -= gamma
    r = np.where(goal, 0.0, rew[rows, policies])
    return np.linalg.solve(system, r[..., None])[..., 0]


@pytest.mark.parametrize("layout", ["rafati2015", "sutton1996"])
def test_undiscounted_optimum_equals_dijkstra_shortest_paths(layout):
    env = PuddleWorldEnv(layout=layout)
    optimum = puddle_world_optimum(env, gamma=1.0)
    np.testing.assert_allclose(optimum.V, dijkstra_values(env), atol=1e-9)


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_discounted_optimum_equals_exhaustive_search_over_all_policies_on_a_3x3_grid(gamma):
    env = PuddleWorldEnv(step_size=0.5)  # cells 0, 0.5, 1 per axis; (0.5, 0.5) is in a puddle
    assert env.is_in_puddle(0.5, 0.5)
    cells, succ, rew, term, goal = mdp(env)
    free = np.flatnonzero(~goal)
    policies = np.zeros((4 ** len(free), len(cells)), dtype=int)
    policies[:, free] = list(itertools.product(range(4), repeat=len(free)))  # all 4^8 deterministic policies
    best = policy_values(succ, rew, term, goal, policies, gamma).max(axis=0)
    optimum = puddle_world_optimum(env, gamma=gamma)
    np.testing.assert_allclose(optimum.V.ravel(), best, atol=1e-9)


def test_discounted_optimum_equals_policy_iteration_on_the_full_grid():
    env = PuddleWorldEnv()
    cells, succ, rew, term, goal = mdp(env)
    gamma, pi = 0.99, np.zeros(len(cells), dtype=int)
    while True:
        v = policy_values(succ, rew, term, goal, [pi], gamma)[0]
        q = rew + np.where(term, 0.0, gamma) * v[succ]
        better = np.where(q.max(axis=1) > q[np.arange(len(cells)), pi] + 1e-12, q.argmax(axis=1), pi)
        if np.array_equal(better, pi):
            break
        pi = better
    np.testing.assert_allclose(puddle_world_optimum(env, gamma).V.ravel(), v, atol=1e-8)


def test_values_are_zero_at_the_goal_and_q_is_consistent_with_v():
    optimum = puddle_world_optimum()
    assert optimum.V[20, 20] == 0.0
    np.testing.assert_array_equal(optimum.V, optimum.Q.max(axis=2))
    assert optimum.V[0, 0] == pytest.approx(-(1 - 0.99**39) / (1 - 0.99))  # 40 moves, the last one pays 0


def test_greedy_rollout_returns_match_the_values_when_the_cap_does_not_bind():
    for gamma in (1.0, 0.99):
        optimum = puddle_world_optimum(gamma=gamma)
        for x, y in optimum.env.grid_positions():
            if optimum.env.is_goal(x, y):
                continue
            episode = optimum.rollout((x, y))
            assert episode.reached_goal and episode.length < 80
            assert episode.discounted_return == pytest.approx(optimum.value((x, y)), abs=1e-9)
            if gamma == 1.0:
                assert episode.episode_return == pytest.approx(optimum.value((x, y)), abs=1e-9)


def test_rollout_stops_at_the_episode_cap():
    optimum = puddle_world_optimum({"max_steps": 5})
    episode = optimum.rollout((0.0, 0.0))
    assert (episode.length, episode.reached_goal, episode.episode_return) == (5, False, -5.0)
    assert optimum.optimal_return((0.95, 1.0)) == 0.0


def test_optimal_agent_from_the_far_corner_takes_40_steps():
    optimum = puddle_world_optimum()
    assert optimum.optimal_return((0.0, 0.0)) == -39.0
    returns = optimum.optimal_returns()
    assert np.isnan(returns[20, 20]) and np.all(returns[~np.isnan(returns)] <= 0)


def test_optimum_rejects_noisy_environments_and_bad_gamma():
    with pytest.raises(ValueError, match="noise_std"):
        puddle_world_optimum({"noise_std": 0.01})
    with pytest.raises(ValueError, match="gamma"):
        puddle_world_optimum(gamma=0.0)
