"""Joining a run through the api: an actor started with only the api URL, a token and a run id.

`assignment_args(api_url, token, run_id)` POSTs `/api/v1/runs/{run_id}/workers/register` and returns
the steady-actor arguments of the Assignment (slot, noise seed, env, control rate, Zenoh endpoints;
with `role="eval"` an evaluation actor's, which carry `--role eval` and no noise seed),
after this robot's own allow-list (`allowlist`) accepted them: the api never decides what runs here.
Standard library only (urllib): the robot side stays free of torch, httpx and the api's stack.
"""

from __future__ import annotations

import json
import os
import re
import ssl
import sys
import urllib.error
import urllib.parse
import urllib.request
from typing import Any

from steady_shared.zenoh.session import PASSWORD_ENV, loopback_host

from steady_actor.allowlist import AllowList, AssignmentRefused, check_assignment

REGISTER_PATH = "/api/v1/runs/{run_id}/workers/register"
ID_RE = re.compile(r"(?=.{1,64}$)[A-Za-z0-9_.-]*[A-Za-z0-9_-][A-Za-z0-9_.-]*")
"""A run or actor id that is also a safe folder name: never `.` or `..`."""
REQUIRED_FLAGS = ("--run-id", "--actor-id", "--env")
MAX_RESPONSE_BYTES = 1024 * 1024


class RegistrationError(ValueError):
    """The api refused the registration, could not be reached, or answered something unusable; the
    message says why. A ValueError, like every other bad-configuration error of the actor's CLI.
    `retry` is true when trying again later may succeed: the api was not reachable, answered 5xx,
    408 or 429, or lost a registration race (409 "try again"); every other refusal is for good."""

    def __init__(self, message: str, status: int | None = None, *, retry: bool = False) -> None:
        super().__init__(message)
        self.status = status
        self.retry = retry


def _worth_retrying(status: int, detail: str) -> bool:
    return status >= 500 or status in (408, 429) or (status == 409 and "try again" in detail)


def _flag_values(argv: list[str], flag: str) -> list[str]:
    return [argv[i + 1] for i, part in enumerate(argv[:-1]) if part == flag]


def validate_argv(argv: Any, run_id: str, actor_id: str | None = None, role: str = "train") -> list[str]:
    """Check an Assignment's argv: a list of strings naming this run (and actor, if asked for, and
    role), with the flags steady-actor requires. Returns it as a new list; RegistrationError otherwise."""
    if not isinstance(argv, list) or not all(isinstance(part, str) for part in argv):
        raise RegistrationError("the assignment's argv is not a list of strings")
    for flag in REQUIRED_FLAGS:
        if len(_flag_values(argv, flag)) != 1:
            raise RegistrationError(f"the assignment's argv must carry {flag} exactly once")
    if _flag_values(argv, "--run-id") != [run_id]:
        raise RegistrationError(
            f"the assignment is for run {_flag_values(argv, '--run-id')[0]!r}, not {run_id!r}"
        )
    assigned = _flag_values(argv, "--actor-id")[0]
    if not ID_RE.fullmatch(assigned):
        raise RegistrationError(f"the assigned actor id {assigned!r} is not a valid id")
    if actor_id is not None and assigned != actor_id:
        raise RegistrationError(f"asked for actor id {actor_id!r}, the api assigned {assigned!r}")
    assigned_role = (_flag_values(argv, "--role") or ["train"])[-1]
    if assigned_role != role:
        raise RegistrationError(f"asked for role {role!r}, the api assigned {assigned_role!r}")
    return list(argv)


def tls_context(api_url: str, ca_file: str | None, *, secured: bool) -> ssl.SSLContext | None:
    """How this robot talks to the api: https verifies the api's certificate against `ca_file` (the
    deployment's CA; the system's CAs when None), http gets no context. With Zenoh security on
    (`secured`) the answer carries this robot's Zenoh password, so plain http is refused unless the
    api is on this machine's loopback. RegistrationError (for good) otherwise."""
    parsed = urllib.parse.urlsplit(api_url)
    if parsed.scheme not in ("http", "https") or not parsed.hostname:
        raise RegistrationError(f"the api URL must be http(s)://host[:port], got {api_url!r}")
    if parsed.scheme == "http":
        if secured and not loopback_host(parsed.hostname):
            raise RegistrationError(
                f"Zenoh security is on, and the api at {api_url} would hand this robot its Zenoh "
                "password over plain HTTP: use https:// (the secured compose serves it) or a loopback api"
            )
        return None
    try:
        return ssl.create_default_context(cafile=ca_file)
    except (OSError, ssl.SSLError) as error:
        raise RegistrationError(f"cannot load the api's CA {ca_file}: {error}") from None


def register(
    api_url: str,
    token: str,
    run_id: str,
    actor_id: str | None = None,
    *,
    role: str = "train",
    timeout_s: float = 30.0,
    context: ssl.SSLContext | None = None,
) -> dict[str, Any]:
    """POST the register route and return the Assignment (a dict); RegistrationError on any failure.
    `context` verifies an https api (tls_context)."""
    if not ID_RE.fullmatch(run_id):
        raise RegistrationError(f"invalid run id {run_id!r}")
    if actor_id is not None and not ID_RE.fullmatch(actor_id):
        raise RegistrationError(f"invalid actor id {actor_id!r}")
    parsed = urllib.parse.urlsplit(api_url)
    if parsed.scheme not in ("http", "https") or not parsed.netloc:
        raise RegistrationError(f"the api URL must be http(s)://host[:port], got {api_url!r}")
    url = api_url.rstrip("/") + REGISTER_PATH.format(run_id=run_id)
    fields: dict[str, str] = {} if actor_id is None else {"actor_id": actor_id}
    if role != "train":  # an api without evaluation roles refuses the field rather than ignoring it
        fields["role"] = role
    body = json.dumps(fields).encode()
    try:
        raw = _post(url, token, body, context, timeout_s)
    except urllib.error.HTTPError as error:
        detail = _detail(error)
        raise RegistrationError(
            f"the api refused the registration ({error.code}): {detail}",
            status=error.code,
            retry=_worth_retrying(error.code, detail),
        ) from None
    except (urllib.error.URLError, OSError) as error:
        reason = getattr(error, "reason", error)
        if isinstance(reason, ssl.SSLCertVerificationError):  # the wrong api, or the wrong CA: for good
            raise RegistrationError(
                f"the api at {api_url} failed certificate verification: {reason.verify_message}"
            ) from None
        raise RegistrationError(f"cannot reach the api at {api_url}: {reason}", retry=True) from None
    if len(raw) > MAX_RESPONSE_BYTES:
        raise RegistrationError("the api's answer is too large")
    try:
        assignment = json.loads(raw)
    except ValueError:
        raise RegistrationError("the api's answer is not JSON") from None
    if not isinstance(assignment, dict):
        raise RegistrationError("the api's answer is not a JSON object")
    return assignment


def _post(url: str, token: str, body: bytes, context: ssl.SSLContext | None, timeout_s: float) -> bytes:
    """POST a JSON body with the robot token; the answer's first MAX_RESPONSE_BYTES + 1 bytes (so a
    caller sees an answer that is too large). urllib's errors propagate."""
    request = urllib.request.Request(
        url,
        data=body,
        method="POST",
        headers={
            "Authorization": f"Bearer {token}",
            "Content-Type": "application/json",
            "Accept": "application/json",
        },
    )
    with urllib.request.urlopen(request, timeout=timeout_s, context=context) as response:
        return bytes(response.read(MAX_RESPONSE_BYTES + 1))


def _detail(error: urllib.error.HTTPError) -> str:
    try:
        body = json.loads(error.read(65536) or b"{}")
    except (ValueError, OSError):
        return str(error.reason)
    detail = body.get("detail") if isinstance(body, dict) else None
    return str(detail) if detail else str(error.reason)


def assignment_args(
    api_url: str,
    token: str,
    run_id: str,
    actor_id: str | None = None,
    *,
    allow: AllowList | None = None,
    role: str = "train",
    ca_file: str | None = None,
    secured: bool = False,
) -> list[str]:
    """Register with the api (as a training worker, or with role "eval" as an evaluation actor) and
    return the steady-actor arguments of the Assignment, validated and checked against `allow`
    (default: this robot's list from its environment); AssignmentRefused (a ValueError) when the
    robot will not run what it asks for. `ca_file` and `secured`: see tls_context."""
    context = tls_context(api_url, ca_file, secured=secured)
    assignment = register(api_url, token, run_id, actor_id, role=role, context=context)
    argv = validate_argv(assignment.get("argv"), run_id, actor_id, role)
    try:
        check_assignment(argv, allow if allow is not None else AllowList.gather())
    except AssignmentRefused as error:
        assigned = _flag_values(argv, "--actor-id")[0]
        report_refusal(
            api_url, token, run_id, assigned, f"this robot refuses the assignment: {error}", context
        )
        raise
    adopt_zenoh_password(assignment)
    return argv


REFUSAL_PATH = "/api/v1/runs/{run_id}/workers/refusal"


def report_refusal(
    api_url: str,
    token: str,
    run_id: str,
    actor_id: str,
    reason: str,
    context: ssl.SSLContext | None = None,
    *,
    timeout_s: float = 10.0,
) -> bool:
    """Tell the api this robot refuses its assignment, and why (`POST .../workers/refusal`): the
    worker shows it, and a run every robot refused fails with the reason. Best effort: False (and a
    line on stderr) when the api cannot be told; the robot exits 2 either way."""
    body = json.dumps({"actor_id": actor_id, "reason": reason[:2000]}).encode()
    try:
        _post(api_url.rstrip("/") + REFUSAL_PATH.format(run_id=run_id), token, body, context, timeout_s)
        return True
    except (urllib.error.URLError, OSError) as error:
        print(f"steady-actor: could not tell the api of this refusal: {error}", file=sys.stderr)
        return False


def adopt_zenoh_password(assignment: dict[str, Any]) -> None:
    """With Zenoh security on, the Assignment carries this actor's Zenoh password: put it in this
    process's STEADY_ZENOH_PASSWORD, where its Zenoh settings read it (never on a command line)."""
    zenoh = assignment.get("zenoh")
    password = zenoh.get("password") if isinstance(zenoh, dict) else None
    if password is None:
        return
    if not isinstance(password, str) or not password or any(c in password for c in ":\r\n"):
        raise RegistrationError("the assignment's Zenoh password is not a usable string")
    os.environ[PASSWORD_ENV] = password
