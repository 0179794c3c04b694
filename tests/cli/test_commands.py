"""`steady` against a real api: runs, lifecycle, workers, episodes and metrics, checkpoints, errors."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import threading
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from steady_cli.download_bar import ProgressBar
from steady_cli.main import EXIT_OK, EXIT_REFUSED, EXIT_UNREACHABLE, EXIT_USAGE, main

from .conftest import ApiServer


@dataclass
class Result:
    code: int
    out: str
    err: str


Steady = Callable[..., Result]


@pytest.fixture
def steady(api: ApiServer, capsys: pytest.CaptureFixture[str]) -> Steady:
    """Run `steady ARGS` in this process against the test api; token=None runs without one."""

    def run(*argv: str, token: str | None = api.token) -> Result:
        capsys.readouterr()
        connection = ["--api-url", api.url] + (["--token", token] if token else [])
        code = main([*connection, *argv])
        captured = capsys.readouterr()
        return Result(code, captured.out, captured.err)

    return run


def _columns(header: str, *names: str) -> list[int]:
    return [header.index(name) for name in names]


def test_create_from_yaml_and_flags_then_list_and_get(steady: Steady, tmp_path: Path) -> None:
    spec = tmp_path / "run.yaml"
    spec.write_text(
        "name: cli-yaml\nenv: Pendulum-v1\nworkers: 1\ntotal_timesteps: 3000\n"
        "hyperparams:\n  learning_rate: 0.001\n  batch_size: 64\n"
        "exploration:\n  name: gsde\n"
    )
    created = steady("runs", "create", str(spec), "--workers", "2", "-p", "gamma=0.98", "--json")
    assert created.code == EXIT_OK, created.err
    run = json.loads(created.out)
    assert run["state"] == "created"
    assert run["spec"]["workers"] == 2
    assert run["spec"]["hyperparams"] == {"learning_rate": 0.001, "batch_size": 64, "gamma": 0.98}

    listed = steady("runs", "list")
    assert listed.code == EXIT_OK, listed.err
    lines = listed.out.splitlines()
    header = lines[0]
    assert header.split() == [
        "ID",
        "NAME",
        "STATE",
        "ENV",
        "WORKERS",
        "STEPS",
        "EPISODES",
        "UPDATES",
        "CREATED",
    ]
    row = next(line for line in lines if line.startswith(run["id"]))
    # every column starts where its header starts (left-aligned) or ends where it ends (right-aligned)
    name_at, state_at, env_at = _columns(header, "NAME", "STATE", "ENV")
    assert row[name_at:].startswith("cli-yaml")
    assert row[state_at:].startswith("created")
    assert row[env_at:].startswith("Pendulum-v1")
    steps_end = header.index("STEPS") + len("STEPS")
    assert row[:steps_end].endswith("0/3000 (0%)")

    only_running = steady("runs", "list", "--state", "running", "--json")
    assert run["id"] not in {r["id"] for r in json.loads(only_running.out)["items"]}

    shown = steady("runs", "get", run["id"])
    assert shown.code == EXIT_OK
    fields = dict(line.split(":", 1) for line in shown.out.splitlines())
    assert fields["id"].strip() == run["id"]
    assert fields["state"].strip() == "created"
    assert fields["workers"].strip() == "2"
    assert fields["steps"].strip() == "0/3000 (0%)"


def test_lifecycle_commands_change_the_state_seen_over_rest(steady: Steady, api: ApiServer) -> None:
    run_id = api.create_run(name="cli-lifecycle")["id"]
    for verb, state in [
        ("start", "running"),
        ("pause", "paused"),
        ("resume", "running"),
        ("stop", "stopping"),
    ]:
        result = steady("runs", verb, run_id)
        assert result.code == EXIT_OK, result.err
        assert result.out.strip() == f"run {run_id}: {state}"
        assert api.state(run_id) == state

    other = api.create_run(name="cli-estop")["id"]
    assert (
        steady("runs", "create", "--env", "Pendulum-v1", "--name", "cli-started", "--start").code == EXIT_OK
    )
    assert steady("runs", "start", other).code == EXIT_OK
    estop = steady("runs", "estop", other, "--reason", "arm left its workspace", "--json")
    assert estop.code == EXIT_OK, estop.err
    body = json.loads(estop.out)
    assert body["state"] == "stopping"
    assert body["estopped"] is True
    assert api.state(other) == "stopping"


def test_illegal_transition_exits_1_with_the_reason(steady: Steady, api: ApiServer) -> None:
    run_id = api.create_run(name="cli-illegal")["id"]
    result = steady("runs", "pause", run_id)
    assert result.code == EXIT_REFUSED
    assert result.out == ""
    assert f"POST /api/v1/runs/{run_id}/pause: 409 Conflict" in result.err
    assert f"cannot pause run {run_id} in state created" in result.err
    assert "allowed in state created: start, stop" in result.err
    assert api.state(run_id) == "created"

    # several runs: each one is tried, the exit code reports the refusal
    other = api.create_run(name="cli-illegal-2")["id"]
    many = steady("runs", "start", run_id, other)
    assert many.code == EXIT_OK
    again = steady("runs", "start", run_id, "no-such-run")
    assert again.code == EXIT_REFUSED
    assert "409 Conflict" in again.err
    assert "404 Not Found" in again.err


def test_validation_errors_name_the_field_and_reason(steady: Steady, tmp_path: Path) -> None:
    # hyperparameters are checked with the shared rules before anything is sent (exit 2)
    result = steady("runs", "create", "--env", "Pendulum-v1", "--name", "bad", "-p", "learning_rat=0.1")
    assert result.code == EXIT_USAGE
    assert "hyperparams.learning_rat: unknown SAC hyperparameter (known: policy, learning_rate" in result.err

    result = steady(
        "runs",
        "create",
        "--env",
        "Pendulum-v1",
        "--name",
        "bad",
        "-p",
        "use_sde=false",
        "--exploration",
        "gsde",
    )
    assert result.code == EXIT_REFUSED  # the cross-field rule is the server's: use_sde vs gsde
    assert "POST /api/v1/runs: 422 Unprocessable" in result.err
    assert "exploration: hyperparams.use_sde: false disagrees" in result.err

    result = steady("runs", "create", "--env", "Pendulum-v1", "--name", "bad", "--workers", "0")
    assert result.code == EXIT_REFUSED
    assert "workers: Input should be greater than or equal to 1" in result.err

    result = steady("runs", "create", "--name", "no-env")
    assert result.code == EXIT_REFUSED
    assert "env: Field required" in result.err

    broken = tmp_path / "broken.json"
    broken.write_text("{oops")
    result = steady("runs", "create", str(broken))
    assert result.code == EXIT_USAGE
    assert "not valid JSON" in result.err

    result = steady("runs", "list", "--limit", "0")
    assert result.code == EXIT_REFUSED
    assert "query parameter limit: Input should be greater than or equal to 1" in result.err


def test_auth_errors_and_an_unreachable_api(steady: Steady, api: ApiServer) -> None:
    missing = steady("runs", "list", token=None)
    assert missing.code == EXIT_REFUSED
    assert "401 Unauthorized" in missing.err
    assert "--token or STEADY_TOKEN" in missing.err
    assert steady("runs", "list", token="not-a-token").code == EXIT_REFUSED

    run_id = api.create_run(name="cli-auth")["id"]
    made = steady("users", "create", "robot-1", "--role", "robot", "--run-id", run_id, "--json")
    assert made.code == EXIT_OK, made.err
    robot = json.loads(made.out)["token"]
    forbidden = steady("runs", "list", token=robot)
    assert forbidden.code == EXIT_REFUSED
    assert "403 Forbidden" in forbidden.err
    assert steady("runs", "get", run_id, token=robot).code == EXIT_OK
    bound = steady(
        "users", "create", "arm-1", "--role", "robot", "--run-id", run_id, "--actor-id", "worker-2", "--json"
    )
    assert bound.code == EXIT_OK and json.loads(bound.out)["actor_id"] == "worker-2", bound.err
    pool = ("--actor-pool", "arm-a, arm-b")
    fleet = steady("users", "create", "arms", "--role", "robot", "--run-id", run_id, *pool, "--json")
    assert fleet.code == EXIT_OK and json.loads(fleet.out)["actor_pool"] == ["arm-a", "arm-b"], fleet.err

    assert steady("runs", "get", "no-such-run").code == EXIT_REFUSED
    code = main(["--api-url", "http://127.0.0.1:9", "runs", "list"])
    assert code == EXIT_UNREACHABLE
    assert main(["--api-url", "ftp://example", "runs", "list"]) == EXIT_USAGE


def _publish_episodes(api: ApiServer, run_id: str, actor_id: str, noise_seed: int) -> None:
    """Four EpisodeReports (three training, one evaluation) over Zenoh to the api's bridge, as the
    actor holding the slot would send them (its noise seed, 5 resamples so far)."""
    from steady_shared.protocol.codec import encode
    from steady_shared.protocol.keys import Keys
    from steady_shared.protocol.messages import EpisodeReport
    from steady_shared.zenoh.session import ZenohSettings, open_session

    keys = Keys(run_id)
    session = open_session(ZenohSettings(connect=(api.zenoh_endpoint,), listen=("tcp/127.0.0.1:0",)))
    try:
        time.sleep(0.5)  # let the session reach the api before publishing
        for seq, (steps, ret, cost, det) in enumerate(
            [
                (200, -1500.0, 0.8, False),
                (400, -1200.0, 0.6, False),
                (600, -900.0, 0.5, False),
                (600, -700.0, 0.3, True),
            ]
        ):
            report = EpisodeReport(
                run_id=run_id,
                actor_id=actor_id,
                seq=seq,
                policy_version=seq,
                episode=seq,
                steps_total=steps,
                length=200,
                episode_return=ret,
                continuity_cost=cost,
                deterministic=det,
                achieved_hz=50.0,
                jitter_p99_ms=0.5,
                dropped_batches=0,
                noise_seed=noise_seed,
                noise_resamples=5,
            )
            session.put(keys.episodes(actor_id), encode(report))
        time.sleep(0.5)
    finally:
        session.close()


def test_workers_episodes_and_metrics(steady: Steady, api: ApiServer) -> None:
    run_id = api.create_run(name="cli-workers", workers=2, seed=7)["id"]
    assert steady("workers", run_id).out.strip() == "no workers yet"
    assert steady("runs", "start", run_id).code == EXIT_OK
    with api.client() as http:
        assignment = http.post(
            f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "arm-left"}
        ).json()
    assert assignment["slot"] == 0

    _publish_episodes(api, run_id, "arm-left", assignment["noise_seed"])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        result = steady("workers", run_id, "--json")
        workers = json.loads(result.out)
        if workers and workers[0]["episodes"] == 3:
            break
        time.sleep(0.2)
    assert workers[0]["episodes"] == 3, workers

    table = steady("workers", run_id).out.splitlines()
    headers = "SLOT ACTOR ONLINE LAST SEEN STEPS EPISODES VERSION RETURN CONTINUITY NOISE SEED RESAMPLES"
    assert table[0].split() == headers.split()
    row = table[1]
    assert row[table[0].index("ACTOR") :].startswith("arm-left")
    assert row[: table[0].index("STEPS") + len("STEPS")].endswith("600")
    assert row[: table[0].index("NOISE SEED") + len("NOISE SEED")].endswith(str(assignment["noise_seed"]))
    assert row.endswith("5")

    episodes = steady("episodes", run_id).out.splitlines()
    assert episodes[0].split() == [
        "ACTOR",
        "EPISODE",
        "STEP",
        "LENGTH",
        "RETURN",
        "CONTINUITY",
        "EVAL",
        "RECEIVED",
    ]
    assert len(episodes) == 1 + 4 + 1
    assert episodes[-1] == "(last 4 of 4 episodes)"
    assert "-1500" in episodes[1]
    evals = steady("episodes", run_id, "--kind", "eval", "--json")
    assert [e["episode_return"] for e in json.loads(evals.out)["items"]] == [-700.0]

    summary = steady("metrics", run_id, "--names", "episode/return,eval/return").out.splitlines()
    assert summary[0].split() == ["METRIC", "POINTS", "LAST", "STEP", "LAST", "MIN", "MAX"]
    rows = {line.split()[0]: line.split()[1:] for line in summary[1:]}
    assert rows["episode/return"] == ["3", "600", "-900", "-1500", "-900"]
    assert rows["eval/return"] == ["1", "600", "-700", "-700", "-700"]
    points = steady("metrics", run_id, "--names", "episode/continuity_cost", "--points").out.splitlines()
    assert points[0].split() == ["STEP", "episode/continuity_cost"]
    assert [line.split() for line in points[1:]] == [["200", "0.8"], ["400", "0.6"], ["600", "0.5"]]


def test_checkpoints_list_and_download_with_progress(steady: Steady, api: ApiServer, tmp_path: Path) -> None:
    run_id = api.create_run(name="cli-checkpoints")["id"]
    assert steady("checkpoints", "list", run_id).out.strip() == "no checkpoints yet"
    no_checkpoint = steady("checkpoints", "get", run_id)
    assert no_checkpoint.code == EXIT_REFUSED
    assert "has no checkpoints yet" in no_checkpoint.err

    # what a learner leaves in its run folder: model zips and state.json (the api serves these files)
    folder = api.runs_dir / run_id / "checkpoint"
    folder.mkdir(parents=True)
    payload = os.urandom(300_000)
    for name, steps in (("model_1000.zip", None), ("model.zip", 2000)):
        with zipfile.ZipFile(folder / name, "w") as archive:
            archive.writestr("data", f"checkpoint at {steps}")
            archive.writestr("policy.pth", payload)
    (folder / "state.json").write_text(json.dumps({"num_timesteps": 2000}))

    listing = steady("checkpoints", "list", run_id).out.splitlines()
    assert listing[0].split() == ["NAME", "SIZE", "STEPS", "CREATED"]
    names = [line.split()[0] for line in listing[1:]]
    assert sorted(names) == ["model.zip", "model_1000.zip"]
    rows = {line.split()[0]: line for line in listing[1:]}
    assert f"{(folder / 'model.zip').stat().st_size / 1024:.1f} KiB   2000" in rows["model.zip"]
    assert "1000" in rows["model_1000.zip"]

    out = tmp_path / "downloads" / "newest.zip"
    result = steady("checkpoints", "get", run_id, "-o", str(out))  # newest: model.zip (2000 steps)
    assert result.code == EXIT_OK, result.err
    assert out.read_bytes() == (folder / "model.zip").read_bytes()
    assert result.out.strip().startswith(f"saved {out.stat().st_size // 1024}")
    assert "model.zip [##############################] 100%" in result.err
    with zipfile.ZipFile(out) as archive:
        assert archive.read("data") == b"checkpoint at 2000"

    into_dir = steady("checkpoints", "get", run_id, "model_1000.zip", "-o", str(tmp_path), "-q")
    assert into_dir.code == EXIT_OK
    assert into_dir.err == ""
    assert (tmp_path / "model_1000.zip").read_bytes() == (folder / "model_1000.zip").read_bytes()

    missing = steady("checkpoints", "get", run_id, "model_9.zip", "-o", str(tmp_path / "x.zip"))
    assert missing.code == EXIT_REFUSED
    assert "404 Not Found" in missing.err
    assert not (tmp_path / "x.zip").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_progress_bar_redraws_in_place_on_a_terminal() -> None:
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Terminal()
    bar = ProgressBar("model.zip", stream, interval_s=0.0)
    for done in (0, 512 * 1024, 1024 * 1024):
        bar(done, 1024 * 1024)
    bar.finish()
    frames = stream.getvalue().split("\r")[1:]
    assert len(frames) == 4
    assert "[" + "." * 30 + "]   0%" in frames[0]
    assert "[" + "#" * 15 + "." * 15 + "]  50%  512.0 KiB / 1.0 MiB" in frames[1]
    assert frames[-1].endswith("\x1b[K\n")
    unknown = io.StringIO()
    bar = ProgressBar("x", unknown)
    bar(2048, None)
    bar.finish()
    assert unknown.getvalue().startswith("x 2.0 KiB  ")  # not a terminal: only the closing line


def test_events_are_followed_until_count(steady: Steady, api: ApiServer) -> None:
    run_id = api.create_run(name="cli-events")["id"]

    def start_soon() -> None:
        time.sleep(1.0)
        with api.client() as http:
            http.post(f"/api/v1/runs/{run_id}/start")

    threading.Thread(target=start_soon, daemon=True).start()
    result = steady("events", run_id, "--count", "1", "--json")
    assert result.code == EXIT_OK, result.err
    event = json.loads(result.out)
    assert event["event"] == "state"
    assert event["data"]["state"] == "running"
    assert event["data"]["previous"] == "created"


def test_events_of_a_run_that_is_over_end_at_once_saying_so(steady: Steady, api: ApiServer) -> None:
    """Issue 16: `steady events` on a finished run printed nothing and never returned. Now it says the
    run is over at once; a run followed while it ends stops with its last state event."""
    run_id = api.create_run(name="cli-events-over")["id"]
    with api.client() as http:
        http.post(f"/api/v1/runs/{run_id}/start").raise_for_status()

    def stop_soon() -> None:
        time.sleep(1.0)
        with api.client() as http:
            http.post(f"/api/v1/runs/{run_id}/estop", json={"reason": "test"})

    threading.Thread(target=stop_soon, daemon=True).start()
    started = time.monotonic()
    followed = steady("events", run_id, "--json")  # no --count: it ends when the run does
    assert followed.code == EXIT_OK, followed.err
    states = [json.loads(line)["data"]["state"] for line in followed.out.splitlines() if '"state"' in line]
    assert states[-1] in ("finished", "failed") and time.monotonic() - started < 60, followed.out
    over = steady("events", run_id)
    assert over.code == EXIT_OK and over.out == ""
    assert f"run {run_id} is {states[-1]} (emergency stop): it sends no more events" in over.err


def test_console_script_reads_url_and_token_from_the_environment(api: ApiServer) -> None:
    run_id = api.create_run(name="cli-env")["id"]
    script = Path(sys.executable).with_name("steady")
    env = {**os.environ, "STEADY_API_URL": api.url + "/api/v1", "STEADY_TOKEN": api.token}
    done = subprocess.run(
        [str(script), "runs", "get", run_id, "--json"], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["id"] == run_id
    usage = subprocess.run([str(script), "runs", "frobnicate"], capture_output=True, text=True, timeout=60)
    assert usage.returncode == EXIT_USAGE
    assert "invalid choice: 'frobnicate'" in usage.stderr
