"""Zenoh secured by one setting: the security folders steady-certs writes, their checks, and a real
router on loopback enforcing TLS, user/password login and Steady's access control."""

from __future__ import annotations

import argparse
import json
import re
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from steady_shared.ports import free_port
from steady_shared.protocol.keys import Keys
from steady_shared.zenoh.certs import generate, main
from steady_shared.zenoh.security import SecurityError, load_folder, parse_user_lines
from steady_shared.zenoh.session import (
    ZenohSettings,
    add_zenoh_arguments,
    open_session,
    zenoh_settings_from_args,
)

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="steady-certs needs openssl")

KEYS = Keys("run-1")
SETTLE_S = 0.5
"""Time for declarations to reach the router (loopback: a few ms) before a put is judged."""
WAIT_S = 2.0
"""How long a receiver waits for what must (or must not) arrive."""


@pytest.fixture(scope="module")
def secrets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("secrets")
    generate(out, robots=2, router_names=("127.0.0.1", "localhost"))
    return out


def copy_folder(secrets: Path, role: str, tmp_path: Path) -> Path:
    folder = tmp_path / role
    shutil.copytree(secrets / role, folder)
    return folder


# -- the folders and their checks ------------------------------------------------------------
@pytest.mark.process
def test_steady_certs_writes_every_role_with_private_files_closed(secrets: Path) -> None:
    users = parse_user_lines(secrets / "router" / "users.txt")
    assert sorted(users) == ["api", "eval-0", "learner", "worker-0", "worker-1"]
    assert parse_user_lines(secrets / "api" / "robots.txt") == {
        u: p for u, p in users.items() if u not in ("api", "learner")
    }
    for secret in ("router/key.pem", "router/users.txt", "api/robots.txt", "learner/credentials.txt"):
        assert (secrets / secret).stat().st_mode & 0o077 == 0, secret
    assert load_folder(secrets / "router", router=True).users == users
    assert load_folder(secrets / "learner", need_credentials=True).credentials == (
        "learner",
        users["learner"],
    )
    assert load_folder(secrets / "robot").credentials is None


@pytest.mark.process
def test_steady_certs_refuses_a_folder_that_has_a_ca(secrets: Path) -> None:
    assert main([str(secrets)]) == 2


@pytest.mark.process
@pytest.mark.parametrize(
    ("role", "damage", "named"),
    [
        ("robot", lambda f: (f / "ca.pem").unlink(), "ca.pem is missing"),
        ("robot", lambda f: (f / "ca.pem").write_text("not a certificate"), "ca.pem is not a PEM file"),
        (
            "robot",
            lambda f: (f / "ca.pem").write_text(
                "-----BEGIN CERTIFICATE-----\nAAAA\n-----END CERTIFICATE-----\n"
            ),
            "ca.pem is not a valid CA certificate",
        ),
        ("router", lambda f: (f / "key.pem").unlink(), "key.pem is missing"),
        ("router", lambda f: shutil.copyfile(f / "ca.pem", f / "cert.pem"), "are not a valid certificate"),
        (
            "router",
            lambda f: (f / "users.txt").write_text("api\n"),
            "users.txt line 1: expected user:password",
        ),
        (
            "router",
            lambda f: (f / "users.txt").write_text("a:1\na:2\n"),
            "users.txt line 2: user 'a' appears twice",
        ),
        ("router", lambda f: (f / "users.txt").write_text("../x:1\n"), "invalid Zenoh user name"),
        ("learner", lambda f: (f / "credentials.txt").unlink(), "credentials.txt is missing and no user"),
        ("learner", lambda f: (f / "credentials.txt").write_text("a:1\nb:2\n"), "exactly one user:password"),
    ],
)
def test_a_damaged_folder_is_refused_naming_the_file(
    secrets: Path, tmp_path: Path, role: str, damage: Callable[[Path], object], named: str
) -> None:
    folder = copy_folder(secrets, role, tmp_path)
    damage(folder)
    mode = "router" if role == "router" else "client"
    with pytest.raises(SecurityError, match=re.escape(named)):
        ZenohSettings(mode=mode, connect=("tcp/127.0.0.1:1",), security=str(folder)).to_config()


@pytest.mark.process
def test_an_unreadable_file_is_refused_naming_it(secrets: Path, tmp_path: Path) -> None:
    folder = copy_folder(secrets, "learner", tmp_path)
    (folder / "credentials.txt").unlink()
    (folder / "credentials.txt").mkdir()  # unreadable as a file, whoever runs the test (root too)
    with pytest.raises(SecurityError, match=re.escape("credentials.txt is missing")):
        load_folder(folder, need_credentials=True)
    with pytest.raises(SecurityError, match="does not exist"):
        load_folder(tmp_path / "nowhere")


@pytest.mark.process
def test_security_refuses_peer_mode_and_other_transports(secrets: Path) -> None:
    with pytest.raises(ValueError, match="client mode"):
        ZenohSettings(mode="peer", security=str(secrets / "learner"))
    with pytest.raises(ValueError, match="must be tcp/ or tls/"):
        ZenohSettings(mode="client", connect=("udp/127.0.0.1:1",), security=str(secrets / "learner"))
    with pytest.raises(ValueError, match="needs a security folder"):
        ZenohSettings(mode="client", user="worker-0")


@pytest.mark.process
def test_one_setting_turns_on_tls_login_and_access_control(
    secrets: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def get(config: zenoh.Config, key: str) -> object:
        return json.loads(config.get_json(key))

    router = ZenohSettings(mode="router", listen=("tcp/0.0.0.0:7447",), security=str(secrets / "router"))
    config = router.to_config()
    assert get(config, "listen/endpoints") == ["tls/0.0.0.0:7447"]
    assert get(config, "transport/link/protocols") == ["tls"]
    assert get(config, "transport/link/tls/listen_certificate") == str(secrets / "router" / "cert.pem")
    assert get(config, "transport/auth/usrpwd/dictionary_file") == str(secrets / "router" / "users.txt")
    acl = get(config, "access_control")
    assert isinstance(acl, dict) and acl["enabled"] is True and acl["default_permission"] == "deny"

    monkeypatch.setenv("STEADY_ZENOH_SECURITY", str(secrets / "robot"))
    monkeypatch.setenv("STEADY_ZENOH_USER", "worker-1")
    monkeypatch.setenv("STEADY_ZENOH_PASSWORD", "s3cret")
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    robot = zenoh_settings_from_args(
        parser.parse_args(["--zenoh-mode", "client", "--zenoh-connect", "tcp/h:1"])
    )
    assert (robot.security, robot.user, robot.password) == (str(secrets / "robot"), "worker-1", "s3cret")
    assert "s3cret" not in repr(robot)
    config = robot.to_config()
    assert get(config, "connect/endpoints") == ["tls/h:1"]
    assert get(config, "transport/auth/usrpwd/user") == "worker-1"
    assert get(config, "transport/link/tls/root_ca_certificate") == str(secrets / "robot" / "ca.pem")


# -- a real router on loopback -----------------------------------------------------------------
class Inbox:
    """What one subscriber received, with a bounded wait."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self._lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.keys.append(str(sample.key_expr))

    def wait_for(self, key: str, timeout_s: float = WAIT_S) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if key in self.keys:
                    return True
            time.sleep(0.02)
        return False


class Secured:
    """A secured steady-router on loopback and the sessions a test opens through it."""

    def __init__(self, secrets: Path) -> None:
        self.secrets = secrets
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.sessions: list[zenoh.Session] = []
        self.passwords = parse_user_lines(secrets / "router" / "users.txt")
        self.refused_config = secrets.parent / "refused-client.json5"
        self.refused_config.write_text("{ connect: { timeout_ms: 2000 } }")
        self.router = self._open(
            ZenohSettings(mode="router", listen=(self.endpoint,), security=str(secrets / "router"))
        )

    def _open(self, settings: ZenohSettings) -> zenoh.Session:
        session = open_session(settings)
        self.sessions.append(session)
        return session

    def client(
        self, role: str, user: str | None = None, password: str | None = None, *, refused: bool = False
    ) -> zenoh.Session:
        """A client session of `role`; `refused`: one the router is expected to refuse, which gives
        up after one 2 s try instead of retrying for CLIENT_CONNECT_TIMEOUT_MS (15 s)."""
        if user is not None and password is None:
            password = self.passwords[user]
        return self._open(
            ZenohSettings(
                mode="client",
                connect=(self.endpoint,),
                security=str(self.secrets / role),
                user=user,
                password=password,
                config_file=str(self.refused_config) if refused else None,
            )
        )

    def close(self) -> None:
        for session in reversed(self.sessions):
            session.close()


@pytest.fixture
def secured(secrets: Path) -> Iterator[Secured]:
    net = Secured(secrets)
    try:
        yield net
    finally:
        net.close()


def learner_inboxes(secured: Secured) -> tuple[Inbox, Inbox]:
    learner = secured.client("learner")
    transitions, commands = Inbox(), Inbox()
    learner.declare_subscriber(KEYS.transitions_any(), transitions)
    learner.declare_subscriber(KEYS.commands(), commands)
    return transitions, commands


@pytest.mark.process
def test_a_session_without_credentials_cannot_inject_transitions_or_an_estop(
    secured: Secured, tmp_path: Path
) -> None:
    transitions, commands = learner_inboxes(secured)
    anonymous = zenoh.Config()
    anonymous.insert_json5("mode", '"client"')
    anonymous.insert_json5("scouting/multicast/enabled", "false")
    anonymous.insert_json5("connect/endpoints", json.dumps([secured.endpoint.replace("tcp/", "tls/")]))
    anonymous.insert_json5(
        "transport/link/tls/root_ca_certificate", json.dumps(str(secured.secrets / "robot/ca.pem"))
    )
    with pytest.raises(zenoh.ZError):  # TLS with the right CA but no login: the router closes the link
        zenoh.open(anonymous)
    plain = zenoh.Config()
    plain.insert_json5("mode", '"client"')
    plain.insert_json5("scouting/multicast/enabled", "false")
    plain.insert_json5("connect/endpoints", json.dumps([secured.endpoint]))
    with pytest.raises(zenoh.ZError):  # plain TCP to the TLS port
        zenoh.open(plain)
    with pytest.raises(zenoh.ZError):  # a robot user with a wrong password
        secured.client("robot", user="worker-0", password="guessed", refused=True)
    other_ca = tmp_path / "other"
    generate(other_ca, robots=1, router_names=("127.0.0.1",))
    with pytest.raises(zenoh.ZError):  # right password, but the router's certificate is not this CA's
        open_session(
            ZenohSettings(
                mode="client",
                connect=(secured.endpoint,),
                security=str(other_ca / "robot"),
                user="worker-0",
                password=secured.passwords["worker-0"],
                config_file=str(secured.refused_config),
            )
        )
    # the learner's session is up and would have received them: the api's estop arrives
    api = secured.client("api")
    time.sleep(SETTLE_S)
    api.put(KEYS.commands(), b"estop")
    assert commands.wait_for(KEYS.commands())
    assert transitions.keys == []


@pytest.mark.process
def test_a_robot_writes_only_its_own_actor_keys_and_never_commands_or_weights(secured: Secured) -> None:
    transitions, commands = learner_inboxes(secured)
    api = secured.client("api")
    weights = Inbox()
    api.declare_subscriber(KEYS.weights(), weights)
    robot = secured.client("robot", user="worker-0")
    time.sleep(SETTLE_S)
    robot.put(KEYS.transitions("worker-1"), b"forged")
    robot.put(KEYS.commands(), b"estop")
    robot.put(KEYS.weights(), b"forged")
    robot.put(KEYS.transitions("worker-0"), b"own")
    assert transitions.wait_for(KEYS.transitions("worker-0"))
    time.sleep(SETTLE_S)  # the forged puts went first on the same link: had they passed, they are here
    assert transitions.keys == [KEYS.transitions("worker-0")]
    assert commands.keys == [] and weights.keys == []


@pytest.mark.process
def test_a_robot_receives_weights_and_commands_but_not_another_robots_stream(secured: Secured) -> None:
    learner = secured.client("learner")
    robot = secured.client("robot", user="worker-0")
    got, spied = Inbox(), Inbox()
    robot.declare_subscriber(KEYS.weights(), got)
    robot.declare_subscriber(KEYS.commands(), got)
    robot.declare_subscriber(KEYS.transitions_any(), spied)  # another robot's data: denied
    other = secured.client("robot", user="worker-1")
    time.sleep(SETTLE_S)
    other.put(KEYS.transitions("worker-1"), b"x")
    learner.put(KEYS.weights(), b"w")
    learner.put(KEYS.commands(), b"stop")
    assert got.wait_for(KEYS.weights()) and got.wait_for(KEYS.commands())
    assert spied.keys == []


def _answers(session: zenoh.Session, key: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, payload=b"hello", timeout=WAIT_S) if r.ok]


@pytest.mark.process
def test_a_robot_asks_only_its_own_hello_key(secured: Secured) -> None:
    """Issue 15: worker-0's login asked the shared hello key with worker-1's id and reset its stream.
    Now each robot may ask only steady/<run>/learner/hello/<its own id>."""
    learner = secured.client("learner")

    def answer(query: zenoh.Query) -> None:
        query.reply(query.key_expr, b"answer " + str(query.key_expr).encode())

    learner.declare_queryable(KEYS.hello(), answer)
    learner.declare_queryable(KEYS.hello_any(), answer)
    robot = secured.client("robot", user="worker-0")
    time.sleep(SETTLE_S)
    assert _answers(robot, KEYS.hello_from("worker-0")) == [f"answer {KEYS.hello_from('worker-0')}".encode()]
    assert _answers(robot, KEYS.hello_from("worker-1")) == []  # another robot's key: denied
    assert _answers(robot, KEYS.hello()) == []  # the shared key of older actors: denied
    assert _answers(robot, f"{KEYS.hello()}/*") == []
    api = secured.client("api")  # the learner still answers everyone it should
    assert _answers(api, KEYS.hello_from("worker-1"))


@pytest.mark.process
def test_only_the_learner_holds_the_learners_liveliness_token(secured: Secured) -> None:
    """Issue 15: a robot declaring steady/<run>/alive/learner hid a learner restart from everyone."""
    api = secured.client("api")
    seen = Inbox()
    api.liveliness().declare_subscriber(KEYS.learner_alive(), seen, history=True)
    robot = secured.client("robot", user="worker-0")
    robot.liveliness().declare_token(KEYS.learner_alive())
    time.sleep(SETTLE_S)
    assert not seen.wait_for(KEYS.learner_alive(), timeout_s=WAIT_S)
    watcher = Inbox()  # the robot itself still sees the real learner's token
    robot.liveliness().declare_subscriber(KEYS.learner_alive(), watcher, history=True)
    learner = secured.client("learner")
    learner.liveliness().declare_token(KEYS.learner_alive())
    assert seen.wait_for(KEYS.learner_alive()) and watcher.wait_for(KEYS.learner_alive())
