"""Bearer tokens and roles.

A token is 32 random bytes (`secrets.token_urlsafe`) behind the prefix `stdy_`; only its SHA-256 is
stored. A fast hash is enough here because the token itself carries 256 bits of entropy: there is no
password to brute-force. Roles:

- admin: users and everything else;
- operator: runs, workers, metrics, checkpoints, events (everything but users);
- robot: bound to one run; may read that run and its workers and register a worker in it, nothing else.

A missing or unknown token answers 401 (with `WWW-Authenticate: Bearer`); a valid token without the
right answers 403. A robot token naming another run always gets 403, whether that run exists or not.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from typing import Literal

from fastapi import HTTPException, Request, status
from sqlalchemy import select
from sqlalchemy.orm import Session

from steady_api import models

Role = Literal["admin", "operator", "robot"]
ROLES: tuple[Role, ...] = ("admin", "operator", "robot")
TOKEN_PREFIX = "stdy_"


def new_token() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Principal:
    """Who is calling: a stored user, or the bootstrap admin (user_id None)."""

    role: Role
    name: str
    user_id: int | None = None
    run_id: str | None = None
    actor_id: str | None = None
    """A robot token's one actor id."""
    actor_pool: tuple[str, ...] | None = None
    """A robot token's actor ids (a fleet on one token). Neither: any free slot of its run."""

    def can_read_run(self, run_id: str) -> bool:
        return self.role != "robot" or self.run_id == run_id


def unauthorized(detail: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, detail=detail, headers={"WWW-Authenticate": "Bearer"})


def forbidden(detail: str) -> HTTPException:
    return HTTPException(status.HTTP_403_FORBIDDEN, detail=detail)


def bearer_token(request: Request) -> str:
    header = request.headers.get("authorization")
    if not header:
        raise unauthorized("missing bearer token (Authorization: Bearer <token>)")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise unauthorized("the Authorization header must be 'Bearer <token>'")
    return token.strip()


def authenticate(token: str, db: Session, admin_token: str | None) -> Principal:
    """The principal holding `token`; 401 if it is unknown."""
    digest = hash_token(token)
    if admin_token and hmac.compare_digest(digest, hash_token(admin_token)):
        return Principal(role="admin", name="bootstrap-admin")
    user = db.scalar(select(models.User).where(models.User.token_hash == digest))
    if user is None:
        raise unauthorized("invalid token")
    role: Role = user.role  # type: ignore[assignment]
    pool = None if user.actor_pool is None else tuple(user.actor_pool)
    return Principal(
        role=role,
        name=user.name,
        user_id=user.id,
        run_id=user.run_id,
        actor_id=user.actor_id,
        actor_pool=pool,
    )


def require(principal: Principal, *roles: Role) -> Principal:
    if principal.role not in roles:
        raise forbidden(f"role {principal.role} may not do this (needs {' or '.join(roles)})")
    return principal


def require_run_access(principal: Principal, run_id: str, *, robot_allowed: bool) -> Principal:
    """Admins and operators may touch every run; a robot only its own, and only where allowed."""
    if principal.role == "robot":
        if principal.run_id != run_id:
            raise forbidden("this robot token is bound to another run")
        if not robot_allowed:
            raise forbidden("role robot may not do this (needs admin or operator)")
    return principal
