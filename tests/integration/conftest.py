"""Helpers for tests that run Steady's real processes on loopback (tiny nets, short budgets)."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from steady_launcher.processes import Child, start, stop_all, tail
from steady_shared.ports import free_port

TINY = [
    "-p",
    "policy_kwargs=dict(net_arch=[16, 16])",
    "-p",
    "buffer_size=5000",
    "-p",
    "batch_size=32",
    "-p",
    "learning_starts=100",
]


SHORT_FINAL_EVAL = ["--final-eval-episodes", "1"]
"""One final-evaluation episode instead of the default 10: the actors run it at their control rate (a
Pendulum episode is 4 s at 50 Hz). The tests of the final evaluation itself pass their own count, which
comes later on the command line and wins."""


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def wait_exit(child: Child, timeout_s: float) -> int:
    try:
        return child.process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise AssertionError(
            f"{child.name} still running after {timeout_s:.0f} s:\n{tail(child.log_path)}"
        ) from None


def read_json(path: Path) -> Any:
    return json.loads(path.read_text())


class Processes:
    """Starts learners and actors for one test and stops whatever is left at the end."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.port = free_port()
        self.children: list[Child] = []

    def learner(self, run_dir: Path, *args: str, name: str = "learner") -> Child:
        child = start(
            name,
            "steady_learner.main",
            [
                "--run-id",
                "test",
                "--run-dir",
                str(run_dir),
                "--zenoh-listen",
                endpoint(self.port),
                "--torch-threads",
                "1",
                *TINY,
                *SHORT_FINAL_EVAL,
                *args,
            ],
            self.tmp_path / "logs",
        )
        self.children.append(child)
        return child

    def actor(self, actor_id: str, *args: str, env: str = "Pendulum-v1") -> Child:
        child = start(
            actor_id,
            "steady_actor.main",
            [
                "--run-id",
                "test",
                "--actor-id",
                actor_id,
                "--env",
                env,
                "--zenoh-connect",
                endpoint(self.port),
                "--zenoh-listen",
                "tcp/127.0.0.1:0",
                "--summary-file",
                str(self.tmp_path / f"{actor_id}.json"),
                "--hello-timeout-s",
                "60",
                *args,
            ],
            self.tmp_path / "logs",
        )
        self.children.append(child)
        return child

    def stop(self) -> None:
        stop_all([self.children], timeout_s=15)


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Processes]:
    procs = Processes(tmp_path)
    try:
        yield procs
    finally:
        procs.stop()
