"""`steady-certs DIR`: a deployment's certificate authority, the router's certificate and every
Zenoh user's password, laid out as the security folders `--zenoh-security` reads.

    DIR/ca/ca.pem ca-key.pem                      the CA (keep ca-key.pem off the machines)
    DIR/router/ca.pem cert.pem key.pem users.txt  the router: its TLS certificate, every user:password
    DIR/learner/ca.pem credentials.txt            the learner's user:password (user `learner`)
    DIR/api/ca.pem credentials.txt robots.txt     the api's user:password, and the robots' it hands out
    DIR/api/https-cert.pem https-key.pem          the api's HTTPS certificate (STEADY_TLS_CERT / _KEY)
    DIR/robot/ca.pem                              a robot's: the CA only (its password comes from the api)

Robots get users `worker-0` .. `worker-{N-1}`, the actor ids the api gives slots 0..N-1, and
evaluation actors `eval-0` .. `eval-{E-1}` (the api's names for them). Uses the
`openssl` command (OpenSSL 1.1.1 or newer) for the keys and certificates; private keys and password
files are written with mode 0600.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from steady_shared.zenoh.security import (
    API_USER,
    CERT_FILE,
    CREDENTIALS_FILE,
    KEY_FILE,
    LEARNER_USER,
    ROBOTS_FILE,
    USERS_FILE,
    check_user,
)

DEFAULT_ROUTER_NAMES = ("localhost", "127.0.0.1", "router")
DEFAULT_API_NAMES = ("localhost", "127.0.0.1", "api")
HTTPS_CERT_FILE = "https-cert.pem"
HTTPS_KEY_FILE = "https-key.pem"
"""The api's HTTPS certificate and key in its folder: robots fetch their Zenoh password over it."""


def robot_user(slot: int) -> str:
    """The Zenoh user (and actor id) of a slot's robot: the api's default actor id `worker-{slot}`."""
    return f"worker-{slot}"


def new_password() -> str:
    """A random password (32 bytes, URL-safe): no ':' and no newline, which the files' format needs."""
    return secrets.token_urlsafe(32)


def _openssl(*args: str, cwd: Path) -> None:
    if shutil.which("openssl") is None:
        raise RuntimeError("steady-certs needs the openssl command (apt-get install openssl)")
    result = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {result.stderr.strip()}")


def _san(names: tuple[str, ...]) -> str:
    entries = []
    for name in names:
        try:
            ipaddress.ip_address(name)
            entries.append(f"IP:{name}")
        except ValueError:
            entries.append(f"DNS:{name}")
    return ",".join(entries)


def _write_secret(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as handle:
        handle.write(text)


def make_ca(ca_dir: Path, days: int) -> None:
    """A self-signed EC P-256 CA: ca_dir/ca.pem and ca_dir/ca-key.pem."""
    ca_dir.mkdir(parents=True, exist_ok=True)
    _openssl(
        "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", str(days), "-subj", "/CN=Steady deployment CA",
        "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
        cwd=ca_dir,
    )  # fmt: skip
    (ca_dir / "ca-key.pem").chmod(0o600)


def make_server_cert(
    ca_dir: Path,
    out_dir: Path,
    common_name: str,
    names: tuple[str, ...],
    days: int,
    files: tuple[str, str] = (CERT_FILE, KEY_FILE),
) -> None:
    """out_dir/cert.pem and key.pem (or the `files` named): a TLS server certificate for `names`
    signed by the CA in ca_dir."""
    cert_file, key_file = files
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        (work / "ext.cnf").write_text(
            f"subjectAltName={_san(names)}\nbasicConstraints=critical,CA:FALSE\n"
            "keyUsage=critical,digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n"
        )
        _openssl(
            "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
            "-keyout", str(out_dir / key_file), "-out", "req.csr", "-subj", f"/CN={common_name}",
            cwd=work,
        )  # fmt: skip
        _openssl(
            "x509", "-req", "-in", "req.csr",
            "-CA", str(ca_dir / "ca.pem"), "-CAkey", str(ca_dir / "ca-key.pem"),
            "-set_serial", str(secrets.randbits(63)), "-days", str(days), "-extfile", "ext.cnf",
            "-out", str(out_dir / cert_file),
            cwd=work,
        )  # fmt: skip
    (out_dir / key_file).chmod(0o600)


def _lines(pairs: dict[str, str]) -> str:
    return "".join(f"{user}:{password}\n" for user, password in pairs.items())


def generate(
    out: Path,
    robots: int,
    router_names: tuple[str, ...],
    days: int = 825,
    evaluators: int = 1,
    api_names: tuple[str, ...] = DEFAULT_API_NAMES,
) -> dict[str, str]:
    """Write a deployment's security folders under `out` (see the module docstring); returns every
    user's password. Refuses a folder that already holds a CA (rotating keys is a deliberate act)."""
    if robots < 0 or evaluators < 0:
        raise ValueError(f"--robots and --evaluators must be >= 0, got {robots} and {evaluators}")
    if not router_names:
        raise ValueError("the router needs at least one host name or address")
    if not api_names:
        raise ValueError("the api needs at least one host name or address")
    if (out / "ca" / "ca.pem").exists():
        raise FileExistsError(f"{out / 'ca' / 'ca.pem'} exists: pick an empty folder")
    make_ca(out / "ca", days)
    make_server_cert(out / "ca", out / "router", "steady-router", router_names, days)
    make_server_cert(
        out / "ca", out / "api", "steady-api", api_names, days, files=(HTTPS_CERT_FILE, HTTPS_KEY_FILE)
    )
    users = {LEARNER_USER: new_password(), API_USER: new_password()}
    robot_users = {robot_user(slot): new_password() for slot in range(robots)}
    robot_users |= {f"eval-{n}": new_password() for n in range(evaluators)}
    for user in (*users, *robot_users):
        check_user(user)
    for name in ("router", "learner", "api", "robot"):
        (out / name).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "ca" / "ca.pem", out / name / "ca.pem")
    _write_secret(out / "router" / USERS_FILE, _lines({**users, **robot_users}))
    _write_secret(out / "learner" / CREDENTIALS_FILE, _lines({LEARNER_USER: users[LEARNER_USER]}))
    _write_secret(out / "api" / CREDENTIALS_FILE, _lines({API_USER: users[API_USER]}))
    _write_secret(out / "api" / ROBOTS_FILE, _lines(robot_users))
    return {**users, **robot_users}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="steady-certs", description=__doc__.splitlines()[0] if __doc__ else ""
    )
    parser.add_argument("out", type=Path, help="Folder to write (must not hold a CA yet).")
    parser.add_argument(
        "--robots", type=int, default=8, help="Robot users worker-0..worker-N-1 to issue (default 8)."
    )
    for server, names in (("router", DEFAULT_ROUTER_NAMES), ("api", DEFAULT_API_NAMES)):
        parser.add_argument(
            f"--{server}-name",
            action="append",
            default=[],
            metavar="HOST",
            help=f"A host name or IP address robots use to reach the {server} (repeat; default "
            f"{', '.join(names)}).",
        )
    parser.add_argument(
        "--evaluators", type=int, default=1, help="Evaluation actor users eval-0..eval-E-1 (default 1)."
    )
    parser.add_argument("--days", type=int, default=825, help="Certificate lifetime in days.")
    args = parser.parse_args(argv)
    try:
        names = tuple(args.router_name) or DEFAULT_ROUTER_NAMES
        api_names = tuple(args.api_name) or DEFAULT_API_NAMES
        generate(args.out, args.robots, names, args.days, args.evaluators, api_names)
    except (ValueError, OSError, RuntimeError) as error:
        print(f"steady-certs: {error}", file=sys.stderr)
        return 2
    print(
        f"wrote {args.out}/{{ca,router,learner,api,robot}} "
        f"({args.robots} robot and {args.evaluators} evaluation users)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
