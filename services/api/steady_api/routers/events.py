"""Server-sent events: run state changes, episode reports, learner status, workers online/offline."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Header, Request
from fastapi.responses import StreamingResponse

from ..deps import DbDep, Services, ServicesDep, StaffDep, readable_run
from ..schemas import Responses, responses

router = APIRouter(prefix="/api/v1", tags=["events"])

ERRORS = responses(401, 403, 404)
KEEPALIVE_S = 15.0
SSE: Responses = {
    200: {"content": {"text/event-stream": {}}, "description": "An event stream (text/event-stream)."}
}


async def _stream(
    request: Request, services: Services, run_id: str | None, last_event_id: int | None
) -> AsyncIterator[str]:
    sub, missed = services.hub.subscribe(run_id, last_event_id)
    services.telemetry.sse_clients.inc()
    try:
        yield "retry: 2000\n: connected\n\n"
        for old in missed:
            yield old.sse()
        lagged = 0
        loop = asyncio.get_running_loop()
        last_sent = loop.time()
        while not await request.is_disconnected():
            event = await sub.get(timeout_s=1.0)
            if sub.lagged != lagged:
                yield f'event: lagged\ndata: {{"dropped": {sub.lagged - lagged}}}\n\n'
                lagged = sub.lagged
            if event is not None:
                yield event.sse()
                last_sent = loop.time()
            elif loop.time() - last_sent >= KEEPALIVE_S:
                yield ": keepalive\n\n"
                last_sent = loop.time()
    finally:
        sub.close()
        services.telemetry.sse_clients.dec()


def _last_id(value: str | None) -> int | None:
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


HEADERS = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}


@router.get("/runs/{run_id}/events", response_class=StreamingResponse, responses={**ERRORS, **SSE})
def run_events(
    run_id: str,
    request: Request,
    services: ServicesDep,
    db: DbDep,
    principal: StaffDep,
    last_event_id: Annotated[str | None, Header(max_length=32)] = None,
) -> StreamingResponse:
    """Events of one run: `state`, `episode`, `status`, `worker`, `learner` (and `lagged` when this
    client fell behind). Reconnect with Last-Event-ID to get the events missed meanwhile."""
    readable_run(principal, db, run_id, robot_allowed=False)
    db.close()
    stream = _stream(request, services, run_id, _last_id(last_event_id))
    return StreamingResponse(stream, media_type="text/event-stream", headers=HEADERS)


@router.get("/events", response_class=StreamingResponse, responses={**ERRORS, **SSE})
def all_events(
    request: Request,
    services: ServicesDep,
    principal: StaffDep,
    last_event_id: Annotated[str | None, Header(max_length=32)] = None,
) -> StreamingResponse:
    """Events of every run (the same stream as per run)."""
    stream = _stream(request, services, None, _last_id(last_event_id))
    return StreamingResponse(stream, media_type="text/event-stream", headers=HEADERS)
