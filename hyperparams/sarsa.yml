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
# (sb3_kwta.experiment.DIFFERENCES and PRESETS; README, "The authors' code, difference by difference").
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
