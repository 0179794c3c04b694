"""The auth matrix: every role against every route family. 401 without a valid token, 403 with a valid
token that lacks the right, never 401/403 where the role is allowed; robot tokens see their run only."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from .conftest import ADMIN_TOKEN, ApiServer, make_run, make_token


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


ROLES = ("anonymous", "invalid", "admin", "operator", "robot", "other_robot")
STAFF = {"admin", "operator"}
ROBOT = STAFF | {"robot"}
ALL = ROBOT | {"other_robot"}
EVERYONE = set(ROLES)

# (family, method, path, json body, roles allowed); {run} is the robot's own run
ROUTES: list[tuple[str, str, str, object, set[str]]] = [
    ("health", "GET", "/healthz", None, EVERYONE),
    ("health", "GET", "/readyz", None, EVERYONE),
    ("prometheus", "GET", "/metrics", None, STAFF),
    ("users", "GET", "/api/v1/users", None, {"admin"}),
    ("users", "POST", "/api/v1/users", {"name": "x", "role": "operator"}, {"admin"}),
    ("users", "DELETE", "/api/v1/users/999999", None, {"admin"}),
    ("me", "GET", "/api/v1/me", None, ALL),
    ("runs", "GET", "/api/v1/runs", None, STAFF),
    ("runs", "POST", "/api/v1/runs", {"name": "m", "env": "Pendulum-v1"}, STAFF),
    ("runs", "GET", "/api/v1/runs/{run}", None, ROBOT),
    ("runs", "DELETE", "/api/v1/runs/{run}", None, STAFF),
    ("lifecycle", "POST", "/api/v1/runs/{run}/pause", None, STAFF),
    ("lifecycle", "POST", "/api/v1/runs/{run}/resume", None, STAFF),
    ("lifecycle", "POST", "/api/v1/runs/{run}/estop", None, STAFF),
    ("workers", "GET", "/api/v1/runs/{run}/workers", None, ROBOT),
    ("workers", "POST", "/api/v1/runs/{run}/workers/register", {}, ROBOT),
    ("workers", "POST", "/api/v1/runs/{run}/workers/refusal", {"actor_id": "nobody", "reason": "r"}, ROBOT),
    ("workers", "POST", "/api/v1/runs/{run}/workers/0/reseed", {"seed": 5}, STAFF),
    ("workers", "GET", "/api/v1/runs/{run}/workers/0/noise", None, ROBOT),
    ("data", "GET", "/api/v1/runs/{run}/metrics", None, STAFF),
    ("data", "GET", "/api/v1/runs/{run}/episodes", None, STAFF),
    ("checkpoints", "GET", "/api/v1/runs/{run}/checkpoints", None, STAFF),
    ("checkpoints", "GET", "/api/v1/runs/{run}/checkpoints/model.zip", None, STAFF),
    ("checkpoints", "GET", "/api/v1/runs/{run}/policy", None, STAFF),
    ("checkpoints", "GET", "/api/v1/runs/{run}/policy/versions", None, STAFF),
    ("events", "GET", "/api/v1/runs/{run}/events", None, STAFF),
    ("events", "GET", "/api/v1/events", None, STAFF),
]


@pytest.fixture(scope="module")
def tokens(api: ApiServer, admin: httpx.Client) -> Iterator[tuple[dict[str, str | None], str]]:
    own = make_run(admin, name="auth-own", workers=16)["id"]
    other = make_run(admin, name="auth-other")["id"]
    tokens: dict[str, str | None] = {
        "anonymous": None,
        "invalid": "stdy_not-a-real-token",
        "admin": ADMIN_TOKEN,
        "operator": make_token(admin, "operator", name="op"),
        "robot": make_token(admin, "robot", own, name="robot-own"),
        "other_robot": make_token(admin, "robot", other, name="robot-other"),
    }
    yield tokens, own


def _call(client: httpx.Client, method: str, path: str, body: object) -> int:
    if path.endswith("/events"):
        with client.stream(method, path) as response:
            return response.status_code
    return client.request(method, path, json=body).status_code


@pytest.mark.parametrize("role", ROLES)
def test_auth_matrix(api: ApiServer, tokens: tuple[dict[str, str | None], str], role: str) -> None:
    by_role, own = tokens
    failures = []
    with api.client(by_role[role]) as client:
        for family, method, template, body, allowed in ROUTES:
            path = template.format(run=own)
            code = _call(client, method, path, body)
            if role in allowed:
                ok = code not in (401, 403)
            elif role in ("anonymous", "invalid"):
                ok = code == 401
            else:
                ok = code == 403
            if not ok:
                failures.append(f"{family} {method} {path}: {code}")
    assert not failures, f"role {role}:\n" + "\n".join(failures)


def test_robot_tokens_never_reach_another_run(
    api: ApiServer, tokens: tuple[dict[str, str | None], str]
) -> None:
    by_role, own = tokens
    with api.client(by_role["other_robot"]) as robot:
        me = robot.get("/api/v1/me").json()
        assert me["role"] == "robot" and me["run_id"] != own
        # another run, and a run that does not exist: 403 either way (nothing learned about other runs)
        for run_id in (own, "does-not-exist"):
            assert robot.get(f"/api/v1/runs/{run_id}").status_code == 403
            assert robot.post(f"/api/v1/runs/{run_id}/workers/register", json={}).status_code == 403
        assert robot.get(f"/api/v1/runs/{me['run_id']}").status_code == 200
        assert robot.post(f"/api/v1/runs/{me['run_id']}/start").status_code == 403


def test_401_details(api: ApiServer) -> None:
    with api.client(None) as client:
        response = client.get("/api/v1/runs")
        assert response.status_code == 401 and response.headers["www-authenticate"] == "Bearer"
        assert client.get("/api/v1/runs", headers={"Authorization": "Basic YTpi"}).status_code == 401
        assert client.get("/api/v1/runs", headers={"Authorization": "Bearer"}).status_code == 401


def test_tokens_are_stored_hashed_and_revocable(api: ApiServer, admin: httpx.Client) -> None:
    created = admin.post("/api/v1/users", json={"name": "temp", "role": "operator"}).json()
    token = created["token"]
    assert token.startswith("stdy_") and len(token) > 40
    assert all("token" not in user for user in admin.get("/api/v1/users").json())
    assert token not in repr(api.sql("SELECT * FROM users"))
    if api.backend == "sqlite":
        assert token.encode() not in api.db_path.read_bytes()
    with api.client(token) as client:
        assert client.get("/api/v1/runs").status_code == 200
        assert admin.delete(f"/api/v1/users/{created['id']}").status_code == 204
        assert client.get("/api/v1/runs").status_code == 401


def test_user_validation(admin: httpx.Client) -> None:
    response = admin.post("/api/v1/users", json={"name": "r", "role": "robot"})
    assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["body", "run_id"]
    response = admin.post("/api/v1/users", json={"name": "r", "role": "robot", "run_id": "missing-run"})
    assert response.status_code == 422 and "missing-run" in response.json()["detail"][0]["msg"]
    response = admin.post("/api/v1/users", json={"name": "o", "role": "operator", "run_id": "x"})
    assert response.status_code == 422
    assert admin.post("/api/v1/users", json={"name": "o", "role": "root"}).status_code == 422
