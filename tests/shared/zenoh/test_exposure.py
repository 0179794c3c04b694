"""The unsecured default says what it is: a peer without --zenoh-listen listens on loopback only, and
a process listening beyond loopback without security prints one warning at start (a real router and
a real learner here)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from steady_shared.ports import free_port
from steady_shared.zenoh.session import PEER_DEFAULT_LISTEN, ZenohSettings, loopback

WARNING = "without --zenoh-security: anyone who reaches this port"


@pytest.mark.parametrize(
    ("endpoint", "local"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("tcp/127.3.4.5:1", True),
        ("tcp/localhost:7447", True),
        ("tcp/[::1]:7447", True),
        ("unixsock-stream//tmp/zenoh.sock", True),
        ("tcp/0.0.0.0:7447", False),
        ("tcp/[::]:0", False),
        ("tcp/192.168.1.20:7447", False),
        ("tcp/robot-3:7447", False),
    ],
)
def test_loopback_endpoints(endpoint: str, local: bool) -> None:
    assert loopback(endpoint) is local


def test_a_peer_listens_on_loopback_unless_told_otherwise() -> None:
    config = json.loads(ZenohSettings().to_config().get_json("listen"))
    assert config["endpoints"] == [PEER_DEFAULT_LISTEN] and ZenohSettings().exposed() == []
    assert ZenohSettings(mode="client", connect=("tcp/10.0.0.1:7447",)).exposed() == []
    assert ZenohSettings(listen=("tcp/0.0.0.0:7447",)).exposed() == ["tcp/0.0.0.0:7447"]
    assert ZenohSettings(mode="router").exposed() == ["tcp/[::]:7447"]


def _stderr_of(argv: list[str], seconds: float) -> str:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    child = subprocess.Popen(
        [sys.executable, *argv], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
    )
    time.sleep(seconds)
    child.terminate()
    try:
        _, err = child.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        child.kill()
        _, err = child.communicate()
    return err


@pytest.mark.process
def test_an_exposed_router_and_learner_warn_once_and_a_loopback_one_does_not(tmp_path: Path) -> None:
    router = _stderr_of(["-m", "steady_shared.zenoh.router", "--listen", f"tcp/0.0.0.0:{free_port()}"], 3.0)
    assert router.count(WARNING) == 1, router
    learner = [
        "-m",
        "steady_learner.main",
        "--run-id",
        "exposed",
        "--run-dir",
        str(tmp_path / "run"),
        "--torch-threads",
        "1",
    ]
    exposed = _stderr_of([*learner, "--zenoh-listen", f"tcp/0.0.0.0:{free_port()}"], 6.0)
    assert exposed.count(WARNING) == 1, exposed
    quiet = _stderr_of([*learner, "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}", "--no-resume"], 6.0)
    assert WARNING not in quiet, quiet
