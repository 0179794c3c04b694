"""The actor's outgoing path never blocks: a full outbox drops its oldest item and counts it."""

import numpy as np
import pytest
from steady_actor.transport.batching import BatchBuilder
from steady_actor.transport.link import Outbox
from steady_shared.protocol.messages import EpisodeReport


def _builder(capacity: int = 3) -> BatchBuilder:
    return BatchBuilder("run", "a0", (2,), (1,), capacity)


def _fill(builder: BatchBuilder, n: int, version: int = 0) -> None:
    for i in range(n):
        builder.add(
            np.full(2, i, np.float32),
            np.zeros(1, np.float32),
            float(i),
            np.full(2, i + 1, np.float32),
            False,
            i == n - 1,
            version,
        )


def test_batches_carry_consecutive_sequence_numbers_and_copies() -> None:
    builder = _builder()
    _fill(builder, 3)
    assert builder.full
    first = builder.take()
    _fill(builder, 2)
    second = builder.take()
    assert (first.seq, second.seq) == (0, 1)
    assert first.size == 3 and second.size == 2
    np.testing.assert_array_equal(first.rewards, [0, 1, 2])
    np.testing.assert_array_equal(first.truncated, [False, False, True])
    np.testing.assert_array_equal(second.observations[:, 0], [0, 1])  # not overwritten by reuse


def test_outbox_drops_oldest_and_counts_by_kind() -> None:
    outbox = Outbox(capacity=2)
    builder = _builder(1)
    batches = []
    for _ in range(3):
        _fill(builder, 1)
        batches.append(builder.take())
    report = EpisodeReport(
        run_id="run",
        actor_id="a0",
        seq=0,
        policy_version=0,
        episode=1,
        steps_total=3,
        length=3,
        episode_return=0.0,
        continuity_cost=0.0,
        deterministic=False,
        achieved_hz=0.0,
        jitter_p99_ms=0.0,
        dropped_batches=0,
    )
    for item in batches:
        outbox.put(item)
    outbox.put(report)
    assert outbox.dropped_batches == 2 and outbox.dropped_reports == 0
    assert outbox.peek(0.0) is batches[2]
    outbox.pop(batches[2])
    assert outbox.peek(0.0) is report
    assert len(outbox) == 1


def test_outbox_pop_ignores_an_item_already_dropped() -> None:
    outbox = Outbox(capacity=1)
    builder = _builder(1)
    _fill(builder, 1)
    old = builder.take()
    outbox.put(old)
    _fill(builder, 1)
    new = builder.take()
    outbox.put(new)
    outbox.pop(old)
    assert outbox.peek(0.0) is new


def test_bad_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="capacity"):
        Outbox(0)
    with pytest.raises(ValueError, match="batch size"):
        _builder(0)
