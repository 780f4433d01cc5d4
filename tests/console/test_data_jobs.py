"""The console's export and report made in the server process: any study name, progress to
the page, and a database that cannot be read told apart from an unknown study."""

from __future__ import annotations

import io
import threading
import zipfile

import pytest
from sqlalchemy import create_engine, text

from app.console.data_jobs import DataJobs
from app.data.db import make_engine, upgrade
from tests.console.conftest import add_account, login, session_csrf
from tests.export.synthetic import add_participant, add_trial

pytestmark = pytest.mark.slow

NAMES = ("-x", "a/b", "Étude ünïcode 試験", "--help")


@pytest.fixture
def db_url(migrated_database) -> str:
    """The console's app on SQLite, then on PostgreSQL (migrated: ``tests/conftest.py``)."""
    return migrated_database


CONDITIONS = ("baseline", "baseline", "trust_preserved", "trust_preserved")
EVENTS = 1 + 3 * len(CONDITIONS) * 10  # header, 3 participants' games of 10 events


def _add_study(url: str, name: str, first: int, n: int = 3, events: int = 10) -> None:
    engine = make_engine(url)
    try:
        for p in range(first, first + n):
            pid = add_participant(engine, p, study=name)
            for i, condition in enumerate(CONDITIONS, 1):
                add_trial(engine, pid, i, condition=condition, n_events=events, seed=100 * p + i)
    finally:
        engine.dispose()


@pytest.fixture
def named_client(make_client, db_url):
    upgrade(db_url)
    for k, name in enumerate(NAMES):
        _add_study(db_url, name, first=10 * k)
    add_account(db_url)
    client = make_client()
    assert login(client).status_code == 303
    return client


def _events_of(content: bytes) -> tuple[set[str], list[str]]:
    with zipfile.ZipFile(io.BytesIO(content)) as z:
        names = set(z.namelist())
        folder = next(iter(names)).split("/")[0]
        return names, z.read(f"{folder}/events.csv").decode().splitlines()


def test_any_study_name_exports_and_reports(named_client):
    """Names the command line would take for options (``-x``, ``--help``), a ``/`` and
    unicode: each its own data, from the console page's own links."""
    client = named_client
    home = client.get("/console").text
    for name in NAMES:
        assert f'data-job-study="{name}"' in home
        got = client.get(f"/console/studies/{name}/export.zip")
        assert got.status_code == 200, (name, got.text[:300])
        assert got.headers["content-type"] == "application/zip"
        files, events = _events_of(got.content)
        assert any(f.endswith("/datapackage.json") for f in files)
        assert len(events) == EVENTS  # this study's own
        with zipfile.ZipFile(io.BytesIO(got.content)) as z:
            participants = z.read(next(f for f in files if f.endswith("/participants.csv")))
        assert participants.decode().count(name if "," not in name else f'"{name}"') == 3
    report = client.get("/console/studies/a/b/report")
    assert report.status_code == 200 and "SARTrust analysis" in report.text
    assert "(study a/b)" in report.text


def test_a_job_shows_its_progress_and_its_result(named_client):
    """The page's way: start a job, read its state, fetch the result; the job's last state
    names the file written last and its rows written of all."""
    client = named_client
    csrf = session_csrf(client)
    refused = client.post("/console/data-jobs", data={"kind": "export", "study": "-x"})
    assert refused.status_code == 403  # no CSRF token: nothing started
    started = client.post(
        "/console/data-jobs", data={"kind": "export", "study": "-x"}, headers={"X-CSRF-Token": csrf}
    )
    assert started.status_code == 202, started.text
    job = started.json()
    assert job["state"] in ("queued", "running", "done") and job["study"] == "-x"
    # the no-script link asks for the same export while it is made: it waits for that job
    assert client.get("/console/studies/-x/export.zip").status_code == 200
    state = client.get(job["url"]).json()
    assert state["state"] == "done" and state["error"] is None
    got = client.get(state["result"])
    assert got.status_code == 200 and got.headers["content-type"] == "application/zip"
    assert 'filename="-x-export.zip"' in got.headers["content-disposition"]
    files, events = _events_of(got.content)
    assert len(events) == EVENTS
    csvs = sorted(f for f in files if f.endswith(".csv"))
    assert state["files_done"] == len(csvs)  # one step per CSV file, each told when written
    assert state["file"] == "participants_wide.csv" and f"-x-export/{state['file']}" in csvs
    assert state["done"] == 3  # its rows: one per participant
    assert (
        client.post(
            "/console/data-jobs",
            data={"kind": "nope", "study": "-x"},
            headers={"X-CSRF-Token": csrf},
        ).status_code
        == 422
    )
    assert (
        client.post(
            "/console/data-jobs",
            data={"kind": "nope", "study": "-x"},
            headers={"X-CSRF-Token": csrf},
        ).json()["detail"]
        == "unknown kind 'nope' (export or report)"
    )
    assert client.get("/console/data-jobs/not-a-job").status_code == 404


def test_an_unknown_study_is_404_with_the_studies_named(named_client):
    client = named_client
    for path in ("/console/studies/nope/export.zip", "/console/studies/no/pe/report"):
        got = client.get(path)
        assert got.status_code == 404, got.text
        assert "no study" in got.text and "a/b" in got.text  # and the studies there are


def test_a_database_that_cannot_be_read_is_503_not_no_study(tmp_path):
    """A database file that cannot be opened (its folder gone, as with a mount lost): the job
    says the database cannot be read, with status 503, not "no study"."""
    gone = tmp_path / "gone"
    gone.mkdir()
    url = f"sqlite:///{gone / 'db.sqlite'}"
    upgrade(url)
    _add_study(url, "-x", first=0, n=1)
    gone.joinpath("db.sqlite").unlink()
    for extra in gone.iterdir():
        extra.unlink()
    gone.rmdir()
    engine = make_engine(url)
    jobs = DataJobs(engine, list)
    try:
        for kind in ("export", "report"):
            job = jobs.start(kind, "-x", owner=1)
            assert job.future is not None
            job.future.result(timeout=600)
            assert job.state == "failed" and job.status == 503, (kind, job.error)
            assert job.error is not None and "cannot be read now" in job.error
            assert "no study" not in job.error
    finally:
        jobs.close()
        engine.dispose()


@pytest.mark.postgresql
def test_the_database_going_away_during_an_export_gives_503_then_it_works_again(pg_cluster):
    """PostgreSQL drops every connection (as on a restart) while the export reads: the job
    fails with 503 and ``Retry-After``, the server goes on, and the same export then succeeds."""
    url = pg_cluster.new_database()
    upgrade(url)
    _add_study(url, "a/b", first=0)
    add_account(url)
    from starlette.testclient import TestClient

    from app.live.settings import LiveSettings
    from app.web.config import Settings
    from app.web.main import create_app

    settings = Settings(database_url=url, live=LiveSettings(time_scale=10.0, writer="thread"))
    with TestClient(create_app(settings)) as client:
        assert login(client).status_code == 303
        csrf = session_csrf(client)
        admin = create_engine(url, isolation_level="AUTOCOMMIT")
        locker = create_engine(url)
        database = url.rsplit("/", 1)[1]
        with locker.connect() as holder:
            # the export's read waits behind this lock: a fixed point to drop the connections at
            tx = holder.begin()
            holder.execute(text("LOCK TABLE study_participants IN ACCESS EXCLUSIVE MODE"))
            job = client.post(
                "/console/data-jobs",
                data={"kind": "export", "study": "a/b"},
                headers={"X-CSRF-Token": csrf},
            ).json()
            waiting = threading.Event()
            with admin.connect() as watch:
                for _ in range(6000):
                    n = watch.execute(
                        text(
                            "SELECT count(*) FROM pg_stat_activity WHERE datname = :d "
                            "AND wait_event_type = 'Lock' "
                            "AND query ILIKE '%GROUP BY study_participants.study%'"
                        ),
                        {"d": database},
                    ).scalar()
                    if n:
                        waiting.set()
                        break
                    waiting.wait(0.05)
                assert waiting.is_set(), "the export never reached the database"
                watch.execute(
                    text(
                        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = :d "
                        "AND pid <> pg_backend_pid() AND pid <> :holder"
                    ),
                    {"d": database, "holder": holder.connection.dbapi_connection.info.backend_pid},
                )
            tx.rollback()
        admin.dispose()
        locker.dispose()
        for _ in range(6000):  # the job ends (its thread saw the connection go)
            state = client.get(job["url"]).json()
            if state["state"] not in ("queued", "running"):
                break
            waiting.clear()
            waiting.wait(0.05)
        failed = client.get(f"{job['url']}/result")
        assert failed.status_code == 503, failed.text
        assert failed.headers["retry-after"] == "60"
        assert "cannot be read now" in failed.text
        state = client.get(job["url"]).json()
        assert state["state"] == "failed" and state["status"] == 503
        again = client.get("/console/studies/a/b/export.zip")
        assert again.status_code == 200 and len(_events_of(again.content)[1]) == EVENTS
