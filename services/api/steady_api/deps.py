"""FastAPI dependencies shared by the routers: the database session, the caller, the app's services."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated

import anyio
from fastapi import Depends, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session, sessionmaker

from steady_api import models
from steady_api.auth import Principal, authenticate, require, require_run_access, unauthorized
from steady_api.bridge import ZenohBridge
from steady_api.catchup import CatchUp
from steady_api.events import EventHub
from steady_api.executor import ExternalExecutor, LocalExecutor
from steady_api.noise import NoiseReplay
from steady_api.recorder import Recorder
from steady_api.schemas import SAFE_ID
from steady_api.settings import ApiSettings
from steady_api.streams import StreamSlots
from steady_api.supervisor import Supervisor
from steady_api.telemetry import Telemetry


@dataclass
class Services:
    """Everything the lifespan builds, kept on `app.state.services`."""

    settings: ApiSettings
    sessions: sessionmaker[Session]
    hub: EventHub
    telemetry: Telemetry
    executor: LocalExecutor | ExternalExecutor
    streams: StreamSlots
    priority_sessions: sessionmaker[Session] | None = None
    """A small pool of its own for the emergency stop's token lookup: it never waits for the main pool."""
    priority_limiter: anyio.CapacityLimiter | None = None
    """Worker threads of their own for the emergency stop's token check and publish: it never waits
    for the request threadpool."""
    record_limiter: anyio.CapacityLimiter | None = None
    """Worker threads of their own for recording an emergency stop (a write that may wait for the
    database), so that a slow write never holds up the next emergency stop's publish."""
    bridge: ZenohBridge | None = None
    recorder: Recorder | None = None
    catch_up: CatchUp | None = None
    supervisor: Supervisor | None = None
    noise: NoiseReplay | None = None


# `get_services` and the role checks are `async def`: they only read app state, so the event loop
# does them without a thread hop. Whatever touches the database is a plain `def` (FastAPI runs it in
# its threadpool): a lookup that waits for the pool must never block the event loop.


async def get_services(request: Request) -> Services:
    services: Services | None = getattr(request.app.state, "services", None)
    if services is None:
        raise HTTPException(503, detail="the api is starting or stopping")
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_db(services: ServicesDep) -> Iterator[Session]:
    session = services.sessions()
    try:
        yield session
    finally:
        session.close()


DbDep = Annotated[Session, Depends(get_db)]

_bearer = HTTPBearer(auto_error=False, description="A Steady token: `Authorization: Bearer <token>`.")
BearerDep = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def principal_of(
    services: Services,
    credentials: HTTPAuthorizationCredentials | None,
    request: Request,
    sessions: sessionmaker[Session] | None = None,
) -> Principal:
    """Who holds the request's bearer token (401 if nobody); the lookup uses a short session of
    its own (from `sessions`, default the main pool), returned before this returns."""
    if credentials is None:
        if request.headers.get("authorization"):
            raise unauthorized("the Authorization header must be 'Bearer <token>'")
        raise unauthorized("missing bearer token (Authorization: Bearer <token>)")
    admin = services.settings.admin_token
    with (sessions or services.sessions)() as db:
        return authenticate(credentials.credentials, db, admin.get_secret_value() if admin else None)


def get_principal(services: ServicesDep, credentials: BearerDep, request: Request) -> Principal:
    return principal_of(services, credentials, request)


PrincipalDep = Annotated[Principal, Depends(get_principal)]


async def admin(principal: PrincipalDep) -> Principal:
    return require(principal, "admin")


async def staff(principal: PrincipalDep) -> Principal:
    """admin or operator"""
    return require(principal, "admin", "operator")


AdminDep = Annotated[Principal, Depends(admin)]
StaffDep = Annotated[Principal, Depends(staff)]

RunId = Annotated[
    str,
    PathParam(
        pattern=SAFE_ID, max_length=64, description="A run id (letters, digits, `_.-`; not `.` or `..`)."
    ),
]


def run_or_404(db: Session, run_id: str) -> models.Run:
    run = db.get(models.Run, run_id)
    if run is None:
        raise HTTPException(404, detail=f"no run {run_id!r}")
    return run


def readable_run(principal: Principal, db: Session, run_id: str, *, robot_allowed: bool) -> models.Run:
    """The run, after the role check (403 comes before 404: a robot learns nothing of other runs)."""
    require_run_access(principal, run_id, robot_allowed=robot_allowed)
    return run_or_404(db, run_id)
