"""The on-policy fragment collector: completeness, stale/incomplete/oversized, stragglers, episode starts,
bounded memory under hostile input. Time is passed in; nothing sleeps."""

import numpy as np
import pytest
from steady_learner.on_policy.fragments import (
    MAX_COUNTED_WORKERS,
    MAX_REMEMBERED_WORKERS,
    SPARE_FRAGMENTS,
    FragmentCollector,
)
from steady_shared.protocol.messages import TransitionBatch

STEPS = 8


def batch(
    actor: str,
    seq: int,
    version: int = 0,
    n: int = 4,
    *,
    incarnation: int = 1,
    first: float = 0.0,
    done_at: int | None = None,
    truncated_at: int | None = None,
) -> TransitionBatch:
    rows = np.arange(first, first + n, dtype=np.float32)[:, None]
    terminated = np.zeros(n, bool)
    truncated = np.zeros(n, bool)
    if done_at is not None:
        terminated[done_at] = True
    if truncated_at is not None:
        truncated[truncated_at] = True
    return TransitionBatch(
        run_id="run",
        actor_id=actor,
        seq=seq,
        policy_version=version,
        observations=np.repeat(rows, 3, axis=1),
        actions=rows.copy(),
        rewards=rows[:, 0].copy(),
        next_observations=np.repeat(rows + 1, 3, axis=1),
        terminated=terminated,
        truncated=truncated,
        incarnation=incarnation,
    )


def collector(n_workers: int = 2, min_workers: int = 0, timeout: float = 30.0) -> FragmentCollector:
    c = FragmentCollector(
        rollout_steps=STEPS, n_workers=n_workers, min_workers=min_workers, rollout_timeout_s=timeout
    )
    c.open_round(0)
    return c


def rollout(
    c: FragmentCollector, actor: str, seq: int, version: int = 0, now: float = 0.0, incarnation: int = 1
) -> int:
    """Send one whole rollout (not done at its end) as two batches; return the next seq."""
    c.add(batch(actor, seq, version, first=0.0, incarnation=incarnation), now)
    c.add(batch(actor, seq + 1, version, first=4.0, incarnation=incarnation), now)
    return seq + 2


def test_round_of_complete_fragments_ordered_by_actor() -> None:
    c = collector()
    c.add(batch("w1", 0), 0.0)
    assert not c.round_ready(0.0)
    rollout(c, "w0", 0)
    assert not c.round_ready(1.0)  # w1 has half a rollout
    c.add(batch("w1", 1, first=4.0), 2.0)
    assert c.round_ready(2.0)
    r = c.take_round()
    assert r.version == 0 and r.stragglers == 0 and r.transitions == 2 * STEPS
    assert [f.actor_id for f in r.fragments] == ["w0", "w1"]
    np.testing.assert_array_equal(r.fragments[0].actions[:, 0], np.arange(STEPS, dtype=np.float32))
    assert all(f.episode_start for f in r.fragments)
    assert c.counters["rollout/stale"] == 0 and c.counters["rollout/stragglers"] == 0


def test_other_versions_are_stale_and_counted_in_transitions() -> None:
    c = collector()
    c.add(batch("w0", 0, version=-1), 0.0)
    c.add(batch("w0", 1, version=1), 0.0)
    c.add(batch("w0", 2, version=2**62), 0.0)
    assert c.counters["rollout/stale"] == 12 and c.open_fragments() == 0
    rollout(c, "w0", 3)
    rollout(c, "w1", 0)
    c.take_round()
    c.add(batch("w0", 5, version=0), 0.0)  # the round is closed: late batches of v are stale
    assert c.counters["rollout/stale"] == 16
    c.open_round(1)
    c.add(batch("w0", 6, version=0), 0.0)
    assert c.counters["rollout/stale"] == 20 and c.open_fragments() == 0


def test_seq_gap_drops_the_fragment_and_the_rest_of_that_rollout() -> None:
    c = collector()
    c.add(batch("w0", 0), 0.0)
    c.add(batch("w0", 2, first=4.0), 0.0)  # batch 1 lost or refused
    assert c.counters["rollout/incomplete"] == 1 and c.open_fragments() == 0
    c.add(batch("w0", 3), 0.0)
    c.add(batch("w0", 4, first=4.0), 0.0)
    assert c.counters["rollout/incomplete"] == 1 and c.complete_workers() == []


def test_new_incarnation_drops_the_open_fragment_and_starts_over() -> None:
    c = collector()
    c.add(batch("w0", 0, incarnation=1), 0.0)
    rollout(c, "w0", 0, incarnation=2)
    assert c.counters["rollout/incomplete"] == 1 and c.complete_workers() == ["w0"]
    rollout(c, "w1", 0)
    r = c.take_round()
    assert r.fragments[0].incarnation == 2 and r.fragments[0].episode_start


def test_oversized_fragment_dropped_whole() -> None:
    c = collector()
    c.add(batch("w0", 0, n=6), 0.0)
    c.add(batch("w0", 1, n=6), 0.0)  # 12 > 8
    assert c.counters["rollout/oversized"] == 1 and c.open_fragments() == 0
    rollout(c, "w1", 0)
    rollout(c, "w1", 2)  # a second rollout of the same version after a complete one
    assert c.counters["rollout/oversized"] == 2 and c.complete_workers() == []
    assert not c.round_ready(1e9)


def test_straggler_deadline_trains_on_min_workers() -> None:
    c = collector(n_workers=3, min_workers=2, timeout=5.0)
    rollout(c, "w0", 0, now=10.0)
    assert c.deadline() == 15.0
    assert not c.round_ready(100.0)  # one complete < min_workers: keep waiting
    rollout(c, "w2", 0, now=12.0)
    c.add(batch("w1", 0), 12.0)
    assert not c.round_ready(14.9)
    assert c.round_ready(15.0)
    r = c.take_round()
    assert [f.actor_id for f in r.fragments] == ["w0", "w2"] and r.stragglers == 1
    assert c.counters["rollout/stragglers"] == 1
    c.open_round(1)
    c.add(batch("w1", 1, version=0, first=4.0), 16.0)  # the straggler's tail arrives late
    assert c.counters["rollout/stale"] == 4
    # per worker: w0 and w2 trained on, w1 missing from the round and then stale
    assert c.counters["worker/w0/fragments"] == c.counters["worker/w2/fragments"] == 1
    assert c.counters["worker/w1/fragments"] == 0 and c.counters["worker/w1/stragglers"] == 1
    assert c.counters["worker/w0/stragglers"] == 0 and c.counters["worker/w1/stale"] == 4


def test_timeout_zero_waits_for_every_worker() -> None:
    c = collector(n_workers=2, min_workers=1, timeout=0.0)
    rollout(c, "w0", 0)
    assert c.deadline() is None and not c.round_ready(1e12)


def test_min_workers_zero_means_all() -> None:
    c = collector(n_workers=2, min_workers=0, timeout=1.0)
    rollout(c, "w0", 0)
    assert not c.round_ready(1e6)


def test_more_complete_than_workers_takes_first_n() -> None:
    c = collector(n_workers=2)
    rollout(c, "w9", 0)
    rollout(c, "w5", 0)
    rollout(c, "w0", 0)  # arrived third: not trained on
    r = c.take_round()
    assert [f.actor_id for f in r.fragments] == ["w5", "w9"]
    assert c.counters["rollout/surplus"] == 1 and c.counters["rollout/stragglers"] == 0


def test_episode_start_carries_over_rounds() -> None:
    c = collector(n_workers=2)
    s0 = rollout(c, "w0", 0)  # not done at its end
    c.add(batch("w1", 0), 0.0)
    c.add(batch("w1", 1, first=4.0, truncated_at=3), 0.0)  # last transition truncated
    assert all(f.episode_start for f in c.take_round().fragments)
    c.open_round(1)
    rollout(c, "w0", s0, version=1)
    rollout(c, "w1", 2, version=1)
    starts = {f.actor_id: f.episode_start for f in c.take_round().fragments}
    assert starts == {"w0": False, "w1": True}


def test_straggler_next_fragment_uses_its_last_known_done() -> None:
    c = collector(n_workers=2, min_workers=1, timeout=1.0)
    rollout(c, "w0", 0, now=0.0)
    c.add(batch("w1", 0, done_at=3), 0.0)  # half a rollout, last transition terminal
    assert c.round_ready(1.0)
    c.take_round()
    c.open_round(1)
    rollout(c, "w1", 1, version=1)
    rollout(c, "w0", 2, version=1)
    starts = {f.actor_id: f.episode_start for f in c.take_round().fragments}
    assert starts == {"w0": False, "w1": True}


def test_restarted_worker_starts_an_episode() -> None:
    c = collector(n_workers=1)
    rollout(c, "w0", 0)
    c.take_round()
    c.open_round(1)
    rollout(c, "w0", 0, version=1, incarnation=2)
    assert c.take_round().fragments[0].episode_start


def test_open_fragments_are_bounded_under_many_actors() -> None:
    c = collector(n_workers=2)
    for i in range(3000):
        c.add(batch(f"hostile{i}", 0, n=1), 0.0)
    assert c.open_fragments() == 2 + SPARE_FRAGMENTS
    assert c.counters["rollout/refused"] == 3000 - (2 + SPARE_FRAGMENTS)
    assert len(c.state()) <= MAX_REMEMBERED_WORKERS
    per_worker = {name.split("/")[1] for name in c.counters if name.startswith("worker/")}
    assert len(per_worker) == MAX_COUNTED_WORKERS  # the status message stays bounded


def test_hostile_seq_and_versions_do_not_break_it() -> None:
    c = collector(n_workers=1)
    c.add(batch("w0", 2**63 - 1), 0.0)
    c.add(batch("w0", 0, first=4.0), 0.0)  # back to 0: a gap
    assert c.counters["rollout/incomplete"] == 1
    c.add(batch("w1", 0, version=2**63 - 1), 0.0)
    assert c.counters["rollout/stale"] == 4 and c.open_fragments() == 0


def test_state_round_trip() -> None:
    c = collector(n_workers=1)
    c.add(batch("w0", 0, n=8, done_at=7), 0.0)
    c.take_round()
    other = FragmentCollector(rollout_steps=STEPS, n_workers=1)
    other.restore(c.state(), dict(c.counters))
    other.open_round(1)
    other.add(batch("w0", 1, version=1, n=8), 0.0)
    assert other.take_round().fragments[0].episode_start
    assert other.state() == {"w0": [1, 0]}


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"rollout_steps": 0}, "rollout_steps"),
        ({"n_workers": 0}, "n_workers"),
        ({"min_workers": 3}, "min_workers"),
        ({"rollout_timeout_s": -1.0}, "rollout_timeout_s"),
        ({"rollout_timeout_s": float("nan")}, "rollout_timeout_s"),
    ],
)
def test_settings_validated(kwargs: dict[str, float], word: str) -> None:
    args = {"rollout_steps": 4, "n_workers": 2} | kwargs
    with pytest.raises(ValueError, match=word):
        FragmentCollector(**args)  # type: ignore[arg-type]


def test_take_round_without_open_round_raises() -> None:
    c = FragmentCollector(rollout_steps=4, n_workers=1)
    with pytest.raises(RuntimeError, match="no round"):
        c.take_round()


def test_partial_fragment_at_the_deadline_is_counted_dropped() -> None:
    c = collector(n_workers=2, min_workers=1, timeout=1.0)
    rollout(c, "w0", 0, now=0.0)
    c.add(batch("w1", 0, n=3), 0.5)  # 3 of 8 transitions when the deadline passes
    assert c.round_ready(1.0)
    assert c.held_transitions() == {"w0": STEPS, "w1": 3}
    r = c.take_round()
    assert [f.actor_id for f in r.fragments] == ["w0"]
    assert c.counters["rollout/dropped_transitions"] == 3
    assert c.counters["worker/w1/dropped"] == 3 and c.counters["worker/w0/dropped"] == 0
    assert c.held_transitions() == {}
    c.open_round(1)
    c.add(batch("w1", 1, first=3.0), 2.0)  # the rest of that rollout, late: stale, not dropped
    assert c.counters["rollout/stale"] == 4 and c.counters["rollout/dropped_transitions"] == 3


def test_every_dropped_fragment_counts_its_transitions() -> None:
    c = collector(n_workers=2)
    c.add(batch("w0", 0), 0.0)
    c.add(batch("w0", 2), 0.0)  # a gap: the 4 held and these 4 are dropped
    c.add(batch("w0", 3), 0.0)  # the rest of that rollout: ignored, counted too
    assert c.counters["rollout/incomplete"] == 1 and c.counters["rollout/dropped_transitions"] == 12
    c.add(batch("w1", 0, n=6), 0.0)
    c.add(batch("w1", 1, n=6), 0.0)  # 12 > 8: oversized, all 12 dropped
    assert c.counters["rollout/oversized"] == 1 and c.counters["rollout/dropped_transitions"] == 24
    c.add(batch("w2", 0, incarnation=1), 0.0)
    c.add(batch("w2", 0, incarnation=2), 0.0)  # a restart: the old open fragment goes, the new one stays
    assert c.counters["rollout/dropped_transitions"] == 28 and c.held_transitions()["w2"] == 4
    assert c.counters["worker/w0/dropped"] == 12 and c.counters["worker/w1/dropped"] == 12
    assert c.counters["worker/w2/dropped"] == 4


def test_surplus_and_refused_fragments_count_their_transitions() -> None:
    c = collector(n_workers=1)
    rollout(c, "w0", 0)
    rollout(c, "w1", 0)  # a second complete fragment: surplus at take_round
    for i in range(SPARE_FRAGMENTS - 1):
        c.add(batch(f"x{i}", 0, n=1), 0.0)  # open, partial
    c.add(batch("late", 0, n=2), 0.0)  # beyond n_workers + SPARE_FRAGMENTS: refused
    c.add(batch("late", 1, n=2), 0.0)  # the rest of the refused rollout
    assert c.counters["rollout/refused"] == 1 and c.counters["rollout/dropped_transitions"] == 4
    c.take_round()
    assert c.counters["rollout/surplus"] == 1
    assert c.counters["rollout/dropped_transitions"] == 4 + STEPS + (SPARE_FRAGMENTS - 1)


def test_every_transition_is_trained_stale_dropped_or_held() -> None:
    """Random traffic (gaps, restarts, other versions, oversized and partial rollouts, rounds taken at
    random deadlines): per worker and in all, what was added equals what was trained on plus stale
    plus dropped plus still held."""
    rng = np.random.default_rng(7)
    c = collector(n_workers=3, min_workers=1, timeout=2.0)
    actors = [f"w{i}" for i in range(5)]
    seq = dict.fromkeys(actors, 0)
    incarnation = dict.fromkeys(actors, 1)
    added = dict.fromkeys(actors, 0)
    trained = dict.fromkeys(actors, 0)
    version, now = 0, 0.0
    for _ in range(4000):
        now += float(rng.uniform(0.0, 0.2))
        actor = actors[int(rng.integers(len(actors)))]
        roll = rng.random()
        if roll < 0.03:
            incarnation[actor] += 1
            seq[actor] = 0
        elif roll < 0.06:
            seq[actor] += 1  # a lost batch
        n = int(rng.integers(1, 6))
        v = version if rng.random() < 0.9 else version - int(rng.integers(1, 3))
        c.add(batch(actor, seq[actor], v, n, incarnation=incarnation[actor]), now)
        added[actor] += n
        seq[actor] += 1
        if c.version is not None and c.round_ready(now):
            for fragment in c.take_round().fragments:
                trained[fragment.actor_id] += fragment.size
        if c.version is None and rng.random() < 0.3:
            version += 1
            c.open_round(version)
    held = c.held_transitions()
    assert c.counters["rollout/dropped_transitions"] > 0 and c.counters["rollout/stale"] > 0
    assert sum(trained.values()) > 0
    for actor in actors:
        counted = (
            trained[actor]
            + c.counters[f"worker/{actor}/stale"]
            + c.counters[f"worker/{actor}/dropped"]
            + held.get(actor, 0)
        )
        assert counted == added[actor], actor
    assert sum(added.values()) == (
        sum(trained.values())
        + c.counters["rollout/stale"]
        + c.counters["rollout/dropped_transitions"]
        + sum(held.values())
    )
