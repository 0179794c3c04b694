"""Accepting what actors send: admission, validation, sequence accounting and every counter.

`Ingest` is bookkeeping with no Zenoh in it, so it is tested directly. It is shared by the inbox
thread (which feeds it) and the main thread (which reads counters, actor lists and checkpoint
snapshots), so every public method holds one lock.

For a batch it decides, per `sequence.plan`, whether it is in sequence. An in-sequence batch is
written to the journal (the write-ahead log) first, then checked for content (the run's spaces and
`ValueBounds`): one that fits is returned for the replay buffer, one that does not is refused and
counted (``transport/rejected/<kind>``, ``transport/rejected_transitions``), but both advance the
actor's ``next_seq`` and are acknowledged: the actor must not resend what will be refused again.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from steady_shared.protocol.codec import ProtocolError, check_batch_against_spaces, decode
from steady_shared.protocol.messages import ActorHello, BoxSpace, EpisodeReport, TransitionBatch
from steady_shared.protocol.spaces import RunSpaces, action_space_problem
from steady_shared.ratelog import RateLimitedLog

from steady_learner.intake.bounds import OutOfBounds, ValueBounds
from steady_learner.intake.run_bounds import RunBounds
from steady_learner.intake.screen import BatchScreen
from steady_learner.intake.sequence import (
    ActorSequence,
    Decision,
    Verdict,
    apply,
    lost_after_out_of_order,
    plan,
    plausible_gap,
)

log = logging.getLogger(__name__)

DEFAULT_MAX_ACTORS = 256
"""Most distinct actor ids one run admits (each costs a little state for the rest of the run)."""

ACTION_TOLERANCE = 1e-4
"""How far outside the action space a SAC batch's action may lie (float rounding in the actor)."""

RECORD_HELLO = 1
"""Journal record: the hello that fixed the run's spaces (so a replay can build the model)."""
RECORD_BATCH = 2
"""Journal record: an in-sequence batch that was stored."""
RECORD_REFUSED = 3
"""Journal record: an in-sequence batch refused for its content: ``kind + b"\\n" + payload``."""


class Journal(Protocol):
    """Where in-sequence payloads are written before they count as received (`wal.WriteAheadLog`)."""

    def append(self, kind: int, payload: bytes) -> int:
        """Write one record; return the position just after it."""
        ...


@dataclass(frozen=True)
class Ack:
    """An acknowledgement owed to a version-3 actor (`urgent`: a duplicate or a gap, send now)."""

    actor_id: str
    incarnation: int
    next_seq: int
    gap: bool = False
    urgent: bool = False


@dataclass(frozen=True)
class Admission:
    hello: ActorHello | None
    reason: str
    """Why it was refused ("" when accepted)."""
    acked_seq: int = 0
    """For an accepted version-3 hello: the next batch number expected from its incarnation."""


@dataclass(frozen=True)
class Intake:
    """What became of one transition-batch payload."""

    batch: TransitionBatch | None = None
    """The batch, when it goes into the replay buffer."""
    position: int = -1
    """Journal position after its record (-1: not journaled)."""
    ack: Ack | None = None


@dataclass(frozen=True)
class Snapshot:
    """Ingest state at one journal position, saved with a checkpoint."""

    sequences: dict[str, dict[str, int]]
    counters: dict[str, int]
    position: int
    bounds: dict[str, float]
    """The run's learned bounds (`RunBounds.to_dict`)."""


class Ingest:
    """Validates payloads from actors against the run's spaces and keeps the transport counters."""

    def __init__(
        self,
        run_id: str,
        *,
        max_message_bytes: int,
        exploration: str = "gsde",
        bounds: ValueBounds | None = None,
        max_actors: int = DEFAULT_MAX_ACTORS,
        journal: Journal | None = None,
        refusal: Callable[[ActorHello], str] | None = None,
        spaces: RunSpaces | None = None,
        clock: Callable[[], float] = time.time,
        run_bounds: RunBounds | None = None,
    ) -> None:
        self.run_id = run_id
        self.clock = clock
        """Wall-clock seconds (persisted in the sequence state: `plausible_gap`)."""
        self.exploration = exploration
        self.max_message_bytes = max_message_bytes
        self.bounds = bounds or ValueBounds()
        self.run_bounds = run_bounds or RunBounds()
        """The bounds that follow the run (its observation space, the reward scale it has seen)."""
        self.max_actors = max_actors
        self.journal = journal
        self.refusal = refusal
        """The run's algorithm's own reason to refuse a hello ("" for none), asked after every other
        check (`Algorithm.refusal`)."""
        self.declared = spaces
        """The spaces the run declared (`--spaces`): every hello must announce them. None: the first
        accepted hello fixes them (trust on first use)."""
        self.observation_space: BoxSpace | None = None if spaces is None else spaces.observation
        self.action_space: BoxSpace | None = None if spaces is None else spaces.action
        self.actors: dict[str, ActorHello] = {}
        """Actors admitted by this process (a restarted learner waits for each hello again)."""
        self.sequences: dict[str, ActorSequence] = {}
        """Sequence state of every actor id the run ever admitted (restored from checkpoints)."""
        self.counters: Counter[str] = Counter()
        self._position = -1
        self._screen: BatchScreen | None = None
        self._lock = threading.RLock()
        self._log = RateLimitedLog(log)

    # -- handshake -------------------------------------------------------------------------------
    def fix_spaces(self, observation_space: BoxSpace, action_space: BoxSpace) -> None:
        """Set the run's spaces (from a checkpoint); ValueError when they are not the declared ones."""
        with self._lock:
            if self.declared is not None and (
                wrong := self.declared.differences(observation_space, action_space)
            ):
                raise ValueError(f"the checkpoint's spaces are not the run's declared --spaces: {wrong}")
            self.observation_space, self.action_space = observation_space, action_space

    def admit(self, payload: bytes, key_actor: str | None = None) -> Admission:
        """Decide on a hello (the reply's reason and acked_seq come from the result); `key_actor` is
        the actor id of the key it was asked on (None: the shared key of older actors)."""
        with self._lock:
            try:
                hello = decode(payload, max_bytes=self.max_message_bytes, expect=ActorHello)
            except ProtocolError as error:
                return Admission(None, self._reject(error.kind, f"hello rejected: {error}"))
            if key_actor is not None and hello.actor_id != key_actor:
                reason = self._reject(
                    "key_mismatch", f"hello of actor {hello.actor_id!r} asked on {key_actor!r}'s key: refused"
                )
                return Admission(hello, reason)
            reason = self._refusal(hello)
            if reason:
                return Admission(hello, reason)
            if self.observation_space is None or self.action_space is None:
                if self.journal is not None:
                    try:
                        self._position = self.journal.append(RECORD_HELLO, payload)
                    except OSError as error:
                        return Admission(
                            hello, self._reject("journal_error", f"hello not stored, ask again: {error}")
                        )
                self.observation_space, self.action_space = hello.observation_space, hello.action_space
                log.info(
                    "run spaces fixed by actor %s's hello: observation %s, action %s (no --spaces "
                    "declared: the first accepted hello decides; declare them to refuse any other)",
                    hello.actor_id,
                    list(hello.observation_space.shape),
                    list(hello.action_space.shape),
                )
            state = self.sequences.get(hello.actor_id)
            if state is None:
                state = self.sequences[hello.actor_id] = ActorSequence(
                    incarnation=hello.incarnation, heard_at=int(self.clock())
                )
            elif state.incarnation != hello.incarnation:
                self.counters["transport/incarnations"] += 1
                log.info(
                    "actor %s restarted (incarnation %d -> %d): its batches count from 0 again",
                    hello.actor_id,
                    state.incarnation,
                    hello.incarnation,
                )
                state.new_incarnation(hello.incarnation, self.clock())
            self.actors[hello.actor_id] = hello
            return Admission(hello, "", state.next_seq if hello.incarnation else 0)

    def _refusal(self, hello: ActorHello) -> str:
        if hello.run_id != self.run_id:
            return self._reject(
                "wrong_run", f"actor {hello.actor_id} belongs to run {hello.run_id!r}, not {self.run_id!r}"
            )
        if hello.exploration not in ("auto", self.exploration):
            return self._reject(
                "exploration_mismatch",
                f"actor {hello.actor_id} asks for exploration {hello.exploration!r} but this run explores "
                f"with {self.exploration!r} (ask for 'auto' to follow the run)",
            )
        if problem := action_space_problem(hello.action_space):
            return self._reject("invalid_space", f"actor {hello.actor_id} refused: {problem}")
        if (
            self.observation_space is not None
            and self.action_space is not None
            and (hello.observation_space != self.observation_space or hello.action_space != self.action_space)
        ):
            return self._reject(
                "space_mismatch",
                f"actor {hello.actor_id} announced observation {hello.observation_space.shape} / action "
                f"{hello.action_space.shape} spaces that differ from this run's "
                f"{'declared ' if self.declared is not None else ''}"
                f"{self.observation_space.shape} / {self.action_space.shape} (bounds included)",
            )
        if hello.actor_id not in self.sequences and len(self.sequences) >= self.max_actors:
            return self._reject(
                "too_many_actors",
                f"actor {hello.actor_id} refused: this run admits at most {self.max_actors} actor ids",
            )
        if self.refusal is not None and (reason := self.refusal(hello)):
            return self._reject("algorithm_mismatch", f"actor {hello.actor_id} refused: {reason}")
        return ""

    def actor_ids(self, *, role: str, protocol: int = 0) -> list[str]:
        """Admitted actors with this role (train or eval), sorted; with `protocol`, only those that
        speak that schema version or a later one."""
        with self._lock:
            return sorted(
                a for a, hello in self.actors.items() if hello.role == role and hello.protocol >= protocol
            )

    # -- data ------------------------------------------------------------------------------------
    def accept_batch(self, payload: bytes, key_actor: str | None = None) -> Intake:
        """Judge one transition-batch payload (see the module docstring). `key_actor` is the actor
        named by the key it arrived on, which must match the payload's."""
        with self._lock:
            try:
                batch = decode(payload, max_bytes=self.max_message_bytes, expect=TransitionBatch)
            except ProtocolError as error:
                self._reject(error.kind, f"transition batch rejected: {error}")
                return Intake()
            if key_actor is not None and key_actor != batch.actor_id:
                self._reject(
                    "key_mismatch", f"batch of actor {batch.actor_id!r} arrived on {key_actor!r}'s key"
                )
                return Intake()
            hello = self._admitted(batch.run_id, batch.actor_id, "transition batch")
            if hello is None:
                return Intake()
            state = self.sequences[batch.actor_id]
            now = self.clock()
            verdict = plan(
                state,
                seq=batch.seq,
                incarnation=batch.incarnation,
                oldest_held=batch.oldest_held,
                resend_window=hello.resend_window,
                max_gap=plausible_gap(
                    state, control_hz=hello.control_hz, resend_window=hello.resend_window, now=now
                ),
            )
            v3 = batch.incarnation > 0
            who = f"actor {batch.actor_id}"
            if verdict.decision is Decision.STALE:
                self.counters["transport/stale_incarnation"] += 1
                self._log.warning("stale", f"{who}: batch {batch.seq} dropped: {verdict.reason}")
                return Intake()
            if verdict.decision is Decision.IMPLAUSIBLE:
                self._reject("implausible_seq", f"{who}: batch refused: {verdict.reason}")
                return Intake()
            if verdict.decision is Decision.DUPLICATE:
                self.counters["transport/duplicates"] += 1
                self._log.warning("duplicate", f"{who}: duplicate batch {batch.seq} dropped")
                return Intake(ack=self._ack(batch, state, urgent=True) if v3 else None)
            if verdict.decision is Decision.OUT_OF_ORDER:
                if lost := lost_after_out_of_order(state, verdict):
                    self._count_lost(who, state.next_seq - lost, state.next_seq)
                self.counters["transport/out_of_order"] += 1
                self._log.warning(
                    "out_of_order", f"{who}: batch {batch.seq} dropped, waiting for {state.next_seq}"
                )
                return Intake(ack=self._ack(batch, state, gap=True, urgent=True))
            problem, largest_reward = self._content_problem(batch)
            record = RECORD_REFUSED if problem else RECORD_BATCH
            if self.journal is not None:
                body = f"{problem[0]}\n".encode() + payload if problem else payload
                try:
                    self._position = self.journal.append(record, body)
                except OSError as error:
                    self._reject("journal_error", f"{who}: batch {batch.seq} not stored: {error}")
                    return Intake()
            stored = self._commit(state, batch, verdict, problem, largest_reward)
            state.heard_at = int(now)
            return Intake(
                batch=batch if stored else None,
                position=self._position if self.journal is not None else -1,
                ack=self._ack(batch, state) if v3 else None,
            )

    def _content_problem(self, batch: TransitionBatch) -> tuple[tuple[str, str] | None, float | None]:
        """(kind, message) if the batch's content does not fit this run, else None; and the largest
        reward magnitude when the screen found it. The screen passes almost every batch; one it does
        not pass is judged by the exact checks, which name what is wrong."""
        assert self.observation_space is not None and self.action_space is not None
        screen = self._batch_screen(self.observation_space, self.action_space)
        largest = screen.passes(batch, min(self.bounds.max_abs_reward, self.run_bounds.reward_bound()))
        if largest is not None:
            return None, largest
        try:
            check_batch_against_spaces(
                batch, self.observation_space, self.action_space, action_tolerance=self._action_tolerance()
            )
            self.bounds.check(batch)
            self.run_bounds.check(batch, self.observation_space)
        except ProtocolError as error:
            return (error.kind, str(error)), None
        except OutOfBounds as error:
            return (error.kind, str(error)), None
        return None, None

    def _action_tolerance(self) -> float:
        # an on-policy run's actions are unclipped samples: only their magnitude is bounded
        return ACTION_TOLERANCE if self.bounds.actions_in_space else math.inf

    def _batch_screen(self, observation_space: BoxSpace, action_space: BoxSpace) -> BatchScreen:
        screen = self._screen
        if (
            screen is None
            or screen.observation_space is not observation_space
            or (screen.action_space is not action_space)
        ):
            screen = self._screen = BatchScreen(
                observation_space,
                action_space,
                observation_window=self.run_bounds.observation_window(observation_space),
                max_abs_observation=self.bounds.max_abs_observation,
                max_abs_action=self.bounds.max_abs_action,
                action_tolerance=self._action_tolerance(),
            )
        return screen

    def _commit(
        self,
        state: ActorSequence,
        batch: TransitionBatch,
        verdict: Verdict,
        problem: tuple[str, str] | None,
        largest_reward: float | None = None,
    ) -> bool:
        """Advance the sequence for a journaled batch and count it; True if it is stored."""
        who = f"actor {batch.actor_id}"
        change = apply(state, verdict, seq=batch.seq)
        if change > 0:
            self._count_lost(who, batch.seq - change, batch.seq)
        elif change < 0:
            self.counters["transport/lost"] -= 1
            self.counters["transport/late"] += 1
        if problem is not None:
            kind, message = problem
            self._reject(kind, f"transition batch {batch.seq} from {batch.actor_id} rejected: {message}")
            self.counters["transport/rejected_transitions"] += batch.size
            return False
        state.transitions += batch.size
        self.run_bounds.learn(batch, largest_reward)
        self.counters["transport/transitions"] += batch.size
        self.counters["transport/batches"] += 1
        return True

    def _ack(
        self, batch: TransitionBatch, state: ActorSequence, *, gap: bool = False, urgent: bool = False
    ) -> Ack:
        return Ack(batch.actor_id, state.incarnation, state.next_seq, gap=gap, urgent=urgent)

    def _count_lost(self, who: str, first: int, stop: int) -> None:
        self.counters["transport/lost"] += stop - first
        self._log.warning("lost", f"{who}: batches {first}..{stop - 1} missing (counted as lost)")

    def accept_report(self, payload: bytes, key_actor: str | None = None) -> EpisodeReport | None:
        """The episode report if it is valid and from an admitted actor; otherwise None (counted)."""
        with self._lock:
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
            if self._admitted(report.run_id, report.actor_id, "episode report") is None:
                return None
            return report

    # -- replay and state ------------------------------------------------------------------------
    def replay(self, kind: int, body: bytes, *, position: int, counted: bool) -> TransitionBatch | None:
        """Apply one journal record (ending at ``position``) again after a restart; return the batch
        if it goes into the buffer. ``counted``: the restored snapshot already includes this record
        (only the buffer lacks it), so sequences and counters are left alone."""
        with self._lock:
            self._position = max(self._position, position)
            if kind == RECORD_HELLO:
                if self.observation_space is None or self.action_space is None:
                    hello = decode(body, max_bytes=self.max_message_bytes, expect=ActorHello)
                    self.observation_space, self.action_space = hello.observation_space, hello.action_space
                return None
            problem: tuple[str, str] | None = None
            if kind == RECORD_REFUSED:
                name, _, body = body.partition(b"\n")
                problem = (name.decode("utf-8", "replace"), "refused before the restart")
            elif kind != RECORD_BATCH:
                raise ValueError(f"unknown journal record kind {kind}")
            batch = decode(body, max_bytes=self.max_message_bytes, expect=TransitionBatch)
            if counted:  # in the checkpoint's counters (and its learned bounds) already
                return batch if problem is None else None
            state = self.sequences.get(batch.actor_id)
            if state is None:
                state = self.sequences[batch.actor_id] = ActorSequence(incarnation=batch.incarnation)
            elif state.incarnation != batch.incarnation:
                state.new_incarnation(batch.incarnation, 0)  # no time in the log: see plausible_gap
            verdict = plan(
                state, seq=batch.seq, incarnation=batch.incarnation, oldest_held=-1, resend_window=0
            )
            if verdict.decision is Decision.OUT_OF_ORDER:  # v3 with numbers lost before it
                verdict = Verdict(Decision.STORE, lost=batch.seq - state.next_seq)
            if verdict.decision not in (Decision.STORE, Decision.LATE):
                return None  # journaled twice (cannot happen unless the log was copied around)
            return batch if self._commit(state, batch, verdict, problem) else None

    def snapshot(self) -> Snapshot:
        """Sequences, counters and the journal position they belong to, taken together."""
        with self._lock:
            return Snapshot(
                sequences={a: s.to_dict() for a, s in self.sequences.items()},
                counters=dict(self.counters),
                position=self._position,
                bounds=self.run_bounds.to_dict(),
            )

    def sequence_state(self) -> dict[str, dict[str, int]]:
        """Per-actor sequence accounting (as saved with checkpoints and in the summary)."""
        return self.snapshot().sequences

    def restore(
        self,
        sequences: dict[str, dict[str, int]],
        counters: dict[str, int] | None = None,
        position: int = -1,
        bounds: dict[str, float] | None = None,
    ) -> None:
        """Restore a checkpoint's snapshot; each actor's accounting applies when it says hello again."""
        with self._lock:
            self.sequences = {a: ActorSequence.from_dict(raw) for a, raw in sequences.items()}
            self.counters.update(counters or {})
            self._position = position
            self.run_bounds.restore(bounds or {})

    def count(self, name: str, amount: int = 1) -> None:
        """Add to a counter from another thread."""
        with self._lock:
            self.counters[name] += amount

    def counter_values(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counters)

    # -- helpers ---------------------------------------------------------------------------------
    def _admitted(self, run_id: str, actor_id: str, what: str) -> ActorHello | None:
        if run_id != self.run_id:
            self._reject("wrong_run", f"{what} for run {run_id!r} ignored (this is {self.run_id!r})")
            return None
        hello = self.actors.get(actor_id)
        if hello is None:
            self._reject("unknown_actor", f"{what} from unknown actor {actor_id!r} (no accepted hello)")
        return hello

    def _reject(self, kind: str, message: str) -> str:
        self.counters[f"transport/rejected/{kind}"] += 1
        self.counters["transport/rejected"] += 1
        self._log.warning(kind, message)
        return message
