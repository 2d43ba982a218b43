algo: dqn
env_id: sb3_kwta/Acrobot-v0
task: acrobot
net: mlp
seed: 2
hyperparams:
  n_timesteps: 500000
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[256, 256])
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
