"""`steady-local --api` when the api dies mid-run. The api is not in the data path: the learner and the
actor train on to the budget with nothing lost, the launcher waits for them and exits 1 to say the api
died. A Ctrl-C after the api died stops the learner the api started too (nothing is left idling). The
robot token never appears on a command line."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from .test_local_launcher import TINY, _processes_mentioning

pytestmark = pytest.mark.timeout(240)


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                found.append(int(entry.name))
    return found


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _launch(tmp_path: Path, run_id: str, total_timesteps: int) -> tuple[subprocess.Popen[str], list[str]]:
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "steady_launcher.main",
            "--run-id",
            run_id,
            "--runs-dir",
            str(tmp_path),
            *TINY,
            "--api",
            "--actors",
            "1",
            "--total-timesteps",
            str(total_timesteps),
            "--control-hz",
            "100",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(launcher.stdout.readline, "")), daemon=True)  # type: ignore[union-attr]
    reader.start()
    return launcher, lines


def _kill_the_api_once_training(launcher: subprocess.Popen[str], lines: list[str], tmp_path: Path) -> None:
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and launcher.poll() is None:
        if any((m := re.match(r"running: (\d+)/", line)) and int(m.group(1)) > 0 for line in lines):
            break
        time.sleep(0.5)
    else:
        raise AssertionError("the run never made progress:\n" + "".join(lines))
    learners = [p for p in _processes_mentioning(str(tmp_path)) if "steady_learner" in _cmdline(p)]
    assert len(learners) == 1, learners
    for pid in _processes_mentioning(str(tmp_path)):  # the token stays off every command line
        assert "stdy_" not in _cmdline(pid), _cmdline(pid)
    (api,) = [p for p in _children(launcher.pid) if "steady_api" in _cmdline(p)]
    os.kill(api, signal.SIGKILL)


def _cleanup(launcher: subprocess.Popen[str], tmp_path: Path) -> None:
    if launcher.poll() is None:
        os.killpg(launcher.pid, signal.SIGKILL)
    for pid in _processes_mentioning(str(tmp_path)):
        os.kill(pid, signal.SIGKILL)


@pytest.mark.process
def test_training_goes_on_to_the_budget_when_the_api_dies(tmp_path: Path) -> None:
    budget = 1500
    launcher, lines = _launch(tmp_path, "api-dies", budget)
    try:
        _kill_the_api_once_training(launcher, lines, tmp_path)
        code = launcher.wait(timeout=120)
        output = "".join(lines)
        assert code == 1, output
        assert "the api exited" in output and "training goes on without it" in output, output
        assert not _processes_mentioning(str(tmp_path)), output
        learner = json.loads((tmp_path / "api-dies" / "summary.json").read_text())
        actor = json.loads((tmp_path / "api-dies" / "actor-0.json").read_text())
        assert learner["num_timesteps"] == budget and not learner["failure"], learner
        counters = learner["counters"]
        assert counters.get("transport/lost", 0) == 0 and counters.get("transport/rejected", 0) == 0, counters
        # everything the actor produced is in the buffer or past the budget, and acknowledged
        assert actor["pending_transitions"] == 0 and actor["dropped_transitions"] == 0, actor
        assert actor["acked_transitions"] == actor["sent_transitions"], actor
        assert actor["sent_transitions"] == budget + counters.get("transport/after_budget", 0), (
            actor,
            counters,
        )
    finally:
        _cleanup(launcher, tmp_path)


@pytest.mark.process
def test_ctrl_c_after_the_api_died_leaves_no_learner_behind(tmp_path: Path) -> None:
    launcher, lines = _launch(tmp_path, "api-dies-int", 1_000_000)
    try:
        _kill_the_api_once_training(launcher, lines, tmp_path)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any("training goes on" in line for line in lines):
            time.sleep(0.2)
        assert any("training goes on" in line for line in lines), "".join(lines)
        launcher.send_signal(signal.SIGINT)
        code = launcher.wait(timeout=90)
        output = "".join(lines)
        assert code == 130, output
        assert "stopping the learner" in output, output
        assert not _processes_mentioning(str(tmp_path)), output
        assert (tmp_path / "api-dies-int" / "summary.json").is_file()  # the learner stopped cleanly
    finally:
        _cleanup(launcher, tmp_path)
