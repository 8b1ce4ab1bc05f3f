# cDDQN: reef_sb3.DDQN on the context-wrapped multi-task env (rl_zoo3 format, keyed by env id).
# Provenance of each value: "paper" (the source paper), "rl-blox" (default of rl-blox's
# algorithm/ddqn.py, the library the paper used; the paper does not state it), "ours" (our
# choice: the paper is silent).
ReefGrid-Fixed-v0: &grid
  n_timesteps: !!float 1e6                 # paper: 1M steps (fixed layout)
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[32, 32])" # paper: MLP with two hidden layers of 32
  env_wrapper: reef_sb3.ContextObservation # paper: context concatenated to the state
  env_kwargs:
    tasks: reef_grid/train                 # paper: train set red, green, yellow, grey
  learning_rate: !!float 3e-4              # ours
  buffer_size: 1000000                     # ours
  replay_buffer_kwargs:                    # ours: the {0, 1} observations stored exactly as
    observation_dtype: uint8               #   uint8 (0.7 GB for 1M, not 2.8 GB)
  learning_starts: 1000                    # ours
  batch_size: 64                           # rl-blox
  gamma: 0.99                              # rl-blox
  train_freq: 4                            # rl-blox: update every 4 steps
  target_update_interval: 1000             # rl-blox: hard target copy every 1000 steps
  exploration_fraction: 0.1                # rl-blox: epsilon 1 -> 0.1 over the first 10 %
  exploration_final_eps: 0.1               # rl-blox
  reward_scale: 0.01                       # ours: Q-targets of +-10, not +-1000 (docs/results/minigrid-fixed-cddqn)
  callback:
    - reef_sb3.MultiTaskEvalCallback:
        env_id: ReefGrid-Fixed-v0
        train_tasks: reef_grid/train       # paper
        test_tasks: reef_grid/test         # paper: blue, purple
        n_eval_episodes: 25                # paper: 25 rollouts per task
        eval_freq: 20000                   # ours: 50 points per curve
        method: cddqn

ReefGrid-Random-v0:
  <<: *grid
  n_timesteps: !!float 5e6                 # paper: 5M steps (random layout)
  callback:
    - reef_sb3.MultiTaskEvalCallback:
        env_id: ReefGrid-Random-v0
        train_tasks: reef_grid/train
        test_tasks: reef_grid/test
        n_eval_episodes: 25                # paper
        eval_freq: 100000                  # ours: 50 points per curve
        method: cddqn

ReefAUV-v0:
  <<: *grid
  n_timesteps: !!float 2.5e5               # paper: 250k steps
  policy_kwargs: "dict(net_arch=[128, 128])" # paper: 2 x 128 (AUV)
  env_kwargs:
    tasks: reef_auv/train                  # paper: 5 currents x 4 organism types
    normalize_observation: true            # ours: the paper's state in units of order one
  buffer_size: 250000                      # ours: the whole budget
  replay_buffer_kwargs: {}                 # SI observations: stored as float32
  reward_scale: 0.01                       # ours: +-1000 terminal rewards become +-10
  n_steps: 5                               # ours: 5-step returns (3 before; docs/results/auv-cddqn)
  exploration_final_eps: 0.05              # ours: 10 % random actions drift the vehicle out
  train_freq: 1                            # ours: one gradient step per env step (4 before)
  callback:
    - reef_sb3.MultiTaskEvalCallback:
        env_id: ReefAUV-v0
        train_tasks: reef_auv/train        # paper
        test_tasks: reef_auv/test          # paper: 4 diagonal currents x 4 types + all types
        n_eval_episodes: 25                # paper
        eval_freq: 12500                   # ours: 20 points per curve
        method: cddqn
