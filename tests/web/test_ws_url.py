"""The trial page names its websocket by its path: the page's script (``resolveWsUrl``) and the
bots (``resolve_ws_url``) make it ws:// or wss:// with the page's own scheme and host, so
wss:// behind https and nothing taken from the request's Host header."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

from app.live.client import resolve_ws_url
from app.live.settings import LiveSettings
from app.web.config import Settings
from app.web.main import create_app


@pytest.mark.parametrize(
    ("base", "scheme"), [("http://testserver", "ws"), ("https://testserver", "wss")]
)
def test_the_trial_socket_follows_the_page_scheme(migrated_sqlite_url, base, scheme):
    app = create_app(
        Settings(
            database_url=migrated_sqlite_url,
            live=LiveSettings(writer="thread"),  # no writer process to spawn and stop
        )
    )
    with TestClient(app, base_url=base) as client:
        page = client.get("/play?seed=3", follow_redirects=True)
        (url,) = re.findall(r'data-ws-url="([^"]+)"', page.text)
        assert url.startswith("/ws/trial/")
        assert resolve_ws_url(url, str(page.url)).startswith(f"{scheme}://testserver/ws/trial/")
