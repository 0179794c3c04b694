"""Steady's control plane: a FastAPI service for runs, workers, noise streams, metrics and checkpoints.

`create_app(settings)` (in `steady_api.app`) builds the application; nothing is built at import time.
The `steady-api` console script (`steady_api.cli`) migrates the database and serves it with uvicorn.
"""
