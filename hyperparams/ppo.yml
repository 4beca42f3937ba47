# rl-zoo3 hyperparameters for PPO on dvsa-gym's Box-action ids (README, "rl-zoo3").
# python -m rl_zoo3.train --algo ppo --env <id> --gym-packages <dvsa_gym | agents.residual> \
#     --conf-file hyperparams/ppo.yml
# Episodes are 0.2 s random scenarios (2,000 steps at 10 kHz) so that a short run sees many
# returns; the recipe is train.py's (docs/residual.md), with 16 envs for SB3's DummyVecEnv.

DVSA-TorqueContinuous-v0:
  env_kwargs:
    random_duration: 0.2
  normalize: true
  n_envs: 16
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 128
  batch_size: 1024
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1e-3
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[64, 64])"

DVSA-TorqueResidual-v0:
  env_kwargs:
    random_duration: 0.2
  n_envs: 16
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 128
  batch_size: 1024
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1e-3
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[64, 64])"
