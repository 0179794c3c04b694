"""steady_shared.ports.free_port: a port below the kernel's ephemeral range, free when returned."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from steady_shared import ports


def test_the_port_is_below_the_ephemeral_range_and_free() -> None:
    low = ports._ephemeral_low()
    for _ in range(20):
        port = ports.free_port()
        assert ports.LOWEST <= port < low
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.bind(("127.0.0.1", port))  # free: binding it works


def test_a_taken_port_is_never_returned(monkeypatch: pytest.MonkeyPatch) -> None:
    free = ports.free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", ports.free_port()))
        taken.listen()
        port = taken.getsockname()[1]
        picks = iter([port, port, free])  # the listener's port twice, then a free one
        monkeypatch.setattr(ports.random.SystemRandom, "randrange", lambda self, a, b: next(picks))
        assert ports.free_port() == free


def test_without_room_below_the_range_the_kernel_picks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    narrow = tmp_path / "ip_local_port_range"
    narrow.write_text("10500\t60999\n")
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE", narrow)
    assert ports._ephemeral_low() == 10_500
    assert ports.free_port() >= 1024  # from port 0
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE", tmp_path / "missing")
    assert ports._ephemeral_low() == ports.EPHEMERAL_LOW_DEFAULT
