# Short-budget SAC for the five-training-seed leaderboard entry `sac-5seed` (issue 11):
# configs/sac.yaml with a smaller network ([32, 32] instead of [64, 64]) and 20k env steps per
# seed instead of 100k, so that the five runs and their benches fit about 90 minutes of one
# core shared with other work (one run at a time; measured 230-250 steps/s at 5k steps).
# At this budget SAC is far from trained; the entry shows where it stands, honestly.
# The recommended default stays configs/sac.yaml.
GrainCart-v0:
  n_timesteps: 20000
  n_envs: 1                 # off-policy: one env, the learner is the bottleneck
  train_envs:
    - {trajectory: straight}
    - {trajectory: headland-turn}
    - {trajectory: finishing-pass}
  normalize: true
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [32, 32]
  eval_freq: 4000
  eval_episodes: 1
  eval_env: {trajectory: headland-turn}
  checkpoint_freq: 4000
  # SAC hyperparameters
  learning_rate: 3.0e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
