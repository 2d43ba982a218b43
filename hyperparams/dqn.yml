# SB3 DQN on the paper's tasks, in RL Baselines3 Zoo's format (the baseline of the
# study, not part of the paper).
#
# Every entry starts from the zoo's tuned DQN hyperparameters (rl-baselines3-zoo,
# hyperparams/dqn.yml) and changes only what the environments require:
# - sb3_kwta/MountainCar-v0 <- zoo MountainCar-v0 (same dynamics, but our episodes
#   start anywhere in the state space and last up to T = 3000 steps instead of 200;
#   x is bounded at 0.5, the goal, not 0.6).
# - sb3_kwta/Acrobot-v0 <- zoo Acrobot-v1 (our acrobot is the paper's: it observes the
#   angles and velocities, not cos/sin; Euler sub-steps; T = 2000 instead of 500;
#   it always starts hanging at rest).
# - sb3_kwta/PuddleWorld-v0 <- zoo Acrobot-v1 as well (the zoo has no puddle world; its
#   Acrobot settings, with gamma 0.99 and updates every 4 steps, suit a short-episode
#   sparse-reward navigation task); n_timesteps 1e5.
# gamma: the zoo's values (MountainCar-v0: 0.98), not the paper's 0.99.
#
# The network is chosen at the command line: `--net mlp` (default) keeps the zoo's
# MlpPolicy; `--net linear|regular|kwta` replaces it by the paper's KWTAPolicy with
# the sizes of hyperparams/sarsa.yml for the same task, trained with DQN's default
# optimizer (Adam) at this entry's learning rate.

sb3_kwta/PuddleWorld-v0:
  n_timesteps: 100000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  learning_rate: 0.00063
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  n_envs: 1
  env_kwargs:
    max_steps: 80

sb3_kwta/MountainCar-v0:
  n_timesteps: 120000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  learning_rate: 0.004
  batch_size: 128
  buffer_size: 10000
  learning_starts: 1000
  gamma: 0.98
  target_update_interval: 600
  train_freq: 16
  gradient_steps: 8
  exploration_fraction: 0.2
  exploration_final_eps: 0.07
  n_envs: 1
  env_kwargs:
    max_steps: 3000

sb3_kwta/Acrobot-v0:
  n_timesteps: 100000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  learning_rate: 0.00063
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  n_envs: 1
  env_kwargs:
    max_steps: 2000
