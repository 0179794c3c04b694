# RL Zoo SAC entries (rl-baselines3-zoo, hyperparams/sac.yml, "Bullet envs") for the smoothness grid,
# in the Zoo's own format: each run reads one entry with
# `steady-local --hyperparams bench/smoothness/sac_pybullet.yml --hyperparams-entry ENV`.
# Values are the Zoo's, which are the paper's appendix ("SAC Hyperparameters" and "SAC Environment
# Specific Parameters": a linear learning-rate schedule for Hopper and Walker2D).
#
# The harness changes, on the command line (-p), never here:
#   n_timesteps      = --budget
#   learning_starts  = round(learning_starts x budget / n_timesteps) when the budget is smaller than
#                      n_timesteps (1 % of the budget for these entries, as the Zoo's 10000 of 1e6);
#                      unchanged at the entry's own n_timesteps
#   train_freq       = [1, "episode"], gradient_steps = -1 with --train-mode episodic (the default, the
#                      paper's protocol: "we apply the gradient updates only at the end of each episode")
# The exploration strategy (gSDE and its sample_freq, Gaussian, OU, ...) comes from --exploration, so
# use_sde / sde_sample_freq / log_std_init below only matter to the gSDE strategies.

# Not a PyBullet task: the Zoo's Pendulum entry with an explicit learning_starts (SB3's default), for
# smoke runs of the grid.
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  learning_starts: 100
  use_sde: True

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
  policy_kwargs: "dict(log_std_init=-3, net_arch=[400, 300])"

AntBulletEnv-v0:
  <<: *pybullet-defaults

HopperBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: lin_7.3e-4

Walker2DBulletEnv-v0:
  <<: *pybullet-defaults
  learning_rate: lin_7.3e-4
