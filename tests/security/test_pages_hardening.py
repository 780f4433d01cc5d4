"""Security headers, relative websocket URLs, the page limit on the study link, ASCII digits
only, the console's stream cap per login, and the proxy's own error pages."""

from __future__ import annotations

import re
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from app.study.answers import validate_ratings
from app.study.flow_errors import AnswerError
from app.study.protocol import Item
from app.web.headers import CSP
from app.web.proxy_pages import PAGES, errorfile
from tests.live.server_process import HAPROXY, ProxyProcess, free_port

from .conftest import client

REPO = Path(__file__).resolve().parents[2]


def test_every_answer_carries_the_security_headers(make_app):
    app = make_app()
    c = client(app)
    for path in ("/study", "/login", "/api/health", "/no-such-page", "/static/css/base.css"):
        r = c.get(path)
        assert r.headers["content-security-policy"] == CSP, path
        assert r.headers["x-frame-options"] == "DENY"
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["referrer-policy"] == "no-referrer"
        assert "strict-transport-security" not in r.headers  # plain http: no HSTS
    policy = dict(p.strip().split(" ", 1) for p in CSP.split(";"))
    assert policy["script-src"] == "'self'" and policy["frame-ancestors"] == "'none'"
    tls = client(app)
    tls.base_url = tls.base_url.copy_with(scheme="https")
    assert tls.get("/study").headers["strict-transport-security"] == "max-age=31536000"


def test_no_template_holds_an_inline_script_or_handler():
    for path in (REPO / "templates").rglob("*.html"):
        text = path.read_text()
        for tag in re.findall(r"<script\b[^>]*>", text):
            assert "src=" in tag, f"{path.name}: inline script {tag}"
        assert not re.search(r"\son[a-z]+\s*=", text), f"{path.name}: an inline event handler"


def test_the_play_page_names_its_socket_by_path_whatever_the_host_header(make_app):
    app = make_app()
    c = client(app)
    r = c.get("/play?seed=3", headers={"host": "evil.example:666"}, follow_redirects=True)
    assert r.status_code == 200
    (url,) = re.findall(r'data-ws-url="([^"]*)"', r.text)
    assert url.startswith("/ws/trial/") and "evil" not in r.text


def test_the_study_link_counts_toward_the_page_limit(make_app):
    app = make_app(limits={"pages": "5/minute"})
    c = client(app, "10.0.0.9")
    codes = [c.get("/study").status_code for _ in range(6)]
    assert codes == [200] * 5 + [429]
    assert client(app, "10.0.0.10").get("/study").status_code == 200  # per address


@pytest.mark.parametrize("digit", ["٣", "३", "３", "𝟑", "³"])
def test_ratings_take_ascii_digits_only(digit):
    item = Item(id="easy", text="Easy?", low="0", high="10")
    with pytest.raises(AnswerError):
        validate_ratings([item], {"easy": digit})
    assert validate_ratings([item], {"easy": "3"}) == {"easy": 3}


def test_shipped_error_pages_are_the_apps_own():
    for status in PAGES:
        shipped = (REPO / "deploy" / "errors" / f"{status}.http").read_bytes()
        assert shipped == errorfile(status)
        head, _, body = shipped.partition(b"\r\n\r\n")
        assert head.startswith(f"HTTP/1.1 {status} ".encode())
        assert b"Retry-After: 30" in head and int(
            re.search(rb"Content-Length: (\d+)", head).group(1)
        ) == len(body)
        assert PAGES[status][0].encode() in body and b"Try again" in body


@pytest.mark.skipif(not ProxyProcess.available(), reason="haproxy is not installed")
def test_with_no_worker_up_haproxy_answers_with_the_apps_503_page(tmp_path):
    from app.live.hosting.proxy import haproxy_config

    port = free_port()
    config = tmp_path / "haproxy.cfg"
    config.write_text(
        haproxy_config(
            [f"127.0.0.1:{free_port()}"],  # nothing listens there
            bind=f"127.0.0.1:{port}",
            errors=str(REPO / "deploy" / "errors"),
        )
    )
    proc = subprocess.Popen([HAPROXY, "-db", "-f", str(config)], stderr=subprocess.DEVNULL)
    try:
        answer = None
        for _ in range(600):  # until it listens (HAProxy has no readiness signal)
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/study", timeout=30)
            except urllib.error.HTTPError as exc:
                answer = exc
                break
            except OSError:
                time.sleep(0.05)
        assert answer is not None and answer.code == 503
        assert answer.headers["Retry-After"] == "30"
        assert PAGES[503][0] in answer.read().decode()
    finally:
        proc.terminate()
        proc.wait(10)
