# Short-budget PPO for the five-training-seed leaderboard entry `ppo-5seed` (issue 11):
# configs/ppo.yaml with n_envs 1 and 150k env steps per seed instead of 2M, because the five
# runs share a 2-core machine with other work (one core, one run at a time). The recommended
# default stays configs/ppo.yaml; this entry measures the spread over training seeds at a
# short budget, not PPO's best. Run: graincart sweep --algo ppo --name ppo-5seed --seeds 0-4
#   --config configs/ppo-5seed.yaml --workers 0 --out sweeps/ppo (see models/README.md).
# PPO (stable-baselines3) on GrainCart-v0, rl-baselines3-zoo layout: one block per env id.
# Training fields (see graincart/agents/config.py, TrainConfig, for each one's meaning):
#   n_timesteps, n_envs, train_envs, env_kwargs, normalize, policy, policy_kwargs,
#   eval_freq, eval_episodes, eval_env, checkpoint_freq.
# Every other key is a keyword of stable_baselines3.PPO and is checked against it.
# Defaults sized for 2 CPU cores: 2 SubprocVecEnv workers, one torch thread.
GrainCart-v0:
  n_timesteps: 150000
  n_envs: 1                 # one core: DummyVecEnv, no worker processes
  train_envs:               # each worker draws one of these per episode
    - {trajectory: straight}
    - {trajectory: headland-turn}
    - {trajectory: finishing-pass}
    - {trajectory: speed-changes}
    - {trajectory: s-curve}
    - {trajectory: finishing-pass, actuation_delay: 0.3}
    - {trajectory: finishing-pass, gnss_noise: 0.1}
    - {preset: lab, trajectory: finishing-pass}
  normalize: true           # VecNormalize on observations and rewards, saved with the model
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0      # start with small exploration noise: large speed noise collides
  eval_freq: 25000
  eval_episodes: 1
  eval_env: {trajectory: headland-turn}
  checkpoint_freq: 25000
  # PPO hyperparameters
  learning_rate: 3.0e-4
  n_steps: 2048             # one env: 2048 steps per rollout, as the default's 2 x 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
