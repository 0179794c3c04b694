"""FastAPI dependencies shared by the routers: the database session, the caller, the app's services."""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session, sessionmaker

from . import models
from .bridge import ZenohBridge
from .events import EventHub
from .executor import ExternalExecutor, LocalExecutor
from .noise import NoiseReplay
from .recorder import Recorder
from .security import Principal, authenticate, require, require_run_access, unauthorized
from .settings import ApiSettings
from .supervisor import Supervisor
from .telemetry import Telemetry


@dataclass
class Services:
    """Everything the lifespan builds, kept on `app.state.services`."""

    settings: ApiSettings
    sessions: sessionmaker[Session]
    hub: EventHub
    telemetry: Telemetry
    executor: LocalExecutor | ExternalExecutor
    bridge: ZenohBridge | None = None
    recorder: Recorder | None = None
    supervisor: Supervisor | None = None
    noise: NoiseReplay | None = None


# The dependencies below are `async def` on purpose: FastAPI runs every sync dependency in its
# threadpool, a thread hop per dependency per request. These only read app state or run one indexed
# SQLite lookup (WAL: readers never wait for the recorder's writes), so the event loop does them.


async def get_services(request: Request) -> Services:
    services: Services | None = getattr(request.app.state, "services", None)
    if services is None:
        raise HTTPException(503, detail="the api is starting or stopping")
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


async def get_db(services: ServicesDep) -> AsyncIterator[Session]:
    session = services.sessions()
    try:
        yield session
    finally:
        session.close()


DbDep = Annotated[Session, Depends(get_db)]

_bearer = HTTPBearer(auto_error=False, description="A Steady token: `Authorization: Bearer <token>`.")


async def get_principal(
    services: ServicesDep,
    db: DbDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    request: Request,
) -> Principal:
    if credentials is None:
        if request.headers.get("authorization"):
            raise unauthorized("the Authorization header must be 'Bearer <token>'")
        raise unauthorized("missing bearer token (Authorization: Bearer <token>)")
    admin = services.settings.admin_token
    return authenticate(credentials.credentials, db, admin.get_secret_value() if admin else None)


PrincipalDep = Annotated[Principal, Depends(get_principal)]


async def admin(principal: PrincipalDep) -> Principal:
    return require(principal, "admin")


async def staff(principal: PrincipalDep) -> Principal:
    """admin or operator"""
    return require(principal, "admin", "operator")


AdminDep = Annotated[Principal, Depends(admin)]
StaffDep = Annotated[Principal, Depends(staff)]


def run_or_404(db: Session, run_id: str) -> models.Run:
    run = db.get(models.Run, run_id)
    if run is None:
        raise HTTPException(404, detail=f"no run {run_id!r}")
    return run


def readable_run(principal: Principal, db: Session, run_id: str, *, robot_allowed: bool) -> models.Run:
    """The run, after the role check (403 comes before 404: a robot learns nothing of other runs)."""
    require_run_access(principal, run_id, robot_allowed=robot_allowed)
    return run_or_404(db, run_id)
