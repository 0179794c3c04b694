"""Per-actor batch sequence accounting: which batch numbers are new, resent, missing or implausible.

Two regimes, by the batch's incarnation (docs/protocol.md, "Delivery and acknowledgements"):
  - version 3 (incarnation > 0, the actor resends): strictly in order. ``seq == next_seq`` is stored;
    below it a duplicate (a resend); above it out of order (dropped, the actor is asked to resend from
    ``next_seq``) unless ``oldest_held`` says the numbers in between are gone for good (counted lost).
  - version 2 (incarnation 0, no resends): a gap is counted lost at once and the numbers remembered
    (at most `MAX_REMEMBERED_MISSING` per actor) so that a late arrival is still stored once.
A jump further than the caller's ``max_gap`` (`plausible_gap`: what the actor could have numbered
since the learner last stored one of its batches, at its control rate, plus its window; never more
than `MAX_V2_GAP` for version 2 or `MAX_V3_GAP` for version 3), or a version-3 batch claiming to hold
more than its ``resend_window``, is refused as implausible without moving anything: it would
otherwise count numbers that were never sent as lost and turn the actor's real batches into
duplicates (issue 18: one batch with seq + 2**30 did).
`plan` decides without changing anything; `apply` commits a decision once the batch is stored.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

MAX_V2_GAP = 100_000
"""Most batch numbers a version-2 actor may skip at once (at 100 batches/s, over 16 minutes)."""
MAX_V3_GAP = 2**40
"""Most batch numbers a version-3 batch may declare lost at once (keeps every counter far from 2**63)."""
UNPACED_STEPS_PER_S = 100_000
"""An unpaced actor (control rate 0) is taken to number at most this many batches a second (one
transition each), for `plausible_gap`."""
GAP_SLACK_S = 60.0
"""Seconds added to the time since the learner last stored a batch (clock steps, a slow hello)."""
MAX_REMEMBERED_MISSING = 1024
"""Most missing numbers remembered per version-2 actor for late arrivals (8 KiB-ish each actor)."""


class Decision(enum.Enum):
    STORE = "store"
    """In sequence: store it (or refuse its content) and advance."""
    LATE = "late"
    """A version-2 batch that was counted lost arrived after all: store it, un-count the loss."""
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"
    IMPLAUSIBLE = "implausible"
    STALE = "stale_incarnation"


@dataclass(frozen=True)
class Verdict:
    decision: Decision
    lost: int = 0
    """Batch numbers this batch declares gone (counted lost when it is stored)."""
    reason: str = ""


@dataclass
class ActorSequence:
    """Sequence state of one actor id (persisted in checkpoints, see `to_dict`)."""

    incarnation: int = 0
    next_seq: int = 0
    transitions: int = 0
    steps_in_episode: int = 0
    heard_at: int = 0
    """Wall-clock second of the last batch stored from it (or of its first hello): how long it may
    have been numbering batches the learner never saw (`plausible_gap`)."""
    missing: set[int] = field(default_factory=set)

    def to_dict(self) -> dict[str, int]:
        return {
            "incarnation": self.incarnation,
            "next_seq": self.next_seq,
            "transitions": self.transitions,
            "steps_in_episode": self.steps_in_episode,
            "heard_at": self.heard_at,
        }

    @classmethod
    def from_dict(cls, raw: dict[str, int]) -> ActorSequence:
        return cls(
            incarnation=int(raw.get("incarnation", 0)),
            next_seq=int(raw.get("next_seq", 0)),
            transitions=int(raw.get("transitions", 0)),
            steps_in_episode=int(raw.get("steps_in_episode", 0)),
            heard_at=int(raw.get("heard_at", 0)),
        )

    def new_incarnation(self, incarnation: int, now: float) -> None:
        """A restarted actor (another incarnation) counts its batches from 0 again."""
        self.incarnation = incarnation
        self.heard_at = int(now)
        self.next_seq = 0
        self.steps_in_episode = 0
        self.missing.clear()


def plausible_gap(state: ActorSequence, *, control_hz: float, resend_window: int, now: float) -> int:
    """The most batch numbers an actor can have skipped past ``state.next_seq``: one batch per control
    step (a batch holds at least one transition) since the last stored batch, plus slack, plus the
    batches it holds. A restored state with no time (older checkpoints) allows `MAX_V3_GAP`."""
    if state.heard_at <= 0:
        return MAX_V3_GAP
    rate = control_hz if control_hz > 0 else UNPACED_STEPS_PER_S
    elapsed = max(0.0, now - state.heard_at) + GAP_SLACK_S
    return min(MAX_V3_GAP, max(0, resend_window) + int(min(rate, 1e6) * elapsed) + 1)


def plan(
    state: ActorSequence,
    *,
    seq: int,
    incarnation: int,
    oldest_held: int,
    resend_window: int,
    max_gap: int = MAX_V3_GAP,
) -> Verdict:
    """What to do with batch ``seq`` of ``incarnation`` (nothing is changed); ``max_gap``: the jump
    past the expected number this actor can make (`plausible_gap`)."""
    if incarnation != state.incarnation:
        return Verdict(
            Decision.STALE,
            reason=f"incarnation {incarnation} is not the actor's current one ({state.incarnation})",
        )
    expected = state.next_seq
    if seq == expected:
        return Verdict(Decision.STORE)
    if incarnation == 0:
        if seq < expected:
            return Verdict(Decision.LATE if seq in state.missing else Decision.DUPLICATE)
        if seq - expected > min(MAX_V2_GAP, max_gap):
            return Verdict(
                Decision.IMPLAUSIBLE,
                reason=f"batch {seq} skips {seq - expected} numbers past {expected} "
                f"(at most {min(MAX_V2_GAP, max_gap)})",
            )
        return Verdict(Decision.STORE, lost=seq - expected)
    if seq < expected:
        return Verdict(Decision.DUPLICATE)
    held = seq - oldest_held if oldest_held >= 0 else 0
    if resend_window > 0 and held > resend_window:
        return Verdict(
            Decision.IMPLAUSIBLE,
            reason=f"batch {seq} claims to hold {held} batches back to {oldest_held}, more than the "
            f"{resend_window} this actor holds",
        )
    if seq - expected > min(MAX_V3_GAP, max_gap):
        return Verdict(
            Decision.IMPLAUSIBLE,
            reason=f"batch {seq} is {seq - expected} past the expected {expected}: more than this actor "
            f"can have numbered since its last stored batch (at most {min(MAX_V3_GAP, max_gap)})",
        )
    if oldest_held > expected:
        gone = oldest_held - expected
        return Verdict(Decision.STORE if seq == oldest_held else Decision.OUT_OF_ORDER, lost=gone)
    return Verdict(Decision.OUT_OF_ORDER)


def apply(state: ActorSequence, verdict: Verdict, *, seq: int) -> int:
    """Commit a STORE or LATE verdict for batch ``seq``; return the change of the lost count."""
    if verdict.decision is Decision.LATE:
        state.missing.discard(seq)
        return -1
    if verdict.decision is not Decision.STORE:
        raise ValueError(f"only STORE and LATE verdicts are applied, got {verdict.decision}")
    if verdict.lost and state.incarnation == 0:
        room = MAX_REMEMBERED_MISSING - len(state.missing)
        if verdict.lost <= room:
            state.missing.update(range(seq - verdict.lost, seq))
    state.next_seq = seq + 1
    return verdict.lost


def lost_after_out_of_order(state: ActorSequence, verdict: Verdict) -> int:
    """A version-3 OUT_OF_ORDER batch whose ``oldest_held`` declares numbers gone: jump past them
    (they are lost) and keep waiting for ``oldest_held`` itself. Returns the lost count added."""
    if verdict.decision is not Decision.OUT_OF_ORDER or not verdict.lost:
        return 0
    state.next_seq += verdict.lost
    return verdict.lost
