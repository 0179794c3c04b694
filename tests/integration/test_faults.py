"""Faults with real processes in the router topology: every transition ends in the learner's buffer or
in an honest counter (issue 8, "No transition lost, end to end"). Router kill, router freeze, learner
kill, actor kill and an actor interrupted during a cut; the api-down fault is
tests/launcher/test_api_death.py.

The topology, the wire counter and the accounting are the chaos benchmark's own (bench/_faults.py,
bench/_accounting.py): a steady-router, a learner and two Pendulum actors at 100 Hz as its Zenoh
clients, and a test-side Zenoh client that counts the distinct batches crossing the router. Each test
applies one fault once a third of the budget is on the wire, lets the run reach its budget, then checks:
  - unaccounted == 0: actor steps = buffer + past the budget + actor dropped + pending + rejected;
  - nothing on the wire is missing from the buffer (a batch wrongly dropped as a duplicate would be);
  - no counter says lost, no actor gave anything up, nothing is left pending.
"""

from __future__ import annotations

import json
import re
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

from _accounting import Accounting, account  # noqa: E402
from _faults import RunShape, Topology  # noqa: E402

BUDGET = 2000
FAULT_AT = BUDGET // 3
LEASE_MS = 1000
"""A short Zenoh link lease (every process): a frozen router is declared gone after 1 s, not 10 s."""


@pytest.fixture
def topology(tmp_path: Path) -> Iterator[Topology]:
    shape = RunShape(
        budget=BUDGET,
        actors=2,
        control_hz=100.0,
        checkpoint_every_steps=500,
        lease_ms=LEASE_MS,
        # a quarter of SAC's gradient step per env step: the 100 Hz actors (never held) outrun the
        # learner on a loaded machine, which then trains on for tens of seconds after the budget; what
        # these tests check is the accounting of every transition, not the update ratio
        learner_extra=["--updates-per-step", "0.25"],
    )
    topo = Topology(tmp_path, shape, run_id="faults")
    try:
        topo.start()
        yield topo
    finally:
        topo.stop_everything()


def _wait_for_fault_point(topo: Topology) -> None:
    assert topo.wire is not None
    assert topo.wire.wait_for(FAULT_AT, timeout_s=40), (
        f"only {topo.wire.total()} transitions crossed the router in 40 s"
    )


def _finish_and_account(topo: Topology) -> Accounting:
    codes = topo.finish(timeout_s=120)  # a bound on a hang, not a timing: a loaded machine is slow
    logs = {p.name: p.tail(15) for p in [*topo.learners, *(a.proc for a in topo.actors)]}
    assert codes.pop("learner") == 0, logs
    codes.pop("router", None)
    assert all(rc == 0 for rc in codes.values()), (codes, logs)
    assert topo.wire is not None
    result = account(topo.incarnations(), topo.learner_summary(), topo.wire.by_actor())
    assert result.in_buffer == BUDGET, result
    return result


def _assert_nothing_lost(result: Accounting) -> None:
    assert result.produced > BUDGET // 2, result
    assert result.unexplained == 0, result
    assert result.wire_missing_from_buffer == 0, result
    assert result.counter_lost_batches == 0, result
    assert (result.actor_dropped, result.actor_pending) == (0, 0), result


def test_router_killed_and_restarted_loses_nothing(topology: Topology) -> None:
    _wait_for_fault_point(topology)
    assert topology.router is not None
    topology.kill(topology.router)
    time.sleep(2.0)
    topology.start_router()
    _assert_nothing_lost(_finish_and_account(topology))


def test_router_frozen_past_the_lease_loses_nothing(topology: Topology) -> None:
    _wait_for_fault_point(topology)
    assert topology.router is not None
    topology.signal(topology.router, signal.SIGSTOP)
    time.sleep(4 * LEASE_MS / 1000)
    topology.signal(topology.router, signal.SIGCONT)
    _assert_nothing_lost(_finish_and_account(topology))


def test_learner_killed_and_resumed_loses_nothing(topology: Topology) -> None:
    _wait_for_fault_point(topology)
    assert topology.learner is not None
    topology.kill(topology.learner)
    topology.start_learner(resume=True)
    _assert_nothing_lost(_finish_and_account(topology))


def test_actor_killed_and_restarted_with_its_id_loses_nothing(topology: Topology) -> None:
    _wait_for_fault_point(topology)
    topology.kill_actor(topology.latest_actor(1))
    topology.start_actor(1)
    result = _finish_and_account(topology)
    assert result.produced_estimated > 0, result  # the killed process's share came from the wire
    _assert_nothing_lost(result)


def test_actor_interrupted_during_a_router_cut_loses_nothing(topology: Topology) -> None:
    # SIGINT while the router is stopped: the actor flushes for a bounded time, exits with batches
    # pending (in its summary and its spool folder), and its successor resends them
    _wait_for_fault_point(topology)
    assert topology.router is not None
    topology.signal(topology.router, signal.SIGSTOP)
    time.sleep(1.0)
    actor = topology.latest_actor(1)
    actor.proc.interrupt()
    try:
        actor.proc.popen.wait(timeout=30)
    finally:
        topology.signal(topology.router, signal.SIGCONT)
    assert actor.proc.returncode == 0, actor.proc.tail(15)
    interrupted = json.loads(actor.summary_file.read_text())
    assert interrupted["pending_transitions"] > 0, interrupted  # the cut really held some back
    # and it said so at exit, loudly, with where they are (issue 18 item 5)
    said = re.search(
        r"WARNING: (\d+) transitions \((\d+) batches\) were not acknowledged by the learner: kept in (\S+)",
        actor.proc.tail(40),
    )
    assert said is not None, actor.proc.tail(40)
    assert int(said[1]) >= interrupted["pending_transitions"], said[0]
    assert said[3].rstrip(":").endswith("spool/a1"), said[0]
    topology.start_actor(1)
    _assert_nothing_lost(_finish_and_account(topology))
