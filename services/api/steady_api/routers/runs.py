"""Runs: create with a validated spec, list, get, delete, and the lifecycle actions."""

from __future__ import annotations

import logging
import re
import secrets
from pathlib import Path
from typing import Annotated, Literal

import anyio
from fastapi import APIRouter, Body, HTTPException, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from sqlalchemy import case, delete, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from steady_api import lifecycle, models
from steady_api.admission import check_run_spec, run_folder
from steady_api.auth import Principal, require, require_run_access
from steady_api.deps import (
    BearerDep,
    DbDep,
    PrincipalDep,
    RunId,
    Services,
    ServicesDep,
    StaffDep,
    principal_of,
    readable_run,
)
from steady_api.models import utcnow
from steady_api.schemas import ActionRequest, Page, RunOut, responses
from steady_api.spec import NO_NUL, RunSpec

log = logging.getLogger(__name__)

RunState = Literal["created", "running", "paused", "stopping", "finished", "failed"]

router = APIRouter(prefix="/api/v1/runs", tags=["runs"])

ERRORS = responses(401, 403, 404)
CONFLICT = responses(409)


def new_run_id(name: str) -> str:
    """A readable, unique run id from the name: `pendulum-sde-3f9a1c` (fits the protocol's id syntax)."""
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.")[:40] or "run"
    return f"{slug}-{secrets.token_hex(3)}"


def workers_online(db: Session, run_ids: list[str]) -> dict[str, int]:
    """Training workers online per run (evaluation actors hold no slot of `spec.workers`)."""
    if not run_ids:
        return {}
    rows = db.execute(
        select(models.Worker.run_id, func.count())
        .where(
            models.Worker.run_id.in_(run_ids), models.Worker.online.is_(True), models.Worker.role != "eval"
        )
        .group_by(models.Worker.run_id)
    )
    return {run_id: int(n) for run_id, n in rows}


def run_out(run: models.Run, online: int) -> RunOut:
    spec, spec_error = RunSpec.read_stored(run.spec, run.id)
    return RunOut(
        id=run.id,
        name=run.name,
        state=run.state,  # type: ignore[arg-type]
        spec=spec,
        spec_error=spec_error,
        created_at=run.created_at,
        started_at=run.started_at,
        finished_at=run.finished_at,
        state_changed_at=run.state_changed_at,
        allowed_actions=lifecycle.allowed_actions(run.state),
        num_timesteps=run.num_timesteps,
        total_timesteps=run.total_timesteps,
        n_updates=run.n_updates,
        episodes=run.episodes,
        weights_version=run.weights_version,
        learner_online=run.learner_online,
        learner_endpoint=run.learner_endpoint,
        workers_online=online,
        estopped=run.estopped,
        stop_reason=run.stop_reason,
        error=run.error,
        last_status_at=run.last_status_at,
        counters={k: int(v) for k, v in (run.counters or {}).items()},
        metrics={k: float(v) for k, v in (run.status_metrics or {}).items()},
    )


def one_run_out(db: Session, run_id: str) -> RunOut:
    run = db.get(models.Run, run_id)
    if run is None:
        raise HTTPException(404, detail=f"no run {run_id!r}")
    db.refresh(run)
    return run_out(run, workers_online(db, [run_id]).get(run_id, 0))


@router.post("", status_code=201, response_model=RunOut, responses={**ERRORS, **responses(409)})
def create_run(spec: RunSpec, services: ServicesDep, db: DbDep, _: StaffDep) -> RunOut:
    """Validate and store a run (state `created`); nothing starts yet. 422 names what the robots
    would refuse to run (see `admission`) and a run id that is not a safe folder name."""
    check_run_spec(spec, services.settings)
    run_id = spec.run_id or new_run_id(spec.name)
    if spec.run_id is not None and db.get(models.Run, run_id) is not None:
        raise HTTPException(409, detail=f"run id {run_id!r} is taken")
    try:
        run_dir = run_folder(services.settings, run_id)
    except ValueError as error:
        entry = {"type": "value_error", "loc": ("body", "run_id"), "msg": str(error), "input": run_id}
        raise RequestValidationError([entry]) from None
    now = utcnow()
    run = models.Run(
        id=run_id,
        name=spec.name,
        env=spec.env,
        state="created",
        spec=spec.stored(),
        created_at=now,
        state_changed_at=now,
        run_dir=str(run_dir),
        total_timesteps=spec.total_timesteps,
        num_timesteps=0,
        n_updates=0,
        episodes=0,
        weights_version=-1,
        estopped=False,
        learner_online=False,
        counters={},
        status_metrics={},
    )
    db.add(run)
    try:
        db.commit()
    except IntegrityError:
        db.rollback()
        raise HTTPException(409, detail=f"run id {run_id!r} is taken") from None
    services.hub.publish("state", run_id, {"state": "created", "previous": None})
    return run_out(run, 0)


@router.get("", response_model=Page[RunOut], responses=ERRORS)
def list_runs(
    db: DbDep,
    _: StaffDep,
    state: Annotated[RunState | None, Query(description="Only runs in this state.")] = None,
    env: Annotated[
        str | None, Query(max_length=200, pattern=NO_NUL, description="Only runs of this env.")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
) -> Page[RunOut]:
    """Runs, newest first."""
    where = []
    if state is not None:
        where.append(models.Run.state == state)
    if env is not None:
        where.append(models.Run.env == env)
    total = db.scalar(select(func.count()).select_from(models.Run).where(*where)) or 0
    rows = db.scalars(
        select(models.Run)
        .where(*where)
        .order_by(models.Run.created_at.desc(), models.Run.id)
        .limit(limit)
        .offset(offset)
    ).all()
    online = workers_online(db, [r.id for r in rows])
    return Page[RunOut](
        items=[run_out(r, online.get(r.id, 0)) for r in rows], total=total, limit=limit, offset=offset
    )


@router.get("/{run_id}", response_model=RunOut, responses=ERRORS)
def get_run(run_id: RunId, db: DbDep, principal: PrincipalDep) -> RunOut:
    """One run (a robot token may read its own run)."""
    readable_run(principal, db, run_id, robot_allowed=True)
    return one_run_out(db, run_id)


@router.delete("/{run_id}", status_code=204, responses={**ERRORS, **CONFLICT})
def delete_run(run_id: RunId, services: ServicesDep, db: DbDep, principal: StaffDep) -> Response:
    """Delete a finished or failed run with its workers, episodes, metrics and robot tokens (its
    folder under runs_dir stays on disk)."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    state = run.state
    db.rollback()
    deleted = db.execute(
        delete(models.Run).where(models.Run.id == run_id, models.Run.state.in_(lifecycle.TERMINAL))
    )
    db.commit()
    if deleted.rowcount != 1:  # type: ignore[attr-defined]
        current = db.get(models.Run, run_id)
        if current is None:
            raise HTTPException(404, detail=f"no run {run_id!r}")
        raise lifecycle.IllegalTransition(run_id, "delete", current.state)
    if services.bridge is not None:
        services.bridge.unwatch(run_id)
    if services.recorder is not None:
        services.recorder.forget(run_id)
    if services.noise is not None:
        services.noise.forget(run_id)
    services.hub.publish("state", run_id, {"state": "deleted", "previous": state})
    return Response(status_code=204)


# -- lifecycle actions -------------------------------------------------------------------------
def _publish_state(services: Services, run_id: str, previous: str, state: str, **extra: object) -> None:
    services.hub.publish("state", run_id, {"state": state, "previous": previous, **extra})


def _command(services: Services, run_id: str, command: str, reason: str) -> None:
    if services.bridge is not None:
        services.bridge.command(run_id, command, reason)


ActionBody = Annotated[ActionRequest | None, Body(description="Optional reason, recorded and sent along.")]


@router.post("/{run_id}/start", response_model=RunOut, responses={**ERRORS, **CONFLICT, **responses(500)})
def start_run(
    run_id: RunId, services: ServicesDep, db: DbDep, principal: StaffDep, body: ActionBody = None
) -> RunOut:
    """created -> running: start the run's learner (a local process, or an external learner's turn)."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    spec = RunSpec.from_stored(run.spec)
    run_dir = Path(run.run_dir)
    previous, state = lifecycle.apply(db, run_id, "start", started_at=utcnow())
    if services.bridge is not None:
        services.bridge.watch(run_id)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        handle = services.executor.start(run_id, spec, run_dir)
    except Exception as error:
        log.exception("run %s: the learner could not be started", run_id)
        failed = lifecycle.finish(db, run_id, failed=True, error=f"the learner could not be started: {error}")
        if failed:
            _publish_state(services, run_id, state, failed)
        raise HTTPException(500, detail=f"the learner could not be started: {error}") from None
    recorded = db.execute(
        update(models.Run)
        .where(models.Run.id == run_id, models.Run.state.in_(lifecycle.ACTIVE))
        .values(learner_endpoint=handle.endpoints[0] if handle.endpoints else None, learner_pid=handle.pid)
    )
    db.commit()
    if recorded.rowcount != 1:  # type: ignore[attr-defined]
        # the run ended while its learner was being started (it failed): the learner must not linger
        services.executor.stop(run_id, handle.pid, kill=True)
    _publish_state(services, run_id, previous, state)
    return one_run_out(db, run_id)


@router.post("/{run_id}/pause", response_model=RunOut, responses={**ERRORS, **CONFLICT})
def pause_run(
    run_id: RunId, services: ServicesDep, db: DbDep, principal: StaffDep, body: ActionBody = None
) -> RunOut:
    """running -> paused: actors hold a safe action and wait; the learner keeps its state."""
    return _transition_and_command(run_id, "pause", services, db, principal, body)


@router.post("/{run_id}/resume", response_model=RunOut, responses={**ERRORS, **CONFLICT})
def resume_run(
    run_id: RunId, services: ServicesDep, db: DbDep, principal: StaffDep, body: ActionBody = None
) -> RunOut:
    """paused -> running."""
    return _transition_and_command(run_id, "resume", services, db, principal, body)


def _transition_and_command(
    run_id: str,
    action: str,
    services: Services,
    db: Session,
    principal: Principal,
    body: ActionRequest | None,
) -> RunOut:
    """A state change whose command carries the same name (pause, resume): change, command, announce."""
    readable_run(principal, db, run_id, robot_allowed=False)
    previous, state = lifecycle.apply(db, run_id, action)
    _command(services, run_id, action, body.reason if body else "")
    _publish_state(services, run_id, previous, state)
    return one_run_out(db, run_id)


@router.post("/{run_id}/stop", response_model=RunOut, responses={**ERRORS, **CONFLICT})
def stop_run(
    run_id: RunId, services: ServicesDep, db: DbDep, principal: StaffDep, body: ActionBody = None
) -> RunOut:
    """running | paused -> stopping (actors finish and leave, then the learner checkpoints and exits,
    then finished); created -> finished (cancelled)."""
    readable_run(principal, db, run_id, robot_allowed=False)
    reason = (body.reason if body else "") or "stopped by request"
    now = utcnow()
    previous, state = lifecycle.apply(
        db,
        run_id,
        "stop",
        stop_reason=reason,
        finished_at=case({"created": now}, value=models.Run.state, else_=models.Run.finished_at),
    )
    if state == "stopping":
        _command(services, run_id, "stop", reason)
    _publish_state(services, run_id, previous, state)
    return one_run_out(db, run_id)


@router.post("/{run_id}/estop", response_model=RunOut, responses={**ERRORS, **CONFLICT})
async def estop_run(
    run_id: RunId, request: Request, services: ServicesDep, credentials: BearerDep, body: ActionBody = None
) -> RunOut:
    """Emergency stop: every actor of the run holds its safe action and stops stepping at once; then
    the run stops as with stop. The command is published right after the token check, before the
    run is read or anything is written, on database connections and threads kept for it alone."""
    reason = (body.reason if body else "") or "emergency stop"

    def check_and_publish() -> None:
        principal = principal_of(services, credentials, request, services.priority_sessions)
        require(principal, "admin", "operator")
        require_run_access(principal, run_id, robot_allowed=False)
        _command(services, run_id, "estop", reason)

    await anyio.to_thread.run_sync(check_and_publish, limiter=services.priority_limiter)
    return await anyio.to_thread.run_sync(
        _record_estop, services, run_id, reason, limiter=services.record_limiter
    )


def _record_estop(services: Services, run_id: str, reason: str) -> RunOut:
    with (services.priority_sessions or services.sessions)() as db:
        previous, state = lifecycle.apply(db, run_id, "estop", estopped=True, stop_reason=reason)
        _publish_state(services, run_id, previous, state, estopped=True)
        return one_run_out(db, run_id)
