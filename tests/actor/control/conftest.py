"""The Zenoh session the control-loop tests give their loops (unconnected, loopback only)."""

from collections.abc import Iterator

import pytest
import zenoh
from steady_shared.zenoh.session import ZenohSettings, open_session


@pytest.fixture
def session() -> Iterator[zenoh.Session]:
    session = open_session(ZenohSettings(listen=("tcp/127.0.0.1:0",)))
    try:
        yield session
    finally:
        session.close()
