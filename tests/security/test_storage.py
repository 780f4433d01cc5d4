"""Storage failures said plainly: a read-only database refuses the start in one line, and the
readiness check tells a full disk from a working one (real mounts: root only)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from starlette.testclient import TestClient

from app.data.db import upgrade
from app.web.config import Settings
from app.web.main import create_app

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="mounts a small tmpfs (root only)")


def test_the_server_refuses_to_start_on_a_read_only_database(mount):
    url = f"sqlite:///{mount / 'ro.sqlite'}"
    upgrade(url)
    subprocess.run(["mount", "-o", "remount,ro", str(mount)], check=True)
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--db", url, "--port", "8239"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode != 0
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith("sartrust serve: the database") and "cannot be written" in lines[-1]
    assert "Traceback" not in done.stderr


def test_readiness_says_a_full_disk_and_recovers_when_space_returns(mount):
    url = f"sqlite:///{mount / 'full.sqlite'}"
    with TestClient(create_app(Settings(database_url=url))) as client:
        assert client.get("/api/health/ready").json() == {"ok": True, "database": "writable"}
        filler = mount / "filler"
        subprocess.run(["dd", "if=/dev/zero", f"of={filler}", "bs=64k"], capture_output=True)
        r = client.get("/api/health/ready")
        assert r.status_code == 503 and r.json()["database"] == "not writable"
        assert "full" in r.json()["detail"]
        assert client.get("/api/health").status_code == 200  # alive all the same
        filler.unlink()
        assert client.get("/api/health/ready").status_code == 200
