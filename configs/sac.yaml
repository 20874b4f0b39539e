# SAC (stable-baselines3) on GrainCart-v0, rl-baselines3-zoo layout: one block per env id.
# Training fields: see graincart/agents/config.py (TrainConfig). Every other key is a keyword
# of stable_baselines3.SAC and is checked against it. SAC runs 35-90 steps/s on 2 cores here
# (one gradient step per env step), so its default budget is 100k steps (about 30 min).
GrainCart-v0:
  n_timesteps: 100000
  n_envs: 1                 # off-policy: one env, the learner is the bottleneck
  train_envs:
    - {trajectory: straight}
    - {trajectory: headland-turn}
    - {trajectory: finishing-pass}
  normalize: true
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
  eval_freq: 20000
  eval_episodes: 1
  eval_env: {trajectory: headland-turn}
  checkpoint_freq: 20000
  # SAC hyperparameters
  learning_rate: 3.0e-4
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
