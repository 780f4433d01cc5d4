"""Every route of the app is either a participant's (short explicit list) or behind login.

A new route that is neither fails here, so an experimenter route cannot slip in unguarded.
Every guarded route is then called without a login, with a forged cookie and with an expired
session: each answers 401 or a redirect to /login, never data. Every guarded route that
changes state refuses a logged-in request without the CSRF token with 403.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta

import pytest
from fastapi.routing import APIWebSocketRoute, iter_route_contexts
from starlette.routing import Mount

from app.web.auth import SESSION_COOKIE, require_experimenter

#: (method, path) reachable without login: a participant's own pages, socket and status, the
#: public landing page and health check, and the login/setup forms themselves
PUBLIC = {
    ("GET", "/"),
    ("GET", "/favicon.ico"),
    ("GET", "/api/health"),
    ("GET", "/api/health/ready"),  # for a load balancer: writable or not, no data
    ("GET", "/play"),
    ("GET", "/play/{trial_token}"),
    ("WS", "/ws/trial/{trial_token}"),
    ("GET", "/api/trials/{trial_token}"),
    ("GET", "/study"),
    ("POST", "/study"),  # the consent form: a visitor becomes a participant
    ("GET", "/study/{study_slug}"),
    ("POST", "/study/{study_slug}"),
    ("GET", "/p/{code}"),
    ("GET", "/p/{code}/withdraw"),
    ("POST", "/p/{code}/withdraw"),
    ("GET", "/p/{code}/{position}/{slug}"),
    ("POST", "/p/{code}/{position}/{slug}"),
    ("POST", "/p/{code}/interactions"),  # the page's tab/focus/resize reports
    ("GET", "/api/study/participants/{code}"),
    ("GET", "/login"),
    ("POST", "/login"),
    ("GET", "/setup"),
    ("POST", "/setup"),
    ("GET", "/reset"),  # an admin's one-time link to set a password (its token is the key)
    ("POST", "/reset"),
}
PUBLIC_MOUNTS = {"/static"}
#: behind the Prometheus bearer token instead of a login: 404 while no token is set (as here),
#: 401 without the right token (tests/web/test_prometheus.py)
BEARER = {("GET", "/metrics")}


def _calls(dependant) -> set:
    seen, stack = set(), [dependant]
    while stack:
        d = stack.pop()
        seen.add(d.call)
        stack.extend(d.dependencies)
    return seen


def routes(app) -> list[tuple[str, str, bool]]:
    """(method, path, guarded) of every endpoint; mounts as ('MOUNT', path, False)."""
    out = []
    for ctx in iter_route_contexts(app.routes):
        route = ctx.original_route
        if isinstance(route, Mount):
            out.append(("MOUNT", route.path, False))
            continue
        guarded = require_experimenter in _calls(ctx.dependant)
        if isinstance(route, APIWebSocketRoute):
            out.append(("WS", ctx.path, guarded))
            continue
        for method in sorted(ctx.methods or ()):
            if method != "HEAD":
                out.append((method, ctx.path, guarded))
    return out


def _fill(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "abcdefgh12345678", path)


def test_every_route_is_public_by_name_or_guarded(client):
    table = routes(client.app)
    assert len(table) > len(PUBLIC)  # the walk sees the routes
    for method, path, guarded in table:
        if method == "MOUNT":
            assert path in PUBLIC_MOUNTS, f"mount {path} is not on the public list"
            continue
        if (method, path) in PUBLIC:
            continue
        if (method, path) in BEARER:
            assert client.get(path).status_code == 404, f"{path} answers with no token set"
            continue
        assert guarded, f"{method} {path} is neither a participant route nor behind login"
    listed = {(m, p) for m, p, _ in table}
    assert listed >= PUBLIC, f"stale public entries: {PUBLIC - listed}"


def _guarded(client):
    return [(m, p) for m, p, g in routes(client.app) if g and m not in ("WS", "MOUNT")]


def _call(client, method, path, **kw):
    return client.request(method, _fill(path), follow_redirects=False, **kw)


def _assert_refused(response, method, path):
    if response.status_code == 303:
        assert response.headers["location"].startswith("/login"), (method, path)
    else:
        assert response.status_code == 401, (method, path, response.status_code)
        assert response.json() == {"detail": "login required"}


@pytest.mark.parametrize("accept", ["application/json", "text/html"])
def test_guarded_routes_refuse_without_login(client, accept):
    guarded = _guarded(client)
    assert ("GET", "/console") in guarded and ("GET", "/openapi.json") in guarded
    assert ("GET", "/docs") in guarded and ("POST", "/api/metrics/reset") in guarded
    for method, path in guarded:
        _assert_refused(_call(client, method, path, headers={"accept": accept}), method, path)


def test_guarded_routes_refuse_a_forged_cookie(logged_in):
    real = logged_in.cookies.get(SESSION_COOKIE)
    value, _, signature = real.rpartition(".")
    forgeries = [
        "x" * 43 + ".AAAAAAAAAAAAAAAAAAAAAAAAAAA",  # a made-up token and signature
        value[:-1] + ("A" if value[-1] != "A" else "B") + "." + signature,  # one character off
        value,  # no signature
    ]
    for forged in forgeries:
        logged_in.cookies.clear()
        logged_in.cookies.set(SESSION_COOKIE, forged)
        for method, path in _guarded(logged_in):
            _assert_refused(_call(logged_in, method, path), method, path)


def test_guarded_routes_refuse_an_expired_session(logged_in, query):
    old = (datetime.now(UTC) - timedelta(hours=2)).isoformat()
    query("update experimenter_sessions set last_seen_at = :t", t=old)
    for method, path in _guarded(logged_in):
        _assert_refused(_call(logged_in, method, path), method, path)


def test_state_changes_without_csrf_get_403_and_change_nothing(logged_in, query):
    unsafe = [(m, p) for m, p in _guarded(logged_in) if m not in ("GET", "HEAD", "OPTIONS")]
    assert ("POST", "/logout") in unsafe
    for method, path in unsafe:
        for headers in ({}, {"x-csrf-token": "0" * 64}):
            response = _call(logged_in, method, path, headers=headers)
            assert response.status_code == 403, (method, path, response.status_code)
    # the logout above was refused: the session still works
    assert query("select count(*) from experimenter_sessions where ended_at is null") == [(1,)]
    assert logged_in.get("/console").status_code == 200


def test_metrics_and_schema_answer_a_logged_in_experimenter(logged_in):
    assert "tick_lateness" in logged_in.get("/api/metrics").json()
    assert logged_in.get("/openapi.json").json()["info"]["title"] == "SARTrust"
    assert "swagger" in logged_in.get("/docs").text.lower()
    token = logged_in.get("/console").text
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', token).group(1)
    assert logged_in.post("/api/metrics/reset", headers={"x-csrf-token": csrf}).json() == {
        "ok": True
    }
