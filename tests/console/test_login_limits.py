"""Login attempts cost a bounded amount and their limits cannot be aimed at a person: counted
in the database before the password is checked (shared by every worker, kept across a
restart), a few checks at once, and a browser that logged in before is let through while an
attacker fails from elsewhere (``app.web.routes.login``, ``app.console.throttle``)."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import pytest
from argon2 import PasswordHasher
from starlette.testclient import TestClient

from app.console import accounts, throttle
from app.data.db import make_engine, session_factory, upgrade
from app.live.settings import LiveSettings
from app.web.config import Settings
from app.web.main import create_app

from .conftest import EMAIL, PASSWORD, add_account, csrf_of, login

WRONG = "not the password at all"


def _settings(url: str, **extra) -> Settings:
    return Settings(database_url=url, live=LiveSettings(time_scale=10.0, writer="thread"), **extra)


def _from(client: TestClient, address: str) -> TestClient:
    """Another browser at ``address`` on the same running app (its lifespan already ran)."""
    return TestClient(client.app, client=(address, 40000))


@pytest.mark.usefixtures("production_hasher")  # checks that take time
def test_concurrent_wrong_logins_check_a_bounded_number_of_passwords(make_client, db_url, query):
    add_account(db_url)
    client = make_client(login_concurrent_checks=2)
    token = csrf_of(client.get("/login").text)

    def attempt(_: int) -> int:
        return client.post(
            "/login",
            data={"email": EMAIL, "password": WRONG, "csrf_token": token},
            follow_redirects=False,
        ).status_code

    with ThreadPoolExecutor(40) as pool:
        codes = list(pool.map(attempt, range(40)))
    checked = codes.count(401)
    assert set(codes) <= {401, 429}
    # counted before checking: never more checks than the limit of the account and address
    assert 1 <= checked <= 5, codes
    auth = client.app.state.auth
    assert auth.peak_checking <= 2 and auth.checking == 0
    stored = dict(query("select key, attempts from login_throttle"))
    assert stored[f"account-address:{EMAIL}:testclient"] == checked
    # the rest of the limit, one by one; then even the right password waits, from here
    for _ in range(5 - checked):
        assert login(client, password=WRONG).status_code == 401
    assert login(client).status_code == 429


@pytest.mark.usefixtures("production_hasher")  # checks that take time
def test_checks_beyond_the_concurrent_bound_get_429_at_once(make_client, db_url):
    add_account(db_url)
    client = make_client(
        login_concurrent_checks=1,
        login_failures_per_minute=1000,
        login_attempts_per_address=1000,
        login_unknown_browser_attempts=1000,
    )
    token = csrf_of(client.get("/login").text)

    def attempt(_: int):
        return client.post(
            "/login",
            data={"email": EMAIL, "password": WRONG, "csrf_token": token},
            follow_redirects=False,
        )

    with ThreadPoolExecutor(30) as pool:
        answers = list(pool.map(attempt, range(30)))
    assert client.app.state.auth.peak_checking == 1
    busy = [a for a in answers if a.status_code == 429]
    assert all(a.headers["retry-after"] == "1" and "at once" in a.text for a in busy)
    assert {a.status_code for a in answers} <= {401, 429}


def test_a_known_browser_logs_in_while_an_attacker_fails_from_elsewhere(make_client, db_url):
    add_account(db_url)
    first = make_client()
    own = _from(first, "10.0.0.1")
    assert login(own).status_code == 303  # the experimenter's own browser, known from now on
    assert "sartrust_device" in own.cookies
    own.cookies.delete("sartrust_session")
    # an attacker guesses from one address, then from many
    attacker = _from(first, "10.6.6.6")
    codes = [login(attacker, password=WRONG).status_code for _ in range(8)]
    assert codes[:5] == [401] * 5 and set(codes[5:]) == {429}
    for i in range(10):
        other = _from(first, f"10.7.0.{i}")
        login(other, password=WRONG)
    # browsers that never logged in to the account are now held back, even with the password
    assert login(_from(first, "10.8.0.1")).status_code == 429
    # the experimenter's own browser is not: its attempts are counted apart
    assert login(own).status_code == 303
    page = own.get("/console")
    assert page.status_code == 200 and EMAIL in page.text


def test_a_device_cookie_of_another_account_or_forged_counts_for_nothing(make_client, db_url):
    add_account(db_url)
    add_account(db_url, email="other@lab.example")
    client = make_client()
    assert login(client, email="other@lab.example").status_code == 303
    auth = client.app.state.auth
    assert auth.device_of(client.cookies["sartrust_device"], "other@lab.example")
    assert auth.device_of(client.cookies["sartrust_device"], EMAIL) is None
    forged = client.cookies["sartrust_device"].replace("-", "-x", 1)
    assert auth.device_of(forged, "other@lab.example") is None
    assert "other@lab.example" not in client.cookies["sartrust_device"]


@pytest.mark.slow
def test_two_app_instances_share_the_limit_and_a_restart_keeps_it(database):
    upgrade(database)
    engine = make_engine(database)
    with session_factory(engine).begin() as s:
        accounts.add_account(s, email=EMAIL, password=PASSWORD)
    engine.dispose()
    with (
        TestClient(create_app(_settings(database))) as one,
        TestClient(create_app(_settings(database))) as two,
    ):
        for _ in range(3):
            assert login(one, password=WRONG).status_code == 401
        for _ in range(2):
            assert login(two, password=WRONG).status_code == 401
        assert login(one, password=WRONG).status_code == 429
        assert login(two).status_code == 429
    with TestClient(create_app(_settings(database))) as again:
        refused = login(again)
        assert refused.status_code == 429
        assert 1 <= int(refused.headers["retry-after"]) <= 60


@pytest.mark.usefixtures("production_hasher")
def test_an_old_hash_still_verifies_and_is_made_again_with_the_new_parameters(
    make_client, db_url, query
):
    upgrade(db_url)
    old = PasswordHasher()  # argon2-cffi's default, 64 MiB: what accounts were made with before
    engine = make_engine(db_url)
    with engine.begin() as conn:
        conn.exec_driver_sql(
            "insert into experimenters (email, password_hash, created_at) "
            "values (?, ?, current_timestamp)",
            (EMAIL, old.hash(PASSWORD)),
        )
    engine.dispose()
    client = make_client()
    assert login(client).status_code == 303
    ((stored,),) = query("select password_hash from experimenters")
    assert stored.startswith("$argon2id$v=19$m=19456,t=2,p=1$")
    assert accounts.HASHER.verify(stored, PASSWORD)


@pytest.mark.parametrize("limit", [1, 5, 20])
def test_the_sliding_count_allows_exactly_the_limit_then_frees_as_attempts_age(db_url, limit):
    upgrade(db_url)
    engine = make_engine(db_url)
    key = [throttle.Key("address:x", limit)]
    start = 1_000_000 * throttle.PERIOD  # the start of a period
    try:
        sessions = session_factory(engine)
        with sessions.begin() as s:
            results = [throttle.hit(s, key, now=start + i * 0.01) for i in range(limit + 3)]
        assert results[:limit] == [None] * limit
        assert all(r is not None and r[0] == "address:x" for r in results[limit:])
        # refused attempts are not counted: the count is the limit
        with sessions.begin() as s:
            assert throttle.hit(s, key, now=start + 0.5) is not None
        # half a period into the next one, half of the last period's attempts still count
        with sessions.begin() as s:
            allowed = throttle.estimate(0, limit, 0.5) + 1 <= limit
            assert (throttle.hit(s, key, now=start + 1.5 * throttle.PERIOD) is None) == allowed
        # two periods on, nothing of them is left
        with sessions.begin() as s:
            assert throttle.hit(s, key, now=start + 3 * throttle.PERIOD) is None
            assert throttle.prune(s, now=start + 10 * throttle.PERIOD) == 1
    finally:
        engine.dispose()


@pytest.mark.skipif(not hasattr(os, "setpriority"), reason="thread priorities are Linux's")
def test_passwords_are_checked_in_low_priority_threads_and_refusals_are_the_same_page(
    make_client, db_url
):
    """The argon2 checks run in threads of their own at niceness ``CHECK_NICE`` (the live
    games' threads win the CPU; a server already nicer stays so); a refusal's page is rendered
    once per kind and wait."""
    import threading
    from pathlib import Path

    from app.web.auth import CHECK_NICE
    from app.web.routes.login import _REFUSALS

    add_account(db_url)
    client = make_client()
    assert login(client, password=WRONG).status_code == 401
    checkers = [t for t in threading.enumerate() if t.name.startswith("sartrust-login")]
    assert checkers, "no password check thread"
    for thread in checkers:
        stat = Path(f"/proc/self/task/{thread.native_id}/stat").read_text()
        nice = int(stat.rsplit(")", 1)[1].split()[16])  # field 19 of proc(5)
        base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        assert nice == max(CHECK_NICE, base), (thread.name, nice, base)
    pages = []
    for _ in range(8):
        answer = login(client, password=WRONG)
    for _ in range(3):
        answer = login(client, password=WRONG)
        assert answer.status_code == 429 and answer.headers["retry-after"].isdigit()
        pages.append(answer.text)
    assert "Too many attempts" in pages[0] and 'href="/login"' in pages[0]
    assert any(key[1] == "too many" for key in _REFUSALS)
