"""The database: migrations create exactly the models' schema; SQLite runs in WAL mode."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, text

from app.cli import main
from app.data.db import current_revision, make_engine, upgrade
from app.data.models import TRANSITIONS, TrialStatus
from app.data.schema import metadata


def test_migrations_match_the_models(tmp_path):
    url = f"sqlite:///{tmp_path / 'schema.sqlite'}"
    upgrade(url)
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn), metadata)
            assert diff == []
            tables = set(inspect(conn).get_table_names())
            assert {
                "participant_sessions", "trials", "trial_inputs", "relational_events",
                "game_events", "outcomes", "autonomy_changes", "trust_windows",
                "trial_transitions",
            } <= tables  # fmt: skip
            assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
            assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
    finally:
        engine.dispose()


def test_migrations_have_exactly_one_head():
    from alembic.script import ScriptDirectory

    from app.data.db import alembic_config

    heads = ScriptDirectory.from_config(alembic_config("sqlite://")).get_heads()
    assert len(heads) == 1, f"several heads: {heads}; chain the newest onto the others"


def test_db_upgrade_command(tmp_path, capsys):
    from alembic.script import ScriptDirectory

    from app.data.db import alembic_config

    (head,) = ScriptDirectory.from_config(alembic_config("sqlite://")).get_heads()
    url = f"sqlite:///{tmp_path / 'cli.sqlite'}"
    assert main(["db", "upgrade", "--db", url]) == 0
    assert head in capsys.readouterr().out
    assert current_revision(url) == head
    assert main(["db", "upgrade", "--db", url]) == 0  # idempotent


def test_status_transitions_are_closed():
    for status in TrialStatus:
        assert status in TRANSITIONS
    for final in (TrialStatus.ENDED, TrialStatus.INVALID, TrialStatus.INTERRUPTED):
        assert TRANSITIONS[final] == frozenset()


def test_migrations_upgrade_downgrade_and_upgrade_again(database):
    """Every revision goes down and up again cleanly, on SQLite and on PostgreSQL."""
    from alembic import command

    from app.data.db import alembic_config

    upgrade(database)
    engine = make_engine(database)
    try:
        with engine.connect() as conn:
            assert compare_metadata(MigrationContext.configure(conn), metadata) == []
        command.downgrade(alembic_config(database), "base")
        with engine.connect() as conn:
            assert set(inspect(conn).get_table_names()) <= {"alembic_version"}
        upgrade(database)
        with engine.connect() as conn:
            assert compare_metadata(MigrationContext.configure(conn), metadata) == []
    finally:
        engine.dispose()
