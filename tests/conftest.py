"""Fixtures shared by every test folder: the databases a test may run against."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.pg import Cluster, start_or_skip


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator[Cluster]:
    """A throwaway PostgreSQL cluster for the session (see ``tests/pg.py``)."""
    cluster = start_or_skip()
    yield cluster
    cluster.stop()


@pytest.fixture(
    params=[
        pytest.param("sqlite", id="sqlite"),
        pytest.param("postgresql", id="postgresql", marks=pytest.mark.postgresql),
    ]
)
def database(request: pytest.FixtureRequest, tmp_path) -> str:
    """An empty database's URL: a SQLite file, then a fresh PostgreSQL database."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'db.sqlite'}"
    return request.getfixturevalue("pg_cluster").new_database()
