"""`steady-api`: serve the control plane, migrate its database, or create an admin token.

    steady-api                 # = serve: migrate, then uvicorn on STEADY_HOST:STEADY_PORT
    steady-api serve --port 8000
    steady-api migrate         # alembic upgrade head on STEADY_DATABASE_URL
    steady-api create-admin --name alice   # prints a new admin token (shown once)

Settings come from STEADY_* environment variables (`steady_api.settings.ApiSettings`); the flags
here override the few that are handy on a command line.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Any

from steady_api.settings import ApiSettings


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="steady-api", description="Steady's control plane (REST api).")
    commands = parser.add_subparsers(dest="command")
    serve = commands.add_parser("serve", help="Migrate the database and serve the api (the default).")
    serve.add_argument("--host", default=None, help="Bind address (STEADY_HOST).")
    serve.add_argument("--port", type=int, default=None, help="Port (STEADY_PORT).")
    serve.add_argument("--database-url", default=None, help="SQLAlchemy URL (STEADY_DATABASE_URL).")
    migrate = commands.add_parser("migrate", help="Bring the database schema up to date.")
    migrate.add_argument("--database-url", default=None)
    admin = commands.add_parser("create-admin", help="Create an admin user and print its token.")
    admin.add_argument("--name", default="admin")
    admin.add_argument("--database-url", default=None)
    return parser


def settings_from_args(args: argparse.Namespace) -> ApiSettings:
    overrides: dict[str, Any] = {}
    for name in ("host", "port", "database_url"):
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = value
    return ApiSettings(**overrides)


def serve(settings: ApiSettings) -> int:
    import uvicorn

    from steady_api.app import create_app

    app = create_app(settings)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        timeout_graceful_shutdown=3,
        access_log=False,
        ssl_certfile=None if settings.tls_cert is None else str(settings.tls_cert),
        ssl_keyfile=None if settings.tls_key is None else str(settings.tls_key),
    )
    return 0


def create_admin(settings: ApiSettings, name: str) -> int:
    from steady_api import migrate, models
    from steady_api.auth import hash_token, new_token
    from steady_api.db import make_engine, make_sessionmaker

    migrate.upgrade(settings.database_url)
    engine = make_engine(settings.database_url)
    try:
        token = new_token()
        with make_sessionmaker(engine)() as db:
            db.add(models.User(name=name, role="admin", run_id=None, token_hash=hash_token(token)))
            db.commit()
    finally:
        engine.dispose()
    print(token)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = settings_from_args(args)
    except ValueError as error:
        parser.error(str(error))
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s api %(levelname)s %(name)s %(message)s"
    )
    if args.command == "migrate":
        from steady_api import migrate

        migrate.upgrade(settings.database_url)
        print(f"database {settings.database_url} is at the latest schema")
        return 0
    if args.command == "create-admin":
        return create_admin(settings, args.name)
    return serve(settings)


if __name__ == "__main__":
    sys.exit(main())
