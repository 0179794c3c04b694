# docker compose up: a Zenoh router, the learner and two simulated PyBullet robots.
# The same processes run without Docker through `steady-local` (see README).
# The api service joins here with issue 4; until then runs are configured by the learner's flags.

x-actor: &actor
  build:
    context: .
    dockerfile: services/actor/Dockerfile
  depends_on:
    learner:
      condition: service_started
  restart: on-failure

services:
  router:
    build:
      context: .
      dockerfile: shared/Dockerfile
    command: ["--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "127.0.0.1:7447:7447"

  learner:
    build:
      context: .
      dockerfile: services/learner/Dockerfile
    command:
      - --run-id=cheetah
      - --run-dir=/app/runs/cheetah
      - --hyperparams=/app/configs/sac.yml
      - --env-id=HalfCheetahBulletEnv-v0
      - --zenoh-mode=client
      - --zenoh-connect=tcp/router:7447
    volumes:
      - ./runs:/app/runs
    depends_on:
      router:
        condition: service_started

  robot-0:
    <<: *actor
    command:
      - --run-id=cheetah
      - --actor-id=robot-0
      - --env=HalfCheetahBulletEnv-v0
      - --seed=1
      - --control-hz=30
      - --zenoh-mode=client
      - --zenoh-connect=tcp/router:7447

  robot-1:
    <<: *actor
    command:
      - --run-id=cheetah
      - --actor-id=robot-1
      - --env=HalfCheetahBulletEnv-v0
      - --seed=2
      - --control-hz=30
      - --zenoh-mode=client
      - --zenoh-connect=tcp/router:7447
