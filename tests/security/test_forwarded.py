"""Forwarded headers are believed only from the proxies named in ``--forwarded-allow-ips``
(default none): a real server, asked directly and through the shipped HAProxy configuration.

What the server takes as the client's address shows in the login throttle's keys
(``address:...``), the same address every per-address limit counts."""

from __future__ import annotations

import http.cookiejar
import re
import time
import urllib.error
import urllib.parse
import urllib.request

import pytest
from sqlalchemy import create_engine, text

from app.console.throttle import PERIOD
from tests.live.server_process import ProxyProcess, ServerProcess

pytestmark = pytest.mark.slow  # each test starts real servers (and HAProxy)

CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
FORGED = "203.0.113.7"


def wrong_login(base: str, headers: dict[str, str], email: str = "lead@lab.example") -> int:
    """One wrong login to ``base`` with ``headers``; its status."""
    opener = urllib.request.build_opener(
        urllib.request.HTTPCookieProcessor(http.cookiejar.CookieJar())
    )
    page = opener.open(urllib.request.Request(base + "/login", headers=headers), timeout=30)
    token = CSRF.search(page.read().decode()).group(1)
    form = {"email": email, "password": "not the password", "csrf_token": token}
    request = urllib.request.Request(
        base + "/login", data=urllib.parse.urlencode(form).encode(), headers=headers
    )
    try:
        with opener.open(request, timeout=30) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def addresses(db_url: str) -> set[str]:
    engine = create_engine(db_url)
    try:
        with engine.connect() as conn:
            keys = conn.execute(text("select key from login_throttle")).scalars()
            return {k.removeprefix("address:") for k in keys if k.startswith("address:")}
    finally:
        engine.dispose()


@pytest.fixture
def db_url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'forwarded.sqlite'}"


def test_by_default_forwarded_headers_are_believed_from_nobody(tmp_path, db_url):
    # a small per-address limit, so that its attempts fit in one of the throttle's minutes
    # however slowly a loaded machine checks passwords
    limit = 4
    server = ServerProcess(
        db_url, tmp_path / "server.log", env={"SARTRUST_LOGIN_ATTEMPTS_PER_ADDRESS": str(limit)}
    ).start()
    try:
        # one loopback client rotating the header (and the account, so that only the
        # address's limit applies) is still one address: it is refused once over the limit
        codes: list[int] = []
        started = time.time()
        while 429 not in codes and len(codes) < 4 * limit:
            i = len(codes)
            codes.append(
                wrong_login(
                    server.base, {"X-Forwarded-For": f"198.51.100.{i}"}, f"u{i}@lab.example"
                )
            )
        ended = time.time()
    finally:
        server.stop()
    assert codes[-1] == 429 and set(codes[:-1]) == {401}, codes
    if int(started // PERIOD) == int(ended // PERIOD):  # no period boundary: the exact count
        assert len(codes) == limit + 1, codes
    assert addresses(db_url) == {"127.0.0.1"}


def test_a_named_proxy_is_believed(tmp_path, db_url):
    server = ServerProcess(
        db_url, tmp_path / "server.log", "--forwarded-allow-ips", "127.0.0.1"
    ).start()
    try:
        assert wrong_login(server.base, {"X-Forwarded-For": FORGED}) == 401
    finally:
        server.stop()
    assert addresses(db_url) == {FORGED}


def test_a_proxy_not_named_is_not_believed(tmp_path, db_url):
    server = ServerProcess(
        db_url, tmp_path / "server.log", "--forwarded-allow-ips", "192.0.2.1"
    ).start()
    try:
        assert wrong_login(server.base, {"X-Forwarded-For": FORGED}) == 401
    finally:
        server.stop()
    assert addresses(db_url) == {"127.0.0.1"}


@pytest.mark.skipif(not ProxyProcess.available(), reason="haproxy is not installed")
def test_behind_the_shipped_haproxy_a_client_cannot_claim_an_address(tmp_path, db_url):
    server = ServerProcess(
        db_url, tmp_path / "server.log", "--forwarded-allow-ips", "127.0.0.1"
    ).start()
    proxy = ProxyProcess([f"127.0.0.1:{server.port}"], tmp_path / "proxy.log").start(timeout=60)
    try:
        forged = {"X-Forwarded-For": FORGED, "Forwarded": f"for={FORGED}"}
        for _ in range(60):  # a loaded worker may be out of the proxy for a moment (503)
            try:
                code = wrong_login(proxy.base, forged)
            except urllib.error.HTTPError as exc:
                code = exc.code
            if code != 503:
                break
            time.sleep(0.5)
        assert code == 401
    finally:
        proxy.stop()
        server.stop()
    # HAProxy dropped the client's header and sent its real address (this machine's)
    assert addresses(db_url) == {"127.0.0.1"}
