"""Bounded integration fuzz (issue 8): while a real actor trains a real learner, a hostile Zenoh peer in
the test sends more than 10,000 hostile messages over every key the learner listens on (hello and
weights queries, transitions, episodes, commands), the killers of issue 8 included. Afterwards the
learner still trains (its weights versions rise) and its counters hold exactly what was sent, by kind.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.messages import Command, EpisodeReport, HelloReply, TransitionBatch

from tests.waiting import wait_until

from .conftest import Processes, read_json, wait_exit
from .test_bad_input import (
    KEYS,
    StatusWatch,
    _ask_hello,
    _batch,
    _hello,
    _killer_array,  # issue 8, item 1: shape [1, 0, 2147483647]
    peer,
    replace_action_space,
)

__all__ = ["peer"]  # the fixture, used by name

MAX_MESSAGE = 65536  # --max-message-bytes: Zenoh still delivers up to 64 KiB more, the learner refuses
ROUNDS = 560  # transition kinds every round, episode and command kinds every second round


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _wire(data: bytes) -> dict[str, Any]:
    return msgpack.unpackb(data, raw=False)


def _report(actor: str, run_id: str = "test") -> EpisodeReport:
    return EpisodeReport(
        run_id=run_id,
        actor_id=actor,
        seq=0,
        policy_version=-1,
        episode=1,
        steps_total=8,
        length=8,
        episode_return=-1.0,
        continuity_cost=0.0,
        deterministic=False,
        achieved_hz=0.0,
        jitter_p99_ms=0.0,
        dropped_batches=0,
    )


def _garbage(rng: np.random.Generator) -> bytes:
    return b"\xc1" + rng.bytes(int(rng.integers(0, 64)))  # 0xc1 is never valid msgpack


def _with(data: bytes, **fields: Any) -> bytes:
    return _pack(_wire(data) | fields)


class Flood:
    """The hostile messages, each with the counter it must move, sent in a seeded random order."""

    def __init__(self, rng: np.random.Generator, real_incarnation: int) -> None:
        self.rng = rng
        self.real_incarnation = real_incarnation
        self.puts: list[tuple[str, bytes | Callable[[], bytes]]] = []  # (key, payload or its maker)
        self.expected: Counter[str] = Counter()
        self.x_seq = 0  # the forged, admitted version-2 actor "x": its next in-sequence number

    def put(
        self, key: str, payload: bytes | Callable[[], bytes], counter: str | None, amount: int = 1
    ) -> None:
        self.puts.append((key, payload))
        if counter is not None:
            self.expected[counter] += amount
            if counter.startswith("transport/rejected/"):
                self.expected["transport/rejected"] += amount

    def transitions(self, with_oversized: bool) -> None:
        x, ghost, real = KEYS.transitions("x"), KEYS.transitions("ghost"), KEYS.transitions("real")
        rej = "transport/rejected/"
        good = encode(_batch(0, actor="x"))
        self.put(x, _garbage(self.rng), rej + "malformed")
        self.put(x, _pack(_wire(good) | {"observations": _killer_array()}), rej + "shape")
        nan = _wire(good)
        nan["rewards"] = {"dtype": "<f4", "shape": [8], "data": np.full(8, np.nan, np.float32).tobytes()}
        self.put(x, _pack(nan), rej + "non_finite")
        f64 = _wire(good)
        f64["rewards"] = {"dtype": "<f8", "shape": [8], "data": np.ones(8).tobytes()}
        self.put(x, _pack(f64), rej + "dtype")
        self.put(x, _with(good, v=1), rej + "schema_version")
        self.put(x, _with(good, seq=2**64 - 1), rej + "field")
        self.put(x, encode(_report("x")), rej + "unknown_type")  # a report on the transitions key
        self.put(ghost, encode(_batch(0, actor="ghost")), rej + "unknown_actor")
        self.put(ghost, good, rej + "key_mismatch")
        self.put(x, _with(good, run_id="other"), rej + "wrong_run")
        # issue 8 item 2: seq 2**63-1 under an admitted id, seq 2**62 under the real actor's incarnation
        self.put(x, encode(_batch(2**63 - 1, actor="x")), rej + "implausible_seq")
        forged = encode(_batch(2**62, actor="real"))
        incarnation = self.real_incarnation
        self.put(
            real, _with(forged, v=3, incarnation=incarnation, oldest_held=2**62), rej + "implausible_seq"
        )
        # a batch of another incarnation under the real actor's id is dropped as stale
        self.put(real, _with(forged, v=3, incarnation=incarnation ^ 1, oldest_held=2**62), None)
        self.expected["transport/stale_incarnation"] += 1
        # in sequence but refused for content (issue 8 item 3: finite poison): each takes x's next
        # number, given when it is sent, so that the shuffled order keeps them in sequence
        self.put(x, self.in_sequence(poison=True), rej + "out_of_bounds")
        self.put(x, self.in_sequence(poison=False), rej + "space_mismatch")
        self.expected["transport/rejected_transitions"] += 16
        if with_oversized:
            self.put(x, b"\x00" * (MAX_MESSAGE + 30_000), rej + "oversized")

    def in_sequence(self, *, poison: bool) -> Callable[[], bytes]:
        def make() -> bytes:
            batch = _batch(self.x_seq, actor="x", obs_dim=3 if poison else 5)
            if poison:
                batch.observations[:] = 3e38
                batch.rewards[:] = 3e38
            self.x_seq += 1
            return encode(batch)

        return make

    def episodes(self) -> None:
        x, ghost = KEYS.episodes("x"), KEYS.episodes("ghost")
        rej = "transport/rejected/"
        good = encode(_report("x"))
        self.put(x, _garbage(self.rng), rej + "malformed")
        self.put(x, _with(good, episode_return=float("nan")), rej + "non_finite")
        self.put(x, _with(good, length=0), rej + "field")
        self.put(ghost, encode(_report("ghost")), rej + "unknown_actor")
        self.put(ghost, good, rej + "key_mismatch")
        self.put(x, encode(_report("x", run_id="other")), rej + "wrong_run")

    def commands(self) -> None:
        key = KEYS.commands()
        stop = encode(_command("stop"))
        # an undecodable command is counted under rejected/<kind> (no transport/ prefix)
        self.put(key, _garbage(self.rng), "rejected/malformed")
        self.put(key, _with(stop, command="restart"), "rejected/field")
        self.put(key, _with(stop, v=1), "rejected/schema_version")
        self.put(key, encode(_batch(0, actor="x")), "rejected/unknown_type")
        self.put(key, encode(_command("stop", run_id="other")), None)  # another run's: ignored
        self.put(key, encode(_command("pause", actor_id="ghost")), None)  # one actor's: not the learner's


def _command(command: str, run_id: str = "test", actor_id: str = "") -> Command:
    return Command(run_id=run_id, command=command, reason="hostile", actor_id=actor_id)


class Watch(StatusWatch):
    def weights_version(self) -> int:
        with self.lock:
            return self.latest.weights_version if self.latest else -1


def _hostile_hellos(rng: np.random.Generator) -> list[tuple[bytes, str]]:
    """(payload, kind) of hellos the learner must refuse, each with a reply."""
    good = _hello("h")
    killer = _wire(good)
    killer["observation_space"]["low"] = _killer_array()
    nan_bound = _wire(good)
    nan_bound["action_space"]["low"]["data"] = np.float32(np.nan).tobytes()
    return [
        (_garbage(rng), "malformed"),
        (_pack(killer), "shape"),
        (_with(good, v=1), "schema_version"),
        (_with(good, seed=-1), "field"),
        (_pack(nan_bound), "non_finite"),
        (b"\x00" * (MAX_MESSAGE + 30_000), "oversized"),
        (encode(_batch(0, actor="h")), "unknown_type"),
        (_with(good, run_id="other"), "wrong_run"),
        (_with(good, exploration="ou"), "exploration_mismatch"),
        (replace_action_space(good, [1.0], [1.0]), "invalid_space"),
    ]


def _ask_all(session: zenoh.Session, key: str, payloads: list[bytes], wave: int = 24) -> list[Any]:
    """Send the queries `wave` at a time (below the learner's pending-query bound) and collect one
    reply per query: its payload, or ("err", payload) for an error reply."""
    answers: list[Any] = []
    for start in range(0, len(payloads), wave):
        handlers = [session.get(key, payload=p, timeout=20.0) for p in payloads[start : start + wave]]
        for handler in handlers:
            replies = list(handler)
            assert len(replies) == 1, f"{len(replies)} replies to one query"
            reply = replies[0]
            if reply.ok is not None:
                answers.append(reply.ok.payload.to_bytes())
            else:
                answers.append(("err", reply.err.payload.to_bytes()))
    return answers


def test_a_hostile_flood_on_every_key_while_an_actor_trains(
    processes: Processes, peer: zenoh.Session, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    learner = processes.learner(
        run_dir,
        "--max-message-bytes",
        str(MAX_MESSAGE),
        "-p",
        "n_timesteps=1000000",
        "--keep-running",
        "--publish-every-s",
        "0.5",
    )
    watch = Watch(peer)
    incarnations: list[int] = []
    sniffer = peer.declare_subscriber(
        KEYS.transitions("real"),
        lambda s: incarnations.append(decode(s.payload.to_bytes(), expect=TransitionBatch).incarnation),
    )
    actor = processes.actor("real", "--control-hz", "0")
    assert _ask_hello(peer, _hello("x")).accepted  # the forged version-2 actor the flood speaks as
    wait_until(lambda: bool(incarnations) and watch.n_updates() > 0, 90, "the real actor training")
    sniffer.undeclare()
    real_incarnation = incarnations[0]
    assert real_incarnation > 0
    version_at_start = watch.weights_version()

    rng = np.random.default_rng(8)
    flood = Flood(rng, real_incarnation)
    for i in range(ROUNDS):
        flood.transitions(with_oversized=i % 20 == 0)
        if i % 2 == 0:
            flood.episodes()
            flood.commands()
    order = rng.permutation(len(flood.puts))
    hellos = _hostile_hellos(rng) * 40
    hello_payloads = [payload for payload, _ in hellos]
    for _, kind in hellos:
        flood.expected[f"transport/rejected/{kind}"] += 1
        flood.expected["transport/rejected"] += 1
    sent = len(flood.puts) + len(hellos) + 100
    assert sent >= 10_000, sent

    publishers: dict[str, Any] = {}
    started = time.monotonic()
    for n, index in enumerate(order):
        key, payload = flood.puts[index]
        if callable(payload):
            payload = payload()
        if key not in publishers:
            publishers[key] = peer.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        publishers[key].put(payload)
        if n % 1000 == 999:  # interleave the queries with the puts
            chunk = (n // 1000) * 40
            answers = _ask_all(peer, KEYS.hello(), hello_payloads[chunk : chunk + 40])
            replies = [decode(a, expect=HelloReply) for a in answers]
            assert not any(r.accepted for r in replies)
            assert all(r.reason for r in replies)
    rest = (len(order) // 1000) * 40
    for answer in _ask_all(peer, KEYS.hello(), hello_payloads[rest:]):
        assert not decode(answer, expect=HelloReply).accepted
    weights_answers = _ask_all(peer, KEYS.weights_latest(), [rng.bytes(32) for _ in range(100)])
    assert len(weights_answers) == 100
    flood_s = time.monotonic() - started

    # the learner goes on training: newer weights than before the flood, twice over
    wait_until(lambda: watch.weights_version() >= version_at_start + 2, 60, "weights after the flood")
    expected = dict(flood.expected)

    def counted() -> bool:
        return all(watch.counter(k) >= v for k, v in expected.items())

    deadline = time.monotonic() + 30
    while not counted() and time.monotonic() < deadline:
        time.sleep(0.1)
    short = {k: (watch.counter(k), v) for k, v in expected.items() if watch.counter(k) < v}
    assert not short, f"(counted, sent) of what was not all counted: {short}"
    assert learner.returncode is None and actor.returncode is None
    learner.interrupt()
    assert wait_exit(learner, 60) == 0
    counters: dict[str, int] = read_json(run_dir / "summary.json")["counters"]
    rejected = {k: v for k, v in counters.items() if "rejected" in k or k == "transport/stale_incarnation"}
    assert rejected == expected, f"{sent} hostile messages in {flood_s:.1f} s"
    print(f"{sent} hostile messages in {flood_s:.1f} s, all counted: {sum(flood.expected.values())} counts")
    assert counters.get("learner/internal_errors", 0) == 0
    assert counters.get("transport/lost", 0) == 0
    assert counters["transport/transitions"] > 0
