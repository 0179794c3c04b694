"""Health (no auth) and Prometheus metrics (any role but robot)."""

from __future__ import annotations

from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from sqlalchemy import text

from steady_api.deps import ServicesDep, StaffDep
from steady_api.schemas import Health, responses

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Health:
    """The process answers (liveness)."""
    return Health(status="ok")


@router.get("/readyz", response_model=Health, responses={503: {"model": Health, "description": "Not ready."}})
def readyz(services: ServicesDep) -> Response:
    """Ready to serve: the database answers and the Zenoh session is open (503 otherwise)."""
    checks: dict[str, object] = {}
    ok = True
    try:
        with services.sessions() as db:
            db.execute(text("SELECT 1"))
        checks["database"] = "ok"
    except Exception as error:
        checks["database"] = f"error: {type(error).__name__}"
        ok = False
    if services.settings.zenoh_enabled:
        bridge = services.bridge
        if bridge is not None and bridge.is_open:
            checks["zenoh"] = "ok"
            checks["zenoh_session"] = bridge.session_id()
            checks["watched_runs"] = len(bridge.watched())
        else:
            checks["zenoh"] = "closed"
            ok = False
    else:
        checks["zenoh"] = "disabled"
    body = Health(status="ready" if ok else "unavailable", checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if ok else 503)


@router.get(
    "/metrics",
    responses={200: {"content": {"text/plain": {}}}, **responses(401, 403)},
    response_class=Response,
)
def prometheus(services: ServicesDep, _: StaffDep) -> Response:
    """Prometheus text exposition of the api's own metrics."""
    return Response(generate_latest(services.telemetry.registry), media_type=CONTENT_TYPE_LATEST)
