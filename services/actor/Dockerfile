# A simulated robot: the actor with PyBullet. Build from the repository root:
#   docker build -f services/actor/Dockerfile -t steady-actor .
FROM python:3.11-slim
WORKDIR /app
COPY shared /app/shared
COPY services/actor /app/services/actor
RUN pip install --no-cache-dir ./shared "./services/actor[bullet]"
# No torch, no stable-baselines3: the robot side stays light.
ENTRYPOINT ["steady-actor"]
