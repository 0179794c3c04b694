"""Bad input is logged, but never once per message."""

import logging

import pytest
from steady_shared.ratelog import RateLimitedLog


def test_bursts_then_one_line_per_interval_with_the_suppressed_count(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = [100.0]
    monkeypatch.setattr("steady_shared.ratelog.time.monotonic", lambda: clock[0])
    log = RateLimitedLog(logging.getLogger("test.ratelog"), burst=3, interval_s=10.0)
    with caplog.at_level(logging.WARNING, logger="test.ratelog"):
        for _ in range(1000):
            log.warning("malformed", "bad batch")
        log.warning("oversized", "big batch")  # another kind has its own budget
        clock[0] += 10.0
        log.warning("malformed", "bad batch")
    lines = [record.getMessage() for record in caplog.records]
    assert lines[:3] == ["bad batch"] * 3
    assert lines[3] == "big batch"
    assert lines[4] == "bad batch (997 similar messages suppressed)"
    assert len(lines) == 5
