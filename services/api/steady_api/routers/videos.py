"""A run's evaluation videos: the MP4 files its evaluation actors rendered into run_dir/videos
(`steady-actor --video-dir`; steady-local --eval-videos points its evaluation actor there), listed
and downloaded like the checkpoints (regular single-link files inside the run folder only)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, HTTPException
from fastapi import Path as PathParam
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, Field

from steady_api.deps import DbDep, RunId, StaffDep, readable_run
from steady_api.routers.checkpoints import chunks, inside, opened
from steady_api.schemas import responses

router = APIRouter(prefix="/api/v1/runs/{run_id}/videos", tags=["checkpoints"])

ERRORS = responses(401, 403, 404)
FOLDER = "videos"
NAME = re.compile(r"^eval-(\d{1,19})-([A-Za-z0-9_.-]{1,64})-(\d{1,9})\.mp4$")
"""What steady_actor.video writes: eval-{STEP}-{ACTOR}-{N}.mp4."""


class VideoOut(BaseModel):
    name: str
    eval_at_step: int = Field(description="The evaluation point the episode belongs to.")
    actor_id: str
    size_bytes: int


def video_files(run_dir: Path) -> dict[str, Path]:
    """name -> path of the run's evaluation videos (regular single-link files inside the run folder)."""
    root = run_dir.resolve()
    directory = run_dir / FOLDER
    if directory.is_symlink() or not directory.is_dir() or not directory.resolve().is_relative_to(root):
        return {}
    return {p.name: p for p in directory.iterdir() if NAME.match(p.name) and inside(p, root)}


@router.get("", response_model=list[VideoOut], responses=ERRORS)
def list_videos(run_id: RunId, db: DbDep, principal: StaffDep) -> list[VideoOut]:
    """The run's evaluation videos, by evaluation point then name."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    out = []
    for name, path in video_files(Path(run.run_dir)).items():
        match = NAME.match(name)
        assert match is not None
        try:
            size = path.stat().st_size
        except OSError:
            continue
        out.append(
            VideoOut(name=name, eval_at_step=int(match.group(1)), actor_id=match.group(2), size_bytes=size)
        )
    return sorted(out, key=lambda v: (v.eval_at_step, v.name))


@router.get(
    "/{name}",
    response_class=StreamingResponse,
    responses={**ERRORS, 200: {"content": {"video/mp4": {}}, "description": "An MP4 file."}},
)
def download_video(
    run_id: RunId,
    name: Annotated[str, PathParam(max_length=120, pattern=NAME.pattern)],
    db: DbDep,
    principal: StaffDep,
) -> StreamingResponse:
    """One evaluation video."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    path = video_files(Path(run.run_dir)).get(name)
    served = opened(path) if path is not None else None
    if served is None:
        raise HTTPException(404, detail=f"run {run_id} has no video {name!r}")
    handle, size = served
    headers = {"content-length": str(size), "content-disposition": f'attachment; filename="{run_id}-{name}"'}
    return StreamingResponse(chunks(handle), media_type="video/mp4", headers=headers)
