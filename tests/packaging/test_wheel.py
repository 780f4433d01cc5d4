"""The package outside its checkout: build the sdist and the wheel, install the wheel into a
fresh virtual environment, and from an empty folder serve every page and run a bot study.

This is what ``pip install sartrust`` (or ``pipx install .``) gives a lab: the test fails when
a template, static file, migration or shipped protocol is missing from the wheel, or when any
code finds its files through the checkout. It needs the package index (pip installs the
dependencies into the new environment) and takes minutes.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import httpx
import pytest

from app import __version__
from app.shipped import SHIPPED
from tests.live.server_process import free_port, kill_tree, notify_socket, wait_ready

REPO = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]


def shipped_files() -> list[str]:
    """Every file of the shipped folders that git tracks (no caches), relative to the repo."""
    out = subprocess.run(
        ["git", "ls-files", *SHIPPED], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    assert len(out) > 40, out
    return out


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    """The sdist and the wheel built from it (``python -m build``), in a folder of their own."""
    out = tmp_path_factory.mktemp("dist")
    subprocess.run(
        [sys.executable, "-m", "build", "--outdir", str(out), str(REPO)],
        check=True, capture_output=True, timeout=900,
    )  # fmt: skip
    return out


@pytest.fixture(scope="module")
def installed(dist, tmp_path_factory) -> Path:
    """A fresh virtual environment with the wheel (and its dependencies) installed."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    (wheel,) = dist.glob("sartrust-*.whl")
    subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(wheel)],
        check=True, capture_output=True, timeout=1200,
    )  # fmt: skip
    return venv


def clean_env() -> dict[str, str]:
    """The environment without this checkout's traces (no PYTHONPATH, no SARTRUST_ settings)."""
    return {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("SARTRUST_") and k not in ("PYTHONPATH", "VIRTUAL_ENV")
    }


def test_the_wheel_and_the_sdist_carry_every_shipped_file(dist):
    (wheel,) = dist.glob("sartrust-*.whl")
    (sdist,) = dist.glob("sartrust-*.tar.gz")
    with zipfile.ZipFile(wheel) as z:
        in_wheel = set(z.namelist())
    with tarfile.open(sdist) as t:
        in_sdist = {name.split("/", 1)[1] for name in t.getnames() if "/" in name}
    for path in shipped_files():
        assert f"app/{path}" in in_wheel, path
        assert path in in_sdist, path
    # the message catalogs of every language (compiled when first used: no .mo file)
    catalogs = subprocess.run(
        ["git", "ls-files", "app/i18n/locale"],
        cwd=REPO, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    assert "app/i18n/locale/de/LC_MESSAGES/messages.po" in catalogs
    for path in catalogs:
        assert path in in_wheel and path in in_sdist, path
    assert not [n for n in in_wheel if "__pycache__" in n or n.endswith(".pyc")]


def test_from_an_empty_folder_every_page_answers_and_bots_complete_a_study(installed, tmp_path):
    here = tmp_path / "empty"
    here.mkdir()
    env = clean_env()
    sartrust = str(installed / "bin" / "sartrust")

    version = subprocess.run([sartrust, "--version"], capture_output=True, text=True, env=env)
    assert version.stdout.strip() == __version__

    # the starter protocol and the shipped ones, from the installed package
    new = subprocess.run(
        [sartrust, "protocol", "new", "pilot"], cwd=here, capture_output=True, text=True, env=env
    )
    assert new.returncode == 0, new.stderr
    listed = subprocess.run(
        [sartrust, "protocol", "list"], cwd=here, capture_output=True, text=True, env=env
    )
    assert listed.stdout.split() == ["ablation-2x2", "li-zhang-2024-sim", "li-zhang-2024"]
    (here / "pilot.yaml").unlink()

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    log_path = tmp_path / "serve.log"
    with notify_socket() as (address, sock), open(log_path, "wb") as log:
        proc = subprocess.Popen(
            [sartrust, "serve", "--port", str(port), "--time-scale", "100"],
            cwd=here, stdout=log, stderr=log, env={**env, "NOTIFY_SOCKET": address},
        )  # fmt: skip
        try:
            wait_ready(sock, proc, 300, log_path)
            check_pages(base, log_path, sartrust, here, env)
            bots = subprocess.run(
                [sartrust, "bots", "2", "--server", base, "--seed", "1", "--practice-trials", "1"],
                cwd=here, capture_output=True, text=True, env=env, timeout=1200,
            )  # fmt: skip
            assert bots.returncode == 0, bots.stderr[-3000:]
            summaries = json.loads(bots.stdout)
            assert [s["status"] for s in summaries] == ["completed", "completed"]
            # a finished participant's pages and their trials on the console
            code = summaries[0]["code"]
            with httpx.Client(base_url=base, timeout=60) as http:
                done = http.get(f"/p/{code}", follow_redirects=True)  # their last page
                assert done.status_code == 200 and summaries[0]["completion_code"] in done.text
                assert http.get(f"/p/{code}/withdraw").status_code == 200
            with console_client(base, sartrust, here, env) as client:
                page = client.get(f"/console/participants/{code}")
                assert page.status_code == 200
                for token in re.findall(r'href="/console/trials/([^"]+)"', page.text)[:2]:
                    assert client.get(f"/console/trials/{token}").status_code == 200
        finally:
            kill_tree(proc)
    # the database was created in the folder the server ran in, and nothing else appeared
    assert {p.name for p in here.iterdir()} <= {
        "sartrust.sqlite", "sartrust.sqlite-wal", "sartrust.sqlite-shm",
    }  # fmt: skip


STATIC = re.compile(r'(?:src|href)="(/static/[^"?#]+)')


def check_pages(base: str, log_path: Path, sartrust: str, here: Path, env: dict) -> None:
    statics: set[str] = set()
    with httpx.Client(base_url=base, timeout=60) as http:

        def page(path: str, status: int = 200) -> httpx.Response:
            r = http.get(path, follow_redirects=True)
            assert r.status_code == status, (path, r.status_code, r.text[:500])
            statics.update(STATIC.findall(r.text))
            return r

        page("/")
        assert http.get("/favicon.ico").status_code == 200
        trial = page("/play?seed=3")
        assert "/play/" in str(trial.url)
        page("/study")  # the default study's consent page
        page("/login")
        token = re.search(r"/setup\?token=(\S+)", log_path.read_text()).group(1)
        page(f"/setup?token={token}")
        assert http.get("/api/health/ready").status_code == 200
        for path in sorted(statics):
            assert http.get(path).status_code == 200, path
        assert len(statics) >= 5, statics

    with console_client(base, sartrust, here, env) as client:
        home = client.get("/console")
        assert home.status_code == 200
        # the shipped-protocol picker lists the installed package's protocols ...
        options = re.findall(r"<option>([^<]+\.yaml)</option>", home.text)
        assert options == ["ablation-2x2.yaml", "li-zhang-2024-sim.yaml", "li-zhang-2024.yaml"]
        # ... and creates a study from one of them, wherever the server runs
        csrf = re.search(r'name="csrf_token" value="([^"]+)"', home.text).group(1)
        made = client.post(
            "/console/studies",
            data={"csrf_token": csrf, "shipped": "ablation-2x2.yaml"},
        )
        assert made.status_code == 303, made.text[:1000]
        study_page = client.get(made.headers["location"])
        assert study_page.status_code == 200 and "ablation" in study_page.text
        assert client.get("/docs").status_code == 200
        assert client.get("/openapi.json").json()["info"]["version"] == __version__


class console_client:
    """An httpx client logged in to the console as an account made with ``sartrust admin``."""

    EMAIL, PASSWORD = "lab@example.org", "a long enough passphrase 123"

    def __init__(self, base: str, sartrust: str, here: Path, env: dict) -> None:
        self.base, self.sartrust, self.here, self.env = base, sartrust, here, env

    def __enter__(self) -> httpx.Client:
        listed = subprocess.run(
            [self.sartrust, "admin", "list"], cwd=self.here, capture_output=True, text=True,
            env=self.env,
        )  # fmt: skip
        if self.EMAIL not in listed.stdout:
            subprocess.run(
                [self.sartrust, "admin", "add", self.EMAIL, "--password-stdin"],
                input=self.PASSWORD + "\n", text=True, check=True, cwd=self.here, env=self.env,
                capture_output=True,
            )  # fmt: skip
        self.client = httpx.Client(base_url=self.base, timeout=60)
        form = self.client.get("/login").text
        csrf = re.search(r'name="csrf_token" value="([^"]+)"', form).group(1)
        done = self.client.post(
            "/login", data={"email": self.EMAIL, "password": self.PASSWORD, "csrf_token": csrf}
        )
        assert done.status_code == 303, done.text[:500]
        return self.client

    def __exit__(self, *exc: object) -> None:
        self.client.close()
