"""Accepting what actors send: validation, sequence accounting and rejection counters.

`Ingest` is pure bookkeeping with no Zenoh in it, so it is tested directly. For every payload it
either returns an accepted message or raises nothing and counts a rejection by kind. Per actor it
tracks the next expected batch sequence number:
  - seq == expected: accepted;
Expected numbers start at 0 (or at what a checkpoint recorded):
  - seq > expected: accepted, and the skipped numbers are counted as lost (remembered, up to a bound,
    so that a late arrival is still accepted once and un-counted);
  - seq < expected and not one of the remembered missing numbers: a duplicate, dropped and counted.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field

from steady_shared.codec import ProtocolError, check_batch_against_spaces, decode
from steady_shared.messages import ActorHello, BoxSpace, EpisodeReport, TransitionBatch
from steady_shared.ratelog import RateLimitedLog

log = logging.getLogger(__name__)

MAX_REMEMBERED_GAPS = 100_000


@dataclass
class ActorRecord:
    """What the learner knows of one accepted actor."""

    hello: ActorHello
    next_seq: int = 0
    missing: set[int] = field(default_factory=set)
    transitions: int = 0
    episodes: int = 0
    steps_in_episode: int = 0


class Ingest:
    """Validates payloads from actors against the run's spaces and keeps the transport counters."""

    def __init__(self, run_id: str, *, max_message_bytes: int, exploration: str = "gsde") -> None:
        self.run_id = run_id
        self.exploration = exploration
        self.max_message_bytes = max_message_bytes
        self.observation_space: BoxSpace | None = None
        self.action_space: BoxSpace | None = None
        self.actors: dict[str, ActorRecord] = {}
        self.counters: Counter[str] = Counter()
        self._restored: dict[str, dict[str, int]] = {}
        self._log = RateLimitedLog(log)

    # -- handshake -------------------------------------------------------------------------------
    def fix_spaces(self, observation_space: BoxSpace, action_space: BoxSpace) -> None:
        """Set the run's spaces (from the first actor, or from a checkpoint)."""
        self.observation_space, self.action_space = observation_space, action_space

    def admit(self, payload: bytes) -> tuple[ActorHello | None, str]:
        """Decide on a hello. Returns (hello, "") when accepted, (hello or None, reason) when refused."""
        try:
            hello = decode(payload, max_bytes=self.max_message_bytes, expect=ActorHello)
        except ProtocolError as error:
            return None, self._reject(error.kind, f"hello rejected: {error}")
        if hello.run_id != self.run_id:
            return hello, self._reject(
                "wrong_run", f"actor {hello.actor_id} belongs to run {hello.run_id!r}, not {self.run_id!r}"
            )
        if hello.exploration not in ("auto", self.exploration):
            return hello, self._reject(
                "exploration_mismatch",
                f"actor {hello.actor_id} asks for exploration {hello.exploration!r} but this run explores "
                f"with {self.exploration!r} (ask for 'auto' to follow the run)",
            )
        if self.observation_space is None or self.action_space is None:
            self.fix_spaces(hello.observation_space, hello.action_space)
        elif hello.observation_space != self.observation_space or hello.action_space != self.action_space:
            return hello, self._reject(
                "space_mismatch",
                f"actor {hello.actor_id} announced observation {hello.observation_space.shape} / action "
                f"{hello.action_space.shape} spaces that differ from this run's "
                f"{self.observation_space.shape} / {self.action_space.shape} (bounds included)",
            )
        record = self.actors.get(hello.actor_id)
        if record is None:
            restored = self._restored.get(hello.actor_id, {})
            self.actors[hello.actor_id] = ActorRecord(
                hello=hello,
                next_seq=int(restored.get("next_seq", 0)),
                transitions=int(restored.get("transitions", 0)),
            )
        else:
            record.hello = hello  # a reconnecting actor keeps its sequence accounting
        return hello, ""

    def actor_ids(self, *, role: str) -> list[str]:
        """Admitted actors with this role (train or eval), sorted."""
        return sorted(a for a, record in self.actors.items() if record.hello.role == role)

    # -- data ------------------------------------------------------------------------------------
    def accept_batch(self, payload: bytes, key_actor: str | None = None) -> TransitionBatch | None:
        """The batch if it is valid, new and from an admitted actor; otherwise None (counted).
        `key_actor` is the actor named by the key it arrived on, which must match the payload's."""
        try:
            batch = decode(payload, max_bytes=self.max_message_bytes, expect=TransitionBatch)
        except ProtocolError as error:
            self._reject(error.kind, f"transition batch rejected: {error}")
            return None
        if key_actor is not None and key_actor != batch.actor_id:
            self._reject("key_mismatch", f"batch of actor {batch.actor_id!r} arrived on {key_actor!r}'s key")
            return None
        record = self._record_for(batch.run_id, batch.actor_id, "transition batch")
        if record is None or self.observation_space is None or self.action_space is None:
            return None
        try:
            check_batch_against_spaces(batch, self.observation_space, self.action_space)
        except ProtocolError as error:
            self._reject(error.kind, f"transition batch from {batch.actor_id} rejected: {error}")
            return None
        if not self._sequence_ok(record, batch.seq):
            return None
        record.transitions += batch.size
        self.counters["transport/transitions"] += batch.size
        self.counters["transport/batches"] += 1
        return batch

    def accept_report(self, payload: bytes, key_actor: str | None = None) -> EpisodeReport | None:
        """The episode report if it is valid and from an admitted actor; otherwise None (counted)."""
        try:
            report = decode(payload, max_bytes=self.max_message_bytes, expect=EpisodeReport)
        except ProtocolError as error:
            self._reject(error.kind, f"episode report rejected: {error}")
            return None
        if key_actor is not None and key_actor != report.actor_id:
            self._reject(
                "key_mismatch", f"report of actor {report.actor_id!r} arrived on {key_actor!r}'s key"
            )
            return None
        record = self._record_for(report.run_id, report.actor_id, "episode report")
        if record is None:
            return None
        record.episodes += 1
        return report

    def episode_steps(self, batch: TransitionBatch) -> list[int]:
        """Lengths of the episodes this (accepted) batch completes, in order, per its actor's count."""
        record = self.actors[batch.actor_id]
        ends = (batch.terminated | batch.truncated).nonzero()[0]
        lengths = []
        previous = -1
        for end in ends:
            lengths.append(record.steps_in_episode + int(end) - previous)
            record.steps_in_episode = 0
            previous = int(end)
        record.steps_in_episode += batch.size - 1 - previous
        return lengths

    # -- state -----------------------------------------------------------------------------------
    def sequence_state(self) -> dict[str, dict[str, int]]:
        """Per-actor sequence accounting, saved with checkpoints."""
        return {a: {"next_seq": r.next_seq, "transitions": r.transitions} for a, r in self.actors.items()}

    def _record_for(self, run_id: str, actor_id: str, what: str) -> ActorRecord | None:
        if run_id != self.run_id:
            self._reject("wrong_run", f"{what} for run {run_id!r} ignored (this is {self.run_id!r})")
            return None
        record = self.actors.get(actor_id)
        if record is None:
            self._reject("unknown_actor", f"{what} from unknown actor {actor_id!r} (no accepted hello)")
        return record

    def _sequence_ok(self, record: ActorRecord, seq: int) -> bool:
        if seq == record.next_seq:
            record.next_seq = seq + 1
            return True
        if seq > record.next_seq:
            self._count_gap(record, record.next_seq, seq)
            record.next_seq = seq + 1
            return True
        if seq in record.missing:
            record.missing.discard(seq)
            self.counters["transport/lost"] -= 1
            self.counters["transport/late"] += 1
            return True
        self.counters["transport/duplicates"] += 1
        self._log.warning("duplicate", f"duplicate batch {seq} from actor {record.hello.actor_id} dropped")
        return False

    def _count_gap(self, record: ActorRecord, first: int, stop: int) -> None:
        self.counters["transport/lost"] += stop - first
        self._log.warning(
            "lost", f"actor {record.hello.actor_id}: batches {first}..{stop - 1} missing (counted as lost)"
        )
        if len(record.missing) + (stop - first) <= MAX_REMEMBERED_GAPS:
            record.missing.update(range(first, stop))

    def restore(self, state: dict[str, dict[str, int]]) -> None:
        """Restore per-actor accounting from a checkpoint; it applies when each actor says hello again.
        Batches an actor sent after the checkpoint to the learner that died are then counted as lost."""
        self._restored = dict(state)

    def _reject(self, kind: str, message: str) -> str:
        self.counters[f"transport/rejected/{kind}"] += 1
        self.counters["transport/rejected"] += 1
        self._log.warning(kind, message)
        return message
