"""Users and their tokens (admin only), and `GET /api/v1/me` for any token."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Response
from fastapi.exceptions import RequestValidationError
from sqlalchemy import select

from steady_api import models
from steady_api.auth import hash_token, new_token
from steady_api.deps import AdminDep, DbDep, PrincipalDep
from steady_api.schemas import Me, UserCreate, UserCreated, UserOut, responses

router = APIRouter(prefix="/api/v1", tags=["users"])

ERRORS = responses(401, 403)


@router.post("/users", status_code=201, response_model=UserCreated, responses=ERRORS)
def create_user(body: UserCreate, db: DbDep, _: AdminDep, response: Response) -> UserCreated:
    """Create a user and its token. The token is in this response only (sent with `Cache-Control:
    no-store`, so no cache keeps it); the database keeps its hash."""
    response.headers["Cache-Control"] = "no-store"
    response.headers["Pragma"] = "no-cache"
    if body.run_id is not None and db.get(models.Run, body.run_id) is None:
        raise RequestValidationError(
            [
                {
                    "type": "value_error",
                    "loc": ("body", "run_id"),
                    "msg": f"no run {body.run_id!r}",
                    "input": body.run_id,
                }
            ]
        )
    token = new_token()
    user = models.User(
        name=body.name,
        role=body.role,
        run_id=body.run_id,
        actor_id=body.actor_id,
        actor_pool=body.actor_pool,
        token_hash=hash_token(token),
    )
    db.add(user)
    db.commit()
    return UserCreated.model_validate({**UserOut.model_validate(user).model_dump(), "token": token})


@router.get("/users", response_model=list[UserOut], responses=ERRORS)
def list_users(db: DbDep, _: AdminDep) -> list[UserOut]:
    return [UserOut.model_validate(u) for u in db.scalars(select(models.User).order_by(models.User.id))]


@router.delete("/users/{user_id}", status_code=204, responses={**ERRORS, **responses(404)})
def delete_user(user_id: Annotated[int, Path(ge=1, le=2**31 - 1)], db: DbDep, _: AdminDep) -> Response:
    """Delete a user; its token stops working at once."""
    user = db.get(models.User, user_id)
    if user is None:
        raise HTTPException(404, detail=f"no user {user_id}")
    db.delete(user)
    db.commit()
    return Response(status_code=204)


@router.get("/me", response_model=Me, responses=responses(401))
def me(principal: PrincipalDep) -> Me:
    """Who this token belongs to."""
    return Me(
        name=principal.name,
        role=principal.role,
        run_id=principal.run_id,
        user_id=principal.user_id,
        actor_id=principal.actor_id,
        actor_pool=None if principal.actor_pool is None else list(principal.actor_pool),
    )
