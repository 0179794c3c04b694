"""Fixtures for every test package."""

from __future__ import annotations

import _posixsubprocess
import os
import platform
import subprocess
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Any

import pytest
from _pytest.mark.expression import Expression

ZENOH_CREDENTIAL_ENV = ("STEADY_ZENOH_PASSWORD", "STEADY_ZENOH_USER", "STEADY_ZENOH_SECURITY")
"""Where a process finds its Zenoh login: an actor adopts the password the api hands out by putting it
into its own environment (`steady_actor.register.adopt_zenoh_password`)."""


@pytest.fixture(autouse=True, scope="session")
def sb3_logs_in_the_session_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """SB3's `learn()` without a logger of its own (the reference models of the parity tests) makes a
    folder `$TMPDIR/SB3-<date>` each time, with nothing in it: over a thousand per suite, never removed.
    `SB3_LOGDIR` sends them all to one folder under pytest's own temporary root, which pytest rotates."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-logs")))
        yield


@pytest.fixture(autouse=True)
def isolated_zenoh_credentials() -> Iterator[None]:
    """Each test starts without Zenoh credentials in this process's environment and leaves none
    behind: code under test that adopts a password must not hand it to the processes a later test
    (or a module fixture) starts, since a learner given another login is refused by a secured router.
    (monkeypatch.delenv of an absent name records nothing, so a value set by the test itself would
    outlive it; hence by hand: afterwards only what the shell gave comes back.)"""
    given = {name: os.environ.pop(name) for name in ZENOH_CREDENTIAL_ENV if name in os.environ}
    yield
    for name in ZENOH_CREDENTIAL_ENV:
        os.environ.pop(name, None)
    os.environ.update(given)


# --- Test tiers -------------------------------------------------------------------------------------
# `make check` runs `pytest -m "not process"`: every test that runs in this process alone. A test that
# starts a real process (a learner, an actor, a router, `python -c`, a uvicorn api, chromium, a
# PostgreSQL server) carries `pytest.mark.process` and runs only in the full suite (`make test`).
# Most get it here, by where they live or by the fixtures they use; a test that starts one itself
# takes `@pytest.mark.process`. A run that deselects `process` tests refuses every attempt to start a
# process from an unmarked test (setup, call and teardown), and fails that test naming the marker, so
# a missing mark cannot go unnoticed by `make check`.

TESTS = Path(__file__).parent
platform.processor()  # runs `uname -p` once and keeps it: SB3's save asks it (system info in the zip)
PROCESS_FOLDERS = frozenset({"integration"})
"""Folders under tests/ whose every test starts real processes."""
PROCESS_FIXTURES = frozenset({"api", "shared_api", "postgres_cluster", "processes"})
"""Fixtures that start real processes (the api servers of tests/api and tests/cli, the PostgreSQL
server, the learners and actors of tests/integration): a test that uses one, even indirectly, is
marked."""
PROCESS_PARAMS = frozenset({"postgresql"})
"""Parameter values that start a process when their fixture runs (`database_url[postgresql]` starts
the session's PostgreSQL server from inside the fixture)."""


def starts_processes(item: pytest.Item) -> bool:
    if item.path.is_relative_to(TESTS) and item.path.relative_to(TESTS).parts[0] in PROCESS_FOLDERS:
        return True
    if PROCESS_FIXTURES.intersection(getattr(item, "fixturenames", ())):
        return True
    callspec = getattr(item, "callspec", None)
    return callspec is not None and any(
        isinstance(value, str) and value in PROCESS_PARAMS for value in callspec.params.values()
    )


def module_fixtures(item: pytest.Item) -> bool:
    """Whether the test uses a fixture built once per module or class (an api server, a browser)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs[-1].scope in ("module", "class") for defs in info.name2fixturedefs.values() if defs)


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by marker, and before xdist reads the groups
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("process") is None and starts_processes(item):
            item.add_marker(pytest.mark.process)
        # `make test` runs `pytest -n ... --dist loadgroup` (pytest-xdist): each test goes to whichever
        # worker is free, except that a module's tests that share a module fixture stay on one worker,
        # which builds that fixture once.
        if module_fixtures(item):
            module = getattr(item, "module", None)
            item.add_marker(pytest.mark.xdist_group(module.__name__ if module else item.nodeid))


def excludes_processes(config: pytest.Config) -> bool:
    """Whether `-m` deselects a test marked only `process` and keeps an unmarked one."""
    expression = config.getoption("markexpr")
    if not expression:
        return False
    compiled = Expression.compile(expression)
    return not compiled.evaluate(lambda name, **_: name == "process") and compiled.evaluate(
        lambda name, **_: False
    )


class ProcessStartRefused(RuntimeError):
    pass


class SpawnGuard:
    """While installed, every way this interpreter starts a process raises `ProcessStartRefused`:
    subprocess (and so asyncio, selenium's chromedriver, the PostgreSQL helpers) through its own
    reference to `_posixsubprocess.fork_exec` or through `os.posix_spawn`, multiprocessing's spawn and
    forkserver through `_posixsubprocess.fork_exec`, fork, `os.system` and pty through `os`. Attempts
    are recorded, so a test that swallows the error still fails."""

    TARGETS: tuple[tuple[Any, str], ...] = (
        (subprocess, "_fork_exec"),
        (_posixsubprocess, "fork_exec"),
        (os, "fork"),
        (os, "forkpty"),
        (os, "posix_spawn"),
        (os, "posix_spawnp"),
        (os, "system"),
    )

    def __init__(self, nodeid: str) -> None:
        self.nodeid = nodeid
        self.attempts: list[str] = []
        self.saved: list[tuple[Any, str, Any]] = []

    def refuse(self, what: str) -> Callable[..., Any]:
        def refused(*args: Any, **kwargs: Any) -> Any:
            self.attempts.append(what)
            raise ProcessStartRefused(self.message())

        return refused

    def message(self) -> str:
        return (
            f"{self.nodeid} tried to start a process ({', '.join(self.attempts)}) in a run without "
            "`process` tests (`make check`, `pytest -m 'not process'`): give it "
            "`@pytest.mark.process` (see tests/conftest.py) so that it runs in `make test`"
        )

    def __enter__(self) -> SpawnGuard:
        for owner, name in self.TARGETS:
            if hasattr(owner, name):
                self.saved.append((owner, name, getattr(owner, name)))
                setattr(owner, name, self.refuse(f"{owner.__name__}.{name}"))
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, name, original in reversed(self.saved):
            setattr(owner, name, original)
        self.saved.clear()


def guarded(item: pytest.Item) -> Generator[None, object, object]:
    if item.get_closest_marker("process") is not None or not excludes_processes(item.config):
        return (yield)
    with SpawnGuard(item.nodeid) as guard:
        result = yield
    if guard.attempts:
        raise ProcessStartRefused(guard.message())
    return result


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Generator[None, object, object]:
    return (yield from guarded(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Generator[None, object, object]:
    return (yield from guarded(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item) -> Generator[None, object, object]:
    return (yield from guarded(item))
