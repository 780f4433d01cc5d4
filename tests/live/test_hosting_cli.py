"""The shipped proxy configuration and the command line of several workers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import main
from app.live.hosting.proxy import SHIPPED_BIND, SHIPPED_WORKERS, haproxy_config
from tests.live.server_process import HAPROXY, REPO


def test_the_shipped_config_is_what_proxy_config_prints(capsys):
    shipped = (REPO / "deploy" / "haproxy.cfg").read_text()
    assert shipped == haproxy_config(SHIPPED_WORKERS, bind=SHIPPED_BIND)
    assert main(["proxy-config"]) == 0
    assert capsys.readouterr().out == shipped


def test_proxy_config_routes_sockets_by_token_and_checks_readiness():
    text = haproxy_config(["10.0.0.1:8001", "10.0.0.2:8001", "10.0.0.3:8001"], bind="*:80")
    assert "bind *:80" in text
    sockets = text.split("\nbackend trial_sockets")[1].split("\nbackend pages")[0]
    assert "balance uri" in sockets and "hash-type consistent" in sockets
    assert "option httpchk GET /api/health/ready" in sockets
    for i, w in enumerate(["10.0.0.1:8001", "10.0.0.2:8001", "10.0.0.3:8001"], start=1):
        assert f"server w{i} {w}\n" in sockets
        assert f"server w{i} {w} track trial_sockets/w{i}" in text
    with pytest.raises(ValueError):
        haproxy_config([])


@pytest.mark.skipif(not Path(HAPROXY).exists(), reason="haproxy is not installed")
def test_haproxy_accepts_the_shipped_config():
    done = subprocess.run(
        [HAPROXY, "-c", "-f", str(REPO / "deploy" / "haproxy.cfg")], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.parametrize(
    "args",
    [["--workers", "2"], ["--hosting", "shared"]],
    ids=["workers", "shared"],
)
def test_several_workers_on_sqlite_are_refused_clearly(tmp_path, args):
    db = tmp_path / "db.sqlite"
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--db", f"sqlite:///{db}", "--port", "0", *args],
        capture_output=True, text=True, cwd=REPO, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2
    assert "several workers need a PostgreSQL database" in done.stderr
    assert not db.exists()  # nothing was created


def test_workers_must_be_positive(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--db", f"sqlite:///{tmp_path / 'x'}",
         "--workers", "0"],
        capture_output=True, text=True, cwd=REPO, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and "--workers must be at least 1" in done.stderr
