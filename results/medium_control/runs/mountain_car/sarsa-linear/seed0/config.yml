algo: sarsa
env_id: sb3_kwta/MountainCar-v0
task: mountain_car
net: linear
seed: 0
hyperparams:
  n_timesteps: 900000
  policy: KWTAPolicy
  policy_kwargs: dict(net='linear', n_hidden=2604, k_ratio=0.1, n_bins=60)
  learning_rate: 0.001
  gamma: 0.99
  n_envs: 1
  env_kwargs:
    max_steps: 3000
  callback:
  - sb3_kwta.callbacks.MountainCarEpsilon:
      initial_epsilon: 0.1
      decay: 0.99
      floor: 0.0001
  - sb3_kwta.callbacks.StopOnConvergence:
      td_threshold: 0.05
      max_episodes: 300
eval_every: 100
n_test_episodes: 5
