"""The Alembic migrations: up from an empty database (a SQLite file, and a PostgreSQL database), in
step with the models, down again; and the `steady-api migrate` / `create-admin` commands."""

from __future__ import annotations

import subprocess
import sys

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect
from steady_api import migrate
from steady_api.db import make_engine
from steady_api.models import Base

TABLES = {"users", "runs", "workers", "episodes", "metric_points"}


def test_upgrade_from_empty_matches_the_models_and_downgrades(database_url: str) -> None:
    url = database_url
    head = ScriptDirectory.from_config(migrate.alembic_config(url)).get_current_head()
    assert head is not None
    migrate.upgrade(url)
    engine = make_engine(url)
    try:
        assert set(inspect(engine).get_table_names()) >= TABLES
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            assert context.get_current_revision() == head
            assert compare_metadata(context, Base.metadata) == []
        migrate.downgrade(url, "base")
        assert not TABLES & set(inspect(engine).get_table_names())
        migrate.upgrade(url)  # and up again
        assert set(inspect(engine).get_table_names()) >= TABLES
    finally:
        engine.dispose()


@pytest.mark.process
def test_migrate_and_create_admin_commands(database_url: str) -> None:
    env = {"STEADY_DATABASE_URL": database_url, "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [sys.executable, "-m", "steady_api", "migrate"], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    created = subprocess.run(
        [sys.executable, "-m", "steady_api", "create-admin", "--name", "root"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert created.returncode == 0, created.stderr
    token = created.stdout.strip()
    assert token.startswith("stdy_")
    engine = make_engine(env["STEADY_DATABASE_URL"])
    try:
        with engine.connect() as connection:
            rows = connection.exec_driver_sql("SELECT name, role, token_hash FROM users").all()
    finally:
        engine.dispose()
    assert len(rows) == 1 and rows[0][:2] == ("root", "admin") and token not in rows[0][2]


def test_upgrading_a_database_with_data_keeps_it_and_widens_the_counts(database_url: str) -> None:
    """0002 -> head on a database that holds a run and an episode: the rows stay, and afterwards the
    widened columns take 2**63 - 1 and a 1000-character stop reason."""
    migrate.upgrade(database_url, "0002")
    engine = make_engine(database_url)
    try:
        with engine.begin() as connection:
            connection.exec_driver_sql(
                "INSERT INTO runs (id, name, env, state, spec, created_at, state_changed_at, estopped,"
                " run_dir, learner_online, total_timesteps, num_timesteps, n_updates, episodes,"
                " weights_version, counters, status_metrics) VALUES ('r', 'r', 'e', 'running', '{}',"
                " '2026-01-01 00:00:00+00:00', '2026-01-01 00:00:00+00:00', false, '.', false, 1, 0, 0,"
                " 7, 3, '{}', '{}')"
            )
        migrate.upgrade(database_url)
        with engine.begin() as connection:
            assert connection.exec_driver_sql("SELECT episodes, weights_version FROM runs").all() == [(7, 3)]
            connection.exec_driver_sql(
                f"UPDATE runs SET episodes = {2**63 - 1}, weights_version = {2**63 - 1},"
                f" stop_reason = '{'s' * 1000}'"
            )
            row = connection.exec_driver_sql("SELECT episodes, weights_version, stop_reason FROM runs").one()
        assert tuple(row) == (2**63 - 1, 2**63 - 1, "s" * 1000)
    finally:
        engine.dispose()
