"""The learner's write-ahead log: what it received, on disk before it is acknowledged.

Records live in segment files ``{index:012d}.wal`` in one folder. A record is framed as
``length (u32 LE) | crc32 of kind+payload (u32 LE) | kind (u8) | payload``. A position is one int,
``segment index << 40 | byte offset`` just after a record, so positions only grow: every open starts
a new segment, and a segment rolls over at `segment_bytes`. Reading stops at the first record that is
cut short or fails its CRC (a write the process died in) and truncates the file there.

Thread use: the inbox thread appends and flushes; the main thread deletes old segments after a
checkpoint. One lock guards the file and the segment list.
"""

from __future__ import annotations

import logging
import os
import struct
import threading
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

log = logging.getLogger(__name__)

OFFSET_BITS = 40
HEADER = struct.Struct("<IIB")
SUFFIX = ".wal"
DEFAULT_SEGMENT_BYTES = 64 * 1024 * 1024
MAX_RECORD_BYTES = 1 << 30
READ_BUFFER_BYTES = 1 << 20


def position(segment: int, offset: int) -> int:
    return (segment << OFFSET_BITS) | offset


def split(pos: int) -> tuple[int, int]:
    return pos >> OFFSET_BITS, pos & ((1 << OFFSET_BITS) - 1)


class WriteAheadLog:
    """Append-only framed records in segment files (see the module docstring)."""

    def __init__(self, directory: Path, *, segment_bytes: int = DEFAULT_SEGMENT_BYTES, fsync: bool = False):
        if segment_bytes < HEADER.size + 1:
            raise ValueError(f"segment_bytes must be > {HEADER.size}, got {segment_bytes}")
        self.directory = directory
        self.segment_bytes = segment_bytes
        self.fsync = fsync
        self._lock = threading.Lock()
        self._fd: int | None = None
        self._segment = -1
        self._offset = 0
        self._dirty = False
        self._read_handle: BinaryIO | None = None
        self._read_at = -1
        """Where `_read_handle` (the reader of `read_after`, one thread's) stands, as a position."""
        directory.mkdir(parents=True, exist_ok=True)

    # -- reading (before appending starts) -------------------------------------------------------
    def segments(self) -> list[int]:
        """Indexes of the segment files on disk, oldest first."""
        found = []
        for path in self.directory.glob(f"*{SUFFIX}"):
            try:
                found.append(int(path.name[: -len(SUFFIX)]))
            except ValueError:
                continue
        return sorted(found)

    def records(self, after: int = -1) -> Iterator[tuple[int, int, bytes]]:
        """(position, kind, payload) of every intact record past position ``after``, in order.
        A torn or corrupt record ends its segment: the file is truncated there."""
        first_segment, first_offset = split(after) if after >= 0 else (-1, 0)
        for segment in self.segments():
            if segment < first_segment:
                continue
            yield from self._read_segment(segment, first_offset if segment == first_segment else 0)

    def _read_segment(self, segment: int, skip_to: int) -> Iterator[tuple[int, int, bytes]]:
        path = self._path(segment)
        with path.open("rb") as handle:
            data = handle.read()
        offset = 0
        while offset < len(data):
            if len(data) - offset < HEADER.size:
                break
            length, crc, kind = HEADER.unpack_from(data, offset)
            end = offset + HEADER.size + length
            if length > MAX_RECORD_BYTES or end > len(data):
                break
            payload = data[offset + HEADER.size : end]
            if zlib.crc32(payload, zlib.crc32(bytes([kind]))) != crc:
                break
            offset = end
            if end > skip_to:
                yield position(segment, end), kind, payload
        if offset < len(data):
            log.warning(
                "write-ahead log %s: %d bytes after offset %d are torn or corrupt: truncated",
                path,
                len(data) - offset,
                offset,
            )
            with path.open("r+b") as handle:
                handle.truncate(offset)

    def read_after(self, pos: int) -> tuple[int, int, bytes] | None:
        """The one record that starts at ``pos`` (a position this process wrote and flushed), or the
        first record of the next segment when ``pos`` ends its segment; None if there is none yet.
        For reading back while appending goes on: nothing is truncated. Reading on from the position
        the last call returned uses the file handle that call left open (one buffered sequential read
        per record instead of an open, a seek and two reads: the main thread reads spilled batches
        back this way, as fast as the inbox writes them)."""
        segment, offset = split(pos)
        for _ in range(2):
            handle = self._reader(segment, offset)
            if handle is None:
                return None
            header = handle.read(HEADER.size)
            if len(header) == HEADER.size:
                length, crc, kind = HEADER.unpack(header)
                payload = handle.read(length)
                if len(payload) != length or zlib.crc32(payload, zlib.crc32(bytes([kind]))) != crc:
                    self._close_reader()  # not (wholly) written yet: read it afresh next time
                    return None
                end = offset + HEADER.size + length
                self._read_at = position(segment, end)
                return self._read_at, kind, payload
            self._close_reader()
            segment, offset = segment + 1, 0
        return None

    def _reader(self, segment: int, offset: int) -> BinaryIO | None:
        """A read handle on ``segment`` placed at ``offset`` (the open one when it is there already)."""
        if self._read_handle is not None and self._read_at == position(segment, offset):
            return self._read_handle
        self._close_reader()
        try:
            handle = self._path(segment).open("rb", buffering=READ_BUFFER_BYTES)
        except FileNotFoundError:
            return None
        handle.seek(offset)
        self._read_handle, self._read_at = handle, position(segment, offset)
        return handle

    def _close_reader(self) -> None:
        if self._read_handle is not None:
            self._read_handle.close()
        self._read_handle, self._read_at = None, -1

    def begin(self) -> int:
        """Open this process's first segment now; return the position before its first record."""
        with self._lock:
            if self._fd is None:
                self._roll()
            return position(self._segment, 0) if self._offset == 0 else position(self._segment, self._offset)

    # -- writing ---------------------------------------------------------------------------------
    def append(self, kind: int, payload: bytes) -> int:
        """Write one record (handed to the OS at once: a killed process loses none of it; `flush`
        adds an fsync when asked for); return the position just after it."""
        if not 0 <= kind <= 255:
            raise ValueError(f"record kind must be a byte, got {kind}")
        if len(payload) > MAX_RECORD_BYTES:
            raise ValueError(f"record of {len(payload)} bytes exceeds {MAX_RECORD_BYTES}")
        crc = zlib.crc32(payload, zlib.crc32(bytes([kind])))
        with self._lock:
            if self._fd is None or self._offset >= self.segment_bytes:
                self._roll()
            assert self._fd is not None
            size = HEADER.size + len(payload)
            # one system call, no copy; a short write (disk full) is undone so no torn record is
            # left in the middle of the log
            written = os.writev(self._fd, [HEADER.pack(len(payload), crc, kind), payload])
            if written != size:
                os.ftruncate(self._fd, self._offset)
                raise OSError(f"write-ahead log: wrote {written} of {size} bytes")
            self._offset += size
            self._dirty = True
            return position(self._segment, self._offset)

    def flush(self) -> None:
        """Make everything appended so far durable against a power cut too (with ``fsync``; records
        are in the OS from `append` on)."""
        with self._lock:
            if self._fd is not None and self._dirty:
                if self.fsync:
                    os.fsync(self._fd)
                self._dirty = False

    def delete_before(self, pos: int) -> int:
        """Delete every segment whose records all lie at or before ``pos`` (not the one being written);
        return how many were deleted."""
        if pos < 0:
            return 0
        keep_from, _ = split(pos)
        deleted = 0
        with self._lock:
            for segment in self.segments():
                if segment >= keep_from or segment == self._segment:
                    continue
                self._path(segment).unlink(missing_ok=True)
                deleted += 1
        return deleted

    def close(self) -> None:
        self._close_reader()
        with self._lock:
            if self._fd is not None:
                if self.fsync:
                    os.fsync(self._fd)
                os.close(self._fd)
                self._fd = None

    def _roll(self) -> None:
        if self._fd is not None:
            if self.fsync:
                os.fsync(self._fd)
            os.close(self._fd)
        existing = self.segments()
        self._segment = max(self._segment, existing[-1] if existing else -1) + 1
        self._offset = 0
        self._fd = os.open(self._path(self._segment), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def _path(self, segment: int) -> Path:
        return self.directory / f"{segment:012d}{SUFFIX}"
