# RL Zoo (rl-baselines3-zoo, hyperparams/sac.yml) entries the benchmarks train with, in the Zoo's own
# format: steady-learner reads one entry with `--hyperparams bench/configs/zoo_sac.yml --env-id ENV`,
# and the plain-SB3 baselines in bench/*.py read the same entry. Keys left out are SB3's defaults.
# The benchmarks override n_timesteps (and, for a shortened budget, learning_starts) and the
# train_freq / gradient_steps / sde_sample_freq of each training mode with -p on the command line.

Pendulum-v1:
  n_timesteps: 20000
  policy: MlpPolicy
  learning_rate: 0.001
  use_sde: true

HalfCheetahBulletEnv-v0:
  n_timesteps: 1000000
  policy: MlpPolicy
  learning_rate: 0.00073
  buffer_size: 300000
  batch_size: 256
  ent_coef: auto
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  learning_starts: 10000
  use_sde: true
  policy_kwargs: "dict(log_std_init=-3, net_arch=[400, 300])"

# rl-baselines3-zoo's own entries (hyperparams/sac.yml of the rl_zoo3 wheel), as written there
HopperBulletEnv-v0:
  n_timesteps: 1000000
  policy: MlpPolicy
  learning_rate: lin_7.3e-4
  buffer_size: 300000
  batch_size: 256
  ent_coef: auto
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  learning_starts: 10000
  use_sde: true
  policy_kwargs: "dict(log_std_init=-3, net_arch=[400, 300], use_expln=True)"

Walker2DBulletEnv-v0:
  n_timesteps: 1000000
  policy: MlpPolicy
  learning_rate: lin_7.3e-4
  buffer_size: 300000
  batch_size: 256
  ent_coef: auto
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  learning_starts: 10000
  use_sde: true
  policy_kwargs: "dict(log_std_init=-3, net_arch=[400, 300], use_expln=True)"
