"""`steady-local --api --eval-every-steps N` evaluates as the plain path does: the run spec carries the
protocol, an evaluation actor registers through the api with role eval (no training slot), and the
evaluation points end up both in the learner's summary and in the api (`GET /runs/{id}/evaluations`,
the dashboard's eval curve). Real processes: the launcher, the api, the learner it starts, the actors."""

from __future__ import annotations

import json
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from steady_shared.ports import free_port

from .test_local_launcher import _processes_mentioning

KEPT = re.compile(r"the api keeps running at (\S+) \(admin token (\S+)\)")
RUNS: dict[str, list[str]] = {
    # algorithm: its tiny hyperparameters and budget; evaluation every half of the budget, 1 episode
    "sac": [
        "-p",
        "policy_kwargs=dict(net_arch=[16, 16])",
        "-p",
        "buffer_size=5000",
        "-p",
        "batch_size=32",
        "-p",
        "learning_starts=100",
        "--total-timesteps",
        "400",
        "--eval-every-steps",
        "200",
        "--control-hz",
        "200",
    ],
    "ppo": [
        "-p",
        "policy_kwargs=dict(net_arch=[16, 16])",
        "-p",
        "n_steps=128",
        "-p",
        "batch_size=64",
        "-p",
        "n_epochs=2",
        "--total-timesteps",
        "256",
        "--eval-every-steps",
        "128",
    ],
}


def _lines(process: subprocess.Popen[str], into: queue.Queue[str]) -> None:
    assert process.stdout is not None
    for line in process.stdout:
        into.put(line)


def _wait_for_kept_api(lines: queue.Queue[str], seen: list[str], timeout_s: float) -> tuple[str, str]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.5)
        except queue.Empty:
            continue
        seen.append(line)
        match = KEPT.search(line)
        if match:
            return match.group(1), match.group(2)
    raise AssertionError("the run did not end with the api kept:\n" + "".join(seen))


@pytest.mark.process
@pytest.mark.parametrize("algorithm", sorted(RUNS))
def test_an_api_run_evaluates_and_the_api_records_it(tmp_path: Path, algorithm: str) -> None:
    run_id = f"api-eval-{algorithm}"
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "steady_launcher.main",
            "--api",
            "--keep-api",
            "--api-port",
            str(free_port()),
            "--algo",
            algorithm,
            "--actors",
            "1",
            "--eval-episodes",
            "1",
            "--run-id",
            run_id,
            "--runs-dir",
            str(tmp_path),
            "--torch-threads",
            "1",
            "--quiet",
            *RUNS[algorithm],
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=_lines, args=(launcher, lines), daemon=True)
    reader.start()
    seen: list[str] = []
    try:
        url, token = _wait_for_kept_api(lines, seen, 240)
        summary = json.loads((tmp_path / run_id / "summary.json").read_text())
        learner_points = summary["evaluations"]
        assert learner_points and learner_points[-1]["num_timesteps"] == summary["num_timesteps"]
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=10) as api:

            def recorded() -> list[dict[str, Any]] | None:
                items: list[dict[str, Any]] = api.get(f"/api/v1/runs/{run_id}/evaluations").json()["items"]
                complete = [p for p in items if p["complete"]]
                return complete if len(complete) >= len(learner_points) else None

            deadline = time.monotonic() + 15
            points = recorded()
            while points is None and time.monotonic() < deadline:
                time.sleep(0.2)
                points = recorded()
            assert points is not None, api.get(f"/api/v1/runs/{run_id}/evaluations").text
            run = api.get(f"/api/v1/runs/{run_id}").json()
            workers = api.get(f"/api/v1/runs/{run_id}/workers").json()
            curve = api.get(f"/api/v1/runs/{run_id}/metrics", params={"names": "eval/return"}).json()
    finally:
        # the reader thread alone reads the output (communicate() here would close the pipe under it)
        launcher.send_signal(signal.SIGINT)
        try:
            launcher.wait(timeout=60)
        except subprocess.TimeoutExpired:
            launcher.kill()
            launcher.wait()
        reader.join(timeout=30)
    output = "".join(seen) + "".join(lines.queue)
    assert launcher.returncode == 0, output
    assert run["state"] == "finished" and run["spec"]["eval"] == {
        "every_steps": int(RUNS[algorithm][RUNS[algorithm].index("--eval-every-steps") + 1]),
        "episodes": 1,
        "final_episodes": 10,
    }
    assert [(p["num_timesteps"], p["episodes"]) for p in points] == [
        (p["num_timesteps"], p["episodes"]) for p in learner_points
    ]
    for mine, learners in zip(points, learner_points, strict=True):
        assert mine["mean_return"] == pytest.approx(learners["mean_return"])
    # the evaluation actor registered through the api, after the training slot, with no noise stream
    assert [(w["slot"], w["role"]) for w in workers] == [(0, "train"), (1, "eval")]
    assert workers[1]["actor_id"] == "eval-0" and workers[1]["noise_seed"] == 0
    assert run["spec"]["workers"] == 1
    assert curve["series"]["eval/return"]  # the dashboard's eval curve is not "none"
    evaluator = json.loads((tmp_path / run_id / "eval-0.json").read_text())
    assert evaluator["role"] == "eval" and evaluator["evaluations_run"] >= len(learner_points)
    assert "eval-0: " in output and "evaluation at " in output
    assert not _processes_mentioning(str(tmp_path))
