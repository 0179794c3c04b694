"""The recorder on its own (no server, no Zenoh), on SQLite and PostgreSQL: bad payloads are counted and
skipped, a batch the database refuses is written item by item so that only the bad item is lost, and
the protocol's extreme values are stored as sent."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import replace
from typing import Any, ClassVar

import pytest
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker
from steady_api import migrate, models
from steady_api.bridge import Inbound, ZenohBridge
from steady_api.db import make_engine, make_sessionmaker
from steady_api.events import EventHub
from steady_api.recorder import Recorder
from steady_api.settings import ApiSettings
from steady_api.telemetry import Telemetry
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.keys import Keys
from steady_shared.protocol.messages import EpisodeReport, LearnerStatus


def report(actor_id: str, seq: int, run_id: str = "r") -> bytes:
    return encode(
        EpisodeReport(
            run_id=run_id,
            actor_id=actor_id,
            seq=seq,
            policy_version=-1,
            episode=seq,
            steps_total=100 * (seq + 1),
            length=100,
            episode_return=-1.0,
            continuity_cost=0.25,
            deterministic=False,
            achieved_hz=0.0,
            jitter_p99_ms=0.0,
            dropped_batches=0,
        )
    )


def episode(actor_id: str, seq: int, payload: bytes | None = None, run_id: str = "r") -> Inbound:
    key = f"steady/r/actor/{actor_id}/episodes"
    return Inbound(
        "episode", "r", key, payload=payload or report(actor_id, seq, run_id), received=time.time()
    )


class FlakyRecorder(Recorder):
    """A recorder with one more message kind that the database always refuses."""

    def _refused(self, db: Session, item: Inbound) -> None:
        raise IntegrityError("INSERT ...", {}, Exception("simulated constraint violation"))

    _HANDLERS: ClassVar[dict[str, Any]] = {**Recorder._HANDLERS, "refused": _refused}


@pytest.fixture
def recorder(database_url: str) -> Iterator[tuple[FlakyRecorder, sessionmaker[Session], Telemetry]]:
    url = database_url
    migrate.upgrade(url)
    engine = make_engine(url)
    sessions = make_sessionmaker(engine)
    with sessions() as db:
        db.add(
            models.Run(
                id="r", name="r", env="e", state="running", spec={}, run_dir=".", total_timesteps=1,
                counters={}, status_metrics={},
            )
        )  # fmt: skip
        db.commit()
    telemetry = Telemetry()
    bridge = ZenohBridge(ApiSettings(), telemetry)
    rec = FlakyRecorder(bridge, sessions, EventHub(), telemetry)
    rec.start()
    try:
        yield rec, sessions, telemetry
    finally:
        rec.stop()
        engine.dispose()


def _sample(telemetry: Telemetry, name: str, **labels: str) -> float:
    value = telemetry.registry.get_sample_value(name, labels)
    return 0.0 if value is None else value


def test_bad_input_is_counted_and_a_refused_batch_loses_only_the_bad_item(
    recorder: tuple[FlakyRecorder, sessionmaker[Session], Telemetry],
) -> None:
    rec, sessions, telemetry = recorder
    items = [
        episode("a", 0),
        episode("a", 1, payload=b"\x81\xa1v\x63"),  # schema version 99: not one this api reads
        episode("a", 2, run_id="another-run"),  # names another run
        Inbound("refused", "r", "k", received=time.time()),
        episode("b", 0),
    ]
    for item in items:
        rec.bridge.inbox.put(item)
    assert rec.wait_idle(10)
    with sessions() as db:
        recorded = db.execute(select(models.Episode.actor_id, models.Episode.seq)).all()
        workers = {w.actor_id: w.slot for w in db.scalars(select(models.Worker))}
    assert sorted(recorded) == [("a", 0), ("b", 0)]
    assert workers == {"a": 0, "b": 1}
    assert _sample(telemetry, "steady_api_bridge_rejected_total", kind="schema_version") == 1
    assert _sample(telemetry, "steady_api_bridge_rejected_total", kind="key_mismatch") == 1
    assert _sample(telemetry, "steady_api_bridge_rejected_total", kind="database") == 1
    assert _sample(telemetry, "steady_api_bridge_recorded_total", kind="episode") == 2


INT64_MAX = 2**63 - 1


def test_the_protocols_largest_values_are_stored_as_sent(
    recorder: tuple[FlakyRecorder, sessionmaker[Session], Telemetry],
) -> None:
    """Every count at 2**63 - 1, seeds at 2**32 - 1 (PostgreSQL's INTEGER would refuse the first), and
    a status with a NUL in a counter's name (no series can have it) still updates the run."""
    rec, sessions, telemetry = recorder
    biggest = EpisodeReport(
        run_id="r",
        actor_id="a",
        seq=INT64_MAX,
        policy_version=INT64_MAX,
        episode=INT64_MAX,
        steps_total=INT64_MAX,
        length=INT64_MAX,
        episode_return=-1.0,
        continuity_cost=0.25,
        deterministic=False,
        achieved_hz=0.0,
        jitter_p99_ms=0.0,
        dropped_batches=INT64_MAX,
        noise_seed=2**32 - 1,
        noise_resamples=INT64_MAX,
        weights_timesteps=INT64_MAX,
        eval_at_step=INT64_MAX,
    )
    status = LearnerStatus(
        run_id="r",
        seq=INT64_MAX,
        num_timesteps=INT64_MAX,
        total_timesteps=INT64_MAX,
        n_updates=INT64_MAX,
        weights_version=INT64_MAX,
        episodes=INT64_MAX,
        counters={"transport/lost": INT64_MAX, "nul\x00name": 2},
        metrics={"train/loss": 1.5},
    )
    now = time.time()
    keys = Keys("r")
    rec.bridge.inbox.put(Inbound("episode", "r", keys.episodes("a"), payload=encode(biggest), received=now))
    rec.bridge.inbox.put(Inbound("status", "r", keys.learner_status(), payload=encode(status), received=now))
    assert rec.wait_idle(10)
    assert _sample(telemetry, "steady_api_bridge_rejected_total", kind="database") == 0
    with sessions() as db:
        (row,) = db.scalars(select(models.Episode))
        for name in ("seq", "policy_version", "episode", "steps_total", "length", "dropped_batches"):
            assert getattr(row, name) == INT64_MAX, name
        assert (row.noise_seed, row.noise_resamples, row.eval_at_step) == (2**32 - 1, INT64_MAX, INT64_MAX)
        (worker,) = db.scalars(select(models.Worker))
        assert (worker.steps, worker.noise_seed, worker.noise_resamples) == (INT64_MAX, 2**32 - 1, INT64_MAX)
        run = db.get(models.Run, "r")
        assert run is not None
        assert (run.num_timesteps, run.n_updates, run.episodes, run.weights_version) == (INT64_MAX,) * 4
        assert run.counters == {"transport/lost": INT64_MAX, "nul\x00name": 2}
        points = dict(db.execute(select(models.MetricPoint.name, models.MetricPoint.step)).all())
        assert points == {"transport/lost": INT64_MAX, "train/loss": INT64_MAX}


def _status(counters: dict[str, int], step: int) -> LearnerStatus:
    return LearnerStatus(
        run_id="r",
        seq=step,
        num_timesteps=step,
        total_timesteps=10_000,
        n_updates=step,
        weights_version=1,
        episodes=0,
        counters=counters,
        metrics={"train/critic_loss": 1.0},
    )


def test_a_rise_of_a_health_counter_is_a_health_event(
    recorder: tuple[FlakyRecorder, sessionmaker[Session], Telemetry],
) -> None:
    """Issue 18: the critic's loss exploding is a learner counter (health/critic_loss_explosions) and,
    each time it rises, an api event."""
    rec, _, _ = recorder
    keys = Keys("r")
    name = "health/critic_loss_explosions"
    for counters, step in (({}, 100), ({name: 1}, 200), ({name: 1}, 300), ({name: 3}, 400)):
        status = encode(_status({"transport/transitions": step, **counters}, step))
        rec.bridge.inbox.put(
            Inbound("status", "r", keys.learner_status(), payload=status, received=time.time())
        )
        assert rec.wait_idle(10)
    health = [e.data for e in rec.hub._recent if e.type == "health"]
    assert health == [
        {"counter": name, "value": 1, "previous": 0, "step": 200},
        {"counter": name, "value": 3, "previous": 1, "step": 400},
    ]


def test_a_report_received_live_and_caught_up_is_stored_once(
    recorder: tuple[FlakyRecorder, sessionmaker[Session], Telemetry],
) -> None:
    """The api's catch-up from episodes.csv may read a report it also received live: stored once, in
    one transaction or across two; an actor restarted without its spool (seq and episode from 0
    again, another return) is another report."""
    rec, sessions, _ = recorder
    first = report("a", 0)
    rec.bridge.inbox.put(episode("a", 0, first))
    rec.bridge.inbox.put(episode("a", 0, first))  # the same batch of the recorder
    assert rec.wait_idle(10)
    rec.bridge.inbox.put(replace(episode("a", 0, first), run_step=100))  # a later transaction
    restarted = replace(decode(first, expect=EpisodeReport), episode_return=-2.0)
    rec.bridge.inbox.put(episode("a", 0, encode(restarted)))
    assert rec.wait_idle(10)
    with sessions() as db:
        returns = sorted(e.episode_return for e in db.scalars(select(models.Episode)))
    assert returns == [-2.0, -1.0] and rec.duplicates == 2
