"""Pages that cannot be saved say so: "we could not save this, please retry" with 503 and
``Retry-After``, never a bare 500, and the same request succeeds once writes do.

Real storage failures: a full disk (a 4 MiB tmpfs filled to the last byte; root only) under a
SQLite file, and a PostgreSQL database switched read-only (``default_transaction_read_only``,
what a hot standby or a locked database gives), with its sessions restarted.
"""

from __future__ import annotations

import os
import re

import pytest
from sqlalchemy import create_engine, text
from starlette.testclient import TestClient

from app.web.config import Settings
from app.web.errors import STORAGE_TITLE
from app.web.main import create_app
from tests.admission import AGREE
from tests.security.conftest import fill_disk

COUNTED = ("study_participants", "participant_sessions", "study_transitions", "trials")


def counts(url: str) -> dict[str, int]:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return {t: conn.execute(text(f"select count(*) from {t}")).scalar() for t in COUNTED}
    finally:
        engine.dispose()


def assert_could_not_save(r) -> None:
    assert r.status_code == 503, (r.status_code, r.text[:500])
    assert r.headers["retry-after"].isdigit()
    assert STORAGE_TITLE in r.text and 'data-status="503"' in r.text
    assert "Try again" in r.text  # the page offers to retry


def consent(client: TestClient, pid: str):
    return client.post(f"/study?PROLIFIC_PID={pid}", data=AGREE, follow_redirects=False)


@pytest.mark.skipif(os.geteuid() != 0, reason="mounts a small tmpfs (root only)")
def test_a_full_disk_gives_the_could_not_save_page_then_the_same_request_succeeds(mount):
    url = f"sqlite:///{mount / 'full.sqlite'}"
    app = create_app(Settings(database_url=url))
    with TestClient(app, raise_server_exceptions=False) as client:
        before = counts(url)
        filler = fill_disk(mount)
        assert_could_not_save(consent(client, "full1"))
        assert_could_not_save(client.get("/play?seed=3", follow_redirects=False))
        api = client.post("/study?PROLIFIC_PID=x", data=AGREE)  # HTML, not /api
        assert api.status_code == 503
        filler.unlink()
        assert counts(url) == before  # nothing half-written
        r = consent(client, "full1")  # "Try again": the same request now succeeds
        assert r.status_code == 303 and re.fullmatch(r"/p/[\w-]+/1/\w+", r.headers["location"])
        assert client.get("/play?seed=3", follow_redirects=False).status_code == 303


@pytest.mark.postgresql
def test_a_read_only_postgresql_database_gives_the_could_not_save_page(pg_cluster):
    url = pg_cluster.new_database()
    name = url.rsplit("/", 1)[1]
    admin = create_engine(pg_cluster.url(), isolation_level="AUTOCOMMIT")

    def set_read_only(on: bool) -> None:
        with admin.connect() as conn:
            conn.execute(text(f'ALTER DATABASE "{name}" SET default_transaction_read_only = {on}'))
            conn.execute(  # the server's pooled sessions reconnect (pre-ping) with the setting
                text("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                     "WHERE datname = :name AND pid <> pg_backend_pid()"),
                {"name": name},
            )  # fmt: skip

    try:
        with TestClient(create_app(Settings(database_url=url)), raise_server_exceptions=False) as c:
            before = counts(url)
            set_read_only(True)
            assert_could_not_save(consent(c, "ro1"))
            assert_could_not_save(c.get("/play?seed=4", follow_redirects=False))
            assert c.get("/api/health/ready").status_code == 503
            assert counts(url) == before
            set_read_only(False)
            assert consent(c, "ro1").status_code == 303
    finally:
        admin.dispose()
