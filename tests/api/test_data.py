"""What the bridge records (episodes, learner status, weights), the time series and their downsampling,
server-sent events, Prometheus, and catching up after an api restart."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from steady_api import migrate, models, series
from steady_api.db import make_engine, make_sessionmaker

from .conftest import ApiServer, ZenohPeer, make_run, start_api, wait_until


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


def get(client: httpx.Client, path: str, **params: Any) -> Any:
    response = client.get(path, params=params)
    assert response.status_code == 200, response.text
    return response.json()


def test_reports_status_and_weights_are_recorded_and_served(api: ApiServer, admin: httpx.Client) -> None:
    run_id = make_run(admin, name="data", workers=2)["id"]
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    peer = ZenohPeer(api, run_id)
    try:
        time.sleep(0.3)
        for i in range(3):
            peer.episode("a", continuity_cost=0.1 * (i + 1), mean_abs_action_diff=0.01)
        peer.episode("b", steps_total=50, length=50)
        peer.episode("a", deterministic=True, episode_return=-150.0, eval_at_step=1000, steps_total=600)
        peer.status(400)
        time.sleep(0.05)
        peer.status(600)
        peer.weights(2, np.full((16, 1), -3.0, np.float32))
        path = f"/api/v1/runs/{run_id}"
        wait_until(lambda: get(admin, f"{path}/episodes")["total"] == 5, 10, "five episodes")
        run = wait_until(lambda: (r := get(admin, path))["weights_version"] == 2 and r, 10, "the weights")
    finally:
        peer.close()
    assert run["num_timesteps"] == 600 and run["n_updates"] == 500 and run["episodes"] == 1
    assert run["counters"]["transport/transitions"] == 600
    assert run["metrics"] == {"train/actor_loss": 1.5, "train/ent_coef": 0.1}  # NaN is not stored

    episodes = get(admin, f"{path}/episodes", deterministic=False)
    assert episodes["total"] == 4 and [e["actor_id"] for e in episodes["items"]] == ["a", "a", "a", "b"]
    # run_step: the run's steps when the report arrived (sum of the workers' latest steps_total)
    assert [e["run_step"] for e in episodes["items"]] == [200, 400, 600, 650]
    assert get(admin, f"{path}/episodes", deterministic=True)["items"][0]["eval_at_step"] == 1000
    newest = get(admin, f"{path}/episodes", order="desc", limit=1)
    assert newest["items"][0]["deterministic"] is True and newest["total"] == 5

    workers = {w["actor_id"]: w for w in get(admin, f"{path}/workers")}
    assert workers["a"]["steps"] == 600 and workers["a"]["episodes"] == 3
    assert workers["a"]["continuity_cost"] == pytest.approx(0.3)

    data = get(admin, f"{path}/metrics")
    available = set(data["available"])
    assert {"episode/return", "episode/continuity_cost", "eval/return", "train/actor_loss"} <= available
    assert {"transport/lost", "learner/steps_per_s", "policy/std"} <= available
    assert "train/critic_loss" not in available
    assert data["series"]["episode/continuity_cost"] == [
        [200.0, pytest.approx(0.1)],
        [400.0, pytest.approx(0.2)],
        [600.0, pytest.approx(0.3)],
        [650.0, 0.5],
    ]
    assert data["series"]["eval/return"] == [[1000.0, -150.0]]
    assert data["series"]["policy/std"] == [[200.0, pytest.approx(np.exp(-3.0), rel=1e-5)]]
    assert data["series"]["learner/steps_per_s"][0][1] > 0
    some = get(admin, f"{path}/metrics", names="episode/return,train/ent_coef,nope", since_step=500)
    assert some["series"] == {
        "episode/return": [[600.0, -998.0], [650.0, -1000.0]],
        "train/ent_coef": [[600.0, 0.1]],
        "nope": [],
    }
    assert admin.get(f"{path}/metrics", params={"max_points": 1}).status_code == 422


def test_bucket_mean_downsampling(database_url: str) -> None:
    url = database_url
    migrate.upgrade(url)
    engine = make_engine(url)
    with make_sessionmaker(engine)() as db:
        db.add(
            models.Run(
                id="r",
                name="r",
                env="e",
                state="running",
                spec={},
                run_dir=".",
                total_timesteps=1,
                counters={},
                status_metrics={},
            )
        )
        db.commit()
        db.add_all(
            models.MetricPoint(run_id="r", name="m", step=s, value=float(s % 10)) for s in range(10_000)
        )
        db.commit()
        points = series.read_series(db, "r", "m", since_step=0, max_points=100)
        assert len(points) == 100
        # each bucket covers 100 consecutive steps: mean step in the middle, mean value 4.5
        assert points[0] == (49.5, 4.5) and points[-1] == (9949.5, 4.5)
        assert series.read_series(db, "r", "m", since_step=9990, max_points=100) == [
            (float(s), float(s % 10)) for s in range(9990, 10_000)
        ]
        assert len(series.read_series(db, "r", "m", since_step=0, max_points=7)) <= 7
    engine.dispose()


def _read_events(
    api: ApiServer, path: str, wanted: int, out: list[dict[str, Any]], headers: dict[str, str]
) -> None:
    with api.client() as client, client.stream("GET", path, headers=headers) as response:
        assert response.headers["content-type"].startswith("text/event-stream")
        event: dict[str, Any] = {}
        for line in response.iter_lines():
            if line.startswith("id: "):
                event["id"] = int(line[4:])
            elif line.startswith("event: "):
                event["event"] = line[7:]
            elif line.startswith("data: "):
                event["data"] = json.loads(line[6:])
            elif not line and event:
                out.append(event)
                event = {}
                if len(out) >= wanted:
                    return


def test_server_sent_events_stream_state_episodes_status_and_workers(
    api: ApiServer, admin: httpx.Client
) -> None:
    run_id = make_run(admin, name="sse")["id"]
    events: list[dict[str, Any]] = []
    reader = threading.Thread(target=_read_events, args=(api, f"/api/v1/runs/{run_id}/events", 5, events, {}))
    reader.start()
    time.sleep(0.5)
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    peer = ZenohPeer(api, run_id)
    try:
        time.sleep(0.3)
        peer.alive("a")
        peer.episode("a")
        peer.status(200)
        admin.post(f"/api/v1/runs/{run_id}/pause").raise_for_status()
        reader.join(timeout=15)
    finally:
        peer.close()
    assert not reader.is_alive()
    kinds = [e["event"] for e in events]
    assert kinds[0] == "state" and events[0]["data"]["state"] == "running"
    assert {"worker", "episode", "status"} <= set(kinds), kinds
    assert all(e["data"]["run_id"] == run_id for e in events)
    ids = [e["id"] for e in events]
    assert ids == sorted(ids)
    # a client reconnecting with Last-Event-ID gets what came after
    replay: list[dict[str, Any]] = []
    headers = {"Last-Event-ID": str(ids[0])}
    _read_events(api, f"/api/v1/runs/{run_id}/events", len(events) - 1, replay, headers)
    assert [e["id"] for e in replay] == ids[1:]


def test_prometheus_metrics(admin: httpx.Client) -> None:
    admin.get("/api/v1/runs").raise_for_status()
    text = admin.get("/metrics").text
    assert 'steady_api_requests_total{method="GET",route="/api/v1/runs",status="200"}' in text
    assert "steady_api_request_duration_seconds_bucket" in text
    assert 'steady_api_runs{state="created"}' in text and "steady_api_workers_online" in text
    assert "steady_api_bridge_received_total" in text


@pytest.mark.process
def test_the_api_catches_up_after_a_restart(tmp_path: Path, database_url: str) -> None:
    """SIGKILLed (its database connections dropped without a goodbye) and started again on the same
    database, the api learns who is online and catches the counters up."""
    server = start_api(tmp_path / "restart", database_url=database_url)
    peer: ZenohPeer | None = None
    try:
        with server.client() as admin:
            run_id = make_run(admin, name="restart")["id"]
            admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
            peer = ZenohPeer(server, run_id)
            peer.learner_alive()
            peer.alive("a")
            wait_until(lambda: get(admin, f"/api/v1/runs/{run_id}")["learner_online"], 10, "learner online")
            wait_until(
                lambda: any(
                    w["actor_id"] == "a" and w["online"] for w in get(admin, f"/api/v1/runs/{run_id}/workers")
                ),
                20,
                "worker a recorded before the api goes down",
            )
            server.kill()  # no shutdown at all; the data plane goes on without it
            peer.status(300)
            peer.alive("b")
            peer.alive("a", False)
            server.start()
            run = get(admin, f"/api/v1/runs/{run_id}")
            assert run["state"] == "running"
            # liveliness with history: the api learns at once who is there now
            seen: list[dict[str, bool]] = []

            def online() -> bool:
                seen.append(
                    {w["actor_id"]: w["online"] for w in get(admin, f"/api/v1/runs/{run_id}/workers")}
                )
                return seen[-1] == {"a": False, "b": True}

            try:
                wait_until(online, 20, "the workers' liveliness", every_s=0.2)
            except AssertionError:
                raise AssertionError(f"workers seen: {seen[-1]}\n{server.log()}") from None
            peer.status(900)  # the next status catches the counters up
            wait_until(lambda: get(admin, f"/api/v1/runs/{run_id}")["num_timesteps"] == 900, 10, "status")
    finally:
        if peer is not None:
            peer.close()
        server.stop()


def test_interventions_are_recorded_charted_and_scraped(api: ApiServer, admin: httpx.Client) -> None:
    run_id = make_run(admin, name="interventions", demo_ratio=0.5)["id"]
    assert get(admin, f"/api/v1/runs/{run_id}")["spec"]["demo_ratio"] == 0.5
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    peer = ZenohPeer(api, run_id)
    try:
        time.sleep(0.3)
        peer.episode("a", length=200, intervened_steps=50)
        peer.episode("a", length=200)
        peer.status(
            400,
            counters={"transport/transitions": 400, "interventions/steps": 50},
            metrics={"rollout/intervention_rate": 0.125},
        )
        path = f"/api/v1/runs/{run_id}"
        wait_until(lambda: get(admin, f"{path}/episodes")["total"] == 2, 10, "two episodes")
        wait_until(lambda: get(admin, path)["num_timesteps"] == 400, 10, "the status")
    finally:
        peer.close()
    items = get(admin, f"{path}/episodes")["items"]
    assert [e["intervened_steps"] for e in items] == [50, 0]
    rate = get(admin, f"{path}/metrics", names="episode/intervention_rate")["series"]
    assert rate["episode/intervention_rate"] == [[200.0, 0.25], [400.0, 0.0]]
    scraped = admin.get("/metrics").text
    assert f'steady_run_intervened_steps{{run="{run_id}"}} 50.0' in scraped
    assert f'steady_run_intervention_rate{{run="{run_id}"}} 0.125' in scraped
    admin.post(f"{path}/stop").raise_for_status()
