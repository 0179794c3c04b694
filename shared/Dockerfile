# The Zenoh router (zenoh-python in router mode). Build from the repository root:
#   docker build -f shared/Dockerfile -t steady-router .
FROM python:3.11-slim
WORKDIR /app
COPY shared /app/shared
RUN pip install --no-cache-dir ./shared
EXPOSE 7447
ENTRYPOINT ["steady-router"]
CMD ["--listen", "tcp/0.0.0.0:7447"]
