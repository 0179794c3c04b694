"""Server-sent events: run state changes, episode reports, learner status, workers online/offline.

A stream holds no database session (the run is checked with a short one before it starts) and
counts against `max_event_streams` (503) and `max_event_streams_per_token` (429)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Header, Request
from fastapi.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from steady_api.auth import Principal
from steady_api.deps import RunId, Services, ServicesDep, StaffDep, readable_run
from steady_api.schemas import Responses, responses

router = APIRouter(prefix="/api/v1", tags=["events"])

ERRORS = responses(401, 403, 404)
KEEPALIVE_S = 15.0
FULL: Responses = {
    429: {"description": "This token already holds its limit of open event streams."},
    503: {"description": "The api already serves its limit of open event streams."},
}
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


class _SlotStream(StreamingResponse):
    """An event stream that gives its slot back when the response ends, however it ends (a stream
    whose client left before the first byte never runs its generator's cleanup)."""

    def __init__(self, stream: AsyncIterator[str], services: Services, holder: str) -> None:
        super().__init__(stream, media_type="text/event-stream", headers=HEADERS)
        self._slots = services.streams
        self._holder = holder

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self._slots.release(self._holder)


def _open(
    request: Request, services: Services, principal: Principal, run_id: str | None, last_event_id: str | None
) -> StreamingResponse:
    """Take a stream slot (429/503 when full) and start the stream; no database session is held."""
    holder = f"user:{principal.user_id}" if principal.user_id is not None else f"name:{principal.name}"
    services.streams.acquire(holder)
    try:
        stream = _stream(request, services, run_id, _last_id(last_event_id))
        return _SlotStream(stream, services, holder)
    except BaseException:
        services.streams.release(holder)
        raise


@router.get("/runs/{run_id}/events", response_class=StreamingResponse, responses={**ERRORS, **SSE, **FULL})
def run_events(
    run_id: RunId,
    request: Request,
    services: ServicesDep,
    principal: StaffDep,
    last_event_id: Annotated[str | None, Header(max_length=32)] = None,
) -> StreamingResponse:
    """Events of one run: `state`, `episode`, `status`, `worker`, `learner` (and `lagged` when this
    client fell behind). Reconnect with Last-Event-ID to get the events missed meanwhile."""
    with services.sessions() as db:
        readable_run(principal, db, run_id, robot_allowed=False)
    return _open(request, services, principal, run_id, last_event_id)


@router.get("/events", response_class=StreamingResponse, responses={**ERRORS, **SSE, **FULL})
def all_events(
    request: Request,
    services: ServicesDep,
    principal: StaffDep,
    last_event_id: Annotated[str | None, Header(max_length=32)] = None,
) -> StreamingResponse:
    """Events of every run (the same stream as per run)."""
    return _open(request, services, principal, None, last_event_id)
