"""Fresh and ordered commands: an issuer's stamps, a receiver's refusals (replays, stale or future
copies, an older epoch, unstamped ones where the run stamps), and the wire form (version 6 only when
stamped, all four fields or none)."""

from __future__ import annotations

import msgpack
import pytest
from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.freshness import MAX_AGE_S, CommandFreshness, CommandIssuer
from steady_shared.protocol.messages import Command


class Clock:
    def __init__(self, now: float = 1_800_000_000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def pause(**fields: object) -> Command:
    return Command(run_id="r", command="pause", reason="test", **fields)  # type: ignore[arg-type]


def test_an_issuer_numbers_its_commands_under_one_epoch() -> None:
    clock = Clock()
    issuer = CommandIssuer("api", clock=clock)
    first, second = issuer.stamp(pause()), issuer.stamp(pause())
    assert (first.issuer, first.issuer_seq, second.issuer_seq) == ("api", 1, 2)
    assert first.issuer_epoch == second.issuer_epoch >= 1 and first.sent_at == clock.now
    assert CommandIssuer("api").epoch != issuer.epoch  # a restarted issuer: another epoch


def test_a_receiver_refuses_replays_stale_future_and_older_epoch_commands() -> None:
    clock = Clock()
    issuer, receiver = CommandIssuer("api", clock=clock), CommandFreshness(clock=clock)
    first = issuer.stamp(pause())
    assert receiver.refusal(first, required=True) == ""
    assert "already acted on" in receiver.refusal(first, required=True)  # the same bytes again
    second = issuer.stamp(pause())
    clock.now += 1
    assert receiver.refusal(second, required=True) == ""
    clock.now += MAX_AGE_S + 1
    assert receiver.refusal(issuer.stamp(pause()), required=True) == ""  # stamped now: fresh
    clock.now += 1
    late = CommandIssuer("api", clock=Clock(clock.now - MAX_AGE_S - 5)).stamp(pause())
    assert "s ago" in receiver.refusal(late, required=True)
    ahead = CommandIssuer("api", clock=Clock(clock.now + MAX_AGE_S + 5)).stamp(pause())
    assert "future" in receiver.refusal(ahead, required=True)
    restarted = CommandIssuer("api", clock=clock)
    assert receiver.refusal(restarted.stamp(pause()), required=True) == ""  # new epoch, later time
    older = CommandIssuer("api", clock=Clock(clock.now - 10)).stamp(pause())
    assert "older than the last command" in receiver.refusal(older, required=True)
    other = CommandIssuer("learner", clock=Clock(clock.now - 10)).stamp(pause())
    assert receiver.refusal(other, required=True) == ""  # each issuer counts on its own


def test_unstamped_commands_are_refused_only_where_the_run_stamps() -> None:
    receiver = CommandFreshness()
    assert "no issuer stamp" in receiver.refusal(pause(), required=True)
    assert receiver.refusal(pause(), required=False) == ""


def test_the_wire_form_is_version_6_only_when_stamped() -> None:
    plain = encode(pause())
    assert msgpack.unpackb(plain)["v"] < 6  # an older peer still reads an unstamped command
    stamped = CommandIssuer("api").stamp(pause())
    data = encode(stamped)
    assert msgpack.unpackb(data)["v"] == 6 and decode(data) == stamped
    wire = msgpack.unpackb(data)
    for field, value in (("issuer", ""), ("issuer_epoch", 0), ("issuer_seq", 0), ("sent_at", 0.0)):
        broken = {**wire, field: value}
        with pytest.raises(ProtocolError, match="stamped command needs") as caught:
            decode(msgpack.packb(broken))
        assert caught.value.kind == "field"
    for field, value in (("issuer_epoch", 2**63), ("sent_at", float("nan")), ("issuer", "a b")):
        with pytest.raises(ProtocolError):
            decode(msgpack.packb({**wire, field: value}))
