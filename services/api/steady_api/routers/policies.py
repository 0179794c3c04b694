"""A run's deployable policies (`steady_shared.policy_file`): the files its learner wrote under
run_dir/checkpoint/policies at each checkpoint and at the end, one per weights version. `steady
export RUN` downloads one; `steady-actor --policy FILE --deterministic` runs it with numpy alone."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import StreamingResponse
from steady_shared.policy_file import SUFFIX

from steady_api.deps import DbDep, RunId, StaffDep, readable_run
from steady_api.routers.checkpoints import chunks, inside, opened
from steady_api.schemas import responses

router = APIRouter(prefix="/api/v1/runs/{run_id}/policy", tags=["checkpoints"])

ERRORS = responses(401, 403, 404)
FOLDER = ("checkpoint", "policies")
VERSIONED = re.compile(rf"^v(\d{{1,19}}){re.escape(SUFFIX)}$")


def policy_files(run_dir: Path) -> dict[int, Path]:
    """Weights version -> policy file, for the regular single-link files inside the run folder."""
    root = run_dir.resolve()
    directory = run_dir.joinpath(*FOLDER)
    if directory.is_symlink() or not directory.is_dir() or not directory.resolve().is_relative_to(root):
        return {}
    found = {}
    for path in directory.iterdir():
        match = VERSIONED.match(path.name)
        if match and inside(path, root):
            found[int(match.group(1))] = path
    return found


@router.get("/versions", response_model=list[int], responses=ERRORS)
def list_policy_versions(run_id: RunId, db: DbDep, principal: StaffDep) -> list[int]:
    """The weights versions that have a deployable policy file, oldest first."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    return sorted(policy_files(Path(run.run_dir)))


@router.get(
    "",
    response_class=StreamingResponse,
    responses={
        **ERRORS,
        200: {"content": {"application/octet-stream": {}}, "description": "A .steady policy file."},
    },
)
def download_policy(
    run_id: RunId,
    db: DbDep,
    principal: StaffDep,
    version: Annotated[int | None, Query(ge=0, le=2**63 - 1, description="Default: the newest.")] = None,
) -> StreamingResponse:
    """The deployable policy of one weights version (the newest by default)."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    files = policy_files(Path(run.run_dir))
    if not files:
        raise HTTPException(
            404, detail=f"run {run_id} has no deployable policy yet (one is written at each checkpoint)"
        )
    chosen = max(files) if version is None else version
    path = files.get(chosen)
    served = opened(path) if path is not None else None
    if served is None:
        raise HTTPException(
            404,
            detail=f"run {run_id} has no policy of weights version {chosen} (newest: {sorted(files)[-5:]})",
        )
    handle, size = served
    headers = {
        "content-length": str(size),
        "content-disposition": f'attachment; filename="{run_id}-v{chosen}{SUFFIX}"',
        "x-steady-weights-version": str(chosen),
    }
    return StreamingResponse(chunks(handle), media_type="application/octet-stream", headers=headers)
