algo: sac
seed: 0
total_timesteps: 20000
GrainCart-v0:
  n_timesteps: 20000
  n_envs: 1
  train_envs:
  - trajectory: straight
  - trajectory: headland-turn
  - trajectory: finishing-pass
  env_kwargs: {}
  normalize: true
  policy: MlpPolicy
  policy_kwargs:
    net_arch:
    - 32
    - 32
  eval_freq: 4000
  eval_episodes: 1
  eval_env:
    trajectory: headland-turn
  checkpoint_freq: 4000
  learning_rate: 0.0003
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
