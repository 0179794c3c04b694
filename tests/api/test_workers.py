"""Workers: registration and slots, the noise matrix recomputed from the recorded stream, reseeding,
liveliness, and the commands the api publishes over Zenoh."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
from steady_actor.main import build_parser as actor_parser
from steady_actor.register import RegistrationError, assignment_args
from steady_api.routers.workers import env_seed, slot_seed
from steady_shared.exploration.gsde import GSDENoise

from .conftest import ApiServer, ZenohPeer, make_run, make_token, wait_until


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


@pytest.fixture
def running(api: ApiServer, admin: httpx.Client) -> Iterator[tuple[str, ZenohPeer]]:
    run_id = make_run(
        admin, name="workers", workers=2, seed=7, control_hz=50.0, exploration={"name": "gsde"}
    )["id"]
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    peer = ZenohPeer(api, run_id)
    try:
        yield run_id, peer
    finally:
        peer.close()


def workers(admin: httpx.Client, run_id: str) -> list[dict[str, Any]]:
    response = admin.get(f"/api/v1/runs/{run_id}/workers")
    response.raise_for_status()
    result: list[dict[str, Any]] = response.json()
    return result


def test_register_assigns_slots_seeds_and_actor_arguments(api: ApiServer, admin: httpx.Client) -> None:
    run_id = make_run(admin, name="reg", workers=2, seed=7, control_hz=50.0, env_kwargs={"g": 9.81})["id"]
    robot = make_token(admin, "robot", run_id)
    with api.client(robot) as client:
        first = client.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "arm-1"}).json()
        again = client.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "arm-1"}).json()
        second = client.post(f"/api/v1/runs/{run_id}/workers/register").json()
        full = client.post(f"/api/v1/runs/{run_id}/workers/register", json={})
    assert (first["slot"], first["actor_id"]) == (0, "arm-1") and again == first
    assert (second["slot"], second["actor_id"]) == (1, "worker-1")
    assert full.status_code == 409 and "taken" in full.json()["detail"]
    assert first["noise_seed"] == slot_seed(7, 0) != second["noise_seed"] == slot_seed(7, 1)
    assert first["spec"]["env_kwargs"] == {"g": 9.81} and first["run_id"] == run_id
    # the argv is what steady-actor parses: this run, this worker, its seed, the env and rate
    args = actor_parser().parse_args(first["argv"])
    assert (args.run_id, args.actor_id, args.noise_seed) == (run_id, "arm-1", first["noise_seed"])
    assert (args.env, args.seed) == ("Pendulum-v1", env_seed(7, 0))
    assert args.control_hz == 50.0 and args.env_kwargs == '{"g":9.81}'
    assert args.zenoh_connect == first["zenoh"]["connect"] and args.zenoh_listen == ["tcp/127.0.0.1:0"]
    listed = workers(admin, run_id)
    assert [(w["slot"], w["actor_id"], w["online"], w["registered"]) for w in listed] == [
        (0, "arm-1", False, True),
        (1, "worker-1", False, True),
    ]
    bad = admin.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "no spaces"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "actor_id"]


def test_the_actor_side_helper_registers_with_only_url_token_and_run(
    api: ApiServer, admin: httpx.Client
) -> None:
    run_id = make_run(admin, name="helper", workers=1, seed=3)["id"]
    robot = make_token(admin, "robot", run_id)
    argv = assignment_args(api.url, robot, run_id)
    args = actor_parser().parse_args(argv)
    assert (args.run_id, args.actor_id, args.noise_seed) == (run_id, "worker-0", slot_seed(3, 0))
    assert assignment_args(api.url, robot, run_id, actor_id="worker-0") == argv  # idempotent
    with pytest.raises(RegistrationError, match="401"):
        assignment_args(api.url, "stdy_wrong", run_id)
    other = make_run(admin, name="other")["id"]
    with pytest.raises(RegistrationError, match="403"):
        assignment_args(api.url, robot, other)
    with pytest.raises(RegistrationError, match="409"):
        assignment_args(api.url, robot, run_id, actor_id="a-second-robot")
    with pytest.raises(RegistrationError, match="cannot reach"):
        assignment_args("http://127.0.0.1:1", robot, run_id)
    with pytest.raises(RegistrationError, match="invalid run id"):
        assignment_args(api.url, robot, "bad/id")


def test_noise_matrix_is_recomputed_from_the_recorded_stream(
    admin: httpx.Client, running: tuple[str, ZenohPeer]
) -> None:
    run_id, peer = running
    assignment = admin.post(f"/api/v1/runs/{run_id}/workers/register", json={}).json()
    seed = assignment["noise_seed"]
    no_weights = admin.get(f"/api/v1/runs/{run_id}/workers/0/noise")
    assert no_weights.status_code == 409 and "no weights" in no_weights.json()["detail"]

    log_std = np.random.default_rng(0).uniform(-3.5, -2.5, size=(16, 1)).astype(np.float32)
    peer.weights(1, log_std)
    peer.episode("worker-0", noise_seed=seed, noise_resamples=5)
    wait_until(lambda: workers(admin, run_id)[0]["noise_resamples"] == 5, 10, "the report to be recorded")

    noise = admin.get(f"/api/v1/runs/{run_id}/workers/0/noise").json()
    expected = GSDENoise(log_std, use_expln=False, full_std=True, latent_dim=16, action_dim=1, seed=seed)
    for _ in range(5):
        expected.resample()
    assert (noise["seed"], noise["resample_count"], noise["latent_dim"], noise["action_dim"]) == (
        seed,
        5,
        16,
        1,
    )
    assert noise["weights_version"] == 1 and noise["strategy"] == "gsde"
    np.testing.assert_allclose(np.array(noise["sigma"]), expected.sigma, rtol=1e-6)
    np.testing.assert_allclose(np.array(noise["exploration_matrix"]), expected.exploration_matrix, rtol=1e-6)

    # later draws continue the same stream (the api caches where it stopped)
    peer.episode("worker-0", noise_seed=seed, noise_resamples=9)
    wait_until(lambda: workers(admin, run_id)[0]["noise_resamples"] == 9, 10, "the next report")
    for _ in range(4):
        expected.resample()
    later = admin.get(f"/api/v1/runs/{run_id}/workers/0/noise").json()
    np.testing.assert_allclose(np.array(later["exploration_matrix"]), expected.exploration_matrix, rtol=1e-6)


def test_reseed_records_and_tells_the_actor(admin: httpx.Client, running: tuple[str, ZenohPeer]) -> None:
    run_id, peer = running
    admin.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "arm"}).raise_for_status()
    time.sleep(0.3)  # the peer's command subscription reaches the api
    worker = admin.post(f"/api/v1/runs/{run_id}/workers/0/reseed", json={"seed": 123}).json()
    assert (worker["noise_seed"], worker["noise_resamples"], worker["reseeds"]) == (123, 0, 1)
    command = wait_until(lambda: [c for _, c in peer.commands if c.command == "reseed"], 5, "the reseed")[0]
    assert (command.actor_id, command.seed, command.run_id) == ("arm", 123, run_id)
    random = admin.post(f"/api/v1/runs/{run_id}/workers/0/reseed").json()
    assert random["reseeds"] == 2 and 0 <= random["noise_seed"] < 2**32
    assert admin.post(f"/api/v1/runs/{run_id}/workers/0/reseed", json={"seed": -1}).status_code == 422
    assert admin.post(f"/api/v1/runs/{run_id}/workers/5/reseed", json={}).status_code == 404
    peer.weights(1, np.full((16, 1), -3.0, np.float32))
    wait_until(lambda: admin.get(f"/api/v1/runs/{run_id}").json()["weights_version"] == 1, 10, "weights")
    noise = admin.get(f"/api/v1/runs/{run_id}/workers/0/noise").json()
    assert noise["resample_count"] == 0 and noise["exploration_matrix"] is None  # nothing drawn since


def test_liveliness_marks_workers_online_and_offline(
    admin: httpx.Client, running: tuple[str, ZenohPeer]
) -> None:
    run_id, peer = running
    admin.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "arm"}).raise_for_status()
    peer.alive("arm")
    peer.alive("hand-started")  # an actor that never registered gets the next slot
    wait_until(lambda: sum(w["online"] for w in workers(admin, run_id)) == 2, 10, "two workers online")
    listed = {w["actor_id"]: w for w in workers(admin, run_id)}
    assert listed["hand-started"]["slot"] == 1 and listed["hand-started"]["registered"] is False
    assert admin.get(f"/api/v1/runs/{run_id}").json()["workers_online"] == 2
    peer.alive("arm", False)
    wait_until(
        lambda: not {w["actor_id"]: w for w in workers(admin, run_id)}["arm"]["online"], 10, "arm offline"
    )


def test_lifecycle_commands_reach_the_data_plane_fast(
    admin: httpx.Client, running: tuple[str, ZenohPeer]
) -> None:
    run_id, peer = running
    time.sleep(0.3)
    sent: dict[str, float] = {}
    for action in ("pause", "resume", "estop"):
        sent[action] = time.monotonic()
        admin.post(f"/api/v1/runs/{run_id}/{action}", json={"reason": f"r-{action}"}).raise_for_status()
    wait_until(lambda: len(peer.commands) >= 3, 5, "three commands")
    received = {c.command: (t, c) for t, c in peer.commands}
    assert set(received) >= {"pause", "resume", "estop"}
    for action in ("pause", "resume", "estop"):
        _, command = received[action]
        assert command.reason == f"r-{action}" and command.actor_id == "" and command.seed == -1
    # from the moment the request is sent to the moment a peer has the emergency stop: at once, not
    # after a poll or a batch of the bridge (which would be a second or more). A bound, not a timing
    # (0.11 s seen once with the suite three at a time on 2 cores; the latency itself is measured by
    # bench/fleet.py, docs/benchmarks.md section 24)
    assert received["estop"][0] - sent["estop"] < 0.5, received["estop"][0] - sent["estop"]
    run = admin.get(f"/api/v1/runs/{run_id}").json()
    assert run["state"] == "stopping" and run["estopped"] and run["stop_reason"] == "r-estop"


@pytest.mark.process
def test_the_registration_helper_is_standard_library_only() -> None:
    code = (
        "import sys, steady_actor.register\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "{'torch', 'stable_baselines3', 'fastapi', 'sqlalchemy', 'httpx', 'requests', 'pydantic',"
        " 'steady_api'}))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert result.stdout.strip() == "[]", result.stdout + result.stderr


def test_robots_registering_at_once_get_one_slot_each(api: ApiServer, admin: httpx.Client) -> None:
    """Eight robots register for eight slots at the same moment (a barrier): every one gets a slot of
    its own and that slot's seed; the unique (run, slot) constraint settles the races (both backends)."""
    import threading

    n = 8
    run_id = make_run(admin, name="stampede", workers=n, seed=11)["id"]
    robot = make_token(admin, "robot", run_id)
    barrier = threading.Barrier(n)
    answers: list[httpx.Response] = []
    lock = threading.Lock()

    def register(i: int) -> None:
        with api.client(robot) as client:
            barrier.wait(timeout=10)
            response = client.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": f"r{i}"})
        with lock:
            answers.append(response)

    threads = [threading.Thread(target=register, args=(i,)) for i in range(n)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    assert [r.status_code for r in answers] == [200] * n, [r.text for r in answers if r.status_code != 200]
    slots = {r.json()["actor_id"]: (r.json()["slot"], r.json()["noise_seed"]) for r in answers}
    assert sorted(slot for slot, _ in slots.values()) == list(range(n))
    assert all(seed == slot_seed(11, slot) for slot, seed in slots.values())
    listed = {w["actor_id"]: w["slot"] for w in workers(admin, run_id)}
    assert listed == {actor: slot for actor, (slot, _) in slots.items()}
