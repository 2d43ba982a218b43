# SARSA (Rafati & Noelle, "Learning sparse representations in reinforcement
# learning", Algorithm 1) with the paper's settings for each task, in the format of
# RL Baselines3 Zoo (rl_zoo3): one entry per environment id; `policy_kwargs` is a
# Python expression string the loader evaluates; `callback` is a list of dotted
# class names, each optionally mapped to its keyword arguments.
#
# One entry per task: the network is chosen at the command line
# (`sb3-kwta train --net linear|regular|kwta`, which sets policy_kwargs' `net`);
# the entries say `net='kwta'`, the paper's proposal. For the Linear network
# `n_hidden` and `k_ratio` are ignored.
#
# n_timesteps is only an upper bound (max episodes x T): the paper stops on
# StopOnConvergence (mean |delta| below a threshold and the goal consistently
# reached, or the episode cap), which ends `learn` long before.
#
# env_kwargs: the tasks' episode cap T (the environments' own defaults too). Both
# rl_zoo3 (2.9) and sb3-kwta read them from the entry; rl_zoo3's `--env-kwargs`
# option overrides them.

# The authors' 2015 Matlab code differs from the paper's text in several choices for puddle
# world; `sb3-kwta train --preset authors2015` (or `--differences NAME ...`) switches them on
# (sb3_kwta.paper.differences.DIFFERENCES and PRESETS; README, "The authors' code, difference by difference").
sb3_kwta/PuddleWorld-v0:
  n_timesteps: 3528000            # 44,100 episodes x T = 80
  policy: KWTAPolicy
  # 21 input units per coordinate (20 bins), 220 hidden units, k = 10 % = 22
  policy_kwargs: "dict(net='kwta', n_hidden=220, k_ratio=0.1, n_bins=20)"
  learning_rate: 0.005            # alpha, fixed
  gamma: 0.99                     # not stated for this task; the authors' code uses 0.99
  n_envs: 1
  env_kwargs:
    max_steps: 80                 # T
  callback:
    # epsilon 0.1; once an episode's mean |delta| < 0.2, x 0.999 per goal reached
    - sb3_kwta.callbacks.PuddleWorldEpsilon:
        initial_epsilon: 0.1
        td_threshold: 0.2
        decay: 0.999
    # stop when mean |delta| < 0.01 and the goal is consistently reached, or 44,100 episodes
    - sb3_kwta.callbacks.StopOnConvergence:
        td_threshold: 0.01
        max_episodes: 44100

sb3_kwta/MountainCar-v0:
  n_timesteps: 600000000          # 200,000 episodes x T = 3000
  policy: KWTAPolicy
  # 61 inputs per variable (60 bins), 61 x 61 x 0.7 = 2604 hidden units, k = 10 % = 260
  policy_kwargs: "dict(net='kwta', n_hidden=2604, k_ratio=0.1, n_bins=60)"
  learning_rate: 0.001            # alpha, fixed
  gamma: 0.99                     # not stated in the paper for this task: 0.99 as for the others
  n_envs: 1
  env_kwargs:
    max_steps: 3000               # T
  callback:
    # epsilon 0.1, x 0.99 after every episode, floor 0.0001
    - sb3_kwta.callbacks.MountainCarEpsilon:
        initial_epsilon: 0.1
        decay: 0.99
        floor: 0.0001
    - sb3_kwta.callbacks.StopOnConvergence:
        td_threshold: 0.05
        max_episodes: 200000

sb3_kwta/Acrobot-v0:
  n_timesteps: 400000000          # 200,000 episodes x T = 2000
  policy: KWTAPolicy
  # 21 inputs per variable (20 bins) x 4 = 84 inputs, 8400 hidden units, k = 10 % = 840
  policy_kwargs: "dict(net='kwta', n_hidden=8400, k_ratio=0.1, n_bins=20)"
  learning_rate: 0.0001           # alpha, fixed
  gamma: 0.99
  n_envs: 1
  env_kwargs:
    max_steps: 2000               # T
  callback:
    # epsilon 0.05; from the first goal on, x 0.999 per goal reached, floor 0.0001
    - sb3_kwta.callbacks.AcrobotEpsilon:
        initial_epsilon: 0.05
        decay: 0.999
        floor: 0.0001
    - sb3_kwta.callbacks.StopOnConvergence:
        td_threshold: 0.05
        max_episodes: 200000

# --- Gymnasium's classic control (benchmarks/learning.py) --------------------------------
# UNTUNED: the paper's settings of the matching task, moved to Gymnasium's version of it;
# CartPole-v1 has no counterpart in the paper. No StopOnConvergence: the benchmark trains a
# fixed step budget (the zoo's DQN budget, read from rl_zoo3's dqn.yml; n_timesteps here is
# the same number, for rl_zoo3). The Gaussian code's ranges are given explicitly (low/high).

MountainCar-v0:
  n_timesteps: 120000
  policy: KWTAPolicy
  # the paper's mountain-car network (60 bins, 2604 hidden, k = 260); ranges = Gymnasium's
  # observation bounds, x in [-1.2, 0.6] (the paper's task stops at 0.5), v in [-0.07, 0.07]
  policy_kwargs: "dict(net='kwta', n_hidden=2604, k_ratio=0.1, n_bins=60, low=[-1.2, -0.07], high=[0.6, 0.07])"
  learning_rate: 0.001
  gamma: 0.99
  n_envs: 1
  # info["is_success"] at each episode's end (Gymnasium's tasks do not report it; the
  # epsilon callbacks and success rates read it): the goal is reaching the flag
  env_wrapper:
    - sb3_kwta.envs.wrappers.GoalInfo:
        goal_end: terminated
  callback:
    - sb3_kwta.callbacks.MountainCarEpsilon:
        initial_epsilon: 0.1
        decay: 0.99
        floor: 0.0001

Acrobot-v1:
  n_timesteps: 100000
  policy: KWTAPolicy
  # the paper's acrobot network (20 bins per variable, 8400 hidden, k = 840) on Gymnasium's
  # 6 observations (cos th1, sin th1, cos th2, sin th2, th1', th2'): 126 inputs, not 84.
  # Ranges = Gymnasium's bounds: [-1, 1] for cos/sin, the paper's velocity bounds 4 pi, 9 pi.
  policy_kwargs: "dict(net='kwta', n_hidden=8400, k_ratio=0.1, n_bins=20, low=[-1.0, -1.0, -1.0, -1.0, -12.566370614359172, -28.274333882308138], high=[1.0, 1.0, 1.0, 1.0, 12.566370614359172, 28.274333882308138])"
  learning_rate: 0.0001
  gamma: 0.99
  n_envs: 1
  # info["is_success"] at each episode's end (Gymnasium's tasks do not report it; the
  # epsilon callbacks and success rates read it): the goal is raising the tip above the line
  env_wrapper:
    - sb3_kwta.envs.wrappers.GoalInfo:
        goal_end: terminated
  callback:
    # epsilon 0.05; from the first goal on, x 0.999 per goal reached (GoalInfo above), floor 0.0001
    - sb3_kwta.callbacks.AcrobotEpsilon:
        initial_epsilon: 0.05
        decay: 0.999
        floor: 0.0001

CartPole-v1:
  n_timesteps: 50000
  policy: KWTAPolicy
  # No paper task matches: the paper's puddle-world network (20 bins per variable, 220 hidden,
  # k = 22, alpha 0.005) and its per-episode epsilon rule of mountain car.
  # Ranges (velocities are unbounded in Gymnasium's Box, so they must be given):
  #   x in [-2.4, 2.4] and theta in [-0.2095, 0.2095] rad: the termination thresholds
  #   (2.4, 12 degrees); x' in [-3, 3], theta' in [-3.5, 3.5]: they cover the extremes seen
  #   in 2000 random-policy episodes (|x'| <= 2.7, |theta'| <= 3.1; 99.9 % within 1.9 and 2.6).
  #   Values outside a range are coded as its nearest end (clipped).
  policy_kwargs: "dict(net='kwta', n_hidden=220, k_ratio=0.1, n_bins=20, low=[-2.4, -3.0, -0.2095, -3.5], high=[2.4, 3.0, 0.2095, 3.5])"
  learning_rate: 0.005
  gamma: 0.99
  n_envs: 1
  # info["is_success"] at each episode's end (Gymnasium's tasks do not report it; the
  # epsilon callbacks and success rates read it): the goal is lasting to the time limit
  env_wrapper:
    - sb3_kwta.envs.wrappers.GoalInfo:
        goal_end: truncated
  callback:
    - sb3_kwta.callbacks.MountainCarEpsilon:
        initial_epsilon: 0.1
        decay: 0.99
        floor: 0.0001
