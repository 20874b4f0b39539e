# Learned cart dispatch on graincart_fleet_v0 at action_level="dispatch"
# (`graincart train-dispatch --algo ALGO --config configs/dispatch.yaml --out DIR`).
# scenario: the fields of graincart.agents.dispatch.DispatchScenario (a width_m x height_m
#   box field, procedural yield of mean_t_ha drawn per field seed, fleet sizes, a cart
#   decides at most every decision_s while staged or returning, truncation at max_field_s).
# train: the fields of RllibConfig (agents/rllib_dispatch.py) or Sb3Config
#   (agents/sb3_dispatch.py); sized for 2 shared CPU cores, one torch thread.
rllib-ppo:                  # RLlib multi-agent PPO, one policy shared by both carts
  scenario: {width_m: 200, height_m: 110, combines: 2, carts: 2, mean_t_ha: 10}
  train:
    time_budget_s: 900
    train_batch_size_per_learner: 256   # decisions of both carts per update
    minibatch_size: 64
    num_epochs: 8
    lr: 3.0e-4
    gamma: 0.99
    entropy_coeff: 0.01
    hidden: [64, 64]
sb3-ppo:                    # Stable-Baselines3 PPO, the one cart of GrainCartField-v0
  scenario: {width_m: 200, height_m: 110, combines: 2, carts: 1, mean_t_ha: 10}
  train:
    time_budget_s: 600
    n_steps: 128
    batch_size: 64
    n_epochs: 8
    learning_rate: 3.0e-4
    gamma: 0.99
    ent_coef: 0.01
    hidden: [64, 64]
