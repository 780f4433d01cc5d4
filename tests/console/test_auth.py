"""Accounts, login, logout, idle expiry, CSRF, rate limits and the first-account setup link."""

from __future__ import annotations

import io
import subprocess
import sys
from datetime import UTC, datetime, timedelta

import pytest
from argon2 import PasswordHasher

from app.cli import main
from app.web.config import InsecureConfiguration, Settings
from app.web.main import create_app

from .conftest import EMAIL, PASSWORD, add_account, csrf_of, login, session_csrf


@pytest.mark.usefixtures("production_hasher")
def test_password_is_stored_as_argon2id_only(client, query):
    ((stored,),) = query("select password_hash from experimenters")
    assert stored.startswith("$argon2id$v=19$m=19456,t=2,p=1$")  # production's parameters
    assert PASSWORD not in stored
    assert PasswordHasher().verify(stored, PASSWORD)


def test_login_logout_round_trip(client, query):
    assert client.get("/console", follow_redirects=False).status_code == 401
    response = login(client)
    assert response.status_code == 303 and response.headers["location"] == "/console"
    cookie = response.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=lax" in cookie and "secure" not in cookie
    page = client.get("/console")
    assert page.status_code == 200 and EMAIL in page.text
    ((token_hash,),) = query("select token_hash from experimenter_sessions")
    assert len(token_hash) == 64 and token_hash not in response.headers["set-cookie"]
    out = client.post("/logout", data={"csrf_token": session_csrf(client)}, follow_redirects=False)
    assert out.status_code == 303
    assert query("select ended_at is not null from experimenter_sessions") == [(1,)]
    assert client.get("/console", follow_redirects=False).status_code == 401


def test_cookie_is_secure_over_https(db_url, make_client):
    add_account(db_url)
    client = make_client()
    client.base_url = client.base_url.copy_with(scheme="https")
    response = login(client)
    assert response.status_code == 303
    assert "secure" in response.headers["set-cookie"].lower()


def test_wrong_password_and_unknown_account_look_the_same(client):
    wrong = login(client, password="not the password")
    unknown = login(client, email="nobody@lab.example")
    assert wrong.status_code == unknown.status_code == 401
    assert "Wrong email or password" in wrong.text and "Wrong email or password" in unknown.text
    assert (
        "set-cookie" not in wrong.headers or "sartrust_session" not in wrong.headers["set-cookie"]
    )


def test_sixth_wrong_password_in_a_minute_gets_429(client):
    for _ in range(5):
        assert login(client, password="wrong password!").status_code == 401
    sixth = login(client, password="wrong password!")
    assert sixth.status_code == 429
    assert int(sixth.headers["retry-after"]) >= 1
    assert "Too many attempts" in sixth.text
    # even the right password waits: guessing cannot go on at full speed
    assert login(client).status_code == 429


def test_wrong_passwords_across_accounts_from_one_address_get_429(client):
    for i in range(20):  # login_attempts_per_address
        assert login(client, email=f"guess{i}@lab.example").status_code == 401
    assert login(client, email="guess99@lab.example").status_code == 429


def test_login_form_needs_its_csrf_token(client):
    client.get("/login")
    response = client.post(
        "/login", data={"email": EMAIL, "password": PASSWORD}, follow_redirects=False
    )
    assert response.status_code == 403
    assert "sartrust_session" not in response.headers.get("set-cookie", "")


def test_next_parameter_stays_on_this_site(client):
    page = client.get("/login?next=//evil.example/x")
    assert 'value="/console"' in page.text
    response = client.post(
        "/login",
        data={
            "email": EMAIL,
            "password": PASSWORD,
            "csrf_token": csrf_of(page.text),
            "next": "https://evil.example/",
        },
        follow_redirects=False,
    )
    assert response.headers["location"] == "/console"


def test_redirect_to_login_remembers_the_page(client):
    response = client.get("/console?x=1", headers={"accept": "text/html"}, follow_redirects=False)
    assert response.status_code == 303
    assert response.headers["location"] == "/login?next=%2Fconsole%3Fx%3D1"


def test_idle_session_expires(logged_in, query):
    assert logged_in.get("/console").status_code == 200
    old = (datetime.now(UTC) - timedelta(minutes=61)).isoformat()
    query("update experimenter_sessions set last_seen_at = :t", t=old)
    response = logged_in.get("/api/metrics")
    assert response.status_code == 401 and response.json() == {"detail": "login required"}


def test_session_in_use_is_kept_alive(logged_in, query):
    old = (datetime.now(UTC) - timedelta(minutes=30)).isoformat()
    query("update experimenter_sessions set last_seen_at = :t", t=old)
    assert logged_in.get("/api/metrics").status_code == 200
    ((seen,),) = query("select last_seen_at from experimenter_sessions")
    assert str(seen) > old[:19].replace("T", " ")


def test_removed_account_loses_its_session(logged_in, db_url):
    assert main(["admin", "--db", db_url, "remove", EMAIL]) == 0
    assert logged_in.get("/api/metrics").status_code == 401


def test_admin_cli_add_list_remove(tmp_path, capsys, monkeypatch):
    db_url = f"sqlite:///{tmp_path / 'empty.sqlite'}"  # not migrated: the command migrates it
    monkeypatch.setattr(sys, "stdin", io.StringIO("a long enough password\n"))
    assert main(["admin", "--db", db_url, "add", "Ada@Lab.example", "--password-stdin"]) == 0
    assert "added ada@lab.example" in capsys.readouterr().out
    monkeypatch.setattr(sys, "stdin", io.StringIO("a long enough password\n"))
    assert main(["admin", "--db", db_url, "add", "ada@lab.example", "--password-stdin"]) == 2
    assert "exists already" in capsys.readouterr().err
    monkeypatch.setattr(sys, "stdin", io.StringIO("short\n"))
    assert main(["admin", "--db", db_url, "add", "bob@lab.example", "--password-stdin"]) == 2
    assert "at least 10 characters" in capsys.readouterr().err
    assert main(["admin", "--db", db_url, "list"]) == 0
    listed = capsys.readouterr().out
    assert "ada@lab.example" in listed and "bob@" not in listed
    assert "a long enough password" not in listed
    assert main(["admin", "--db", db_url, "remove", "ada@lab.example"]) == 0
    assert main(["admin", "--db", db_url, "remove", "ada@lab.example"]) == 2
    assert "no account" in capsys.readouterr().err


def _setup_token(out: str) -> str:
    line = next(line for line in out.splitlines() if "/setup?token=" in line)
    return line.split("token=", 1)[1].strip()


def test_setup_link_creates_the_first_account_once(make_client, capsys, query):
    client = make_client(public_url="http://127.0.0.1:8000")
    out = capsys.readouterr().out
    assert "http://127.0.0.1:8000/setup?token=" in out
    token = _setup_token(out)
    assert client.get("/setup?token=wrong").status_code == 404
    page = client.get(f"/setup?token={token}")
    assert page.status_code == 200
    form = {"token": token, "email": "first@lab.example", "csrf_token": csrf_of(page.text)}
    bad = client.post("/setup", data=form | {"password": "long password 1", "password2": "other"})
    assert bad.status_code == 422 and query("select count(*) from experimenters") == [(0,)]
    ok = client.post(
        "/setup",
        data=form | {"password": "long password 1", "password2": "long password 1"},
        follow_redirects=False,
    )
    assert ok.status_code == 303 and ok.headers["location"] == "/console"
    assert client.get("/console").status_code == 200  # logged in
    assert query("select email from experimenters") == [("first@lab.example",)]
    # the link has expired
    assert client.get(f"/setup?token={token}").status_code == 404
    again = client.post(
        "/setup",
        data=form
        | {
            "email": "second@lab.example",
            "password": "long password 2",
            "password2": "long password 2",
        },
    )
    assert again.status_code == 404
    assert query("select count(*) from experimenters") == [(1,)]


def test_no_setup_link_once_an_account_exists(db_url, make_client, capsys):
    add_account(db_url)
    client = make_client()
    assert "/setup?token=" not in capsys.readouterr().out
    assert client.get("/setup?token=anything").status_code == 404


@pytest.mark.parametrize("key", [None, "changeme", "short-key"])
def test_production_refuses_a_missing_or_weak_secret_key(db_url, key):
    settings = Settings(database_url=db_url, environment="production", secret_key=key)
    with pytest.raises(InsecureConfiguration, match="SARTRUST_SECRET_KEY"):
        create_app(settings)


def test_production_runs_with_a_real_secret_key(db_url):
    settings = Settings(database_url=db_url, environment="production", secret_key="k" * 48)
    assert create_app(settings) is not None


def test_serve_in_production_without_a_key_says_how_to_set_one(tmp_path):
    env = {"SARTRUST_ENVIRONMENT": "production", "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.cli",
            "serve",
            "--db",
            f"sqlite:///{tmp_path / 'p.sqlite'}",
            "--port",
            "1",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert done.returncode == 2
    assert "export SARTRUST_SECRET_KEY=" in done.stderr
