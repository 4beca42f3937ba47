DVSA-TorqueContinuous-v0:
  env_kwargs:
    random_duration: 0.2
  normalize: true
  n_envs: 1
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[64, 64])"
