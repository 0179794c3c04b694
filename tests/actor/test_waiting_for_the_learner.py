"""Issue 16: an actor waiting for a learner ignored SIGINT and SIGTERM for up to 120 s and printed only
a Zenoh warning. It says what it waits for, where and for how long, and stops at once on a signal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from steady_shared.ports import free_port

pytestmark = [pytest.mark.process, pytest.mark.timeout(120)]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_waiting_actor_says_so_and_stops_at_once_on_a_signal(tmp_path: Path, signum: int) -> None:
    nobody = f"tcp/127.0.0.1:{free_port()}"  # no learner there
    log = tmp_path / "actor.log"
    with log.open("wb") as out:
        actor = subprocess.Popen(
            [
                sys.executable, "-m", "steady_actor.main", "--run-id", "lonely", "--actor-id", "a0",
                "--env", "Pendulum-v1", "--hello-timeout-s", "120", "--zenoh-connect", nobody,
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while "waiting for the learner" not in log.read_text() and time.monotonic() < deadline:
            assert actor.poll() is None, log.read_text()
            time.sleep(0.2)
        said = log.read_text()
        assert "waiting for the learner of run lonely on steady/lonely/learner/hello/a0" in said, said
        assert f"connecting to {nobody}" in said and "of 120 s (--hello-timeout-s)" in said, said
        sent = time.monotonic()
        actor.send_signal(signum)
        assert actor.wait(timeout=10) == 0, log.read_text()
        assert time.monotonic() - sent < 5.0
        assert "stopped while waiting for the learner" in log.read_text()
    finally:
        if actor.poll() is None:
            actor.kill()
            actor.wait()
