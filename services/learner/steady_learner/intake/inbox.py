"""The learner's inbox thread: answers queries, ingests payloads, journals and acknowledges them, and
hands stored batches to the main thread.

One pass: answer waiting queries; take up to 256 batches, 64 reports and a command from Zenoh's FIFO
channels (each through `Ingest`, which writes in-sequence batches to the write-ahead log); flush the
log; send the acknowledgements that are due (so nothing is acknowledged before it is written); then
hand the stored batches to the main thread through a bounded queue. While that queue is full the inbox
leaves the batches in the log for the main thread to read back (`spill`); only when that spill is full
too it takes nothing more from Zenoh (its channels fill, and Zenoh pushes back to the actors), while it
keeps answering queries; once the main thread reads the spill back, the inbox takes no batch until it
is read (`_takes_batches`). Anything unexpected while handling one message is logged (rate-limited), counted
``learner/internal_errors``, and the loop goes on.

It polls the channels rather than taking a Python callback per sample: a callback makes Zenoh's
thread take the GIL for every sample, which cost the training thread more (learner overhead ratio
0.852 vs 0.931 with two 200 Hz actors, A/B, docs/benchmarks.md). Between passes that found nothing
it sleeps 0.5 ms while messages keep coming, and 5 ms once nothing came for 50 ms: a learner that
waits for robots, or whose robots send a batch a second, then wakes 200 times a second instead of
2,000 (an idle learner used 7.5 % of a core in this thread alone, and every wake-up takes the GIL
from training). A message that arrives in a quiet spell waits at most those 5 ms.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from steady_shared.protocol.codec import encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import BatchAck, EpisodeReport, HelloReply, TransitionBatch
from steady_shared.ratelog import RateLimitedLog

from steady_learner.intake.acks import AckCoalescer
from steady_learner.intake.ingest import Ack, Admission, Ingest
from steady_learner.intake.spill import Spill
from steady_learner.intake.wal import WriteAheadLog

log = logging.getLogger(__name__)

BATCHES_PER_PASS = 256
REPORTS_PER_PASS = 64
HANDOVER_WAIT_S = 0.05
POLL_S = 0.0005
"""Sleep after a pass that found nothing, while messages came within the last `QUIET_AFTER_S`."""
QUIET_AFTER_S = 0.05
QUIET_POLL_S = 0.005
"""Sleep after a pass that found nothing once nothing came for `QUIET_AFTER_S` (see the docstring)."""

Handed = tuple[TransitionBatch, int]
"""A stored batch and the write-ahead log position just after its record."""


class Inbox:
    """Runs on its own thread (`run`); the queryable callbacks come from `query_handler`."""

    def __init__(
        self,
        *,
        ingest: Ingest,
        wal: WriteAheadLog | None,
        keys: Keys,
        hello_reply: Callable[[Admission], HelloReply],
        latest_weights: Callable[[], bytes | None],
        put_ack: Callable[[str, bytes], None],
        on_command: Callable[[bytes], None],
        accepted: queue.Queue[Handed],
        reports: queue.Queue[EpisodeReport],
        max_pending_queries: int,
        stop: threading.Event,
        ack_interval_s: float = 0.02,
        spill: Spill | None = None,
    ) -> None:
        self.ingest = ingest
        self.wal = wal
        self.keys = keys
        self._hello_reply = hello_reply
        self._latest_weights = latest_weights
        self._put_ack = put_ack
        self._on_command = on_command
        self._accepted = accepted
        self._reports = reports
        self._queries: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=max_pending_queries)
        self._stop = stop
        self.spill = spill
        self._acks = AckCoalescer(self._send_ack, interval_s=ack_interval_s)
        self._marks: dict[str, tuple[int, int]] = {}
        self._marks_lock = threading.Lock()
        self._log = RateLimitedLog(log)

    # -- queries ---------------------------------------------------------------------------------
    def query_handler(self, kind: str) -> Callable[[Any], None]:
        """The callback for a queryable of this kind ("hello" or "weights"), run on Zenoh's thread:
        it queues the query, or refuses it at once when too many are waiting."""

        def enqueue(query: Any) -> None:
            try:
                self._queries.put_nowait((kind, query))
            except queue.Full:
                self.ingest.count("learner/queries_refused")
                try:
                    query.reply_err(b"learner busy: too many queries waiting, ask again")
                finally:
                    query.drop()

        return enqueue

    def answer_queries(self) -> bool:
        """Answer every waiting query; True if there was one."""
        busy = False
        while True:
            try:
                kind, query = self._queries.get_nowait()
            except queue.Empty:
                return busy
            busy = True
            self._answer(kind, query)

    def _answer(self, kind: str, query: Any) -> None:
        try:
            if kind == "hello":
                payload = query.payload.to_bytes() if query.payload is not None else b""
                key = str(query.key_expr)
                try:
                    key_actor = self.keys.actor_from_hello_key(key)
                except ValueError:  # a wildcard query, or a key below the actor's: not a hello
                    self.ingest.count("transport/rejected/key_mismatch")
                    query.reply_err(b"ask the hello on steady/<run>/learner/hello/<your actor id>")
                    return
                admission = self.ingest.admit(payload, key_actor)
                if not admission.reason and admission.hello is not None:
                    log.info("actor %s joined", admission.hello.actor_id)
                query.reply(key, encode(self._hello_reply(admission)))
            else:
                latest = self._latest_weights()
                if latest is None:
                    query.reply_err(b"no weights published yet")
                else:
                    query.reply(self.keys.weights_latest(), latest)
        except Exception as error:  # a peer that vanished mid-query must not take the inbox down
            self._internal_error(f"answering a {kind} query", error)
        finally:
            # the reply is final only once the query is dropped: a client with Zenoh's default
            # consolidation would otherwise wait for its own timeout
            query.drop()

    # -- the loop --------------------------------------------------------------------------------
    def run(self, transitions: Any, reports: Any, commands: Any) -> None:
        """Until stopped: queries, payloads, log flush, acks, hand-over (see the module docstring)."""
        last_busy = time.monotonic()
        while not self._stop.is_set():
            try:
                busy = self._pass(transitions, reports, commands)
            except Exception as error:  # outside any one message (a channel, the hand-over): go on
                self._internal_error("an inbox pass", error)
                busy = False
            now = time.monotonic()
            if busy:
                last_busy = now
            else:
                time.sleep(POLL_S if now - last_busy < QUIET_AFTER_S else QUIET_POLL_S)

    def _pass(self, transitions: Any, reports: Any, commands: Any) -> bool:
        busy = self.answer_queries()
        handed: list[Handed] = []
        marks: dict[str, tuple[int, int]] = {}
        for _ in range(BATCHES_PER_PASS if self._takes_batches() else 0):
            sample = transitions.try_recv()
            if sample is None:
                break
            busy = True
            self._guarded("a transition batch", self._on_batch, sample, handed, marks)
        for _ in range(REPORTS_PER_PASS):
            sample = reports.try_recv()
            if sample is None:
                break
            busy = True
            self._guarded("an episode report", self._on_report, sample)
        sample = commands.try_recv()
        if sample is not None:
            busy = True
            self._guarded("a command", lambda s: self._on_command(s.payload.to_bytes()), sample)
        self.flush()
        self._hand_over(handed)
        if marks and not self._stop.is_set():
            with self._marks_lock:  # after the hand-over: every batch below a mark is queued or spilled
                self._marks.update(marks)
        return busy

    def _takes_batches(self) -> bool:
        """False while the main thread reads a spill back (the spill is open and the hand-over queue
        it drained first is empty): the inbox then takes no batch until the spill is read, so the two
        threads do not share the interpreter between new batches and the spilled ones. Otherwise the
        main thread, which reads and decodes each spilled batch again, would stay behind for as long
        as the actors send at full rate, and every batch would take the slower way through the log
        (measured: issue 17, docs/benchmarks.md). While the main thread is stalled (the queue is
        full) the inbox goes on taking and spilling, so a stall does not block the actors."""
        return self.spill is None or not (self.spill.active and self._accepted.empty())

    def seed_marks(self, marks: dict[str, tuple[int, int]]) -> None:
        """Start from the marks of what a restarted learner restored (its checkpoint and write-ahead
        log, all handed over already): an actor waiting for credit then gets it without sending again."""
        with self._marks_lock:
            self._marks.update(marks)

    def handed_marks(self) -> dict[str, tuple[int, int]]:
        """Per actor id, (incarnation, next_seq): every batch of that incarnation below next_seq is
        settled (stored and handed to the main thread, or refused and counted). Read by the main
        thread before it drains, so that everything below a mark is drained when the hand-over is
        empty (the training credit, `steady_learner.credit`)."""
        with self._marks_lock:
            return dict(self._marks)

    def flush(self) -> None:
        """Flush the write-ahead log, then send the acknowledgements that are due."""
        if self.wal is not None:
            try:
                self.wal.flush()
            except OSError as error:
                self._internal_error("flushing the write-ahead log (acks held back)", error)
                return
        self._acks.flush(time.monotonic())

    def _on_batch(self, sample: Any, handed: list[Handed], marks: dict[str, tuple[int, int]]) -> None:
        intake = self.ingest.accept_batch(sample.payload.to_bytes(), self._key_actor(sample))
        if intake.ack is not None:
            self._acks.note(intake.ack)
            marks[intake.ack.actor_id] = (intake.ack.incarnation, intake.ack.next_seq)
        if intake.batch is not None:
            handed.append((intake.batch, intake.position))

    def _on_report(self, sample: Any) -> None:
        report = self.ingest.accept_report(sample.payload.to_bytes(), self._key_actor(sample))
        if report is not None:
            try:
                self._reports.put_nowait(report)
            except queue.Full:
                self.ingest.count("learner/reports_dropped")

    def _hand_over(self, handed: list[Handed]) -> None:
        """Queue stored batches for the main thread. When the queue is full they are spilled (left
        in the write-ahead log for the main thread to read back); when the spill is full too, wait,
        answering queries only."""
        for item in handed:
            while True:
                if self.spill is None or not self.spill.active:
                    try:
                        self._accepted.put(item, timeout=0 if self.spill is not None else HANDOVER_WAIT_S)
                        if self.spill is not None:
                            self.spill.note_queued(item[1])
                        break
                    except queue.Full:
                        pass
                if self.spill is not None and self.spill.add(item[1]):
                    self.ingest.count("learner/spilled_batches")
                    break
                self.answer_queries()
                self._acks.flush(time.monotonic())
                if self._stop.is_set():
                    return  # still in the write-ahead log: a restart replays it
                if self.spill is not None:
                    time.sleep(HANDOVER_WAIT_S / 10)

    def _send_ack(self, ack: Ack) -> None:
        message = BatchAck(
            run_id=self.ingest.run_id,
            actor_id=ack.actor_id,
            incarnation=ack.incarnation,
            next_seq=ack.next_seq,
            gap=ack.gap,
        )
        try:
            self._put_ack(self.keys.ack(ack.actor_id), encode(message))
        except Exception as error:
            self._internal_error(f"acknowledging actor {ack.actor_id}", error)

    def _key_actor(self, sample: Any) -> str:
        try:
            return self.keys.actor_from_key(str(sample.key_expr))
        except ValueError:
            return ""  # a key the subscription matched but that names no valid actor: never a match

    def _guarded(self, what: str, handle: Callable[..., None], *args: Any) -> None:
        try:
            handle(*args)
        except Exception as error:
            self._internal_error(f"handling {what}", error)

    def _internal_error(self, what: str, error: BaseException) -> None:
        self.ingest.count("learner/internal_errors")
        self._log.warning(what, f"{what} failed: {type(error).__name__}: {error}")
