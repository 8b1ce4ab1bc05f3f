# Best trial 1 of study 'ddqn_ReefAUV-v0' (sqlite:///runs/tuning/ddqn/ReefAUV-v0_optuna.db): train IQM 35.73, test IQM -905.1703703703703
ReefAUV-v0:
  batch_size: 256
  buffer_size: 500000
  callback:
  - reef_sb3.MultiTaskEvalCallback:
      env_id: ReefAUV-v0
      train_tasks: reef_auv/train
      test_tasks: reef_auv/test
      n_eval_episodes: 25
      eval_freq: 12500
      method: cddqn
  env_kwargs:
    tasks: reef_auv/train
    normalize_observation: true
  env_wrapper: reef_sb3.ContextObservation
  exploration_final_eps: 0.06744318880004956
  exploration_fraction: 0.0500514686678052
  gamma: 0.98
  learning_rate: 0.00010789816816471728
  learning_starts: 1000
  n_steps: 3
  n_timesteps: 250000.0
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=[256, 256])
  reward_scale: 0.1
  target_update_interval: 2755
  train_freq: 1
