# rl-zoo3 hyperparameters for SAC on dvsa-gym's Box-action ids (README, "rl-zoo3").
# python -m rl_zoo3.train --algo sac --env <id> --gym-packages <dvsa_gym | agents.residual> \
#     --conf-file hyperparams/sac.yml
# Episodes are 0.2 s random scenarios (2,000 steps at 10 kHz); 4 envs give one gradient step
# per 4 transitions. A starting point, not a tuned result: on the shared 2-core machine SAC ran
# at ~7 steps/s and reached the zero command's return by 6,000 steps (README, rl-zoo3).

DVSA-TorqueContinuous-v0:
  env_kwargs:
    random_duration: 0.2
  normalize: true
  n_envs: 4
  n_timesteps: !!float 1.2e4
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[64, 64])"

DVSA-TorqueResidual-v0:
  env_kwargs:
    random_duration: 0.2
  n_envs: 4
  n_timesteps: !!float 1.2e4
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[64, 64])"
