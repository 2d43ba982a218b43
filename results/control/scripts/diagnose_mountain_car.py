"""Why does max_a Q of mountain car exceed 0, and why do greedy policies push forward?

Short SARSA runs (compiled engine) with a probe at every ``--every`` episodes on a 60 x 60
grid of (x, v): max and mean of max_a Q, the fraction of states whose greedy action is
"forward", and the effective step of one update, ``alpha * ||grad_w q(s, a)||^2`` (the
change of q(s, a) per unit of delta, to first order), with its "reach": the mean over
distant grid states s' of ``<grad q(s', a), grad q(s, a)> / ||grad q(s, a)||^2``, i.e. how
much one update at s moves q at other states. Writes one CSV row per probe.

    python results/control/scripts/diagnose_mountain_car.py --net kwta --episodes 1500 --out diag.csv
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
from stable_baselines3.common.utils import ConstantSchedule

from sb3_kwta.callbacks import EpisodeStatsCallback, MountainCarEpsilon
from sb3_kwta.envs.vec_env import make_vec_env
from sb3_kwta.sarsa import SARSA


def grid(n=60):
    xs = np.linspace(-1.2, 0.5, n, endpoint=False) + 0.85 / n
    vs = np.linspace(-0.07, 0.07, n)
    x, v = np.meshgrid(xs, vs, indexing="ij")
    return np.stack([x.ravel(), v.ravel()], 1).astype(np.float32)


def gradients(net, obs, actions):
    """grad_w q(s, a) flattened (all layers), one row per state (float64)."""
    q, cache = net.q_values_with_cache(obs)
    x = cache.x.astype(np.float64)
    rows = []
    if cache.h is None:
        for i, a in enumerate(actions):
            g = np.zeros((net.n_actions, x.shape[1]))
            g[a] = x[i]
            rows.append(np.concatenate([g.ravel(), np.eye(net.n_actions)[a] if net.b2.size else []]))
        return q, np.array(rows)
    h = cache.h.astype(np.float64)
    w2 = net.w2.astype(np.float64)
    for i, a in enumerate(actions):
        g2 = np.zeros((net.n_actions, h.shape[1]))
        g2[a] = h[i]
        e = w2[a] * h[i] * (1 - h[i])
        parts = [g2.ravel(), np.outer(e, x[i]).ravel()]
        if net.b1.size:
            parts.append(e)
        if net.b2.size:
            parts.append(np.eye(net.n_actions)[a])
        rows.append(np.concatenate(parts))
    return q, np.array(rows)


class Probe(EpisodeStatsCallback):
    uses_td_error = False

    def __init__(self, every, states, rng):
        super().__init__()
        self.every, self.states, self.rows, self.t0 = every, states, [], time.perf_counter()
        self.sample = rng.choice(len(states), 40, replace=False)
        self.lengths, self.success, self.td = [], [], []

    def _on_episode_end(self, env_index, mean_abs_td, reached_goal, length):
        self.lengths.append(length)
        self.success.append(reached_goal)
        self.td.append(mean_abs_td)
        if self.n_episodes % self.every:
            return
        from sb3_kwta.policies import ClosedFormNet

        net = ClosedFormNet(self.model.policy)
        q, _ = net.q_values_with_cache(self.states)
        greedy = q.argmax(1)
        sub = self.states[self.sample]
        _, g = gradients(net, sub, greedy[self.sample])
        alpha = float(self.model.lr_schedule(1.0))
        norms = (g * g).sum(1)
        gram = g @ g.T
        reach = (gram / norms[None, :])[~np.eye(len(sub), dtype=bool)]
        # activity: fraction of the hidden layer's squared norm held by the k winners
        self.rows.append(
            {
                "episode": self.n_episodes,
                "timesteps": self.model.num_timesteps,
                "wall_s": time.perf_counter() - self.t0,
                "epsilon": self.model.exploration_rate,
                "alpha": alpha,
                "max_Q": float(q.max()),
                "mean_maxQ": float(q.max(1).mean()),
                "frac_Q_above_0": float((q.max(1) > 0).mean()),
                "frac_forward": float((greedy == 2).mean()),
                "frac_backward": float((greedy == 0).mean()),
                "eff_step_mean": float(alpha * norms.mean()),
                "eff_step_max": float(alpha * norms.max()),
                "reach_mean": float(reach.mean()),
                "reach_min": float(reach.min()),
                "train_steps_mean100": float(np.mean(self.lengths[-100:])),
                "train_success100": float(np.mean(self.success[-100:])),
                "train_td100": float(np.mean(self.td[-100:])),
            }
        )
        print(self.rows[-1], flush=True)


class AuthorsAlpha(EpisodeStatsCallback):
    """The authors' adaptive alpha (for the diagnosis only; the study's version is in callbacks)."""

    uses_td_error = False

    def __init__(self, lo=2e-4, hi=1e-3, start=1e-3):
        super().__init__()
        self.alpha, self.lo, self.hi = start, lo, hi

    def _on_episode_end(self, env_index, mean_abs_td, reached_goal, length):
        if self.n_episodes > 50:
            self.alpha = min(max(self.alpha * (0.99 if reached_goal else 1.1), self.lo), self.hi)
            self.model.lr_schedule = ConstantSchedule(self.alpha)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--net", default="kwta")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=1500)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--alpha", type=float, default=1e-3)
    p.add_argument("--floor", type=float, default=1e-4)
    p.add_argument("--adaptive", action="store_true")
    p.add_argument("--n-envs", type=int, default=1)
    p.add_argument("--out", required=True)
    p.add_argument("--save", default=None, help="save the final model here (for visitation.py)")
    a = p.parse_args()
    env = make_vec_env("sb3_kwta/MountainCar-v0", n_envs=a.n_envs, seed=a.seed)
    model = SARSA(
        "KWTAPolicy",
        env,
        learning_rate=a.alpha,
        gamma=0.99,
        seed=a.seed,
        policy_kwargs=dict(net=a.net, n_hidden=2604, k_ratio=0.1, n_bins=60),
    )
    probe = Probe(a.every, grid(), np.random.default_rng(0))
    cbs = [MountainCarEpsilon(floor=a.floor), probe]
    if a.adaptive:
        cbs.append(AuthorsAlpha())

    class Stop(EpisodeStatsCallback):
        uses_td_error = False

        def _on_episode_end(self, *args):
            return self.n_episodes < a.episodes

    model.learn(a.episodes * 3000, callback=[*cbs, Stop()])
    print("engine", model.engine_used)
    df = pd.DataFrame(probe.rows)
    for k, v in vars(a).items():
        df[f"arg_{k}"] = v  # "alpha" above is the probe's current alpha; the argument is its start
    df["engine"] = model.engine_used
    df.to_csv(a.out, index=False)
    if a.save:
        model.save(a.save)


if __name__ == "__main__":
    main()
