"""Operator input to POST /api/v1/runs: a bad body is a 422 naming the field, never a stored row, and a
stored spec that no longer validates never breaks reading runs (item 14)."""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from steady_shared.params import sac as hyperparams

from .conftest import ApiServer, make_run


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


def total(client: httpx.Client) -> int:
    response = client.get("/api/v1/runs")
    assert response.status_code == 200, response.text
    count: int = response.json()["total"]
    return count


def test_use_sde_false_with_gsde_is_a_422_and_the_runs_stay_readable(admin: httpx.Client) -> None:
    before = total(admin)
    body = {"name": "x", "env": "Pendulum-v1", "hyperparams": {"use_sde": False}}
    response = admin.post("/api/v1/runs", json={**body, "exploration": {"name": "gsde"}})
    assert response.status_code == 422, response.text
    (entry,) = response.json()["detail"]
    assert entry["loc"] == ["body", "exploration"]
    assert entry["msg"].startswith(
        "hyperparams.use_sde: false disagrees with the exploration strategy 'gsde'"
    )
    assert total(admin) == before  # nothing was stored
    run = make_run(admin, hyperparams={"use_sde": False}, exploration={"name": "gaussian"})
    assert admin.get(f"/api/v1/runs/{run['id']}").status_code == 200
    implied = admin.post("/api/v1/runs", json=body)  # no strategy: the hyperparameters' (SB3's) gaussian
    assert implied.status_code == 201 and implied.json()["spec"]["exploration"]["name"] == "gaussian"


def test_a_stored_spec_that_no_longer_validates_is_listed_with_its_reason(
    api: ApiServer, admin: httpx.Client
) -> None:
    run = make_run(admin, name="stale", exploration={"name": "gsde"})
    stale = {**run["spec"], "hyperparams": {"use_sde": False}}  # what the old api stored for item 14
    api.sql("UPDATE runs SET spec = :spec WHERE id = :id", spec=json.dumps(stale), id=run["id"])
    listed = admin.get("/api/v1/runs", params={"limit": 1000})
    assert listed.status_code == 200, listed.text
    (item,) = [r for r in listed.json()["items"] if r["id"] == run["id"]]
    assert "use_sde" in item["spec_error"] and item["spec"]["hyperparams"] == {"use_sde": False}
    one = admin.get(f"/api/v1/runs/{run['id']}")
    assert one.status_code == 200 and one.json()["spec_error"] == item["spec_error"]
    started = admin.post(f"/api/v1/runs/{run['id']}/start")
    assert started.status_code == 409 and "no longer validates" in started.json()["detail"], started.text
    assert "stored spec no longer validates" in api.log()
    assert admin.delete(f"/api/v1/runs/{run['id']}").status_code in (204, 409)


KEYS = [*hyperparams.known_keys(), *hyperparams.NOT_APPLICABLE, "lr", ""]
VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=40)
    | st.sampled_from(["lin_7.3e-4", "auto_0.1", "dict(net_arch=[64, 64])", "nn.ReLU", "episode", "1e6"]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=4),
    max_leaves=8,
)
BODIES = st.fixed_dictionaries(
    {"name": st.just("fuzz"), "env": st.just("Pendulum-v1")},
    optional={
        "hyperparams": st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=4) | VALUES,
        "exploration": st.fixed_dictionaries(
            {"name": st.sampled_from(["gsde", "gaussian", "ou", "sde_obs", "brownian"])},
            optional={
                "params": st.dictionaries(st.sampled_from(["sample_freq", "sigma", "x"]), VALUES, max_size=2)
            },
        )
        | VALUES,
        "total_timesteps": VALUES,
        "seed": VALUES,
        "workers": VALUES,
        "eval": VALUES,
    },
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=BODIES)
def test_no_runs_body_gives_a_5xx_and_every_stored_run_reads_back(
    admin: httpx.Client, body: dict[str, Any]
) -> None:
    response = admin.post("/api/v1/runs", json=body)
    assert response.status_code in (201, 422), (response.status_code, response.text, body)
    if response.status_code == 422:
        for entry in response.json()["detail"]:
            assert entry["loc"] and entry["msg"], entry
        return
    run_id = response.json()["id"]
    got = admin.get(f"/api/v1/runs/{run_id}")
    assert got.status_code == 200 and got.json()["spec_error"] is None, got.text
    assert admin.get("/api/v1/runs").status_code == 200
