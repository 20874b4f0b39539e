# Short-budget residual agent for the five-training-seed leaderboard entry `residual-5seed`
# (issue 11): configs/residual.yaml with n_envs 1 and 150k env steps per seed instead of 500k,
# because the five runs share a 2-core machine with other work (one core, one run at a time).
# The recommended default stays configs/residual.yaml. Run: graincart sweep --algo residual
#   --name residual-5seed --seeds 0-4 --config configs/residual-5seed.yaml --workers 0 ...
# Residual agent on GrainCart-v0: PPO (stable-baselines3) learns a bounded correction added to
# the flatness planner's action (graincart/agents/residual.py). rl-baselines3-zoo layout.
# Training fields: see graincart/agents/config.py (TrainConfig); every other key is a keyword
# of stable_baselines3.PPO and is checked against it.
GrainCart-v0:
  n_timesteps: 150000
  n_envs: 1                 # one core: DummyVecEnv, no worker processes
  residual_scale: 0.3       # |correction| <= 0.3 action units (action range is [-1, 1])
  train_envs:               # the disturbances the planner's model leaves out, and the paths
    - {trajectory: finishing-pass}
    - {trajectory: finishing-pass, gnss_noise: 0.1}
    - {trajectory: finishing-pass, gnss_noise: 0.3}
    - {trajectory: finishing-pass, actuation_delay: 0.3}
    - {trajectory: finishing-pass, wheel_slip: 0.3}
    - {trajectory: headland-turn}
    - {trajectory: s-curve}
    - {trajectory: speed-changes}
    - {preset: lab, trajectory: finishing-pass}
    - {preset: lab, trajectory: headland-turn}
    - {preset: lab, trajectory: finishing-pass, gnss_noise: 0.01}
  normalize: true
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -2.0      # start close to the planner: small exploration corrections
  eval_freq: 25000
  eval_episodes: 1
  eval_env: {trajectory: finishing-pass, actuation_delay: 0.3}
  checkpoint_freq: 25000
  # PPO hyperparameters
  learning_rate: 1.0e-4
  n_steps: 2048             # one env: 2048 steps per rollout, as the default's 2 x 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
