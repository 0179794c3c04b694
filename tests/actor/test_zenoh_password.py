"""steady-actor adopts the Zenoh password of its Assignment into its own environment, never argv."""

from __future__ import annotations

import os

import pytest
from steady_actor.register import RegistrationError, adopt_zenoh_password
from steady_shared.zenoh.session import PASSWORD_ENV


def test_the_assignments_password_becomes_this_processes_zenoh_password(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(PASSWORD_ENV, raising=False)
    adopt_zenoh_password({"zenoh": {"user": None, "password": None}})
    assert PASSWORD_ENV not in os.environ
    adopt_zenoh_password({"zenoh": {"user": "worker-0", "password": "pw-1"}})
    assert os.environ[PASSWORD_ENV] == "pw-1"


@pytest.mark.parametrize("password", ["", "a:b", "line\nbreak", 7])
def test_an_unusable_password_is_refused(password: object, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(PASSWORD_ENV, raising=False)
    with pytest.raises(RegistrationError, match="Zenoh password"):
        adopt_zenoh_password({"zenoh": {"user": "worker-0", "password": password}})
