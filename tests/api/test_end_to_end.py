"""End to end with the real processes: the api starts the learner, an actor joins with only the api URL,
a robot token and the run id, training runs, episodes and metrics show over REST, the checkpoint
downloads and opens with SAC.load. Then a second run: the api dies and comes back while training goes
on, and an emergency stop reaches the actor, which holds its safe action and stops. On SQLite and on
PostgreSQL."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from steady_actor.register import RegistrationError, assignment_args
from steady_shared.episode_csv import read_reports

from .conftest import (
    ADMIN_TOKEN,
    BACKENDS,
    TINY_HYPERPARAMS,
    ApiServer,
    make_token,
    new_database,
    start_api,
    wait_until,
)

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module", params=BACKENDS)
def local_api(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ApiServer]:
    root = tmp_path_factory.mktemp(f"e2e-{request.param}")
    server = start_api(
        root,
        database_url="" if request.param == "sqlite" else new_database(request.param, request, root),
        executor="local",
        env={"STEADY_LEARNER_EXTRA_ARGS": '["--publish-every-s", "0.5", "--log-every-s", "2"]'},
    )
    try:
        yield server
    finally:
        server.stop()
        server.kill_learners()


class Actor:
    """`python -m steady_actor.main` with the arguments the api assigned."""

    def __init__(self, api: ApiServer, token: str, run_id: str, root: Path, *, via_cli: bool = False) -> None:
        if via_cli:  # steady-actor registers itself
            self.argv = ["--api-url", api.url, "--token", token, "--run-id", run_id]
        else:
            try:
                self.argv = assignment_args(api.url, token, run_id)
            except RegistrationError as error:
                raise AssertionError(f"registration failed: {error}\n{api.log()}") from None
        self.summary_path = root / f"actor-{run_id}.json"
        self.log_path = root / f"actor-{run_id}.log"
        with open(self.log_path, "wb") as log:
            self.process = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "steady_actor.main",
                    *self.argv,
                    "--summary-file",
                    str(self.summary_path),
                    "--hello-timeout-s",
                    "60",
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
                start_new_session=True,
            )

    def wait(self, timeout_s: float) -> int:
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the actor is still running:\n{self.log()}") from None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-3000:]

    def summary(self) -> dict[str, Any]:
        result: dict[str, Any] = json.loads(self.summary_path.read_text())
        return result

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


def run_state(client: httpx.Client, run_id: str) -> dict[str, Any]:
    response = client.get(f"/api/v1/runs/{run_id}")
    response.raise_for_status()
    result: dict[str, Any] = response.json()
    return result


def create(client: httpx.Client, **spec: Any) -> str:
    response = client.post("/api/v1/runs", json={"env": "Pendulum-v1", **spec})
    assert response.status_code == 201, response.text
    run_id: str = response.json()["id"]
    return run_id


@pytest.mark.process
def test_train_over_rest_and_download_the_checkpoint(local_api: ApiServer, tmp_path: Path) -> None:
    from stable_baselines3 import SAC

    with local_api.client() as admin:
        run_id = create(
            admin,
            name="e2e",
            hyperparams={**TINY_HYPERPARAMS, "train_freq": 2},
            exploration={"name": "gsde", "params": {"sample_freq": 16}},
            total_timesteps=600,
            control_hz=250.0,
            seed=3,
            eval={"final_episodes": 1},  # one final-evaluation episode instead of 10
        )
        started = admin.post(f"/api/v1/runs/{run_id}/start").json()
        assert started["state"] == "running" and started["learner_endpoint"].startswith("tcp/127.0.0.1:")
        actor = Actor(local_api, make_token(admin, "robot", run_id), run_id, tmp_path)
        try:
            finished = wait_until(
                lambda: (r := run_state(admin, run_id))["state"] in ("finished", "failed") and r,
                150,
                "the run to finish its budget",
                every_s=0.5,
            )
            assert finished["state"] == "finished", finished["error"]
            assert actor.wait(30) == 0, actor.log()
        finally:
            actor.kill()

        assert (
            finished["num_timesteps"] == 600
            and finished["n_updates"] > 0
            and finished["weights_version"] >= 1
        )
        summary = actor.summary()
        assert summary["heavy_modules_loaded"] == [] and summary["noise_seed"] > 0
        episodes = admin.get(f"/api/v1/runs/{run_id}/episodes", params={"deterministic": False}).json()
        assert episodes["total"] >= 2
        assert all(e["actor_id"] == "worker-0" and 1 <= e["length"] <= 200 for e in episodes["items"])
        [worker] = admin.get(f"/api/v1/runs/{run_id}/workers").json()
        assert (worker["slot"], worker["registered"], worker["noise_seed"]) == (
            0,
            True,
            summary["noise_seed"],
        )
        # the api's draw count is the actor's own (a loaded machine may keep every episode in warm-up,
        # which draws nothing, so the count itself may be 0)
        assert worker["episodes"] == episodes["total"]
        assert worker["noise_resamples"] == summary["noise_resamples"]
        assert worker["continuity_cost"] is not None
        offline = lambda: not admin.get(f"/api/v1/runs/{run_id}/workers").json()[0]["online"]  # noqa: E731
        wait_until(offline, 10, "the actor's liveliness token to go")

        metrics = admin.get(f"/api/v1/runs/{run_id}/metrics").json()
        for name in ("episode/return", "episode/continuity_cost", "transport/transitions", "policy/std"):
            assert metrics["series"][name], (name, metrics["available"])
        noise = admin.get(f"/api/v1/runs/{run_id}/workers/0/noise").json()
        assert (
            noise["seed"] == summary["noise_seed"] and noise["action_dim"] == 1 and noise["latent_dim"] == 16
        )
        # before the first draw (every episode in warm-up on a loaded machine) there is no matrix yet
        if noise["resample_count"] == 0:
            assert noise["exploration_matrix"] is None
        else:
            matrix = np.array(noise["exploration_matrix"], dtype=np.float64)
            assert matrix.shape == (16, 1) and np.isfinite(matrix).all()

        [checkpoint] = admin.get(f"/api/v1/runs/{run_id}/checkpoints").json()
        assert checkpoint["name"] == "model.zip" and checkpoint["num_timesteps"] == 600
        download = admin.get(f"/api/v1/runs/{run_id}/checkpoints/model.zip")
        assert download.status_code == 200 and download.headers["content-type"] == "application/zip"
        assert len(download.content) == checkpoint["size"]
        model = SAC.load(io.BytesIO(download.content), device="cpu")
        assert model.num_timesteps == 600
        action, _ = model.predict(np.zeros(3, np.float32), deterministic=True)
        assert action.shape == (1,)

        # issue 16: the trained policy as one file, run on the robot with numpy alone (no learner,
        # no network, no torch), and as ONNX; both act as the final checkpoint's SB3 model does
        assert admin.get(f"/api/v1/runs/{run_id}/policy/versions").json()[-1] == summary_weights(
            local_api, run_id
        )
        _export_and_deploy(local_api, run_id, model, tmp_path)


@pytest.mark.process
def test_api_restart_and_emergency_stop(local_api: ApiServer, tmp_path: Path) -> None:
    with local_api.client() as admin:
        run_id = create(
            admin, name="estop", hyperparams=dict(TINY_HYPERPARAMS), total_timesteps=100_000, control_hz=100.0
        )
        admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
        # this actor is given nothing but the api URL, a robot token and the run id on its command line
        actor = Actor(local_api, make_token(admin, "robot", run_id), run_id, tmp_path, via_cli=True)
        try:
            wait_until(
                lambda: run_state(admin, run_id)["num_timesteps"] > 50, 90, "training steps", every_s=0.3
            )
            # the api dies without any cleanup; learner and actor go on (and the episodes reported
            # meanwhile reach only the learner's episodes.csv: the api catches up on them)
            local_api.kill()
            time.sleep(5.0)
            assert actor.process.poll() is None, actor.log()
            local_api.start()
            before = run_state(admin, run_id)
            assert before["state"] == "running"
            wait_until(
                lambda: run_state(admin, run_id)["num_timesteps"] > before["num_timesteps"], 20, "status"
            )
            wait_until(lambda: run_state(admin, run_id)["workers_online"] == 1, 10, "the worker's liveliness")

            # issue 16: /metrics has the training figures a Prometheus user expects, per active run
            def figure(name: str) -> float | None:
                found = re.search(
                    rf'^steady_run_{name}{{run="{run_id}"}} (\S+)$', admin.get("/metrics").text, re.M
                )
                return float(found[1]) if found else None

            wait_until(lambda: (figure("last_return") or 0) < 0, 30, "an episode return in /metrics")
            assert (figure("timesteps") or 0) > 50 and (figure("transitions") or 0) > 50
            assert figure("workers_online") == 1 and figure("lost_batches") == 0
            assert figure("gradient_steps") is not None and figure("critic_loss_explosions") == 0

            # pause reaches the actor: it holds its safe action and the run's step count stands still
            admin.post(f"/api/v1/runs/{run_id}/pause").raise_for_status()
            time.sleep(1.5)
            held = run_state(admin, run_id)["num_timesteps"]
            time.sleep(1.5)
            assert run_state(admin, run_id)["num_timesteps"] == held
            admin.post(f"/api/v1/runs/{run_id}/resume").raise_for_status()
            wait_until(lambda: run_state(admin, run_id)["num_timesteps"] > held, 20, "steps after resume")

            estopped = admin.post(f"/api/v1/runs/{run_id}/estop", json={"reason": "test"}).json()
            assert estopped["state"] == "stopping" and estopped["estopped"]
            assert actor.wait(30) == 0, actor.log()
            summary = actor.summary()
            assert summary["estopped"] is True, summary
            assert summary["estop_reaction_ms"] is not None and summary["estop_reaction_ms"] < 100, summary
            final = wait_until(
                lambda: (r := run_state(admin, run_id))["state"] in ("finished", "failed") and r,
                60,
                "the learner to stop",
                every_s=0.3,
            )
            assert final["state"] == "finished", final["error"]
            assert final["stop_reason"] == "test"
            # issue 18: the episode table has no holes from the api's downtime: it is the learner's record
            recorded = _learner_record(local_api.runs_dir / run_id, run_id)
            assert len(recorded) >= 2, recorded  # the downtime alone holds two 2-s episodes

            def table() -> list[tuple[str, int, int, int]]:
                rows = local_api.sql(
                    "SELECT actor_id, seq, episode, steps_total FROM episodes WHERE run_id = :id", id=run_id
                )
                return sorted((str(a), int(s), int(e), int(t)) for a, s, e, t in rows)

            try:
                wait_until(
                    lambda: table() == recorded, 20, "the api's episodes to equal the learner's record"
                )
            except AssertionError:
                raise AssertionError(
                    f"api only: {sorted(set(table()) - set(recorded))}, learner only: "
                    f"{sorted(set(recorded) - set(table()))}"
                ) from None
        finally:
            actor.kill()


def summary_weights(api: ApiServer, run_id: str) -> int:
    """The weights version the run ended with (its learner's summary.json)."""
    return int(json.loads((api.runs_dir / run_id / "summary.json").read_text())["weights_version"])


def _export_and_deploy(api: ApiServer, run_id: str, model: Any, tmp_path: Path) -> None:
    from steady_cli.main import main as steady

    connection = ["--api-url", api.url, "--token", ADMIN_TOKEN]
    numpy_file, onnx_file = tmp_path / "policy.steady", tmp_path / "policy.onnx"
    assert steady([*connection, "export", run_id, "--format", "numpy", "-o", str(numpy_file)]) == 0
    assert steady([*connection, "export", run_id, "--format", "onnx", "-o", str(onnx_file)]) == 0
    summary_file = tmp_path / "deployed.json"
    deployed = subprocess.run(
        [
            sys.executable, "-m", "steady_actor.main", "--policy", str(numpy_file), "--deterministic",
            "--env", "Pendulum-v1", "--max-episodes", "2", "--summary-file", str(summary_file),
        ],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert deployed.returncode == 0, deployed.stderr[-2000:]
    summary = json.loads(summary_file.read_text())
    assert [e["length"] for e in summary["episodes"]] == [200, 200] and summary["heavy_modules_loaded"] == []
    assert "episode 2: return" in deployed.stdout
    import onnxruntime
    from steady_actor.control.weights import build_policy
    from steady_shared.policy_file import PolicyFile

    policy_file = PolicyFile.read(numpy_file)
    ready = build_policy(
        policy_file.weights, "sac", np.array([-2.0]), np.array([2.0]), obs_dim=3, action_dim=1
    )
    obs = np.random.default_rng(5).uniform([-1, -1, -8], [1, 1, 8], size=(32, 3)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(ready.policy.deterministic_action(obs), expected, rtol=0, atol=1e-5)
    session = onnxruntime.InferenceSession(str(onnx_file), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(session.run(["action"], {"obs": obs})[0], expected, rtol=0, atol=1e-5)
    wrong_env = subprocess.run(
        [
            sys.executable, "-m", "steady_actor.main", "--policy", str(numpy_file), "--deterministic",
            "--env", "MountainCarContinuous-v0",
        ],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert wrong_env.returncode == 2 and "is not the policy's" in wrong_env.stderr


def _learner_record(run_dir: Path, run_id: str) -> list[tuple[str, int, int, int]]:
    rows = [report for _, report in read_reports(run_dir / "episodes.csv", run_id)]
    assert all(not isinstance(report, str) for report in rows), rows
    return sorted((r.actor_id, r.seq, r.episode, r.steps_total) for r in rows if not isinstance(r, str))


@pytest.mark.process
def test_a_learner_that_crashes_fails_its_run(local_api: ApiServer) -> None:
    with local_api.client() as admin:
        run_id = create(admin, name="crash", hyperparams=dict(TINY_HYPERPARAMS))
        admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
        [(pid,)] = local_api.sql("SELECT learner_pid FROM runs WHERE id = :id", id=run_id)
        os.kill(pid, 9)
        failed = wait_until(
            lambda: (r := run_state(admin, run_id))["state"] in ("finished", "failed") and r,
            20,
            "the failure",
        )
        assert failed["state"] == "failed" and "code -9" in failed["error"], failed
        assert failed["allowed_actions"] == ["delete"] and failed["finished_at"]
        assert admin.delete(f"/api/v1/runs/{run_id}").status_code == 204
