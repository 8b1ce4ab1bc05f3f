# A quick cDDQN run on the fixed grid for `make run` (about a CPU minute): not the paper's
# settings (those are in ../ddqn.yml). n-step returns and a larger learning rate make it learn
# in 50k steps (tests/test_learning.py uses the same settings).
ReefGrid-Fixed-v0:
  n_timesteps: 50000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_wrapper: reef_sb3.ContextObservation
  env_kwargs:
    tasks: reef_grid/train
  learning_rate: !!float 1e-3
  buffer_size: 50000
  replay_buffer_kwargs:
    observation_dtype: uint8
  learning_starts: 1000
  batch_size: 64
  train_freq: 4
  target_update_interval: 500
  exploration_fraction: 0.2
  exploration_final_eps: 0.05
  n_steps: 3
  callback:
    - reef_sb3.MultiTaskEvalCallback:
        env_id: ReefGrid-Fixed-v0
        train_tasks: reef_grid/train
        test_tasks: reef_grid/test
        n_eval_episodes: 5
        eval_freq: 10000
        method: cddqn
