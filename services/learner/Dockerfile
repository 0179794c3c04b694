# The learner (SB3 + torch). Build from the repository root:
#   docker build -f services/learner/Dockerfile -t steady-learner .
# TORCH_SPEC picks the torch build; pass PIP_EXTRA_INDEX_URL to take a CPU-only wheel index.
FROM python:3.11-slim
ARG TORCH_SPEC=torch==2.13.0
ARG PIP_EXTRA_INDEX_URL=
WORKDIR /app
RUN pip install --no-cache-dir "${TORCH_SPEC}"
COPY shared /app/shared
COPY services/learner /app/services/learner
COPY configs /app/configs
RUN pip install --no-cache-dir ./shared ./services/learner
VOLUME /app/runs
ENTRYPOINT ["steady-learner"]
