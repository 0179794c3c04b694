"""A run's checkpoints: the SB3 model zips its learner wrote under run_dir/checkpoint, and for a
`normalize` run the `vecnormalize.pkl` beside them (SB3's VecNormalize, which RL Zoo's enjoy reads)."""

from __future__ import annotations

import json
import os
import re
import stat
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import BinaryIO

from fastapi import APIRouter, HTTPException
from fastapi.responses import StreamingResponse
from steady_shared.params.normalize import VECNORMALIZE_FILE

from steady_api.deps import DbDep, RunId, StaffDep, readable_run
from steady_api.schemas import CheckpointOut, responses

router = APIRouter(prefix="/api/v1/runs/{run_id}/checkpoints", tags=["checkpoints"])

ERRORS = responses(401, 403, 404)
NAME = re.compile(r"^[A-Za-z0-9_.-]{1,200}\.zip$")
CHUNK = 1 << 20
"""Bytes per read while streaming a checkpoint."""


def inside(path: Path, root: Path) -> bool:
    """`path` is a regular file with one link (a hard link can name a file anywhere on the volume),
    not a symbolic link, and really lies under `root` (resolved)."""
    try:
        info = path.lstat()
        return stat.S_ISREG(info.st_mode) and info.st_nlink == 1 and path.resolve().is_relative_to(root)
    except OSError:
        return False


def opened(path: Path) -> tuple[BinaryIO, int] | None:
    """The file opened without following a link at its last component, and its size, if what was
    opened is still a regular file with one link (checked on the open descriptor, so a file swapped
    after the listing's check is not served); None otherwise."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
        os.close(fd)
        return None
    return os.fdopen(fd, "rb"), info.st_size


def chunks(handle: BinaryIO) -> Iterator[bytes]:
    with handle:
        while chunk := handle.read(CHUNK):
            yield chunk


def _checkpoints(run_dir: Path) -> dict[str, Path]:
    """The run's model zips: regular files under run_dir/checkpoint; symbolic links, and anything
    that resolves outside the run folder, are never listed (nor served)."""
    root = run_dir.resolve()
    directory = run_dir / "checkpoint"
    if directory.is_symlink() or not directory.is_dir() or not directory.resolve().is_relative_to(root):
        return {}
    found = [*sorted(directory.glob("*.zip")), directory / VECNORMALIZE_FILE]
    return {
        p.name: p
        for p in found
        if not p.name.startswith(".")
        and (NAME.match(p.name) or p.name == VECNORMALIZE_FILE)
        and inside(p, root)
    }


def _timesteps(path: Path) -> int | None:
    """The step count a checkpoint file belongs to: state.json for the latest (model.zip and
    vecnormalize.pkl), else the number in the name (model_<steps>.zip)."""
    if path.name in ("model.zip", VECNORMALIZE_FILE):
        try:
            return int(json.loads((path.parent / "state.json").read_text())["num_timesteps"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
    match = re.search(r"(\d+)", path.stem)
    return int(match.group(1)) if match else None


@router.get("", response_model=list[CheckpointOut], responses=ERRORS)
def list_checkpoints(run_id: RunId, db: DbDep, principal: StaffDep) -> list[CheckpointOut]:
    run = readable_run(principal, db, run_id, robot_allowed=False)
    out = []
    for name, path in _checkpoints(Path(run.run_dir)).items():
        try:
            info = path.stat()
        except OSError:
            continue
        out.append(
            CheckpointOut(
                name=name,
                size=info.st_size,
                num_timesteps=_timesteps(path),
                created_at=datetime.fromtimestamp(info.st_mtime, UTC),
            )
        )
    return out


@router.get(
    "/{name}",
    response_class=StreamingResponse,
    responses={
        **ERRORS,
        200: {
            "content": {"application/zip": {}, "application/octet-stream": {}},
            "description": "The SB3 model zip, or the run's vecnormalize.pkl.",
        },
    },
)
def download_checkpoint(run_id: RunId, name: str, db: DbDep, principal: StaffDep) -> StreamingResponse:
    """The SB3 zip (`SAC.load` opens it), or `vecnormalize.pkl` (`VecNormalize.load` opens it). Only
    names listed by the checkpoint list are served, and only regular files with one link inside the
    run folder: a symbolic link, a hard link or a path leaving the run folder is a 404."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    path = _checkpoints(Path(run.run_dir)).get(name)
    served = opened(path) if path is not None and inside(path, Path(run.run_dir).resolve()) else None
    if served is None:
        raise HTTPException(404, detail=f"run {run_id} has no checkpoint {name!r}")
    handle, size = served
    media = "application/octet-stream" if name == VECNORMALIZE_FILE else "application/zip"
    headers = {
        "content-length": str(size),
        "content-disposition": f'attachment; filename="{run_id}-{name}"',
    }
    return StreamingResponse(chunks(handle), media_type=media, headers=headers)
