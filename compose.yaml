# docker compose up: a Zenoh router, the api, the learner and two simulated PyBullet robots.
# The same processes run without Docker through `steady-local` (see README; `--api` adds the api).
# Here the learner is its own service (the api's "external" executor): create the run over REST with
# "run_id": "cheetah" to record and command it (docs/api.md). Set STEADY_ADMIN_TOKEN before `up`.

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

  api:
    build:
      context: .
      dockerfile: services/api/Dockerfile
    environment:
      STEADY_ADMIN_TOKEN: ${STEADY_ADMIN_TOKEN:?set STEADY_ADMIN_TOKEN}
      STEADY_HOST: 0.0.0.0
      STEADY_PORT: "8000"
      STEADY_DATABASE_URL: sqlite:////app/data/steady-api.db
      STEADY_EXECUTOR: external
      STEADY_ZENOH_MODE: client
      STEADY_ZENOH_CONNECT: '["tcp/router:7447"]'
      STEADY_ZENOH_LISTEN: "[]"
      STEADY_EXTERNAL_LEARNER_CONNECT: '["tcp/router:7447"]'
      STEADY_ACTOR_ZENOH_MODE: client
      STEADY_ACTOR_ZENOH_LISTEN: "[]"
      STEADY_RUNS_DIR: /app/runs
    volumes:
      - ./runs:/app/runs
      - api-data:/app/data
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      router:
        condition: service_started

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

volumes:
  api-data:
