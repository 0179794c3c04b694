"""The actor's spool on disk: one file per held batch, and a `meta.json` with the incarnation.

Layout of a spool directory (one per actor):
  - `meta.json`: `{"run_id", "actor_id", "incarnation", "next_seq"}`; `next_seq` is a watermark (every
    batch below it was acknowledged or dropped), written when acknowledged files are deleted;
  - `<seq, 20 digits>.batch`: the encoded `TransitionBatch`, exactly as published.
Every file is written to a `.tmp` name and renamed, so a crash leaves either the whole file or none
(a stray `.tmp` is removed at the next start); `fsync=True` also survives a power cut.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
from collections import deque
from pathlib import Path

from steady_shared.protocol.messages import INCARNATION_MAX

log = logging.getLogger(__name__)

SUFFIX = ".batch"


class SpoolError(ValueError):
    """The spool directory cannot be used (another run's or actor's, or an unreadable meta file)."""


def new_incarnation() -> int:
    """A random incarnation in [1, INCARNATION_MAX]."""
    while True:
        value = secrets.randbits(63)
        if 1 <= value <= INCARNATION_MAX:
            return value


class SpoolDir:
    """Reads and writes one actor's spool directory (used by the spooler thread only)."""

    def __init__(self, path: Path, run_id: str, actor_id: str, *, fsync: bool = False) -> None:
        self.path = Path(path)
        self.run_id, self.actor_id, self.fsync = run_id, actor_id, fsync
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise SpoolError(f"cannot create spool directory {self.path}: {error}") from None
        self._on_disk: deque[int] = deque()
        """Seqs of the batch files on disk, ascending (written in order, deleted from the front)."""
        meta = self._read_meta()
        if meta is None:
            self.incarnation = new_incarnation()
            self.watermark = 0
            self._write_meta()
        else:
            self.incarnation, self.watermark = meta

    # -- meta ------------------------------------------------------------------------------------
    def _meta_path(self) -> Path:
        return self.path / "meta.json"

    def _read_meta(self) -> tuple[int, int] | None:
        path = self._meta_path()
        if not path.exists():
            return None
        try:
            meta = json.loads(path.read_text())
        except (OSError, ValueError) as error:
            raise SpoolError(f"spool meta file {path} is unreadable: {error}") from None
        if not isinstance(meta, dict):
            raise SpoolError(f"spool meta file {path} must hold a JSON object")
        if meta.get("run_id") != self.run_id or meta.get("actor_id") != self.actor_id:
            raise SpoolError(
                f"spool directory {self.path} belongs to run {meta.get('run_id')!r} actor "
                f"{meta.get('actor_id')!r}, not run {self.run_id!r} actor {self.actor_id!r}"
            )
        incarnation, watermark = meta.get("incarnation"), meta.get("next_seq", 0)
        if type(incarnation) is not int or not 1 <= incarnation <= INCARNATION_MAX:
            raise SpoolError(f"spool meta file {path}: incarnation must be an int in [1, 2**63-1]")
        if type(watermark) is not int or watermark < 0:
            raise SpoolError(f"spool meta file {path}: next_seq must be an int >= 0")
        return incarnation, watermark

    def _write_meta(self) -> None:
        meta = {
            "run_id": self.run_id,
            "actor_id": self.actor_id,
            "incarnation": self.incarnation,
            "next_seq": self.watermark,
        }
        self._write(self._meta_path(), json.dumps(meta).encode())

    def save_watermark(self, next_seq: int) -> None:
        """Record that every batch below `next_seq` is acknowledged or dropped (never moves back)."""
        if next_seq > self.watermark:
            self.watermark = next_seq
            self._write_meta()

    # -- batches ---------------------------------------------------------------------------------
    def _batch_path(self, seq: int) -> Path:
        return self.path / f"{seq:020d}{SUFFIX}"

    def load(self) -> list[tuple[int, bytes]]:
        """Every spooled batch (seq, bytes), ascending; stray temporary files are removed."""
        found: list[tuple[int, bytes]] = []
        for entry in self.path.iterdir():
            if entry.name.endswith(".tmp"):
                entry.unlink(missing_ok=True)
                continue
            if not entry.name.endswith(SUFFIX) or not entry.name[: -len(SUFFIX)].isdigit():
                continue
            try:
                found.append((int(entry.name[: -len(SUFFIX)]), entry.read_bytes()))
            except OSError as error:
                log.warning("skipped unreadable spool file %s: %s", entry, error)
        found.sort()
        self._on_disk = deque(seq for seq, _ in found)
        return found

    def write(self, seq: int, data: bytes) -> None:
        if self._on_disk and seq <= self._on_disk[-1]:
            raise ValueError(f"spool files are written in order: {seq} after {self._on_disk[-1]}")
        self._write(self._batch_path(seq), data)
        self._on_disk.append(seq)

    def unwrite(self, seq: int) -> None:
        """Remove the newest file again (its batch was numbered anew before it was held)."""
        if self._on_disk and self._on_disk[-1] == seq:
            self._on_disk.pop()
            self._batch_path(seq).unlink(missing_ok=True)

    def delete_below(self, seq: int) -> int:
        """Delete every spooled batch below `seq`; return how many were deleted."""
        deleted = 0
        while self._on_disk and self._on_disk[0] < seq:
            self._batch_path(self._on_disk.popleft()).unlink(missing_ok=True)
            deleted += 1
        return deleted

    def __len__(self) -> int:
        return len(self._on_disk)

    def _write(self, path: Path, data: bytes) -> None:
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as handle:
            handle.write(data)
            if self.fsync:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, path)
