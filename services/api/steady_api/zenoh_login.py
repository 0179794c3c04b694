"""The Zenoh credentials registration hands a robot when Zenoh security is on.

The router reads its users (steady-certs' router/users.txt) only when it starts, so robot users are
issued ahead, one per actor id (`worker-0` .. for the slots, `eval-0` .. for evaluation actors); the
api keeps the same robot lines in its security folder's robots.txt and hands an actor its own. The
file is read at each registration, so lines added there (and to the router's users.txt, with a
router restart) take effect without restarting the api.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import HTTPException
from steady_shared.zenoh.security import ROBOTS_FILE, SecurityError, parse_user_lines


def zenoh_login(security: str | None, actor_id: str) -> tuple[str | None, str | None]:
    """(user, password) for `actor_id`, or (None, None) with security off. 409 when the api's
    robots.txt has no line for it, 503 when the file cannot be read or is malformed."""
    if security is None:
        return None, None
    path = Path(security) / ROBOTS_FILE
    try:
        robots = parse_user_lines(path)
    except SecurityError as error:
        raise HTTPException(503, detail=f"the api's Zenoh robot credentials are unusable: {error}") from None
    password = robots.get(actor_id)
    if password is None:
        raise HTTPException(
            409,
            detail=f"no Zenoh credentials for actor {actor_id} in the api's {ROBOTS_FILE} "
            f"({len(robots)} issued): issue them with steady-certs (and restart the router)",
        )
    return actor_id, password
