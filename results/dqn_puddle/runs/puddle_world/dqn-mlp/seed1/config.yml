algo: dqn
env_id: sb3_kwta/PuddleWorld-v0
task: puddle_world
net: mlp
seed: 1
hyperparams:
  n_timesteps: 100000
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
    max_steps: 80
eval_every: null
n_test_episodes: 10
