"""A quick look at the paper's three tasks, no learning involved.

Each task is run for one episode with a hand-written policy:

- puddle world: the exact optimal policy (value iteration, `sb3_kwta.paper.optimum`);
- mountain car: energy pumping, always pushing along the velocity;
- acrobot: energy pumping, torque along the second link's absolute angular velocity
  (theta1' + theta2').

The episode's length and return are printed and a PNG picture of each task is saved.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sb3_kwta.envs import AcrobotEnv, MountainCarEnv, PuddleWorldEnv
from sb3_kwta.envs._render import figure_to_rgb, new_figure
from sb3_kwta.paper.optimum import puddle_world_optimum


def run_episode(env, policy, seed: int | None = None, options: dict | None = None):
    """Run one episode; return (observations, rewards, info of the last step)."""
    obs, _ = env.reset(seed=seed, options=options)
    observations, rewards = [obs], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), info


def _report(name: str, rewards: np.ndarray, info: dict) -> None:
    outcome = "reached the goal" if info["is_success"] else "did not reach the goal"
    print(f"{name:13s} length {len(rewards):5d}  return {rewards.sum():9.2f}  ({outcome})")


def _save(fig_or_frame, path: Path) -> Path:
    import matplotlib.image

    frame = fig_or_frame if isinstance(fig_or_frame, np.ndarray) else figure_to_rgb(fig_or_frame)
    matplotlib.image.imsave(path, frame)
    return path


def puddle_world_demo(out_dir: Path, seed: int = 0) -> Path:
    env = PuddleWorldEnv(render_mode="rgb_array")
    optimum = puddle_world_optimum(env)
    # A start south-west of the puddles, so the optimal path has to go around them.
    _, rewards, info = run_episode(
        env, lambda obs: int(optimum.policy[env.cell_of(*env.position)]), seed=seed, options={"start": (0.3, 0.5)}
    )
    _report("Puddle world", rewards, info)
    return _save(env.render(), out_dir / "puddle_world.png")


def mountain_car_demo(out_dir: Path, seed: int = 0) -> Path:
    env = MountainCarEnv(render_mode="rgb_array")
    observations, rewards, info = run_episode(env, lambda obs: 2 if obs[1] >= 0 else 0, seed=seed)
    _report("Mountain car", rewards, info)
    fig = new_figure((800, 340))
    ax_car = fig.add_axes((0.0, 0.0, 0.5, 1.0))
    ax_car.imshow(env.render())
    ax_car.set_axis_off()
    ax = fig.add_axes((0.6, 0.16, 0.37, 0.74))
    ax.plot(observations[:, 0], observations[:, 1], "-", color="tab:red", lw=1)
    ax.scatter(observations[:1, 0], observations[:1, 1], c="tab:green", marker="s", zorder=3, label="start")
    ax.axvline(MountainCarEnv.GOAL_POSITION, color="gold", lw=2, label="goal")
    ax.set_xlim(MountainCarEnv.MIN_POSITION, MountainCarEnv.MAX_POSITION + 0.02)
    ax.set_ylim(-MountainCarEnv.MAX_SPEED, MountainCarEnv.MAX_SPEED)
    ax.set_xlabel("position x")
    ax.set_ylabel("velocity")
    ax.set_title("energy pumping in phase space", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, out_dir / "mountain_car.png")


def acrobot_demo(out_dir: Path, seed: int = 0) -> Path:
    env = AcrobotEnv(render_mode="rgb_array")
    observations, rewards, info = run_episode(env, lambda obs: 2 if obs[2] + obs[3] > 0 else 0, seed=seed)
    _report("Acrobot", rewards, info)
    fig = new_figure((800, 360))
    ax_arm = fig.add_axes((0.0, 0.0, 0.45, 1.0))
    ax_arm.imshow(env.render())
    ax_arm.set_axis_off()
    ax = fig.add_axes((0.56, 0.16, 0.41, 0.74))
    heights = [AcrobotEnv.tip_height(o) for o in observations]
    ax.plot(np.arange(len(heights)), heights, "-", color="tab:blue", lw=1)
    ax.axhline(AcrobotEnv.GOAL_HEIGHT, color="tab:green", ls="--", lw=1, label="goal")
    ax.set_xlabel("step (0.2 s)")
    ax.set_ylabel("tip height above the bar")
    ax.set_title("energy pumping from rest", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, out_dir / "acrobot.png")


def main(out_dir: str | Path = "runs/demo", seed: int = 0) -> list[Path]:
    """Run each task once, print length and return, save a PNG of each into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [puddle_world_demo(out, seed), mountain_car_demo(out, seed), acrobot_demo(out, seed)]
    for path in paths:
        print(f"saved {path}")
    return paths
