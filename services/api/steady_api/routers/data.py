"""A run's recorded data: time series (downsampled), episode reports and evaluation points."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query
from sqlalchemy import func, select

from steady_api import models, series
from steady_api.deps import DbDep, RunId, StaffDep, readable_run
from steady_api.evaluations import Protocol, evaluation_points
from steady_api.schemas import EpisodeOut, EvaluationOut, Page, Series, responses
from steady_api.spec import NO_NUL, RunSpec

router = APIRouter(prefix="/api/v1/runs/{run_id}", tags=["data"])

ERRORS = responses(401, 403, 404)
MAX_NAMES = 64


@router.get("/metrics", response_model=Series, responses=ERRORS)
def run_metrics(
    run_id: RunId,
    db: DbDep,
    principal: StaffDep,
    names: Annotated[
        str | None,
        Query(
            max_length=4000,
            pattern=NO_NUL,
            description="Comma-separated series names (default: every available one).",
        ),
    ] = None,
    since_step: Annotated[int, Query(ge=0, le=2**62)] = 0,
    max_points: Annotated[int, Query(ge=2, le=10_000)] = 500,
) -> Series:
    """Time series `{name: [[step, value], ...]}`, each downsampled to at most max_points (bucket
    means over equal step ranges, computed by the database)."""
    readable_run(principal, db, run_id, robot_allowed=False)
    known = series.available(db, run_id)
    wanted = series.parse_names(names, known)
    if len(wanted) > MAX_NAMES:
        raise HTTPException(422, detail=f"names: at most {MAX_NAMES} series per request, got {len(wanted)}")
    data = {
        name: series.read_series(db, run_id, name, since_step=since_step, max_points=max_points)
        for name in wanted
    }
    points = {name: [[step, value] for step, value in rows] for name, rows in data.items()}
    return Series(series=points, available=known, downsampling=series.DOWNSAMPLING)


@router.get("/episodes", response_model=Page[EpisodeOut], responses=ERRORS)
def run_episodes(
    run_id: RunId,
    db: DbDep,
    principal: StaffDep,
    deterministic: Annotated[bool | None, Query(description="true: evaluation episodes only.")] = None,
    actor_id: Annotated[str | None, Query(max_length=64, pattern=NO_NUL)] = None,
    order: Annotated[Literal["asc", "desc"], Query(description="By arrival.")] = "asc",
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
) -> Page[EpisodeOut]:
    """Episode reports as they arrived over Zenoh."""
    readable_run(principal, db, run_id, robot_allowed=False)
    where = [models.Episode.run_id == run_id]
    if deterministic is not None:
        where.append(models.Episode.deterministic.is_(deterministic))
    if actor_id is not None:
        where.append(models.Episode.actor_id == actor_id)
    total = db.scalar(select(func.count()).select_from(models.Episode).where(*where)) or 0
    ordering = models.Episode.id.asc() if order == "asc" else models.Episode.id.desc()
    rows = db.scalars(select(models.Episode).where(*where).order_by(ordering).limit(limit).offset(offset))
    return Page[EpisodeOut](
        items=[EpisodeOut.model_validate(r) for r in rows], total=total, limit=limit, offset=offset
    )


@router.get("/evaluations", response_model=Page[EvaluationOut], responses=ERRORS)
def run_evaluations(
    run_id: RunId,
    db: DbDep,
    principal: StaffDep,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
) -> Page[EvaluationOut]:
    """The run's evaluation points in step order, from its evaluation actors' deterministic episodes
    (as the learner's evaluations.csv: each point's first eval.episodes, the final evaluation's first
    eval.final_episodes; in-progress points too)."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    spec = RunSpec.from_stored(run.spec)
    protocol = Protocol(
        every_steps=spec.eval.every_steps,
        episodes=spec.eval.episodes,
        final_episodes=spec.eval.final_episodes,
    )
    points, total = evaluation_points(db, run_id, protocol, limit=limit, offset=offset)
    return Page[EvaluationOut](
        items=[EvaluationOut(**p) for p in points], total=total, limit=limit, offset=offset
    )
