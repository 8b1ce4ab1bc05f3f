# SB3's plain DQN on the context-wrapped multi-task envs, for rl_zoo3's own train command:
#   python -m rl_zoo3.train --algo dqn --env ReefAUV-v0 --gym-packages reef_sb3 -conf zoo_configs/dqn.yml
# Same settings as ddqn.yml without the multi-task evaluation callback (use --eval-freq for
# rl_zoo3's EvalCallback).
ReefGrid-Fixed-v0: &grid
  n_timesteps: !!float 1e6                 # paper
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[32, 32])" # paper
  env_wrapper: reef_sb3.ContextObservation
  env_kwargs:
    tasks: reef_grid/train                 # paper
  learning_rate: !!float 3e-4              # ours
  buffer_size: 1000000                     # ours
  learning_starts: 1000                    # ours
  batch_size: 64                           # rl-blox
  gamma: 0.99                              # rl-blox
  train_freq: 4                            # rl-blox
  target_update_interval: 1000             # rl-blox
  exploration_fraction: 0.1                # rl-blox
  exploration_final_eps: 0.1               # rl-blox

ReefGrid-Random-v0:
  <<: *grid
  n_timesteps: !!float 5e6                 # paper

ReefAUV-v0:
  <<: *grid
  n_timesteps: !!float 2.5e5               # paper
  policy_kwargs: "dict(net_arch=[128, 128])" # paper
  env_kwargs:
    tasks: reef_auv/train                  # paper
  buffer_size: 250000                      # ours
