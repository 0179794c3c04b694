"""`steady-local` starts a learner and actors, shows progress, and stops cleanly on Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TINY = [
    "-p",
    "policy_kwargs=dict(net_arch=[16, 16])",
    "-p",
    "buffer_size=5000",
    "-p",
    "batch_size=32",
    "-p",
    "learning_starts=100",
    "--torch-threads",
    "1",
    "--final-eval-episodes",  # one episode instead of 10: the actor runs it at its control rate
    "1",
]


def _launch(tmp_path: Path, run_id: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "steady_launcher.main",
            "--run-id",
            run_id,
            "--runs-dir",
            str(tmp_path),
            *TINY,
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmdline:
                found.append(int(entry.name))
    return found


@pytest.mark.process
def test_short_run_trains_and_summarises(tmp_path: Path) -> None:
    launcher = _launch(tmp_path, "short", "--actors", "2", "--total-timesteps", "500", "--control-hz", "200")
    output, _ = launcher.communicate(timeout=180)
    assert launcher.returncode == 0, output
    assert "training budget done" in output
    assert "learner: 500 steps" in output and "lost 0, duplicates 0, rejected 0" in output
    assert "actor-0:" in output and "actor-1:" in output
    assert (tmp_path / "short" / "checkpoint" / "model.zip").is_file()
    assert "steps " in output  # at least one live progress line


@pytest.mark.process
def test_ctrl_c_stops_everything_and_leaves_a_checkpoint(tmp_path: Path) -> None:
    launcher = _launch(
        tmp_path, "interrupted", "--actors", "2", "--total-timesteps", "100000", "--control-hz", "100"
    )
    state = tmp_path / "interrupted" / "actor-0.json"
    logs = tmp_path / "interrupted" / "processes"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:  # both actors in, and the model built (a checkpoint needs one)
        log = (logs / "learner.log").read_text() if (logs / "learner.log").exists() else ""
        if "actor actor-1 joined" in log and " built SAC " in log:
            break
        time.sleep(0.2)
    else:
        launcher.kill()
        raise AssertionError(f"actors never joined or no model was built:\n{launcher.communicate()[0]}")
    time.sleep(2.0)  # let it train a little
    assert len(_processes_mentioning("interrupted")) >= 3
    launcher.send_signal(signal.SIGINT)
    output, _ = launcher.communicate(timeout=90)
    assert launcher.returncode == 130, output
    assert "stopped by Ctrl-C" in output
    assert _processes_mentioning("interrupted") == []
    assert (tmp_path / "interrupted" / "checkpoint" / "model.zip").is_file()
    assert state.is_file()  # actors wrote their summaries on the way out


@pytest.mark.process
def test_api_mode_runs_everything_through_the_control_plane(tmp_path: Path) -> None:
    launcher = _launch(
        tmp_path,
        "via-api",
        "--api",
        "--actors",
        "2",
        "--total-timesteps",
        "400",
        "--control-hz",
        "200",
        "--quiet",
    )
    output, _ = launcher.communicate(timeout=240)
    assert launcher.returncode == 0, output
    assert "training budget done" in output and "/dashboard" in output
    summary = json.loads((tmp_path / "via-api" / "summary.json").read_text())
    assert summary["num_timesteps"] == 400 and summary["counters"].get("transport/lost", 0) == 0
    for index in range(2):  # actors started with only the api URL, a robot token and the run id
        actor = json.loads((tmp_path / "via-api" / f"actor-{index}.json").read_text())
        assert actor["steps_total"] > 0 and actor["heavy_modules_loaded"] == []
    assert (tmp_path / "steady-api.db").is_file()
    assert not _processes_mentioning(str(tmp_path))


@pytest.mark.process
def test_eval_videos_are_rendered_by_the_evaluation_actor(tmp_path: Path) -> None:
    import imageio_ffmpeg

    launcher = _launch(
        tmp_path,
        "videos",
        "--env",
        "InvertedPendulumBulletEnv-v0",  # PyBullet renders rgb_array frames without a display
        "--actors",
        "1",
        "--total-timesteps",
        "300",
        "--eval-every-steps",
        "150",
        "--eval-episodes",
        "1",
        "--final-eval-episodes",
        "0",
        "--eval-videos",
    )
    output, _ = launcher.communicate(timeout=180)
    assert launcher.returncode == 0, output
    evaluator = json.loads((tmp_path / "videos" / "eval-0.json").read_text())
    names = sorted(p.name for p in (tmp_path / "videos" / "videos").iterdir())
    assert names == evaluator["videos"] and evaluator["video_errors"] == 0
    assert names[0].startswith("eval-000000000150-eval-0-") and len(names) >= 2
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "videos" / "videos" / names[0]))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 240) and sum(1 for _ in reader) >= 2
