"""Property-based tests from the api's own OpenAPI schema (schemathesis on hypothesis): generated
requests, valid and invalid, against the real server. No 5xx, every status code and response body as
documented, invalid input refused. Examples are bounded so the suite stays fast."""

from __future__ import annotations

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi import checks
from steady_api.app import create_app
from steady_api.settings import ApiSettings

from .conftest import ADMIN_TOKEN, ApiServer


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


CHECKS = [
    checks.status_code_conformance,
    checks.content_type_conformance,
    checks.response_schema_conformance,
    checks.negative_data_rejection,
]


def _schema() -> schemathesis.BaseSchema:
    """The schema the app serves at /openapi.json, built without a server (the app factory builds
    nothing until its lifespan runs); the test then calls the real server."""
    loaded = schemathesis.openapi.from_dict(create_app(ApiSettings()).openapi())
    return loaded.exclude(path_regex=r".*/events$")  # event streams never end by themselves


schema = _schema()


@pytest.fixture(scope="module", autouse=True)
def a_run(api: ApiServer) -> None:
    """One run to aim at, so that some generated requests find something."""
    with httpx.Client(base_url=api.url, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}) as client:
        client.post("/api/v1/runs", json={"name": "schema", "env": "Pendulum-v1"}).raise_for_status()


@schema.parametrize()
@settings(
    max_examples=8,
    deadline=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
        HealthCheck.function_scoped_fixture,
    ],
    derandomize=True,
    database=None,
)
def test_api_conforms_to_its_schema(case: schemathesis.Case, api: ApiServer) -> None:
    response = case.call(base_url=api.url, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}, timeout=10)
    assert response.status_code < 500, response.text
    case.validate_response(response, checks=CHECKS)
