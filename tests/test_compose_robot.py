"""deploy/compose_robot.sh, the entry point of compose's robot service: it joins the run setup made
with the token setup left, named after its container, and turns steady-actor's exit 2 (refused for
good) into 0 so that Docker's `restart: on-failure` leaves the robot down; other failures stay
failures (Docker retries them). A stand-in steady-actor on PATH records its arguments."""

from __future__ import annotations

import importlib.util
import os
import socket
import struct
import subprocess
import threading
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "deploy" / "compose_robot.sh"


def _robot(
    tmp_path: Path, actor_exit: int, *, with_setup: bool = True, extra_env: dict[str, str] | None = None
) -> tuple[int, str, str]:
    bin_dir, setup = tmp_path / "bin", tmp_path / "setup"
    bin_dir.mkdir()
    setup.mkdir()
    fake = bin_dir / "steady-actor"
    fake.write_text(f'#!/bin/sh\necho "$@" > "{tmp_path}/args"\nexit {actor_exit}\n')
    fake.chmod(0o755)
    if with_setup:
        (setup / "run_id").write_text("compose")
        (setup / "robot.token").write_text("tok")
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "STEADY_SETUP_DIR": str(setup)}
    env.pop("STEADY_ROBOT_PREFIX", None)
    env["STEADY_ROBOT_REPLICA"] = "2"
    env.update(extra_env or {})
    done = subprocess.run(
        [str(SCRIPT), "--max-steps", "5"], env=env, capture_output=True, text=True, timeout=30
    )
    args = (tmp_path / "args").read_text() if (tmp_path / "args").exists() else ""
    return done.returncode, args, done.stderr


@pytest.mark.process
@pytest.mark.parametrize(("actor_exit", "robot_exit"), [(0, 0), (2, 0), (1, 1), (3, 3), (5, 5)])
def test_exit_status_for_the_restart_policy(tmp_path: Path, actor_exit: int, robot_exit: int) -> None:
    code, _, stderr = _robot(tmp_path, actor_exit)
    assert code == robot_exit
    assert ("refused for good" in stderr) == (actor_exit == 2)


@pytest.mark.process
def test_it_joins_through_the_api_with_the_setup_files(tmp_path: Path) -> None:
    _, args, _ = _robot(tmp_path, 0)
    parts = args.split()
    assert parts[parts.index("--api-url") + 1] == "http://api:8000"
    assert parts[parts.index("--run-id") + 1] == "compose"
    assert parts[parts.index("--token-file") + 1] == f"{tmp_path}/setup/robot.token"
    assert parts[parts.index("--actor-id") + 1] == "robot-2"  # the replica's number from 0
    assert parts[-2:] == ["--max-steps", "5"]  # compose's command, passed on


@pytest.mark.process
def test_without_the_setup_files_it_fails_saying_so(tmp_path: Path) -> None:
    code, args, stderr = _robot(tmp_path, 0, with_setup=False)
    assert code == 1 and not args and "setup service has not run" in stderr


@pytest.mark.process
def test_with_zenoh_security_robots_are_the_users_steady_certs_issued(tmp_path: Path) -> None:
    """compose.secure.yaml: credentials exist for worker-0 .. worker-7, so the robot is worker-<n>."""
    code, args, _ = _robot(tmp_path, 0, extra_env={"STEADY_ROBOT_PREFIX": "worker-"})
    parts = args.split()
    assert code == 0 and parts[parts.index("--actor-id") + 1] == "worker-2"


def _name_module() -> Any:
    spec = importlib.util.spec_from_file_location(
        "compose_robot_name", ROOT / "deploy" / "compose_robot_name.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _answer(query: bytes, name: str) -> bytes:
    """Docker's DNS answering a PTR query: the question echoed, one answer with a compressed owner."""
    header = query[:2] + struct.pack(">HHHHH", 0x8180, 1, 1, 0, 0)
    rdata = b"".join(bytes([len(p)]) + p.encode() for p in name.split(".")) + b"\0"
    answer = struct.pack(">HHHIH", 0xC00C, 12, 1, 600, len(rdata)) + rdata
    return header + query[12:] + answer


def test_the_replica_number_comes_from_a_reverse_lookup_in_dockers_dns() -> None:
    names = _name_module()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server:
        server.bind(("127.0.0.1", 0))
        server.settimeout(5)
        port = server.getsockname()[1]

        def serve() -> None:
            query, client = server.recvfrom(512)
            assert b"\x012\x010\x0222\x03172\x07in-addr\x04arpa\x00" in query
            server.sendto(_answer(query, "steady-robot-3.steady_default"), client)

        thread = threading.Thread(target=serve)
        thread.start()
        assert names.lookup("172.22.0.2", "127.0.0.1", port) == "steady-robot-3.steady_default"
        thread.join(5)
    assert names.replica_number("steady-robot-3.steady_default") == 2
    assert names.replica_number("0b2e719a129b") is None and names.replica_number("x-0") is None


def test_an_error_or_foreign_answer_gives_no_name() -> None:
    names = _name_module()
    query = names.ptr_query("10.0.0.1", 7)
    assert names.ptr_answer(_answer(query, "a-1.net"), 7) == "a-1.net"
    assert names.ptr_answer(_answer(query, "a-1.net"), 8) is None  # another query's answer
    refused = bytearray(_answer(query, "a-1.net"))
    refused[3] |= 0x03  # NXDOMAIN
    assert names.ptr_answer(bytes(refused), 7) is None
