"""Ingest for end-to-end delivery: incarnations, strict order for resending (v3) actors, bounded v2
accounting, content refusals in sequence, hello refusals, the journal and replay after a restart."""

import threading

import numpy as np
import pytest
from steady_learner.intake.bounds import ValueBounds
from steady_learner.intake.ingest import RECORD_BATCH, RECORD_HELLO, RECORD_REFUSED, Ingest
from steady_learner.intake.sequence import MAX_REMEMBERED_MISSING, MAX_V2_GAP
from steady_shared.protocol.codec import INT64_MAX, encode
from steady_shared.protocol.messages import ActorHello, BoxSpace, LearnerStatus, TransitionBatch

OBS = BoxSpace.of(np.full(3, -np.inf), np.full(3, np.inf))
ACT = BoxSpace.of(np.full(1, -2.0), np.full(1, 2.0))


def hello(
    actor: str = "a0", incarnation: int = 0, window: int = 0, act: BoxSpace = ACT, control_hz: float = 0.0
) -> bytes:
    return encode(
        ActorHello(
            run_id="run",
            actor_id=actor,
            observation_space=OBS,
            action_space=act,
            control_hz=control_hz,
            exploration="gsde",
            sde_sample_freq=0,
            seed=1,
            incarnation=incarnation,
            resend_window=window,
        )
    )


def batch(
    seq: int, actor: str = "a0", incarnation: int = 0, oldest: int | None = None, value: float = 0.0
) -> bytes:
    n = 4
    return encode(
        TransitionBatch(
            run_id="run",
            actor_id=actor,
            seq=seq,
            policy_version=-1,
            observations=np.full((n, 3), value, np.float32),
            actions=np.zeros((n, 1), np.float32),
            rewards=np.full(n, value, np.float32),
            next_observations=np.zeros((n, 3), np.float32),
            terminated=np.zeros(n, bool),
            truncated=np.zeros(n, bool),
            incarnation=incarnation,
            oldest_held=(seq if oldest is None else oldest) if incarnation else -1,
        )
    )


class ListJournal:
    def __init__(self) -> None:
        self.records: list[tuple[int, bytes]] = []

    def append(self, kind: int, payload: bytes) -> int:
        self.records.append((kind, payload))
        return len(self.records)


def v3(journal: ListJournal | None = None, window: int = 100) -> Ingest:
    ingest = Ingest("run", max_message_bytes=1 << 20, journal=journal)
    admission = ingest.admit(hello(incarnation=7, window=window))
    assert admission.reason == "" and admission.acked_seq == 0
    return ingest


def test_v3_in_order_batches_are_stored_and_acked() -> None:
    ingest = v3()
    for seq in range(3):
        intake = ingest.accept_batch(batch(seq, incarnation=7))
        assert intake.batch is not None and intake.ack is not None
        assert (intake.ack.incarnation, intake.ack.next_seq, intake.ack.gap) == (7, seq + 1, False)
    assert ingest.counters["transport/transitions"] == 12


def test_v3_resends_are_duplicates_and_reacked_at_once() -> None:
    ingest = v3()
    ingest.accept_batch(batch(0, incarnation=7))
    intake = ingest.accept_batch(batch(0, incarnation=7))
    assert intake.batch is None and intake.ack is not None and intake.ack.urgent
    assert intake.ack.next_seq == 1
    assert ingest.counters["transport/duplicates"] == 1


def test_v3_batch_past_a_gap_is_dropped_and_the_actor_asked_to_resend() -> None:
    ingest = v3()
    ingest.accept_batch(batch(0, incarnation=7))
    intake = ingest.accept_batch(batch(3, incarnation=7, oldest=1))
    assert intake.batch is None and intake.ack is not None and intake.ack.gap
    assert intake.ack.next_seq == 1
    assert ingest.counters["transport/out_of_order"] == 1 and ingest.counters["transport/lost"] == 0
    for seq in (1, 2, 3):  # the resend fills it in order
        assert ingest.accept_batch(batch(seq, incarnation=7, oldest=1)).batch is not None


def test_v3_numbers_below_oldest_held_are_lost_for_good() -> None:
    ingest = v3()
    ingest.accept_batch(batch(0, incarnation=7))
    intake = ingest.accept_batch(batch(5, incarnation=7, oldest=5))
    assert intake.batch is not None  # 1..4 are gone, 5 is next
    assert ingest.counters["transport/lost"] == 4
    # a batch past oldest_held jumps to it and then waits for it
    intake = ingest.accept_batch(batch(12, incarnation=7, oldest=10))
    assert intake.batch is None and intake.ack is not None and intake.ack.next_seq == 10
    assert ingest.counters["transport/lost"] == 8


def test_v3_restart_with_a_new_incarnation_starts_at_zero_and_old_batches_are_stale() -> None:
    ingest = v3()
    for seq in range(5):
        ingest.accept_batch(batch(seq, incarnation=7))
    admission = ingest.admit(hello(incarnation=9, window=100))
    assert admission.acked_seq == 0
    assert ingest.counters["transport/incarnations"] == 1
    assert ingest.accept_batch(batch(0, incarnation=9)).batch is not None  # not a "duplicate"
    assert ingest.accept_batch(batch(5, incarnation=7)).batch is None
    assert ingest.counters["transport/stale_incarnation"] == 1
    assert ingest.counters["transport/duplicates"] == 0


def test_v3_same_incarnation_hello_again_tells_where_to_resume() -> None:
    ingest = v3()
    for seq in range(4):
        ingest.accept_batch(batch(seq, incarnation=7))
    assert ingest.admit(hello(incarnation=7, window=100)).acked_seq == 4


def test_v3_jump_beyond_the_resend_window_is_implausible() -> None:
    ingest = v3(window=10)
    intake = ingest.accept_batch(batch(2**62, incarnation=7, oldest=0))
    assert intake.batch is None and intake.ack is None
    assert ingest.counters["transport/rejected/implausible_seq"] == 1
    assert ingest.accept_batch(batch(0, incarnation=7)).batch is not None


def test_v2_jump_beyond_the_bound_is_refused_and_the_actor_goes_on() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20)
    ingest.admit(hello())
    assert ingest.accept_batch(batch(0)).batch is not None
    assert ingest.accept_batch(batch(2**62)).batch is None
    assert ingest.counters["transport/rejected/implausible_seq"] == 1
    assert ingest.accept_batch(batch(1)).batch is not None  # not a "duplicate"
    assert ingest.accept_batch(batch(2 + MAX_V2_GAP + 1)).batch is None
    assert ingest.counters["transport/lost"] == 0 and ingest.counters["transport/duplicates"] == 0


def test_two_forged_int64_max_batches_leave_status_encodable() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20)
    for actor in ("x", "y"):
        ingest.admit(hello(actor))
        assert ingest.accept_batch(batch(INT64_MAX, actor=actor)).batch is None
    assert ingest.counters["transport/lost"] == 0
    status = LearnerStatus(
        run_id="run",
        seq=0,
        num_timesteps=0,
        total_timesteps=1,
        n_updates=0,
        weights_version=-1,
        episodes=0,
        counters=ingest.counter_values(),
        metrics={},
    )
    encode(status)


def test_v2_remembered_missing_numbers_are_bounded() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20)
    ingest.admit(hello())
    ingest.accept_batch(batch(99_999))
    assert ingest.counters["transport/lost"] == 99_999
    assert len(ingest.sequences["a0"].missing) == 0  # too many to remember: not remembered at all
    ingest.accept_batch(batch(100_009))
    assert len(ingest.sequences["a0"].missing) == 9 <= MAX_REMEMBERED_MISSING


def test_values_beyond_the_runs_bound_are_refused_in_sequence() -> None:
    journal = ListJournal()
    ingest = Ingest("run", max_message_bytes=1 << 20, journal=journal, bounds=ValueBounds(1e6, 1e6))
    ingest.admit(hello(incarnation=7, window=100))
    intake = ingest.accept_batch(batch(0, incarnation=7, value=3e38))
    assert intake.batch is None and intake.ack is not None and intake.ack.next_seq == 1
    assert ingest.counters["transport/rejected/out_of_bounds"] == 1
    assert ingest.counters["transport/rejected_transitions"] == 4
    assert journal.records[-1][0] == RECORD_REFUSED
    assert ingest.accept_batch(batch(1, incarnation=7, value=5e5)).batch is not None
    assert ingest.counters["transport/lost"] == 0


def test_a_lower_bound_is_a_run_setting() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20, bounds=ValueBounds(10.0, 10.0))
    ingest.admit(hello())
    assert ingest.accept_batch(batch(0, value=11.0)).batch is None
    assert ingest.counters["transport/rejected/out_of_bounds"] == 1


@pytest.mark.parametrize(
    ("low", "high", "words"),
    [
        ([-np.inf], [1.0], "non-finite"),
        ([-1.0], [np.inf], "non-finite"),
        ([1.0], [1.0], "low == high"),
    ],
)
def test_hello_with_unusable_action_bounds_is_refused(
    low: list[float], high: list[float], words: str
) -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20)
    admission = ingest.admit(hello(act=BoxSpace.of(np.array(low), np.array(high))))
    assert words in admission.reason
    assert ingest.counters["transport/rejected/invalid_space"] == 1
    assert ingest.action_space is None and not ingest.actors


def test_admitted_actor_ids_are_bounded() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20, max_actors=2)
    assert ingest.admit(hello("a")).reason == "" and ingest.admit(hello("b")).reason == ""
    assert "at most 2" in ingest.admit(hello("c")).reason
    assert ingest.admit(hello("a")).reason == ""  # a known one may always come back
    assert ingest.counters["transport/rejected/too_many_actors"] == 1


def test_journal_holds_the_spaces_hello_and_every_in_sequence_batch() -> None:
    journal = ListJournal()
    ingest = v3(journal)
    ingest.accept_batch(batch(0, incarnation=7))
    ingest.accept_batch(batch(0, incarnation=7))  # duplicate: not journaled
    ingest.accept_batch(batch(1, incarnation=7, value=1e9))  # refused, journaled
    assert [kind for kind, _ in journal.records] == [RECORD_HELLO, RECORD_BATCH, RECORD_REFUSED]


def test_journal_failure_stores_nothing_and_acks_nothing() -> None:
    class Full:
        def append(self, kind: int, payload: bytes) -> int:
            if kind == RECORD_HELLO:
                return 0
            raise OSError("No space left on device")

    ingest = Ingest("run", max_message_bytes=1 << 20, journal=Full())
    ingest.admit(hello(incarnation=7, window=10))
    intake = ingest.accept_batch(batch(0, incarnation=7))
    assert intake.batch is None and intake.ack is None
    assert ingest.sequences["a0"].next_seq == 0
    assert ingest.counters["transport/rejected/journal_error"] == 1


def test_replay_rebuilds_spaces_sequences_and_counters() -> None:
    journal = ListJournal()
    live = v3(journal)
    for seq in range(3):
        live.accept_batch(batch(seq, incarnation=7))
    live.accept_batch(batch(3, incarnation=7, value=1e9))
    fresh = Ingest("run", max_message_bytes=1 << 20)
    stored = [
        fresh.replay(kind, body, position=i + 1, counted=False)
        for i, (kind, body) in enumerate(journal.records)
    ]
    assert [b is not None for b in stored] == [False, True, True, True, False]
    assert fresh.action_space == ACT
    replayed, original = fresh.sequences["a0"].to_dict(), live.sequences["a0"].to_dict()
    assert replayed.pop("heard_at") == 0 and original.pop("heard_at") > 0  # the log holds no time
    assert replayed == original
    assert fresh.counter_values() == live.counter_values() | {"transport/rejected": 1}
    assert fresh.admit(hello(incarnation=7, window=100)).acked_seq == 4


def test_replay_of_counted_records_only_refills_the_buffer() -> None:
    journal = ListJournal()
    live = v3(journal)
    live.accept_batch(batch(0, incarnation=7))
    snapshot = live.snapshot()
    fresh = Ingest("run", max_message_bytes=1 << 20)
    fresh.restore(snapshot.sequences, snapshot.counters, snapshot.position)
    assert fresh.replay(*journal.records[1], position=2, counted=True) is not None
    assert fresh.counter_values() == snapshot.counters


def test_snapshots_and_actor_lists_are_safe_while_the_inbox_admits() -> None:
    ingest = Ingest("run", max_message_bytes=1 << 20, max_actors=100_000)
    errors: list[BaseException] = []
    done = threading.Event()

    def inbox() -> None:
        try:
            for index in range(3000):
                ingest.admit(hello(f"a{index}"))
        except BaseException as error:  # pragma: no cover - reported below
            errors.append(error)
        finally:
            done.set()

    thread = threading.Thread(target=inbox)
    thread.start()
    rounds = 0
    while not done.is_set() and rounds < 100_000:
        ingest.sequence_state()
        ingest.actor_ids(role="train")
        ingest.counter_values()
        rounds += 1
    thread.join(timeout=30)
    assert not errors and len(ingest.actor_ids(role="train")) == 3000


class Clock:
    def __init__(self) -> None:
        self.now = 1.8e9

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize("incarnation", [7, 0])
def test_a_sequence_jump_beyond_what_the_actor_can_have_sent_moves_nothing(incarnation: int) -> None:
    """Issue 18: a version-3 batch with the actor's incarnation, seq + 2**30 and oldest_held = that
    seq counted 1,073,741,810 lost, then dropped the actor's next 88 real batches as duplicates and
    acknowledged them. A jump past what the actor can have numbered since its last stored batch (one
    batch per control step at its rate, plus slack and its window) is refused and moves nothing; a
    real gap after a long silence still counts as lost."""
    clock = Clock()
    ingest = Ingest("run", max_message_bytes=1 << 20, clock=clock)
    assert ingest.admit(hello(incarnation=incarnation, window=64, control_hz=200.0)).reason == ""
    for seq in range(3):
        assert ingest.accept_batch(batch(seq, incarnation=incarnation)).batch is not None
    jump = 2 + 2**30
    forged = ingest.accept_batch(batch(jump, incarnation=incarnation, oldest=jump))
    assert forged.batch is None and forged.ack is None
    assert ingest.counters["transport/rejected/implausible_seq"] == 1
    assert ingest.counters["transport/lost"] == 0 and ingest.sequences["a0"].next_seq == 3
    for seq in range(3, 91):  # the actor's real batches go on being stored, none a duplicate
        intake = ingest.accept_batch(batch(seq, incarnation=incarnation))
        assert intake.batch is not None, seq
        assert incarnation == 0 or (intake.ack is not None and intake.ack.next_seq == seq + 1)
    assert ingest.counters["transport/duplicates"] == 0
    # a real gap: 10 minutes without a stored batch at 200 Hz, then the actor resumes past what it
    # dropped (120,000 steps of numbers at most, plus 60 s of slack and its window)
    clock.now += 600
    gap = 90 + 50_000
    resumed = ingest.accept_batch(batch(gap + 1, incarnation=incarnation, oldest=gap + 1))
    assert resumed.batch is not None and ingest.counters["transport/lost"] == 50_000
    beyond = gap + 2 + 200 * 61 + 64 + 2  # just past the bound, right after a stored batch
    assert ingest.accept_batch(batch(beyond, incarnation=incarnation, oldest=beyond)).batch is None
    assert ingest.counters["transport/rejected/implausible_seq"] == 2
    assert ingest.accept_batch(batch(gap + 2, incarnation=incarnation)).batch is not None
