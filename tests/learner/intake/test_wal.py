"""The write-ahead log: framed records survive a reopen, a torn tail is cut, old segments go."""

from pathlib import Path

from steady_learner.intake.wal import WriteAheadLog, split


def test_records_survive_a_reopen_in_order_and_positions_keep_growing(tmp_path: Path) -> None:
    wal = WriteAheadLog(tmp_path)
    first = [wal.append(2, f"batch {i}".encode()) for i in range(3)]
    wal.close()
    again = WriteAheadLog(tmp_path)
    assert [(p, k, b) for p, k, b in again.records()] == [
        (first[i], 2, f"batch {i}".encode()) for i in range(3)
    ]
    later = again.append(2, b"after restart")
    assert later > first[-1] and split(later)[0] == split(first[-1])[0] + 1
    again.close()
    assert [b for _, _, b in WriteAheadLog(tmp_path).records(after=first[1])] == [
        b"batch 2",
        b"after restart",
    ]


def test_a_torn_last_record_is_truncated(tmp_path: Path) -> None:
    wal = WriteAheadLog(tmp_path)
    wal.append(2, b"whole")
    wal.append(2, b"cut short by a kill")
    wal.close()
    (segment,) = tmp_path.glob("*.wal")
    data = segment.read_bytes()
    segment.write_bytes(data[:-5])
    assert [b for _, _, b in WriteAheadLog(tmp_path).records()] == [b"whole"]
    assert len(segment.read_bytes()) < len(data) - 5  # the torn bytes are gone


def test_a_corrupt_record_ends_its_segment(tmp_path: Path) -> None:
    wal = WriteAheadLog(tmp_path)
    wal.append(2, b"good")
    wal.append(2, b"flipped")
    wal.close()
    (segment,) = tmp_path.glob("*.wal")
    data = bytearray(segment.read_bytes())
    data[-1] ^= 0xFF
    segment.write_bytes(bytes(data))
    assert [b for _, _, b in WriteAheadLog(tmp_path).records()] == [b"good"]


def test_segments_roll_over_and_those_before_a_checkpoint_are_deleted(tmp_path: Path) -> None:
    wal = WriteAheadLog(tmp_path, segment_bytes=40)
    positions = [wal.append(2, bytes(40)) for _ in range(5)]
    wal.flush()
    assert len(wal.segments()) == 5
    assert wal.delete_before(positions[3]) == 3
    assert [p for p, _, _ in wal.records(after=positions[3])] == [positions[4]]
    wal.close()


def test_flush_makes_records_readable_by_another_reader(tmp_path: Path) -> None:
    wal = WriteAheadLog(tmp_path, fsync=True)
    wal.append(1, b"hello")
    wal.flush()
    assert [b for _, _, b in WriteAheadLog(tmp_path).records()] == [b"hello"]
    wal.close()


def test_reading_back_while_appending_goes_on_sees_every_record_once_in_order(tmp_path: Path) -> None:
    # the spill's way of reading: each call goes on from the position the last one returned, with
    # records appended (and segments rolled) between the reads, on one kept-open handle
    wal = WriteAheadLog(tmp_path, segment_bytes=200)
    start = wal.begin()
    read: list[tuple[int, bytes]] = []
    written = []

    def read_on(after: int) -> int:
        while (record := wal.read_after(after)) is not None:
            after, _, body = record
            read.append((after, body))
        return after

    after = start
    for i in range(60):
        body = f"record {i} ".encode() * (1 + i % 5)
        written.append((wal.append(2, body), body))
        if i % 7 == 6:
            after = read_on(after)
    after = read_on(after)
    assert read == written
    assert wal.read_after(after) is None  # nothing past the last record yet
    later = wal.append(2, b"later")
    assert wal.read_after(after) == (later, 2, b"later")  # the open handle sees what came after EOF
    assert wal.read_after(start) == (written[0][0], 2, written[0][1])  # and it starts over anywhere
    wal.close()
