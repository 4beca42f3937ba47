DVSA-TorqueContinuous-v0:
  env_kwargs:
    random_duration: 0.2
  normalize: true
  n_envs: 8
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  n_steps: 256
  batch_size: 256
  gamma: 0.99
  gae_lambda: 0.95
  n_epochs: 5
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[64, 64])"
