"""The spooler thread: numbers, encodes and (optionally) persists the batches the control loop cut.

It takes batches from the hand-over queue (`Outbox`, bounded, never blocks the loop), gives each the
next sequence number, the actor's incarnation and the spool's `oldest_held`, encodes it once and holds
the bytes in the `Spool`. A batch that cannot be encoded (NaN or infinity, too large) is dropped and
counted as unsendable before it gets a number, so it is never retried and leaves no hole. With a
spool directory it writes each batch to disk before the sender can see it (so nothing is published
that a crash could renumber) and deletes the files of forgotten ones: a thread of its own, so a
sender blocked in a Zenoh put() (a frozen router) never stops persistence.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import replace

from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.messages import TransitionBatch
from steady_shared.ratelog import RateLimitedLog

from steady_actor.transport.outbox import Outbox
from steady_actor.transport.spool import Held, Spool
from steady_actor.transport.spool_dir import SpoolDir

log = logging.getLogger(__name__)

WATERMARK_INTERVAL_S = 0.2
"""How often at most the spool directory's acknowledged watermark is rewritten."""


def encode_held(batch: TransitionBatch, seq: int, incarnation: int, oldest_held: int, max_bytes: int) -> Held:
    """Encode `batch` as number `seq`; incarnation 0 writes a version-2 batch (no `oldest_held`)."""
    v3 = incarnation > 0
    numbered = replace(batch, seq=seq, incarnation=incarnation, oldest_held=oldest_held if v3 else -1)
    data = encode(numbered, max_bytes=max_bytes)
    return Held(seq=seq, transitions=batch.size, data=data, oldest_held=numbered.oldest_held)


def reencode(held: Held, incarnation: int, oldest_held: int, max_bytes: int) -> Held:
    """`held` with a fresh `oldest_held` (or as version 2 when incarnation is 0)."""
    batch = decode(held.data, max_bytes=max_bytes, expect=TransitionBatch)
    return encode_held(batch, held.seq, incarnation, oldest_held, max_bytes)


class Spooler:
    """Moves batches from the hand-over queue into the spool (and its directory)."""

    def __init__(
        self,
        inbox: Outbox,
        spool: Spool,
        incarnation: Callable[[], int],
        *,
        directory: SpoolDir | None = None,
        max_message_bytes: int,
        on_numbered: Callable[[int, int], None] | None = None,
    ) -> None:
        self.inbox, self.spool, self.directory = inbox, spool, directory
        self._incarnation = incarnation
        """The incarnation to write: the actor's against a version-3 learner, 0 against version 2."""
        self._max_bytes = max_message_bytes
        self._on_numbered = on_numbered
        """Told (seq, transitions) of each batch once it holds its number (the credit ledger)."""
        self.unsendable_batches = 0
        self.unsendable_transitions = 0
        self.disk_errors = 0
        self._stop = threading.Event()
        self._log = RateLimitedLog(log)
        self._last_watermark = 0.0
        self._thread = threading.Thread(target=self._run, name="spooler", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Spool what is still queued, sync the directory, and end the thread."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        else:
            self.drain()

    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            self.drain(wait_s=0.0 if stopping else 0.02)
            if stopping:
                return

    def drain(self, wait_s: float = 0.0) -> None:
        """Spool every queued batch (waiting up to `wait_s` for the first) and sync the directory."""
        item = self.inbox.peek(wait_s)
        while item is not None:
            if isinstance(item, TransitionBatch):
                self._spool(item)
            self.inbox.pop(item)
            item = self.inbox.peek(0.0)
        self.sync_directory(force=self._stop.is_set())

    def _spool(self, batch: TransitionBatch) -> None:
        while True:
            seq, oldest = self.spool.reserve()
            try:
                held = encode_held(batch, seq, self._incarnation(), oldest, self._max_bytes)
            except (ProtocolError, ValueError) as error:
                self.unsendable_batches += 1
                self.unsendable_transitions += batch.size
                self._log.warning("unsendable", f"dropped a batch that cannot be encoded: {error}")
                return
            written = self._persist(held)  # before the sender can see it: nothing is sent unspooled
            if self.spool.commit(held):
                if self._on_numbered is not None:
                    self._on_numbered(held.seq, held.transitions)
                return
            if written and self.directory is not None:  # the learner moved the numbering on: again
                self.directory.unwrite(held.seq)

    def _persist(self, held: Held) -> bool:
        if self.directory is None:
            return False
        try:
            self.directory.write(held.seq, held.data)
        except OSError as error:
            self.disk_errors += 1
            self._log.warning("disk", f"could not spool batch {held.seq} to disk: {error}")
            return False
        return True

    def sync_directory(self, *, force: bool = False) -> None:
        """Delete the files of forgotten batches; now and then record the acknowledged watermark."""
        directory = self.directory
        if directory is None:
            return
        oldest = self.spool.oldest_held
        try:
            directory.delete_below(oldest)
            now = time.monotonic()
            if force or now - self._last_watermark >= WATERMARK_INTERVAL_S:
                directory.save_watermark(oldest)
                self._last_watermark = now
        except OSError as error:
            self.disk_errors += 1
            self._log.warning("disk", f"could not update the spool directory: {error}")
