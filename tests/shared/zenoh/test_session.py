"""Zenoh session settings: what every Steady process sets on top of Zenoh's defaults."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import pytest
import zenoh
from steady_shared.zenoh.session import (
    BLOCK_WAIT_KEY,
    BLOCK_WAIT_US,
    CLIENT_CONNECT_TIMEOUT_MS,
    CONNECT_RETRY,
    ZenohSettings,
    open_session,
)


def value(settings: ZenohSettings, key: str) -> object:
    return json.loads(settings.to_config().get_json(key))


def test_a_blocked_put_waits_30_s_before_zenoh_closes_the_link() -> None:
    assert value(ZenohSettings(), BLOCK_WAIT_KEY) == BLOCK_WAIT_US == 30_000_000


def test_a_config_file_keeps_its_own_block_wait(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "{transport: {link: {tx: {queue: {congestion_control: {block: {wait_before_close: 1000}}}}}}}"
    )
    assert value(ZenohSettings(config_file=str(path)), BLOCK_WAIT_KEY) == 1000


def test_scouting_is_off_and_the_receive_limit_is_applied() -> None:
    settings = ZenohSettings(max_message_bytes=65536)
    assert value(settings, "scouting/multicast/enabled") is False
    assert value(settings, "transport/link/rx/max_message_size") == 65536


def test_a_client_keeps_trying_its_router_until_it_is_up() -> None:
    """Zenoh's client default is one attempt: a router still starting would end the process."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    client = ZenohSettings(mode="client", connect=(endpoint,))
    assert value(client, "connect")["timeout_ms"] == CLIENT_CONNECT_TIMEOUT_MS  # type: ignore[index]
    assert value(ZenohSettings(connect=(endpoint,)), "connect")["timeout_ms"] is None  # type: ignore[index]
    routers: list[zenoh.Session] = []

    def router_later() -> None:
        time.sleep(1.0)
        routers.append(open_session(ZenohSettings(mode="router", listen=(endpoint,))))

    starter = threading.Thread(target=router_later)
    starter.start()
    started = time.monotonic()
    session = open_session(client)
    waited = time.monotonic() - started
    session.close()
    starter.join()
    routers[0].close()
    assert 0.9 <= waited < CLIENT_CONNECT_TIMEOUT_MS / 1000


def test_a_peer_finds_a_learner_that_comes_up_late_within_a_retry_period() -> None:
    """Zenoh's peer default retries 1, 3 and 7 s after the first try: a learner up 3.2 s after it
    would be found 3.8 s later. Steady retries every CONNECT_RETRY (at most 0.5 s apart); the bound
    leaves room for a loaded machine and still tells the two apart."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    peer = ZenohSettings(connect=(endpoint,))
    assert value(peer, "connect")["retry"] == CONNECT_RETRY  # type: ignore[index]
    with open_session(peer) as session:
        time.sleep(2.7)  # open took 0.5 s (the scouting delay): up 3.2 s after the first try
        with open_session(ZenohSettings(listen=(endpoint,))) as learner:
            up = time.monotonic()
            answer = learner.declare_queryable(
                "steady/test/late", lambda query: query.reply(query.key_expr, b"ok")
            )
            found = None
            while found is None and time.monotonic() - up < 5.0:
                if any(r.ok is not None for r in session.get("steady/test/late", timeout=0.05)):
                    found = time.monotonic() - up
                else:
                    time.sleep(0.01)
            answer.undeclare()
    assert found is not None and found < 2.0  # the period is 0.5 s; with Zenoh's default here: 3.8 s


def test_a_config_file_keeps_its_own_retry(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "{connect: {retry: {period_init_ms: 3000, period_max_ms: 3000, period_increase_factor: 1}}}"
    )
    settings = ZenohSettings(config_file=str(path), connect=("tcp/127.0.0.1:7447",))
    assert value(settings, "connect")["retry"]["period_init_ms"] == 3000  # type: ignore[index]


def test_a_close_that_times_out_is_said_not_raised(capsys: pytest.CaptureFixture[str]) -> None:
    """A frozen router made an actor's session.close() raise at exit (Zenoh's close timeout) and the
    actor lost its summary and exit code; close_session says so on stderr and returns."""
    from steady_shared.zenoh.session import close_session

    class Stuck:
        def close(self) -> None:
            raise zenoh.ZError("close operation timed out!")

    close_session(Stuck())  # type: ignore[arg-type]
    assert "closing the zenoh session failed (close operation timed out!)" in capsys.readouterr().err


def test_commands_go_ahead_of_the_data_and_an_estop_first() -> None:
    import zenoh
    from steady_shared.zenoh.qos import command_qos

    for command in ("stop", "pause", "resume", "evaluate", "reseed"):
        assert command_qos(command)["priority"] == zenoh.Priority.INTERACTIVE_HIGH
    estop = command_qos("estop")
    assert estop["priority"] == zenoh.Priority.REAL_TIME and estop["express"] is True
    assert estop["congestion_control"] == zenoh.CongestionControl.BLOCK  # never dropped
