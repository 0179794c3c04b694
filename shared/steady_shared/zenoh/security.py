"""Zenoh security from one folder: TLS links, user/password authentication and the router's access control.

`--zenoh-security DIR` (or `STEADY_ZENOH_SECURITY=DIR`) points a process at its security folder
(`steady-certs` writes one per role):

- ``ca.pem``: the deployment's CA; every TLS link is verified against it (always required);
- ``cert.pem`` + ``key.pem``: this process's TLS certificate, required to listen (the router);
- ``credentials.txt``: ``user:password``, how a client logs in (a robot gets its own from the api at
  registration instead, see `STEADY_ZENOH_PASSWORD`);
- ``users.txt`` (router only): every ``user:password`` the router accepts; it also names the users the
  access control is built for (`access_control`).

`load_folder` checks every file (present, readable, well-formed PEM, key matching certificate) and
raises `SecurityError` naming the file. Zenoh reads the dictionary and certificates when a session
opens, so a router learns new users only when it restarts.
"""

from __future__ import annotations

import ssl
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from steady_shared.protocol.messages import is_valid_id

CA_FILE = "ca.pem"
CERT_FILE = "cert.pem"
KEY_FILE = "key.pem"
CREDENTIALS_FILE = "credentials.txt"
USERS_FILE = "users.txt"
ROBOTS_FILE = "robots.txt"
"""In the api's folder: the robots' ``user:password`` lines it hands out at registration."""

LEARNER_USER = "learner"
API_USER = "api"

ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
MAX_SECRET_FILE_BYTES = 1 << 20


class SecurityError(ValueError):
    """A security folder or one of its files is missing, unreadable or malformed; the message names it."""


def check_user(user: str) -> str:
    """A Zenoh user name Steady accepts: an id (``[A-Za-z0-9_.-]``, at most 64), which a robot's also is."""
    if not is_valid_id(user):
        raise SecurityError(f"invalid Zenoh user name {user!r}: use letters, digits, '_', '-' or '.'")
    return user


def _read(path: Path) -> str:
    if not path.is_file():
        raise SecurityError(f"{path} is missing (or not a file)")
    try:
        if path.stat().st_size > MAX_SECRET_FILE_BYTES:
            raise SecurityError(f"{path} is larger than {MAX_SECRET_FILE_BYTES} bytes")
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise SecurityError(f"cannot read {path}: {error}") from None


def _check_pem(path: Path, kinds: tuple[str, ...]) -> None:
    text = _read(path)
    if not any(f"-----BEGIN {kind}-----" in text and f"-----END {kind}-----" in text for kind in kinds):
        raise SecurityError(f"{path} is not a PEM file holding a {' or '.join(kinds)}")


def _check_ca(path: Path) -> None:
    _check_pem(path, ("CERTIFICATE",))
    try:
        ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT).load_verify_locations(cafile=str(path))
    except ssl.SSLError as error:
        raise SecurityError(f"{path} is not a valid CA certificate: {error}") from None


def _check_cert_key(cert: Path, key: Path) -> None:
    _check_pem(cert, ("CERTIFICATE",))
    _check_pem(key, ("PRIVATE KEY", "EC PRIVATE KEY", "RSA PRIVATE KEY"))
    try:
        ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER).load_cert_chain(str(cert), str(key))
    except ssl.SSLError as error:
        raise SecurityError(f"{cert} and {key} are not a valid certificate and its key: {error}") from None


def parse_user_lines(path: Path) -> dict[str, str]:
    """``user:password`` per line (blank lines and ``#`` comments skipped); SecurityError naming the
    file and line for a malformed or repeated entry."""
    users: dict[str, str] = {}
    for number, raw in enumerate(_read(path).splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not password:
            raise SecurityError(f"{path} line {number}: expected user:password")
        try:
            check_user(user)
        except SecurityError as error:
            raise SecurityError(f"{path} line {number}: {error}") from None
        if user in users:
            raise SecurityError(f"{path} line {number}: user {user!r} appears twice")
        users[user] = password
    return users


@dataclass(frozen=True)
class SecurityFolder:
    """A checked security folder: paths of its files and the users it names."""

    path: Path
    ca: Path
    cert: Path | None = None
    key: Path | None = None
    credentials: tuple[str, str] | None = field(default=None, repr=False)
    users: dict[str, str] | None = field(default=None, repr=False)
    """The router's users.txt (router folders only)."""


def load_folder(path: str | Path, *, router: bool = False, need_credentials: bool = False) -> SecurityFolder:
    """Check the security folder at `path` and return what it holds. A router needs cert.pem,
    key.pem and users.txt; with `need_credentials` a client needs credentials.txt."""
    folder = Path(path)
    if not folder.is_dir():
        raise SecurityError(f"zenoh security folder {folder} does not exist or is not a folder")
    ca = folder / CA_FILE
    _check_ca(ca)
    cert, key = folder / CERT_FILE, folder / KEY_FILE
    has_cert = cert.exists() or key.exists() or router
    if has_cert:
        _check_cert_key(cert, key)
    credentials = None
    credentials_path = folder / CREDENTIALS_FILE
    if credentials_path.exists() or need_credentials:
        lines = parse_user_lines(credentials_path)
        if len(lines) != 1:
            raise SecurityError(f"{credentials_path} must hold exactly one user:password line")
        credentials = next(iter(lines.items()))
    users = None
    if router:
        users = parse_user_lines(folder / USERS_FILE)
        if not users:
            raise SecurityError(f"{folder / USERS_FILE} names no user")
    return SecurityFolder(
        path=folder,
        ca=ca,
        cert=cert if has_cert else None,
        key=key if has_cert else None,
        credentials=credentials,
        users=users,
    )


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": flows,
        "messages": messages,
        "key_exprs": key_exprs,
    }


def robot_rules(actor_id: str) -> list[dict[str, Any]]:
    """What robot `actor_id` may do through the router, in any run: put its own transitions and
    episodes, hold its own liveliness token, ask its own hello key and the latest weights, and receive
    weights, commands, its own acks and training credit, and the learner's liveliness (never hold
    the learner's token: a robot declaring it would hide a learner restart)."""
    own = f"steady/*/actor/{actor_id}"
    name = f"robot {actor_id}"
    return [
        _rule(f"{name} puts", ["ingress"], ["put"], [f"{own}/transitions", f"{own}/episodes"]),
        _rule(f"{name} alive", ["ingress"], ["liveliness_token"], [f"steady/*/alive/actor/{actor_id}"]),
        _rule(
            f"{name} asks",
            ["ingress"],
            ["query"],
            [f"steady/*/learner/hello/{actor_id}", "steady/*/learner/weights"],
        ),
        _rule(
            f"{name} subscribes",
            ["ingress"],
            ["declare_subscriber"],
            ["steady/*/weights", "steady/*/command", f"{own}/ack", f"{own}/credit"],
        ),
        _rule(
            f"{name} watches the learner",
            ["ingress"],
            ["declare_liveliness_subscriber", "liveliness_query"],
            ["steady/*/alive/learner"],
        ),
        _rule(
            f"{name} sees the learner's token",
            ["egress"],
            ["declare_liveliness_subscriber", "liveliness_query", "liveliness_token"],
            ["steady/*/alive/learner"],
        ),
        _rule(
            f"{name} receives",
            ["egress"],
            ["put"],
            ["steady/*/weights", "steady/*/command", f"{own}/ack", f"{own}/credit"],
        ),
        _rule(
            f"{name} gets answers",
            ["egress"],
            ["reply"],
            [f"steady/*/learner/hello/{actor_id}", "steady/*/learner/weights"],
        ),
        _rule(
            f"{name} learns who listens",
            ["egress"],
            ["declare_subscriber", "declare_queryable"],
            ["steady/**"],
        ),
    ]


def access_control(users: list[str]) -> dict[str, Any]:
    """The router's access_control section for `users`: `learner` may do anything on ``steady/**``;
    `api` may read everything and put only commands; every other user is a robot whose actor id is
    its user name (`robot_rules`). Everything else is denied, including anything from a session
    that logged in as no one."""
    rules = [
        _rule("learner", ["ingress", "egress"], list(ALL_MESSAGES), ["steady/**"]),
        _rule("api puts commands", ["ingress"], ["put"], ["steady/*/command"]),
        _rule(
            "api reads",
            ["ingress"],
            ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
            ["steady/**"],
        ),
        _rule("api receives", ["egress"], list(ALL_MESSAGES), ["steady/**"]),
    ]
    subjects = [{"id": "learner", "usernames": [LEARNER_USER]}, {"id": "api", "usernames": [API_USER]}]
    policies = [
        {"id": "learner", "rules": ["learner"], "subjects": ["learner"]},
        {"id": "api", "rules": ["api puts commands", "api reads", "api receives"], "subjects": ["api"]},
    ]
    for user in users:
        if user in (LEARNER_USER, API_USER):
            continue
        own = robot_rules(check_user(user))
        rules += own
        subjects.append({"id": f"robot {user}", "usernames": [user]})
        policies.append(
            {"id": f"robot {user}", "rules": [r["id"] for r in own], "subjects": [f"robot {user}"]}
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
