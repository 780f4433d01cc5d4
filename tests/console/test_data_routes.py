"""The console's export download and report: behind login, real export and analysis."""

from __future__ import annotations

import io
import zipfile

import pytest

from app.data.db import make_engine, upgrade
from tests.console.conftest import add_account, login
from tests.export.synthetic import add_participant, add_trial

pytestmark = pytest.mark.slow


@pytest.fixture
def study_client(make_client, db_url):
    upgrade(db_url)
    engine = make_engine(db_url)
    try:
        for p in range(3):
            pid = add_participant(engine, p)
            for i, condition in enumerate(
                ("baseline", "baseline", "trust_preserved", "trust_preserved"), 1
            ):
                add_trial(engine, pid, i, condition=condition, n_events=40, seed=10 * p + i)
    finally:
        engine.dispose()
    add_account(db_url)
    return make_client()


def test_a_logged_in_experimenter_downloads_the_export_and_reads_the_report(study_client):
    client = study_client
    assert client.get(
        "/console/studies/synthetic/export.zip", follow_redirects=False
    ).status_code in (303, 401, 307)
    assert login(client).status_code in (302, 303)
    home = client.get("/console")
    assert "/console/studies/synthetic/export.zip" in home.text
    got = client.get("/console/studies/synthetic/export.zip")
    assert got.status_code == 200 and got.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(got.content)) as z:
        names = set(z.namelist())
        assert (
            "synthetic-export/events.csv" in names and "synthetic-export/datapackage.json" in names
        )
        events = z.read("synthetic-export/events.csv").decode().splitlines()
    assert (
        events[0].startswith("trial,time,sender,receiver,type,weight")
        and len(events) == 1 + 3 * 4 * 40
    )
    report = client.get("/console/studies/synthetic/report")
    assert report.status_code == 200 and "SARTrust analysis" in report.text
    assert "data:image/png;base64," in report.text
    missing = client.get("/console/studies/nope/report")
    assert missing.status_code == 404
