"""A study completed by bots against a real server (real SQLite, real websockets), exported."""

from __future__ import annotations

import asyncio
import fcntl
import os
import pickle
import shutil
import sqlite3
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from app.bots.participant import run_bots
from app.game.scripted_human import MODERATE_THETA
from app.participants import ParticipantSettings
from tests.admission import LAPTOP_REPORT
from tests.bots.conftest import REPO, Server, start_server, stop_server

#: every optional block on, so that every file has rows
EXTRA = (
    "demographics: {enabled: true}\n"
    "trust_probe: {enabled: true, in_practice: true}\n"
    "nasa_tlx: {enabled: true}\n"
    "attention_checks: {enabled: true}\n"
    "trust: {max_se: 50, min_commands: 3}\n"
)


@dataclass
class Study:
    server: Server
    summaries: list[dict]
    out: Path  # `sartrust export` of the finished study

    @property
    def db_url(self) -> str:
        return f"sqlite:///{self.server.db}"


def sartrust(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


#: synthetic participants who talk to the robots about 3 times as often as the default ones
TALKATIVE = ParticipantSettings.model_validate(
    {
        "commands": {
            "theta": {
                **ParticipantSettings().commands.theta,
                "baseline_inquire": -1.2,
                "baseline_instruct": -0.2,
            }
        }
    }
)


@pytest.fixture(scope="session")
def study(tmp_path_factory: pytest.TempPathFactory) -> Study:
    """Three bots through a short protocol with every optional block, then the export: made
    once per run. Under pytest-xdist the first worker to need it makes it in the run's folder
    (shared by the workers) under a lock, and the others take it from there; the tests only read
    it."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the run's folder, above each worker's own
    folder, made = base / "export-study", base / "export-study.pickle"
    with open(base / "export-study.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not made.exists():
            shutil.rmtree(folder, ignore_errors=True)  # what a failed attempt left
            folder.mkdir()
            study = made_study(folder)
            made.write_bytes(pickle.dumps((study.server.url, study.summaries)))
            return study
    url, summaries = pickle.loads(made.read_bytes())
    server = Server(url, folder / "exported.sqlite", folder / "exported.yaml", process=None)
    return Study(server, summaries, folder / "out")


def made_study(tmp: Path) -> Study:
    """:func:`study`, made in the folder ``tmp`` (its server stopped)."""
    server = start_server(tmp, name="exported", trials=2, limit=60.0, time_scale=40.0, extra=EXTRA)
    try:
        summaries = asyncio.run(
            run_bots(
                3,
                server.url,
                seed=4,
                practice_trials=2,
                theta=MODERATE_THETA,
                timeout=300,
                db=f"sqlite:///{server.db}",  # the bots' latent trust: latent_trust.csv
                participants=TALKATIVE,  # enough practice commands for the grounding fit
                # one reports its tab hidden on every game page: interactions.csv has rows
                behaviours=["switch_tabs", "complete", "complete"],
            )
        )
        # a visitor on a phone, screened out before consent: visitor_outcomes.csv has a row
        phone = {**LAPTOP_REPORT, "adm_fine_pointer": "0", "adm_hover": "0",
                 "adm_touch_points": "5", "adm_width": "390", "adm_height": "844"}  # fmt: skip
        refused = httpx.post(f"{server.url}/study", data={"step": "check", **phone})
        assert refused.status_code == 403 and 'data-rule="keyboard"' in refused.text
    finally:
        stop_server(server)
    # an experimenter's action on the study, so that console_actions.csv has a row
    with sqlite3.connect(server.db) as conn:
        conn.execute(
            "insert into console_actions (at, experimenter, action, target_kind, target, study, "
            "reason, data) values ('2026-01-01 10:00:00', 'ann@lab.org', 'study paused', "
            "'study', 'exported', 'exported', 'checking the data', '{\"from\": \"open\"}')"
        )
    out = tmp / "out"
    done = sartrust(
        "export", "--db", f"sqlite:///{server.db}", "--out", str(out),
        "--protocol", str(server.protocol),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return Study(server, summaries, out)
