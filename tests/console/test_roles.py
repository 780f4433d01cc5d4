"""Roles: every guarded route called as every role, against a real server.

A synthetic participant's study is stored (`sartrust simulate`); its accounts are made and
given their roles with the command line (`sartrust admin add --member`, `admin grant`): an
admin, the study's owner, a collaborator, a viewer and an account with no role in it. The
table below says what each guarded route needs; the test fails when a guarded route is not in
it, and calls every route as every role: a role the route does not allow gets 403 at once
(nothing done), one it allows gets anything else. Then what a viewer sees (no crowdsourcing
ids), the studies list per account, ownership of a new study, the members form, and the
admin's accounts page with its one-time password link. In chromium: a viewer has no exclude
button, and a forced exclude is refused and changes nothing.
"""

from __future__ import annotations

import re

import httpx
import pytest

from app.console import roles
from tests.console.conftest import cli, cli_here, simulated_study, sql
from tests.console.test_replay import SHORT
from tests.console.test_route_guard import routes
from tests.live.server_process import ServerProcess

#: a simulated study, accounts made by the command line and a real server: seconds of set-up
pytestmark = pytest.mark.slow

PASSWORD = "a roles test password"
ACCOUNTS = {
    "admin": "admin@lab.example",
    "owner": "owner@lab.example",
    "collaborator": "collab@lab.example",
    "viewer": "viewer@lab.example",
    "stranger": "stranger@lab.example",
}
#: what each guarded route needs: any login, or an ability in the route's study, or an admin
LOGIN, ADMIN = "login", "admin"
NEEDS = {
    ("POST", "/logout"): LOGIN,
    ("GET", "/console"): LOGIN,
    ("POST", "/console/studies"): LOGIN,  # the new study's owner
    ("GET", "/console/studies/{study_id}"): roles.WATCH,
    ("POST", "/console/studies/{study_id}/status"): roles.MANAGE,
    ("POST", "/console/studies/{study_id}/target"): roles.MANAGE,
    ("POST", "/console/studies/{study_id}/members"): roles.MANAGE,
    ("GET", "/console/api/studies/{study_id}/snapshot"): roles.WATCH,
    ("GET", "/console/api/studies/{study_id}/events"): roles.WATCH,
    ("GET", "/console/trials/{token}"): roles.WATCH,
    ("GET", "/console/trials/{token}/replay"): roles.WATCH,
    ("GET", "/console/api/trials/{token}/replay"): roles.WATCH,
    ("GET", "/console/api/trials/{token}"): roles.WATCH,
    ("GET", "/console/api/trials/{token}/events"): roles.WATCH,
    ("POST", "/console/trials/{token}/end"): roles.ACT,
    ("GET", "/console/participants/{code}"): roles.WATCH,
    ("POST", "/console/participants/{code}/exclude"): roles.ACT,
    ("GET", "/console/accounts"): ADMIN,
    ("POST", "/console/accounts"): ADMIN,
    ("POST", "/console/accounts/reset"): ADMIN,
    ("POST", "/console/accounts/remove"): ADMIN,
    ("POST", "/console/data-jobs"): roles.ACT,  # an export (a report: watch)
    ("GET", "/console/data-jobs/{job_id}"): LOGIN,  # one's own jobs only (others: 404)
    ("GET", "/console/data-jobs/{job_id}/result"): LOGIN,
    ("GET", "/console/data-jobs/{job_id}/figures/{name}"): LOGIN,  # of one's own report
    ("GET", "/console/studies/{study:path}/export.zip"): roles.ACT,
    ("GET", "/console/studies/{study:path}/report"): roles.WATCH,
    ("GET", "/openapi.json"): LOGIN,
    ("GET", "/docs"): LOGIN,
    ("GET", "/api/metrics"): ADMIN,
    ("POST", "/api/metrics/reset"): ADMIN,
}
#: the routes that stream (server-sent events) or wait for a job: only their answer's status
STREAMS = {"/console/api/studies/{study_id}/events", "/console/api/trials/{token}/events"}
WAITS = {"/console/studies/{study:path}/export.zip", "/console/studies/{study:path}/report"}


def allowed(role: str, need: str) -> bool:
    if need == LOGIN:
        return True
    if need == ADMIN:
        return role == "admin"
    return roles.allows(None if role == "stranger" else role, need)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("roles")
    url = simulated_study(tmp, "roles", participants=1, seed=4)
    # the command line's entry point in this process: its effect is what the tests need
    # (`sartrust admin reset` runs in a process of its own in the one-time link test)
    for role, email in ACCOUNTS.items():
        flags = [] if role == "admin" else ["--member"]
        cli_here("admin", "--db", url, "add", email, "--password-stdin", *flags,
                 stdin=PASSWORD + "\n")  # fmt: skip
        if role in roles.ROLES:
            assert f"is {role} of replayshort" in cli_here("admin", "--db", url, "grant", email,
                                                            "replayshort", role)  # fmt: skip
    cli_here("admin", "--db", url, "add", "gone@lab.example", "--password-stdin", "--member",
             stdin=PASSWORD + "\n")  # fmt: skip
    server = ServerProcess(url, tmp / "server.log", env={"SARTRUST_METRICS_ENABLED": "1"})
    server.start(timeout=120)
    yield server, url
    server.stop()


def login(base: str, email: str) -> tuple[httpx.Client, str]:
    client = httpx.Client(base_url=base, timeout=30)
    page = client.get("/login")
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
    done = client.post("/login", data={"email": email, "password": PASSWORD, "csrf_token": csrf})
    assert done.status_code == 303, done.text
    console = client.get("/console")
    return client, re.search(r'name="csrf_token" value="([^"]+)"', console.text).group(1)


def test_every_guarded_route_as_every_role(site):
    server, url = site
    from app.web.config import Settings
    from app.web.main import create_app

    table = routes(create_app(Settings(database_url=url)))
    guarded = {(m, p) for m, p, g in table if g and m not in ("WS", "MOUNT")}
    assert guarded == set(NEEDS), (
        f"routes without a role rule: {sorted(guarded - set(NEEDS))}; "
        f"stale rules: {sorted(set(NEEDS) - guarded)}"
    )
    ((study_id,),) = sql(url, "select id from studies where name = 'replayshort'")
    ((code,),) = sql(url, "select code from study_participants where study = 'replayshort'")
    ((token,),) = sql(url, "select t.token from trials t join study_trials s on s.trial_id = t.id"
                      " where s.phase = 'main' order by t.id limit 1")  # fmt: skip
    values = {"study_id": study_id, "token": token, "code": code, "study:path": "replayshort",
              "job_id": "nosuchjob", "name": "trust.svg"}  # fmt: skip
    forms = {
        "/console/studies": {"shipped": "no-such-protocol.yaml"},
        "/console/studies/{study_id}/status": {"status": "paused", "reason": "roles test"},
        "/console/studies/{study_id}/target": {"target_completers": "5", "reason": "roles test"},
        "/console/studies/{study_id}/members": {"email": ACCOUNTS["viewer"], "role": "viewer"},
        "/console/trials/{token}/end": {"reason": "roles test"},
        "/console/participants/{code}/exclude": {"reason": "roles test"},
        "/console/accounts": {"email": "new-{role}@lab.example"},
        "/console/accounts/reset": {"email": ACCOUNTS["viewer"]},
        "/console/accounts/remove": {"email": "gone@lab.example"},
        "/console/data-jobs": {"kind": "export", "study": "replayshort"},
    }
    seen: dict[tuple[str, str, str], int] = {}
    for role in ("stranger", "viewer", "collaborator", "owner", "admin"):
        client, csrf = login(server.base, ACCOUNTS[role])
        for (method, path), need in sorted(NEEDS.items()):
            if path == "/logout":
                continue  # called last, below
            target = re.sub(r"\{([^}]+)\}", lambda m: str(values[m.group(1)]), path)
            form = {k: v.format(role=role) for k, v in forms.get(path, {}).items()}
            headers = {"x-csrf-token": csrf}
            if path in STREAMS:
                with client.stream(method, target, headers=headers) as response:
                    status = response.status_code
            elif path in WAITS:
                try:
                    status = client.request(method, target, headers=headers, timeout=3).status_code
                except httpx.ReadTimeout:
                    status = 0  # accepted and working: a refusal comes at once
            else:
                status = client.request(method, target, data=form or None,
                                        headers=headers).status_code  # fmt: skip
            seen[(role, method, path)] = status
            if allowed(role, need):
                assert status not in (401, 403), (role, method, path, status)
            else:
                assert status == 403, (role, method, path, status)
        assert client.post("/logout", headers={"x-csrf-token": csrf}).status_code == 303
        assert client.get("/console").status_code in (303, 401)
        client.close()
    # what the allowed calls did: the collaborator excluded, the owner set the target, the admin
    # removed an account
    assert seen[("collaborator", "POST", "/console/participants/{code}/exclude")] == 303
    assert sql(url, "select status from study_participants where code = :c", c=code) == [
        ("excluded",)
    ]
    assert seen[("owner", "POST", "/console/studies/{study_id}/target")] == 303
    assert seen[("owner", "POST", "/console/studies/{study_id}/status")] == 409  # closed
    assert sql(url, "select target_completers from studies where id = :s", s=study_id) == [(5,)]
    assert sql(url, "select email from experimenters where email = 'gone@lab.example'") == []
    actions = sql(url, "select experimenter, action from console_actions order by id")
    assert (ACCOUNTS["collaborator"], "participant excluded") in actions
    assert all(who != ACCOUNTS["viewer"] for who, _ in actions)


def test_what_each_account_sees(site):
    server, url = site
    sql(url, "update study_participants set prolific_pid = 'PID-SECRET-42', "
        "status = 'completed', excluded = :no", no=False)  # fmt: skip
    viewer, _ = login(server.base, ACCOUNTS["viewer"])
    collab, _ = login(server.base, ACCOUNTS["collaborator"])
    stranger, csrf = login(server.base, ACCOUNTS["stranger"])
    ((study_id,),) = sql(url, "select id from studies where name = 'replayshort'")
    ((code,),) = sql(url, "select code from study_participants")
    snapshot = f"/console/api/studies/{study_id}/snapshot"
    assert "PID-SECRET-42" in collab.get(snapshot).text
    assert "PID-SECRET-42" not in viewer.get(snapshot).text
    assert viewer.get(snapshot).json()["participants"][0]["code"] == code
    page = viewer.get(f"/console/participants/{code}").text
    assert "PID-SECRET-42" not in page and "(not shown to viewers)" in page
    assert "data-exclude" not in page
    assert "data-exclude" in collab.get(f"/console/participants/{code}").text
    assert "PID-SECRET-42" in collab.get(f"/console/participants/{code}").text
    # the list of studies: only one's own
    assert "replayshort" in viewer.get("/console").text
    assert "replayshort" not in stranger.get("/console").text
    # a new study: its creator is its owner, and gives roles on its page
    created = stranger.post(
        "/console/studies",
        files={"protocol_file": ("mine.yaml", SHORT.replace("replayshort", "strangers-own"))},
        data={"csrf_token": csrf},
    )
    assert created.status_code == 303, created.text
    new_id = int(created.headers["location"].rsplit("/", 1)[1])
    assert sql(url, "select e.email, m.role from study_members m join experimenters e on "
               "e.id = m.experimenter_id where m.study_id = :s", s=new_id) == [
        (ACCOUNTS["stranger"], "owner")
    ]  # fmt: skip
    assert viewer.get(f"/console/studies/{new_id}").status_code == 403
    given = stranger.post(f"/console/studies/{new_id}/members", data={
        "csrf_token": csrf, "email": ACCOUNTS["viewer"], "role": "viewer"})  # fmt: skip
    assert given.status_code == 303
    assert viewer.get(f"/console/studies/{new_id}").status_code == 200
    # the last owner stays: taking their own role away is refused, nothing changes
    refused = stranger.post(f"/console/studies/{new_id}/members", data={
        "csrf_token": csrf, "email": ACCOUNTS["stranger"], "role": "none"})  # fmt: skip
    assert refused.status_code == 422 and "at least one owner" in refused.text
    for c in (viewer, collab, stranger):
        c.close()


def test_the_admin_adds_an_account_with_a_one_time_link(site):
    server, url = site
    admin, csrf = login(server.base, ACCOUNTS["admin"])
    page = admin.post("/console/accounts", data={"csrf_token": csrf, "email": "ada@lab.example"})
    assert page.status_code == 200
    link = re.search(r"/reset\?token=[\w-]+", page.text).group(0)
    assert sql(url, "select is_admin from experimenters where email = 'ada@lab.example'") == [(0,)]
    ada = httpx.Client(base_url=server.base, timeout=30)
    form = ada.get(link)
    assert form.status_code == 200
    pre = re.search(r'name="csrf_token" value="([^"]+)"', form.text).group(1)
    token = link.split("=", 1)[1]
    short = ada.post("/reset", data={"csrf_token": pre, "token": token, "password": "short",
                                     "password2": "short"})  # fmt: skip
    assert short.status_code == 422  # a bad password: the link still works
    done = ada.post("/reset", data={"csrf_token": pre, "token": token,
                                    "password": "ada's new password", "password2":
                                    "ada's new password"})  # fmt: skip
    assert done.status_code == 303 and done.headers["location"] == "/login"
    assert ada.get(link).status_code == 404  # once only
    again = ada.post("/reset", data={"csrf_token": pre, "token": token,
                                     "password": "another password!", "password2":
                                     "another password!"})  # fmt: skip
    assert again.status_code == 404
    login_page = ada.get("/login")
    pre = re.search(r'name="csrf_token" value="([^"]+)"', login_page.text).group(1)
    ok = ada.post("/login", data={"email": "ada@lab.example", "password": "ada's new password",
                                  "csrf_token": pre})  # fmt: skip
    assert ok.status_code == 303
    assert ada.get("/console/accounts").status_code == 403  # a member, not an admin
    # a new link for an account ends its logins once used, and ends older links
    first = admin.post("/console/accounts/reset", data={"csrf_token": csrf,
                                                        "email": "ada@lab.example"})  # fmt: skip
    second = admin.post("/console/accounts/reset", data={"csrf_token": csrf,
                                                         "email": "ada@lab.example"})  # fmt: skip
    old = re.search(r"/reset\?token=[\w-]+", first.text).group(0)
    new = re.search(r"/reset\?token=[\w-]+", second.text).group(0)
    assert ada.get(old).status_code == 404 and ada.get(new).status_code == 200
    # from the shell too
    out = cli("admin", "--db", url, "reset", "ada@lab.example", "--base-url", server.base)
    assert re.search(r"one-time link \(24 h\): http://127\.0\.0\.1:\d+/reset\?token=", out)
    admin.close()
    ada.close()


@pytest.mark.browser
def test_a_viewer_cannot_exclude_in_the_browser(site, open_page):
    from tests.browser.axe import blocking, run_axe
    from tests.browser.conftest import log_in

    server, url = site
    ((code, status),) = sql(url, "select code, status from study_participants")
    page = open_page()
    log_in(page, server.base, ACCOUNTS["viewer"], PASSWORD)
    page.goto(f"{server.base}/console/participants/{code}")
    assert page.locator("[data-exclude]").count() == 0
    assert "not shown to viewers" in page.text_content("body")
    # the request the form would send, forced from the page: refused, nothing changes
    answer = page.evaluate(
        """async (code) => {
          const csrf = document.querySelector('input[name=csrf_token]').value;
          const body = new URLSearchParams({csrf_token: csrf, reason: 'forced'});
          const r = await fetch(`/console/participants/${code}/exclude`,
                                {method: 'POST', body, redirect: 'manual'});
          return r.status;
        }""",
        code,
    )
    assert answer == 403
    assert blocking(run_axe(page)) == []
    page.goto(server.base + "/console")
    assert page.locator("[data-study=replayshort] [data-role=viewer]").count() == 1
    assert page.locator("[data-export]").count() == 0  # a viewer reads reports only
    assert sql(url, "select code, status from study_participants") == [(code, status)]


@pytest.mark.browser
@pytest.mark.slow
def test_the_roles_pages_have_nothing_serious_for_axe(site, open_page):
    """The pages where roles and accounts are managed: a study's page with its members as its
    owner sees it, and the admin's accounts page before and after adding an account (with the
    one-time link shown)."""
    from tests.browser.axe import assert_accessible
    from tests.browser.conftest import log_in

    server, url = site
    ((study_id,),) = sql(url, "select id from studies where name = 'replayshort'")
    owner = open_page()
    log_in(owner, server.base, ACCOUNTS["owner"], PASSWORD)
    owner.goto(f"{server.base}/console/studies/{study_id}")
    assert owner.locator("[data-my-role=owner]").count() == 1
    assert owner.locator("[data-members-form]").count() == 1
    assert owner.locator(f"[data-member='{ACCOUNTS['viewer']}']").count() == 1
    assert_accessible(owner, "a study's page with its members (owner)")
    admin = open_page()
    log_in(admin, server.base, ACCOUNTS["admin"], PASSWORD)
    admin.goto(f"{server.base}/console/accounts")
    assert admin.locator(f"[data-account='{ACCOUNTS['viewer']}']").count() == 1
    assert_accessible(admin, "the accounts page")
    admin.fill("form.console-form input[name=email]", "axe@lab.example")
    admin.click("form.console-form button[type=submit]")
    admin.wait_for_selector("[data-reset-link]")
    assert "/reset?token=" in admin.text_content("[data-reset-link]")
    assert_accessible(admin, "the accounts page with a one-time link")
