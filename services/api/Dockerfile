# The control plane (FastAPI + uvicorn, SQLAlchemy, Zenoh; no torch). Build from the repository root:
#   docker build -f services/api/Dockerfile -t steady-api .
FROM python:3.11-slim
WORKDIR /app
COPY shared /app/shared
COPY services/api /app/services/api
RUN pip install --no-cache-dir ./shared ./services/api
VOLUME /app/data
EXPOSE 8000
ENTRYPOINT ["steady-api"]
CMD ["serve"]
