algo: sarsa
env_id: sb3_kwta/Acrobot-v0
task: acrobot
net: kwta
seed: 2
hyperparams:
  n_timesteps: 10000000
  policy: KWTAPolicy
  policy_kwargs: dict(net='kwta', n_hidden=16800, k_ratio=0.1, n_bins=20, bias=False)
  learning_rate: 0.0001
  gamma: 0.99
  n_envs: 1
  env_kwargs:
    max_steps: 2000
    dynamics: book
  callback:
  - sb3_kwta.callbacks.AuthorsAdaptiveRates:
      epsilon_bounds:
      - 0.0001
      - 0.05
      epsilon_success: 0.99
      epsilon_failure: 1.01
      alpha_bounds:
      - 1.0e-05
      - 0.0001
      alpha_success: 0.99
      alpha_failure: 1.01
  - sb3_kwta.callbacks.StopOnConvergence:
      td_threshold: 0.05
      max_episodes: 5000
  carry_forward: true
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
