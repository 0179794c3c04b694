"""Opening Zenoh sessions the same way in every Steady process.

Every process (actor, learner, launcher) builds a `ZenohSettings` from its command line and opens its
session with `open_session`. Multicast scouting is off unless asked for: Steady peers find each other
through explicit endpoints (loopback for the local launcher, a router in compose), which keeps tests and
robots from discovering strangers on the lab network.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field

import zenoh

from steady_shared.zenoh.security import (
    CREDENTIALS_FILE,
    SecurityError,
    SecurityFolder,
    access_control,
    load_folder,
)

MODES = ("peer", "client", "router")

PASSWORD_ENV = "STEADY_ZENOH_PASSWORD"
"""A client's Zenoh password (never a flag: flags show in `ps`); the api hands a robot its own."""

PEER_DEFAULT_LISTEN = "tcp/127.0.0.1:0"
"""Where a peer without --zenoh-listen listens: loopback, a free port (Zenoh's own default is every
interface, tcp/[::]:0, which would expose an unsecured peer to the network)."""
ROUTER_DEFAULT_LISTEN = "tcp/[::]:7447"
"""Zenoh's default for a router without listen endpoints (steady-router's own default is
tcp/0.0.0.0:7447)."""
CLIENT_CONNECT_TIMEOUT_MS = 15_000
"""How long a client's `open` keeps trying its router (retrying as CONNECT_RETRY says)."""
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}
"""How often a session tries its connect endpoints again while they refuse (at start, and after a
lost link). Zenoh's default, 1 s doubling up to 4 s, kept every worker of a run started beside its
learner waiting 0.5-4 s after the learner was up (measured: issue 17); a refused TCP connect twice a
second costs nothing."""

BLOCK_WAIT_KEY = "transport/link/tx/queue/congestion_control/block/wait_before_close"
ZENOH_BLOCK_WAIT_US = 5_000_000
"""Zenoh's own default for BLOCK_WAIT_KEY: a put that finds no room for 5 s closes the whole link and
loses what is in flight on it (docs/benchmarks.md section 3)."""
BLOCK_WAIT_US = 30_000_000
"""Steady's value: a receiver busy for 5-30 s (a model build, a checkpoint on a loaded machine) slows
the senders instead of cutting their link. Dead peers are still found by the lease (10 s)."""


@dataclass(frozen=True)
class ZenohSettings:
    """Where a process's Zenoh session listens and connects."""

    mode: str = "peer"
    """Zenoh mode: peer (default), client (through a router) or router."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on, such as tcp/127.0.0.1:7447."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to, such as tcp/127.0.0.1:7447 or tcp/router:7447."""
    multicast_scouting: bool = False
    """Discover peers by UDP multicast. Off by default: endpoints are explicit."""
    config_file: str | None = None
    """A json5 Zenoh config file (TLS, access control...); the fields above override it."""
    max_message_bytes: int | None = None
    """Largest message this session receives (Zenoh's transport/link/rx/max_message_size; Zenoh drops
    larger ones before they are reassembled). None: Zenoh's default (1 GiB)."""
    security: str | None = None
    """A security folder (steady_shared.zenoh.security): TLS links verified against its ca.pem, user/password
    login, and for a router its users and access control. tcp/ endpoints become tls/ ones."""
    user: str | None = None
    """Zenoh user to log in as (with security); default: the folder's credentials.txt."""
    password: str | None = field(default=None, repr=False)
    """The user's password (with security); default: the folder's credentials.txt."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        for endpoint in (*self.listen, *self.connect):
            if "/" not in endpoint:
                raise ValueError(f"zenoh endpoint {endpoint!r} must look like tcp/HOST:PORT")
        if self.max_message_bytes is not None and self.max_message_bytes < 1:
            raise ValueError(f"max_message_bytes must be >= 1, got {self.max_message_bytes}")
        if self.security is not None:
            if self.mode == "peer":
                raise ValueError(
                    "with zenoh security, use client mode through a steady-router (or router mode): "
                    "peers would link to each other directly, past the router's access control"
                )
            for endpoint in (*self.listen, *self.connect):
                if endpoint.split("/", 1)[0] not in ("tcp", "tls"):
                    raise ValueError(f"with zenoh security, endpoint {endpoint!r} must be tcp/ or tls/")
            self._login()  # a bad folder is refused here, where each command reports its flags' errors
        elif self.user is not None or self.password is not None:
            raise ValueError("a zenoh user or password needs a security folder (--zenoh-security)")

    def _login(self) -> tuple[SecurityFolder, str | None, str | None]:
        """The checked security folder and the user and password this session logs in with."""
        assert self.security is not None
        folder = load_folder(self.security, router=self.mode == "router")
        user, password = folder.credentials or (None, None)
        user, password = self.user or user, self.password or password
        if self.mode != "router" and (not user or not password):
            raise SecurityError(
                f"no zenoh login: {folder.path / CREDENTIALS_FILE} is missing and no "
                f"{'password' if user else 'user and password'} was given "
                f"(--zenoh-user or STEADY_ZENOH_USER, {PASSWORD_ENV}; a robot gets both from the api)"
            )
        return folder, user, password

    def _secure(self, config: zenoh.Config) -> None:
        folder, user, password = self._login()
        config.insert_json5("transport/link/protocols", json.dumps(["tls"]))
        config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(folder.ca)))
        if folder.cert is not None and folder.key is not None:
            config.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(folder.cert)))
            config.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(folder.key)))
        if user and password:
            config.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
            config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        if folder.users is not None:
            config.insert_json5(
                "transport/auth/usrpwd/dictionary_file", json.dumps(str(folder.path / "users.txt"))
            )
            config.insert_json5("access_control", json.dumps(access_control(list(folder.users))))

    def _connect_retry(self, config: zenoh.Config) -> None:
        """Connect endpoints are tried again every CONNECT_RETRY; a client keeps trying its router
        for up to CLIENT_CONNECT_TIMEOUT_MS before `open` fails (Zenoh's client default is one
        attempt: a router that is still starting, restarting or briefly refusing would end the
        process at once). A config file's own retry and timeout win."""
        connect = json.loads(config.get_json("connect"))
        connect["retry"] = connect.get("retry") or CONNECT_RETRY
        if self.mode == "client" and connect.get("timeout_ms") is None:
            connect["timeout_ms"] = CLIENT_CONNECT_TIMEOUT_MS
        config.insert_json5("connect", json.dumps(connect))

    def listening(self) -> tuple[str, ...]:
        """The endpoints this session listens on: its own, else a peer's loopback default (Zenoh's own
        would be every interface), a router's Zenoh default (every interface), none for a client."""
        if self.listen:
            return self.listen
        return {"peer": (PEER_DEFAULT_LISTEN,), "router": (ROUTER_DEFAULT_LISTEN,)}.get(self.mode, ())

    def exposed(self) -> list[str]:
        """Endpoints listened on beyond loopback without security (none with a config file, which may
        secure the links its own way)."""
        if self.security is not None or self.config_file:
            return []
        return [endpoint for endpoint in self.listening() if not loopback(endpoint)]

    def describe(self) -> str:
        """Where this session looks for the others, for a person: "zenoh client of tcp/..."."""
        parts = [f"zenoh {self.mode}"]
        if self.connect:
            parts.append("connecting to " + ", ".join(self.endpoints(self.connect)))
        if self.listening():
            parts.append("listening on " + ", ".join(self.endpoints(self.listening())))
        return " ".join(parts)

    def endpoints(self, endpoints: tuple[str, ...]) -> list[str]:
        """`endpoints` as this session uses them: tcp/ becomes tls/ with security on."""
        if self.security is None:
            return list(endpoints)
        return ["tls/" + e.split("/", 1)[1] if e.startswith("tcp/") else e for e in endpoints]

    def to_config(self) -> zenoh.Config:
        """The Zenoh configuration these settings describe."""
        config = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.listen or (self.mode == "peer" and not self.config_file):
            config.insert_json5("listen/endpoints", json.dumps(self.endpoints(self.listening())))
        if self.connect:
            config.insert_json5("connect/endpoints", json.dumps(self.endpoints(self.connect)))
            self._connect_retry(config)
        if self.security is not None:
            self._secure(config)
        if self.max_message_bytes is not None:
            config.insert_json5("transport/link/rx/max_message_size", json.dumps(self.max_message_bytes))
        if (
            json.loads(config.get_json(BLOCK_WAIT_KEY)) == ZENOH_BLOCK_WAIT_US
        ):  # a config file's own value wins
            config.insert_json5(BLOCK_WAIT_KEY, json.dumps(BLOCK_WAIT_US))
        return config


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a Zenoh session. The caller must close it (`with` or `.close()`): sessions left open can
    hang the interpreter at exit, and they are not fork-safe (start child processes with spawn).
    Zenoh's own warnings and errors (a link it closed, for one) go to stderr unless RUST_LOG says
    otherwise."""
    zenoh.init_log_from_env_or("warn")
    warn_if_exposed(settings)
    return zenoh.open(settings.to_config())


def close_session(session: zenoh.Session) -> None:
    """Close `session`; a close that times out (a router frozen or cut off, Zenoh's close.rs) is said on
    stderr instead of raised, so the process still exits with its own result and summary."""
    try:
        session.close()
    except zenoh.ZError as error:
        print(
            f"warning: closing the zenoh session failed ({error}); exiting anyway",
            file=sys.stderr,
            flush=True,
        )


def loopback_host(host: str) -> bool:
    """`host` (a name or address, IPv6 in brackets or not) is this machine's loopback."""
    host = host.strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


def loopback(endpoint: str) -> bool:
    """`endpoint` (PROTO/HOST:PORT, or a unix socket) is reachable from this machine only."""
    protocol, _, address = endpoint.partition("/")
    if protocol.startswith("unix"):
        return True
    return loopback_host(address.rsplit(":", 1)[0].split("#", 1)[0])


_WARNED: set[str] = set()


def warn_if_exposed(settings: ZenohSettings) -> None:
    """One warning on stderr per exposed endpoint and process: without security anyone who reaches it
    can read the run and drive its robots."""
    for endpoint in settings.exposed():
        if endpoint in _WARNED:
            continue
        _WARNED.add(endpoint)
        print(
            f"warning: zenoh listens on {endpoint} without --zenoh-security: anyone who reaches this port "
            "can read the run's transitions and weights, publish weights and commands, and drive the "
            "robots (no login, no encryption). Bind tcp/127.0.0.1 or use the secured deployment "
            "(docs/deployment.md).",
            file=sys.stderr,
            flush=True,
        )


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the --zenoh-* flags every Steady command shares."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--zenoh-mode", default="peer", choices=MODES, help="Zenoh session mode.")
    group.add_argument(
        "--zenoh-listen", action="append", default=[], metavar="ENDPOINT", help="Endpoint to listen on."
    )
    group.add_argument(
        "--zenoh-connect", action="append", default=[], metavar="ENDPOINT", help="Endpoint to connect to."
    )
    group.add_argument(
        "--zenoh-multicast-scouting", action="store_true", help="Discover peers by UDP multicast."
    )
    group.add_argument("--zenoh-config", default=None, metavar="FILE", help="A json5 Zenoh config file.")
    group.add_argument(
        "--zenoh-security",
        default=os.environ.get("STEADY_ZENOH_SECURITY") or None,
        metavar="DIR",
        help="Security folder (ca.pem, credentials.txt; see steady-certs): TLS, login and the router's "
        "access control (default $STEADY_ZENOH_SECURITY). The password may come from $STEADY_ZENOH_PASSWORD.",
    )
    group.add_argument(
        "--zenoh-user",
        default=os.environ.get("STEADY_ZENOH_USER") or None,
        metavar="USER",
        help="Zenoh user with --zenoh-security (default $STEADY_ZENOH_USER, else credentials.txt).",
    )


def zenoh_settings_from_args(args: argparse.Namespace) -> ZenohSettings:
    """Build ZenohSettings from the flags added by `add_zenoh_arguments`."""
    return ZenohSettings(
        mode=args.zenoh_mode,
        listen=tuple(args.zenoh_listen),
        connect=tuple(args.zenoh_connect),
        multicast_scouting=args.zenoh_multicast_scouting,
        config_file=args.zenoh_config,
        security=args.zenoh_security,
        user=args.zenoh_user if args.zenoh_security else None,
        password=(os.environ.get(PASSWORD_ENV) or None) if args.zenoh_security else None,
    )
