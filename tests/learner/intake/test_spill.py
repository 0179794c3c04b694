"""Batches the main thread cannot take yet stay in the write-ahead log and are read back in order."""

from pathlib import Path

from steady_learner.intake.spill import Spill
from steady_learner.intake.wal import WriteAheadLog


def test_spilled_records_are_read_back_in_order_and_the_spill_closes(tmp_path: Path) -> None:
    wal = WriteAheadLog(tmp_path, segment_bytes=64)  # a few records per segment: reading crosses them
    spill = Spill(wal, max_batches=10)
    queued = wal.append(2, b"queued")
    spill.note_queued(queued)
    refused = wal.append(3, b"refused")
    spilled = [wal.append(2, f"spilled {i}".encode()) for i in range(4)]
    wal.flush()
    for position in spilled:
        assert spill.add(position)
    drained = queued
    seen = []
    while (record := spill.next_record(drained)) is not None:
        position, kind, body = record
        seen.append(body)
        spill.consumed(position, batch=kind == 2)
        if kind == 2:
            drained = position
    assert seen == [b"refused"] + [f"spilled {i}".encode() for i in range(4)]
    assert not spill.active and refused < spilled[0]
    wal.close()


def test_a_full_spill_refuses_more_until_the_main_thread_reads(tmp_path: Path) -> None:
    wal = WriteAheadLog(tmp_path)
    spill = Spill(wal, max_batches=2)
    positions = [wal.append(2, b"x") for _ in range(3)]
    wal.flush()
    assert spill.add(positions[0]) and spill.add(positions[1])
    assert not spill.add(positions[2])
    record = spill.next_record(-1)
    assert record is not None and record[0] == positions[0]
    spill.consumed(record[0], batch=True)
    assert spill.add(positions[2]) and spill.total == 3
    wal.close()
