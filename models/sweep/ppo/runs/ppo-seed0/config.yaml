algo: ppo
seed: 0
total_timesteps: 150000
GrainCart-v0:
  n_timesteps: 150000
  n_envs: 1
  train_envs:
  - trajectory: straight
  - trajectory: headland-turn
  - trajectory: finishing-pass
  - trajectory: speed-changes
  - trajectory: s-curve
  - trajectory: finishing-pass
    actuation_delay: 0.3
  - trajectory: finishing-pass
    gnss_noise: 0.1
  - preset: lab
    trajectory: finishing-pass
  env_kwargs: {}
  normalize: true
  policy: MlpPolicy
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -1.0
  eval_freq: 25000
  eval_episodes: 1
  eval_env:
    trajectory: headland-turn
  checkpoint_freq: 25000
  learning_rate: 0.0003
  n_steps: 2048
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
