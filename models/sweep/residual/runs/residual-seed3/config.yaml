algo: residual
seed: 3
total_timesteps: 150000
GrainCart-v0:
  n_timesteps: 150000
  n_envs: 1
  train_envs:
  - trajectory: finishing-pass
  - trajectory: finishing-pass
    gnss_noise: 0.1
  - trajectory: finishing-pass
    gnss_noise: 0.3
  - trajectory: finishing-pass
    actuation_delay: 0.3
  - trajectory: finishing-pass
    wheel_slip: 0.3
  - trajectory: headland-turn
  - trajectory: s-curve
  - trajectory: speed-changes
  - preset: lab
    trajectory: finishing-pass
  - preset: lab
    trajectory: headland-turn
  - preset: lab
    trajectory: finishing-pass
    gnss_noise: 0.01
  env_kwargs: {}
  normalize: true
  policy: MlpPolicy
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -2.0
  residual_scale: 0.3
  eval_freq: 25000
  eval_episodes: 1
  eval_env:
    trajectory: finishing-pass
    actuation_delay: 0.3
  checkpoint_freq: 25000
  learning_rate: 0.0001
  n_steps: 2048
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
