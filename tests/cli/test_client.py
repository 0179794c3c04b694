"""The client's error messages: FastAPI's error bodies become 'field: reason' lines."""

import pytest
from steady_cli.client import ApiError, api_base, describe_detail


def test_validation_errors_name_field_and_reason() -> None:
    detail = [
        {
            "loc": ["body", "hyperparams", "learning_rat"],
            "msg": "unknown hyperparameter for sac",
            "type": "x",
        },
        {"loc": ["query", "limit"], "msg": "Input should be less than or equal to 500", "type": "y"},
        {"loc": ["path", "run_id"], "msg": "String should match pattern", "type": "z"},
        {"loc": [], "msg": "bad body"},
    ]
    assert describe_detail(detail) == [
        "hyperparams.learning_rat: unknown hyperparameter for sac",
        "query parameter limit: Input should be less than or equal to 500",
        "path parameter run_id: String should match pattern",
        "bad body",
    ]


def test_other_details() -> None:
    assert describe_detail("cannot pause a run in state created") == ["cannot pause a run in state created"]
    assert describe_detail({"message": "illegal transition", "state": "created"}) == [
        "illegal transition (state=created)"
    ]
    assert describe_detail(None) == []
    error = ApiError("POST", "/api/v1/runs/r1/pause", 409, "cannot pause a created run")
    assert error.title == "POST /api/v1/runs/r1/pause: 409 Conflict"
    assert str(error).splitlines() == [error.title, "cannot pause a created run"]


def test_api_base_accepts_both_spellings() -> None:
    assert api_base("http://127.0.0.1:8000/") == "http://127.0.0.1:8000"
    assert api_base("http://127.0.0.1:8000/api/v1") == "http://127.0.0.1:8000"
    with pytest.raises(ValueError, match="must start with http"):
        api_base("127.0.0.1:8000")
