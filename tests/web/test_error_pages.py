"""Every error a visitor can meet is a styled page in plain words; `/api` keeps JSON errors."""

from __future__ import annotations

import re

import pytest
from fastapi import HTTPException, Request
from starlette.testclient import TestClient

from app.live.settings import LiveSettings
from app.web.config import Settings
from app.web.errors import message_page
from app.web.main import create_app

#: the thread writer: no writer process to spawn and stop per app (the pages do not depend on it)
THREAD = LiveSettings(writer="thread")
STYLED = ('<link rel="stylesheet" href="/static/css/base.css">', "/static/css/pages.css")


@pytest.fixture
def client(migrated_sqlite_url):
    app = create_app(Settings(database_url=migrated_sqlite_url, live=THREAD))

    @app.get("/boom")
    async def boom() -> None:
        raise RuntimeError("a bug")

    @app.get("/api/boom")
    async def api_boom() -> None:
        raise RuntimeError("a bug")

    @app.get("/busy")
    async def busy() -> None:
        raise HTTPException(429, "Too many sign-in attempts. Wait a little.", {"Retry-After": "30"})

    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


def title_and_message(html: str) -> tuple[str, str]:
    title = re.search(r'<h1 id="message-title">(.*?)</h1>', html, re.S)
    text = re.search(r'<p class="message-text[^"]*">(.*?)</p>', html, re.S)
    assert title and text, html
    return title.group(1).strip(), text.group(1).strip()


def assert_styled_page(response, status: int) -> tuple[str, str]:
    assert response.status_code == status
    assert response.headers["content-type"].startswith("text/html")
    for piece in STYLED:
        assert piece in response.text
    assert f'data-status="{status}"' in response.text
    assert "next-steps" in response.text and 'class="btn' in response.text  # a way on
    return title_and_message(response.text)


@pytest.mark.parametrize("seed", ["abc", "-1", "3.5", "2147483648", "１２", "1e3"])
def test_a_bad_demo_seed_is_a_page_that_says_what_a_seed_must_be(client, seed):
    title, message = assert_styled_page(client.get("/play", params={"seed": seed}), 422)
    assert title == "This game number cannot be used"
    assert "whole number from 0 to 2,147,483,647" in message
    assert 'href="/play"' in client.get("/play", params={"seed": seed}).text


def test_a_good_demo_seed_still_starts_a_game(client):
    for seed in ("0", "3", "2147483647"):
        r = client.get("/play", params={"seed": seed}, follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"].startswith("/play/")


@pytest.mark.parametrize(
    ("url", "status", "title"),
    [
        ("/play/doesnotexist", 404, "This game does not exist"),
        ("/no/such/page", 404, "Page not found"),
        ("/p/abcdefghijk", 404, "Unknown participant"),
        ("/p/short", 404, "Unknown participant"),
        ("/boom", 500, "Something went wrong on our side"),
        ("/busy", 429, "Please wait a moment"),
    ],
)
def test_error_pages_are_styled_with_a_plain_message(client, url, status, title):
    got_title, message = assert_styled_page(client.get(url), status)
    assert got_title == title
    assert "{" not in message and "detail" not in message


def test_a_detail_sentence_becomes_the_message_and_retry_after_a_try_again_button(client):
    r = client.get("/busy")
    _, message = title_and_message(r.text)
    assert message == "Too many sign-in attempts. Wait a little."
    assert r.headers["retry-after"] == "30"
    assert "try again in 30 seconds" in r.text
    assert re.search(r'<a class="btn btn-primary" href="/busy" data-retry>Try again</a>', r.text)


def test_wrong_method_is_a_page_too(client):
    assert_styled_page(client.post("/"), 405)


def test_api_errors_stay_json(client):
    r = client.get("/api/nope")
    assert (r.status_code, r.json()) == (404, {"detail": "Not Found"})
    r = client.get("/api/trials/x")
    assert (r.status_code, r.json()) == (404, {"detail": "unknown trial"})
    r = client.get("/api/boom")
    assert (r.status_code, r.json()) == (500, {"detail": "internal server error"})
    assert r.headers["content-type"] == "application/json"


def test_home_and_favicon(client):
    r = client.get("/")
    assert r.status_code == 200
    for piece in (*STYLED, 'href="/study"', 'href="/play"'):
        assert piece in r.text
    icon = client.get("/favicon.ico")
    assert icon.status_code == 200 and icon.headers["content-type"] == "image/x-icon"
    assert icon.content[:4] == b"\x00\x00\x01\x00"  # an ICO file


def test_demo_switched_off_and_demo_full_are_pages(migrated_sqlite_url):
    url = migrated_sqlite_url
    off = create_app(
        Settings(database_url=url, live=LiveSettings(demo_enabled=False, writer="thread"))
    )
    with TestClient(off) as c:
        title, _ = assert_styled_page(c.get("/play"), 404)
        assert title == "Demo games are switched off"
        assert 'href="/play"' not in c.get("/").text  # the start page offers no demo
    full = create_app(
        Settings(database_url=url, live=LiveSettings(demo_max_trials=1, writer="thread"))
    )
    with TestClient(full) as c:
        assert c.get("/play", follow_redirects=False).status_code == 303
        r = c.get("/play", follow_redirects=False)
        title, message = assert_styled_page(r, 429)
        assert title == "All demo games are taken" and "1 demo game is running" in message
        assert r.headers["retry-after"] == "60"


def test_try_again_never_leads_to_another_host(migrated_sqlite_url):
    app = create_app(Settings(database_url=migrated_sqlite_url, live=THREAD))

    @app.get("/{anything:path}")
    async def limited(request: Request):
        return message_page(request, 429, headers={"Retry-After": "5"})

    with TestClient(app) as c:
        r = c.get("http://testserver//evil.example/x?a=1")
        assert r.status_code == 429
        assert 'href="/evil.example/x?a=1" data-retry' in r.text
