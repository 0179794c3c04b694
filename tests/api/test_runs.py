"""Runs over REST: validation (422 naming the field), listing, the state machine, concurrent starts."""

from __future__ import annotations

import threading
from typing import Any

import httpx
import pytest

from .conftest import ApiServer, make_run, wait_until


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


def detail_locs(response: httpx.Response) -> list[str]:
    assert response.status_code == 422, response.text
    return [".".join(str(part) for part in entry["loc"]) for entry in response.json()["detail"]]


def detail_text(response: httpx.Response) -> str:
    return " | ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in response.json()["detail"])


BASE = {"name": "v", "env": "Pendulum-v1"}


@pytest.mark.parametrize(
    ("patch", "loc", "words"),
    [
        ({"hyperparams": {"learning_rat": 0.001}}, "body.hyperparams.learning_rat", "learning_rat"),
        ({"hyperparams": {"tau": 2.0}}, "body.hyperparams.tau", "(0, 1]"),
        ({"hyperparams": {"batch_size": "64"}}, "body.hyperparams.batch_size", "integer"),
        ({"hyperparams": {"buffer_size": True}}, "body.hyperparams.buffer_size", "integer"),
        ({"hyperparams": {"learning_rate": "fast"}}, "body.hyperparams.learning_rate", "lin_"),
        ({"hyperparams": {"train_freq": [1, "epoch"]}}, "body.hyperparams.train_freq", "episode"),
        ({"hyperparams": {"policy_kwargs": {"net_arch": [0]}}}, "body.hyperparams.policy_kwargs", "net_arch"),
        (
            {"hyperparams": {"policy_kwargs": "dict(full_std=True)"}},
            "body.hyperparams.policy_kwargs",
            "full_std",
        ),
        ({"hyperparams": {"n_timesteps": 10}}, "body.hyperparams.n_timesteps", "total_timesteps"),
        ({"hyperparams": {"sde_sample_freq": 0}}, "body.hyperparams.sde_sample_freq", "-1"),
        ({"algorithm": "ppo", "hyperparams": {"tau": 0.01}}, "body.hyperparams.tau", "unknown PPO"),
        ({"algorithm": "a2c", "hyperparams": {"n_steps": 0}}, "body.hyperparams.n_steps", "n_steps"),
        ({"hyperparams": {"n_epochs": 10}}, "body.hyperparams.n_epochs", "unknown SAC hyperparameter"),
        ({"algorithm": "dqn"}, "body.algorithm", "unknown algorithm"),
        ({"exploration": {"name": "brownian"}}, "body.exploration.name", "unknown exploration"),
        ({"exploration": {"name": "ou", "params": {"sigma": -1.0}}}, "body.exploration", "sigma"),
        ({"exploration": {"name": "gsde", "params": {"speed": 1}}}, "body.exploration", "speed"),
        (
            {"exploration": {"name": "gaussian"}, "hyperparams": {"use_sde": True}},
            "body.exploration",
            "use_sde",
        ),
        (
            {
                "exploration": {"name": "gsde", "params": {"sample_freq": 8}},
                "hyperparams": {"sde_sample_freq": 4},
            },
            "body.exploration",
            "disagrees",
        ),
        ({"workers": 0}, "body.workers", "greater than or equal"),
        ({"env": "not an env!"}, "body.env", "pattern"),
        ({"wrappers": ["no spaces allowed"]}, "body.wrappers.0", "pattern"),
        ({"wrappers": ["history;rm -rf"]}, "body.wrappers.0", "pattern"),
        ({"train_mode": "sometimes"}, "body.train_mode", "ratio"),
        ({"eval": {"every_steps": -5}}, "body.eval.every_steps", "greater than or equal"),
        ({"color": "blue"}, "body.color", "unknown field"),
        ({"seed": 1.5}, "body.seed", "integer"),
        ({"total_timesteps": 0}, "body.total_timesteps", "greater than or equal"),
    ],
)
def test_bad_specs_get_422_naming_the_field(
    admin: httpx.Client, patch: dict[str, Any], loc: str, words: str
) -> None:
    before = admin.get("/api/v1/runs").json()["total"]
    response = admin.post("/api/v1/runs", json={**BASE, **patch})
    assert loc in detail_locs(response), detail_text(response)
    assert words in detail_text(response), detail_text(response)
    assert admin.get("/api/v1/runs").json()["total"] == before  # nothing was stored


def test_bad_bodies_and_queries(admin: httpx.Client) -> None:
    assert detail_locs(
        admin.post("/api/v1/runs", content=b"{not json", headers={"content-type": "application/json"})
    )
    assert "body.name" in detail_locs(admin.post("/api/v1/runs", json={"env": "Pendulum-v1"}))
    assert "query.limit" in detail_locs(admin.get("/api/v1/runs", params={"limit": 0}))
    assert "query.state" in detail_locs(admin.get("/api/v1/runs", params={"state": "sleeping"}))
    assert "query.offset" in detail_locs(admin.get("/api/v1/runs", params={"offset": -1}))


def test_zoo_style_hyperparameters_are_accepted_and_stored_typed(admin: httpx.Client) -> None:
    hyper = {
        "policy": "MlpPolicy",
        "learning_rate": "lin_7.3e-4",
        "train_freq": [1, "episode"],
        "gradient_steps": -1,
        "ent_coef": "auto_0.1",
        "use_sde": True,
        "policy_kwargs": "dict(log_std_init=-3, net_arch=[400, 300], activation_fn=nn.ReLU)",
    }
    run = make_run(admin, hyperparams=hyper, exploration={"name": "gsde", "params": {"sample_freq": 8}})
    # stored with their types (steady_shared.params.sac): the Zoo's policy_kwargs string as its mapping
    typed = {
        **hyper,
        "policy_kwargs": {"log_std_init": -3.0, "net_arch": [400, 300], "activation_fn": "nn.ReLU"},
    }
    assert run["spec"]["hyperparams"] == typed
    assert run["state"] == "created" and run["allowed_actions"] == ["start", "stop"]
    assert run["total_timesteps"] == 20_000 and run["weights_version"] == -1


def test_unknown_ids_are_404(admin: httpx.Client) -> None:
    for method, path in [
        ("GET", "/api/v1/runs/nope"),
        ("POST", "/api/v1/runs/nope/start"),
        ("POST", "/api/v1/runs/nope/estop"),
        ("DELETE", "/api/v1/runs/nope"),
        ("GET", "/api/v1/runs/nope/workers"),
        ("POST", "/api/v1/runs/nope/workers/register"),
        ("GET", "/api/v1/runs/nope/metrics"),
        ("GET", "/api/v1/runs/nope/episodes"),
        ("GET", "/api/v1/runs/nope/checkpoints"),
        ("DELETE", "/api/v1/users/999999"),
    ]:
        assert admin.request(method, path).status_code == 404, (method, path)
    run = make_run(admin)
    assert admin.get(f"/api/v1/runs/{run['id']}/workers/3/noise").status_code == 404
    assert admin.get(f"/api/v1/runs/{run['id']}/checkpoints/model.zip").status_code == 404
    assert admin.get(f"/api/v1/runs/{run['id']}/checkpoints/..%2F..%2Fapi.db").status_code == 404


def test_oversized_bodies_are_refused_with_413(admin: httpx.Client) -> None:
    big = {**BASE, "env_kwargs": {"blob": "x" * (2 * 1024 * 1024)}}
    assert admin.post("/api/v1/runs", json=big).status_code == 413

    def chunks() -> Any:  # no Content-Length: counted as it streams
        yield b'{"name": "v", "env": "Pendulum-v1", "env_kwargs": {"blob": "'
        for _ in range(40):
            yield b"y" * 65536
        yield b'"}}'

    response = admin.post("/api/v1/runs", content=chunks(), headers={"content-type": "application/json"})
    assert response.status_code == 413


def test_list_filters_and_pagination(admin: httpx.Client) -> None:
    ids = [make_run(admin, name=f"page-{i}", env="MountainCarContinuous-v0")["id"] for i in range(5)]
    page = admin.get("/api/v1/runs", params={"env": "MountainCarContinuous-v0", "limit": 2}).json()
    assert page["total"] == 5 and page["limit"] == 2 and page["offset"] == 0
    assert [r["id"] for r in page["items"]] == ids[::-1][:2]  # newest first
    rest = admin.get(
        "/api/v1/runs", params={"env": "MountainCarContinuous-v0", "limit": 10, "offset": 2}
    ).json()
    assert [r["id"] for r in rest["items"]] == ids[::-1][2:]
    admin.post(f"/api/v1/runs/{ids[0]}/start").raise_for_status()
    running = admin.get("/api/v1/runs", params={"env": "MountainCarContinuous-v0", "state": "running"}).json()
    assert [r["id"] for r in running["items"]] == [ids[0]]
    admin.post(f"/api/v1/runs/{ids[0]}/stop").raise_for_status()


def _act(client: httpx.Client, run_id: str, action: str) -> httpx.Response:
    return client.post(f"/api/v1/runs/{run_id}/{action}", json={"reason": f"test {action}"})


def test_state_machine_and_illegal_transitions_change_nothing(admin: httpx.Client) -> None:
    run = make_run(admin)
    run_id = run["id"]
    for action in ("pause", "resume", "estop"):
        response = _act(admin, run_id, action)
        assert response.status_code == 409, response.text
        body = response.json()
        assert body["state"] == "created" and body["allowed_actions"] == ["start", "stop"]
    assert admin.get(f"/api/v1/runs/{run_id}").json()["state_changed_at"] == run["state_changed_at"]

    assert _act(admin, run_id, "start").json()["state"] == "running"
    assert _act(admin, run_id, "start").status_code == 409
    assert _act(admin, run_id, "resume").status_code == 409
    paused = _act(admin, run_id, "pause").json()
    assert paused["state"] == "paused" and paused["allowed_actions"] == ["resume", "stop", "estop"]
    assert _act(admin, run_id, "pause").status_code == 409
    assert _act(admin, run_id, "resume").json()["state"] == "running"
    assert admin.delete(f"/api/v1/runs/{run_id}").status_code == 409  # only finished/failed
    stopping = _act(admin, run_id, "stop").json()
    assert stopping["state"] == "stopping" and stopping["stop_reason"] == "test stop"
    assert _act(admin, run_id, "stop").status_code == 409
    estopped = _act(admin, run_id, "estop").json()  # an emergency stop is allowed while stopping
    assert estopped["state"] == "stopping" and estopped["estopped"] is True
    # external executor, no learner ever seen: the stop completes once the learner is absent
    finished = wait_until(
        lambda: (r := admin.get(f"/api/v1/runs/{run_id}").json())["state"] == "finished" and r, 20, "finished"
    )
    assert finished["finished_at"] and finished["allowed_actions"] == ["delete"]
    for action in ("start", "pause", "resume", "stop", "estop"):
        assert _act(admin, run_id, action).status_code == 409
    assert admin.delete(f"/api/v1/runs/{run_id}").status_code == 204
    assert admin.get(f"/api/v1/runs/{run_id}").status_code == 404


def test_a_created_run_can_be_cancelled_then_deleted(admin: httpx.Client) -> None:
    run_id = make_run(admin)["id"]
    cancelled = _act(admin, run_id, "stop").json()
    assert cancelled["state"] == "finished" and cancelled["finished_at"] is not None
    assert admin.delete(f"/api/v1/runs/{run_id}").status_code == 204


def _start_together(api: ApiServer, run_id: str, n: int) -> list[int]:
    barrier = threading.Barrier(n)
    codes: list[int] = []
    lock = threading.Lock()

    def start() -> None:
        with api.client() as client:
            barrier.wait()
            code = client.post(f"/api/v1/runs/{run_id}/start").status_code
        with lock:
            codes.append(code)

    threads = [threading.Thread(target=start) for _ in range(n)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return codes


def test_concurrent_starts_exactly_one_wins(api: ApiServer, admin: httpx.Client) -> None:
    for _ in range(3):
        run_id = make_run(admin)["id"]
        codes = _start_together(api, run_id, 8)
        assert sorted(codes) == [200] + [409] * 7, codes
        assert admin.get(f"/api/v1/runs/{run_id}").json()["state"] == "running"
        _act(admin, run_id, "stop")


def test_a_chosen_run_id_is_used_once(admin: httpx.Client) -> None:
    run = make_run(admin, run_id="cheetah-compose")
    assert run["id"] == "cheetah-compose" and run["spec"]["run_id"] == "cheetah-compose"
    taken = admin.post("/api/v1/runs", json={**BASE, "run_id": "cheetah-compose"})
    assert taken.status_code == 409 and "taken" in taken.json()["detail"]
    assert "body.run_id" in detail_locs(admin.post("/api/v1/runs", json={**BASE, "run_id": "no/slash"}))


def test_text_the_database_can_hold_is_accepted_and_a_nul_is_refused(admin: httpx.Client) -> None:
    """The same answers on SQLite and PostgreSQL: a 1000-character reason is stored (PostgreSQL's
    VARCHAR(200) refused it with a 500), a NUL anywhere the database would store or search is a 422
    naming the field (PostgreSQL cannot hold it), and a user id past INTEGER is a 422, not a 500."""
    run = make_run(admin, name="reasons")
    stopped = admin.post(f"/api/v1/runs/{run['id']}/stop", json={"reason": "r" * 1000})
    assert stopped.status_code == 200, stopped.text
    assert stopped.json()["stop_reason"] == "r" * 1000
    other = make_run(admin, name="nul")
    refused = [
        (admin.post(f"/api/v1/runs/{other['id']}/stop", json={"reason": "a\x00b"}), "body.reason"),
        (admin.post(f"/api/v1/runs/{other['id']}/estop", json={"reason": "a\x00b"}), "body.reason"),
        (admin.post("/api/v1/runs", json={**BASE, "name": "a\x00b"}), "body.name"),
        (admin.post("/api/v1/users", json={"name": "a\x00b", "role": "operator"}), "body.name"),
        (admin.get("/api/v1/runs", params={"env": "a\x00b"}), "query.env"),
        (admin.get(f"/api/v1/runs/{other['id']}/episodes", params={"actor_id": "a\x00"}), "query.actor_id"),
        (admin.get(f"/api/v1/runs/{other['id']}/metrics", params={"names": "a\x00"}), "query.names"),
        (admin.delete(f"/api/v1/users/{2**31}"), "path.user_id"),
    ]
    for response, loc in refused:
        assert detail_locs(response) == [loc], response.text
    assert admin.get(f"/api/v1/runs/{other['id']}").json()["state"] == "created"
    assert admin.delete(f"/api/v1/users/{2**31 - 1}").status_code == 404
