"""The app factory: `create_app(settings)` builds the FastAPI application; its lifespan builds the rest.

At start the lifespan migrates the database (`alembic upgrade head`, unless turned off), opens the
engine, the Zenoh bridge and its recorder thread, watches every active run again (liveliness history
and the next status catch the api up after a restart), and starts the learner supervisor. At shutdown
it stops them in reverse order. Learners are never stopped by the api shutting down.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import anyio
from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy import func, select, update
from starlette.exceptions import HTTPException as StarletteHTTPException

from steady_api import lifecycle, migrate, models
from steady_api.bridge import ZenohBridge
from steady_api.catchup import CatchUp
from steady_api.db import make_engine, make_sessionmaker
from steady_api.deps import Services
from steady_api.docs_pages import add_docs_pages
from steady_api.events import EventHub
from steady_api.executor import make_executor
from steady_api.limits import BodySizeLimit
from steady_api.noise import NoiseReplay
from steady_api.recorder import Recorder
from steady_api.routers import checkpoints, data, events, health, policies, runs, users, videos, workers
from steady_api.settings import ApiSettings
from steady_api.spec import StoredSpecError
from steady_api.streams import StreamSlots
from steady_api.supervisor import Supervisor
from steady_api.telemetry import RUN_COUNTER_FIGURES, RequestMetrics, Telemetry

log = logging.getLogger(__name__)

PRIORITY_POOL = 2
"""Database connections and threads kept for the emergency stop alone."""
BODY_PARSE_ERROR = "There was an error parsing the body"

DESCRIPTION = """Steady's control plane: runs, workers and their noise streams, metrics, checkpoints.

Every route but `/healthz` and `/readyz` needs `Authorization: Bearer <token>`: 401 when it is missing
or unknown, 403 when the token's role may not do this (robot tokens only ever see their own run)."""


def _explain(error: dict[str, Any]) -> dict[str, Any]:
    """FastAPI's 422 entry, with a sentence that names the field for unknown keys, and no input echo
    (an unknown hyperparameter's sentence, with the algorithm's known keys, comes from the spec)."""
    loc = list(error.get("loc", ()))
    msg = str(error.get("msg", ""))
    kind = str(error.get("type", ""))
    if kind == "extra_forbidden" and loc:
        msg = f"unknown field {loc[-1]!r}"
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    return {"loc": loc, "msg": msg, "type": kind}


def _state_reader(app: FastAPI) -> Any:
    def read() -> tuple[dict[str, int], int]:
        services: Services | None = getattr(app.state, "services", None)
        if services is None:
            return {}, 0
        with services.sessions() as db:
            rows = db.execute(select(models.Run.state, func.count()).group_by(models.Run.state)).all()
            online = db.scalar(
                select(func.count()).select_from(models.Worker).where(models.Worker.online.is_(True))
            )
        counts = dict.fromkeys(lifecycle.STATES, 0)
        counts.update({state: int(n) for state, n in rows})
        return counts, int(online or 0)

    return read


def _training_reader(app: FastAPI) -> Any:
    def read() -> list[dict[str, Any]]:
        services: Services | None = getattr(app.state, "services", None)
        if services is None:
            return []
        with services.sessions() as db:
            runs = db.scalars(select(models.Run).where(models.Run.state.in_(lifecycle.ACTIVE))).all()
            workers = db.scalars(
                select(models.Worker).where(
                    models.Worker.run_id.in_([r.id for r in runs]), models.Worker.role != "eval"
                )
            ).all()
        figures = []
        for run in runs:
            own = [w for w in workers if w.run_id == run.id]
            returns = [w.last_return for w in own if w.last_return is not None]
            costs = [w.continuity_cost for w in own if w.continuity_cost is not None]
            counters = run.counters or {}
            figures.append(
                {
                    "run_id": run.id,
                    "timesteps": run.num_timesteps,
                    "gradient_steps": run.n_updates,
                    "weights_version": run.weights_version,
                    "episodes": run.episodes,
                    "workers_online": sum(1 for w in own if w.online),
                    "last_return": sum(returns) / len(returns) if returns else None,
                    "continuity_cost": sum(costs) / len(costs) if costs else None,
                    **{name: counters.get(counter, 0) for name, counter in RUN_COUNTER_FIGURES.items()},
                    "intervention_rate": (run.status_metrics or {}).get("rollout/intervention_rate"),
                }
            )
        return figures

    return read


def create_app(settings: ApiSettings) -> FastAPI:
    telemetry = Telemetry()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if settings.migrate_on_start:
            await run_in_threadpool(migrate.upgrade, settings.database_url)
        engine = make_engine(settings.database_url)
        priority_engine = make_engine(settings.database_url, pool_size=PRIORITY_POOL)
        sessions = make_sessionmaker(engine)
        services = Services(
            settings=settings,
            sessions=sessions,
            hub=EventHub(settings.events_buffer),
            telemetry=telemetry,
            executor=make_executor(settings),
            streams=StreamSlots(settings.max_event_streams, settings.max_event_streams_per_token),
            priority_sessions=make_sessionmaker(priority_engine),
            priority_limiter=anyio.CapacityLimiter(PRIORITY_POOL),
            record_limiter=anyio.CapacityLimiter(PRIORITY_POOL),
            noise=NoiseReplay(),
        )
        bridge: ZenohBridge | None = None
        if settings.zenoh_enabled:
            bridge = ZenohBridge(settings, telemetry)
            await run_in_threadpool(bridge.open)
            services.bridge = bridge
            services.recorder = Recorder(bridge, sessions, services.hub, telemetry)
            services.recorder.start()
            with sessions() as db:
                active = db.scalars(select(models.Run.id).where(models.Run.state.in_(lifecycle.ACTIVE))).all()
                # who is online is re-learned from liveliness history; tokens that vanished meanwhile
                # would otherwise never be reported gone
                db.execute(update(models.Worker).values(online=False))
                db.execute(update(models.Run).values(learner_online=False))
                db.commit()
            for run_id in active:
                bridge.watch(run_id)
            if active:
                log.info("watching %d active run(s) again: %s", len(active), ", ".join(active))
            # after the watches: a report both received live and read back is stored once
            services.catch_up = CatchUp(sessions, bridge.inbox)
            services.catch_up.start()
        services.supervisor = Supervisor(settings, sessions, services.executor, bridge, services.hub)
        services.supervisor.start()
        app.state.services = services
        try:
            yield
        finally:
            app.state.services = None
            services.supervisor.stop()
            if services.catch_up is not None:
                services.catch_up.stop()
            if services.recorder is not None:
                services.recorder.stop()
            if bridge is not None:
                await run_in_threadpool(bridge.close)
            services.executor.close()
            engine.dispose()
            priority_engine.dispose()

    app = FastAPI(
        title="Steady api",
        version="1.0.0",
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # served with local assets: add_docs_pages
        redoc_url=None,
    )
    add_docs_pages(app)
    app.state.services = None
    app.state.settings = settings
    telemetry.add_state_collector(_state_reader(app))
    telemetry.add_training_collector(_training_reader(app))

    @app.exception_handler(lifecycle.IllegalTransition)
    async def _conflict(request: Request, error: lifecycle.IllegalTransition) -> JSONResponse:
        body = {"detail": str(error), "state": error.state, "allowed_actions": error.allowed}
        return JSONResponse(body, status_code=409)

    @app.exception_handler(lifecycle.RunNotFound)
    async def _not_found(request: Request, error: lifecycle.RunNotFound) -> JSONResponse:
        return JSONResponse({"detail": f"no run {error.args[0]!r}"}, status_code=404)

    @app.exception_handler(StoredSpecError)
    async def _stale_spec(request: Request, error: StoredSpecError) -> JSONResponse:
        detail = f"this run's stored spec no longer validates, so it cannot be started or joined: {error}"
        return JSONResponse({"detail": detail}, status_code=409)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, error: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": [_explain(e) for e in error.errors()]}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, error: StarletteHTTPException) -> Response:
        if error.status_code == 400 and error.detail == BODY_PARSE_ERROR:
            # FastAPI's 400 for a body that is not even text (invalid UTF-8): a 422 like any bad body
            entry = {"loc": ["body"], "msg": "the body is not valid UTF-8 JSON", "type": "json_invalid"}
            return JSONResponse({"detail": [entry]}, status_code=422)
        return await http_exception_handler(request, error)

    for module in (health, users, runs, workers, data, checkpoints, policies, videos, events):
        app.include_router(module.router)
    try:
        dashboard = importlib.import_module("steady_api.dashboard")
    except ImportError:
        dashboard = None
    if dashboard is not None and hasattr(dashboard, "router"):
        app.include_router(dashboard.router)

    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(RequestMetrics, telemetry=telemetry)
    return app
