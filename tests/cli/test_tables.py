"""Tables: aligned columns, numbers right-aligned, readable cells."""

from datetime import UTC, datetime

from steady_cli.tables import Column, format_fields, format_table, show, show_bytes, show_time


def test_columns_align_and_numbers_are_right_aligned() -> None:
    rows = [{"name": "pendulum", "steps": 5}, {"name": "cheetah-long-name", "steps": 12345}]
    columns = (Column("name", "NAME"), Column("steps", "STEPS", numeric=True))
    lines = format_table(rows, columns).splitlines()
    assert lines == [
        "NAME               STEPS",
        "pendulum               5",
        "cheetah-long-name  12345",
    ]


def test_missing_values_booleans_and_floats_read_well() -> None:
    assert show(None) == "-"
    assert show("") == "-"
    assert show(True) == "yes"
    assert show(False) == "no"
    assert show(0.123456789) == "0.1235"
    assert show(-1234.5678) == "-1235"
    assert show(123456.7) == "123457"
    assert show(2000.0) == "2000"
    assert show(1.5e20) == "1.500e+20"
    assert show(float("nan")) == "nan"
    assert show(3) == "3"
    lines = format_table([{}], (Column("a", "A"), Column("b", "B", numeric=True))).splitlines()
    assert lines == ["A  B", "-  -"]


def test_times_bytes_and_fields() -> None:
    local = datetime(2026, 3, 1, 12, 34, 56, tzinfo=UTC).astimezone().strftime("%Y-%m-%d %H:%M:%S")
    assert show_time("2026-03-01T12:34:56.789000+00:00") == local
    assert show_time("2026-03-01T12:34:56Z") == local
    assert show_time("2026-03-01T12:34:56") == "2026-03-01 12:34:56"
    assert show_time("not a time") == "not a time"
    assert show_time(None) == "-"
    assert show_bytes(512) == "512 B"
    assert show_bytes(1536) == "1.5 KiB"
    assert show_bytes(3 * 1024 * 1024) == "3.0 MiB"
    assert format_fields([("id", "r1"), ("state", "running")]) == "id:    r1\nstate: running"


def test_empty_table_is_just_the_header() -> None:
    assert (
        format_table([], (Column("slot", "SLOT", numeric=True), Column("actor_id", "ACTOR"))) == "SLOT  ACTOR"
    )
