algo: sarsa
env_id: sb3_kwta/PuddleWorld-v0
task: puddle_world
net: regular
seed: 18
hyperparams:
  n_timesteps: 3528000
  policy: KWTAPolicy
  policy_kwargs: dict(net='regular', n_hidden=220, k_ratio=0.1, n_bins=20, strict_arithmetic=True)
  learning_rate: 0.005
  gamma: 0.99
  n_envs: 1
  env_kwargs:
    max_steps: 80
  callback:
  - sb3_kwta.callbacks.PuddleWorldEpsilon:
      initial_epsilon: 0.1
      td_threshold: 0.2
      decay: 0.999
  - sb3_kwta.callbacks.StopOnConvergence:
      td_threshold: 0.01
      max_episodes: 44100
eval_every: null
n_test_episodes: 10
