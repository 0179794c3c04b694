# SAC with gSDE, in the RL Zoo's format (hyperparams/sac.yml). Pick an entry with --env / --env-id.
# Values follow the RL Zoo and the paper's appendix; the learner refuses unknown keys by name.

# The Zoo's Pendulum entry with gSDE-8, the paper's interval: with sde_sample_freq -1 the matrix would be
# redrawn at every rollout start as in SB3, here every train_freq = 1 step (as jerky as Gaussian noise).
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  use_sde: True
  sde_sample_freq: 8

# The local demo: Pendulum with smaller networks so two actors and a learner share two cores.
Pendulum-demo:
  n_timesteps: 6000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  use_sde: True
  sde_sample_freq: 8
  learning_starts: 500
  policy_kwargs: "dict(net_arch=[64, 64])"

# The paper's PyBullet settings (appendix, "SAC Hyperparameters").
HalfCheetahBulletEnv-v0: &pybullet-defaults
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 7.3e-4
  buffer_size: 300000
  batch_size: 256
  ent_coef: 'auto'
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  learning_starts: 10000
  use_sde: True
  sde_sample_freq: 8
  policy_kwargs: "dict(log_std_init=-3, net_arch=[400, 300])"

HopperBulletEnv-v0:
  <<: *pybullet-defaults

Walker2DBulletEnv-v0:
  <<: *pybullet-defaults

AntBulletEnv-v0:
  <<: *pybullet-defaults
