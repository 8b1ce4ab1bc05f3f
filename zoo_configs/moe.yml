# Mixture of experts (reef_sb3.moe.BatchedExperts): one expert per task of env_kwargs.tasks,
# each trained only on its own task for n_timesteps (docs/design.md#algorithms: each expert gets the
# paper's per-policy budget, so the MoE uses N x the samples); the experts train together, one
# sub-env each, with batched updates. Expert hyperparameters as in ddqn.yml; provenance marked
# the same way ("paper", "rl-blox", "ours"). expert_algo is the MoE's own key. Steps are per
# expert: n_timesteps, the callback's eval_freq (one learning-curve point) and --save-freq.
ReefGrid-Fixed-v0: &grid
  expert_algo: ddqn                        # paper: DDQN experts
  n_timesteps: !!float 1e6                 # paper: per policy
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[32, 32])" # paper
  env_kwargs:
    tasks: reef_grid/train                 # paper: one expert per train task
  learning_rate: !!float 3e-4              # ours
  buffer_size: 1000000                     # ours (per expert)
  replay_buffer_kwargs:                    # ours: the {0, 1} observations stored exactly as
    observation_dtype: uint8               #   uint8 (2.8 GB for 4 x 1M, not 11 GB)
  learning_starts: 1000                    # ours
  batch_size: 64                           # rl-blox
  gamma: 0.99                              # rl-blox
  train_freq: 4                            # rl-blox
  target_update_interval: 1000             # rl-blox
  exploration_fraction: 0.1                # rl-blox
  exploration_final_eps: 0.1               # rl-blox
  callback:
    - reef_sb3.MultiTaskEvalCallback:
        env_id: ReefGrid-Fixed-v0
        train_tasks: reef_grid/train
        test_tasks: reef_grid/test
        n_eval_episodes: 25                # paper
        eval_freq: 20000                   # ours: 50 points per curve, as cDDQN
        method: moe

ReefGrid-Random-v0:
  <<: *grid
  n_timesteps: !!float 5e6                 # paper
  callback:
    - reef_sb3.MultiTaskEvalCallback:
        env_id: ReefGrid-Random-v0
        train_tasks: reef_grid/train
        test_tasks: reef_grid/test
        n_eval_episodes: 25
        eval_freq: 100000                  # ours: 50 points per curve
        method: moe

ReefAUV-v0:
  <<: *grid
  n_timesteps: !!float 2.5e5               # paper: per policy
  policy_kwargs: "dict(net_arch=[128, 128])" # paper
  env_kwargs:
    tasks: reef_auv/train                  # paper: 20 experts
    normalize_observation: true            # ours, as cDDQN (ddqn.yml)
  buffer_size: 250000                      # ours
  replay_buffer_kwargs: {}                 # SI observations: stored as float32
  reward_scale: 0.01                       # ours, as cDDQN
  n_steps: 3                               # ours, as the published runs (cDDQN now 5, with train_freq 1)
  exploration_final_eps: 0.05              # ours, as cDDQN
  callback:
    - reef_sb3.MultiTaskEvalCallback:
        env_id: ReefAUV-v0
        train_tasks: reef_auv/train
        test_tasks: reef_auv/test
        n_eval_episodes: 25
        eval_freq: 12500                   # ours: 20 points per curve
        method: moe
