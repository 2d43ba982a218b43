algo: sarsa
env_id: sb3_kwta/Acrobot-v0
task: acrobot
net: kwta
seed: 11
hyperparams:
  n_timesteps: 10000000
  policy: KWTAPolicy
  policy_kwargs: dict(net='kwta', n_hidden=8400, k_ratio=0.1, n_bins=20)
  learning_rate: 0.0001
  gamma: 0.99
  n_envs: 1
  env_kwargs:
    max_steps: 2000
  callback:
  - sb3_kwta.callbacks.AcrobotEpsilon:
      initial_epsilon: 0.05
      decay: 0.999
      floor: 0.0001
  - sb3_kwta.callbacks.StopOnConvergence:
      td_threshold: 0.05
      max_episodes: 5000
eval_every: 100
n_test_episodes: 1
test:
  starts:
  - - 0.0
    - 0.0
    - 0.0
    - 0.0
  grid_size: 0
  every_steps: 10000
  interference:
    episodes:
    - 500
    - 1000
    - 1500
    - 3000
    - 5000
    points: 4
