"""Real-time scheduling applies to the calling thread only, and refusals are explained."""

import os
import threading
from collections.abc import Callable

import pytest
from steady_actor.control.realtime import RealtimeError, RealtimeSettings


def _in_thread(work: Callable[[], object]) -> object:
    """Run `work` in a fresh thread (so the test runner's own thread keeps its scheduling)."""
    result: list[object] = []
    thread = threading.Thread(target=lambda: result.append(_capture(work)))
    thread.start()
    thread.join()
    return result[0]


def _capture(work: Callable[[], object]) -> object:
    try:
        return work()
    except RealtimeError as error:
        return error


def test_pinning_applies_to_the_calling_thread_only() -> None:
    cpu = min(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)

    def pin() -> object:
        RealtimeSettings(cpu=cpu).apply()
        return os.sched_getaffinity(0)

    assert _in_thread(pin) == {cpu}
    assert os.sched_getaffinity(0) == before


def test_fifo_priority_is_applied_where_permitted_and_explained_where_not() -> None:
    def raise_priority() -> object:
        RealtimeSettings(priority=10).apply()
        return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority

    outcome = _in_thread(raise_priority)
    if os.geteuid() == 0:
        assert outcome == (os.SCHED_FIFO, 10)
    else:
        assert isinstance(outcome, RealtimeError) and "CAP_SYS_NICE" in str(outcome)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"priority": 100}, "1..99"), ({"priority": -1}, "1..99"), ({"cpu": 4096}, "not available")],
)
def test_bad_settings_name_the_problem(kwargs: dict[str, int], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RealtimeSettings(**kwargs)
