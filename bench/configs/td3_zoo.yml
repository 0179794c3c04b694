# TD3 entries the benchmarks train with (steady-local / steady-learner --algo td3), in the RL Zoo's
# format. Pendulum-v1 is the Zoo's own (rl-baselines3-zoo, hyperparams/td3.yml) without its exploration
# keys; the Bullet entries are the shared part of the paper's TD3 table (appendix, "TD3
# Hyperparameters"). The exploration is each strategy's, added by bench/learning_parity.py --algo td3:
# normal: noise_type normal, noise_std 0.1 (the Zoo's and the paper's); gsde: use_sde true with the
# paper's gSDE column (learning_rate 6e-4, train_freq = gradient_steps = 64, lr_sde 1.5e-3,
# log_std_init -3.62), on every env.

Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  gamma: 0.98
  buffer_size: 200000
  learning_starts: 10000
  gradient_steps: 1
  train_freq: 1
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[400, 300])"

HalfCheetahBulletEnv-v0: &td3-pybullet
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  gamma: 0.98
  buffer_size: 200000
  batch_size: 100
  tau: 0.005
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  learning_starts: 10000
  learning_rate: !!float 1e-3
  train_freq: [1, "episode"]
  gradient_steps: -1
  policy_kwargs: "dict(net_arch=[400, 300])"

HopperBulletEnv-v0:
  <<: *td3-pybullet

Walker2DBulletEnv-v0:
  <<: *td3-pybullet

AntBulletEnv-v0:
  <<: *td3-pybullet
