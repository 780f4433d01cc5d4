"""Fixtures for the console: an app on a temporary SQLite file (TestClient), accounts, logins."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from sqlalchemy import create_engine, text
from starlette.testclient import TestClient

from app.console import accounts
from app.data.db import make_engine, session_factory, upgrade
from tests.conftest import app_settings

EMAIL = "lead@lab.example"
PASSWORD = "correct horse battery"
CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')


@pytest.fixture
def db_url(migrated_sqlite_url) -> str:
    """A migrated SQLite file (``tests/conftest.py``)."""
    return migrated_sqlite_url


def add_account(db_url: str, email: str = EMAIL, password: str = PASSWORD) -> None:
    upgrade(db_url)
    engine = make_engine(db_url)
    try:
        with session_factory(engine).begin() as s:
            accounts.add_account(s, email=email, password=password)
    finally:
        engine.dispose()


@pytest.fixture
def make_client(db_url, start_app) -> Callable[..., TestClient]:
    """``make_client(live={...}, **settings)``: a started app on ``db_url`` (``app_settings``
    of ``tests/conftest.py``, with metrics)."""
    return lambda **settings: start_app(app_settings(db_url, metrics_enabled=True, **settings))


@pytest.fixture
def client(make_client, db_url) -> TestClient:
    add_account(db_url)
    return make_client()


def csrf_of(html: str) -> str:
    found = CSRF.search(html)
    assert found, "no csrf_token in the page"
    return found.group(1)


def login(client: TestClient, email: str = EMAIL, password: str = PASSWORD):
    page = client.get("/login")
    assert page.status_code == 200
    return client.post(
        "/login",
        data={"email": email, "password": password, "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )


@pytest.fixture
def logged_in(client) -> TestClient:
    response = login(client)
    assert response.status_code == 303, response.text
    return client


def session_csrf(client: TestClient) -> str:
    """The CSRF token of the logged-in session (from a console page)."""
    return csrf_of(client.get("/console").text)


@pytest.fixture
def query(db_url) -> Iterator[Callable[..., list[tuple]]]:
    engine = create_engine(db_url)

    def run(sql: str, **params: Any) -> list[tuple]:
        with engine.begin() as conn:
            result = conn.execute(text(sql), params)
            return [tuple(r) for r in result] if result.returns_rows else []

    yield run
    engine.dispose()
