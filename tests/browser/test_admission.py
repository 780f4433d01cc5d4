"""Admission rules in a real browser: the device check runs before consent and admits a laptop
(its report stored with the consent); a phone (touch only), a small window, another browser, a
slow round trip and a participant of an excluded earlier study each meet their own page with
the screened_out outcome (axe: no serious violation), counted in visitor_outcomes and exported;
a game window made too small pauses the game behind a message, and goes on once it fits."""

from __future__ import annotations

import csv
import time

import pytest

from app.data.db import make_engine
from app.data.export.run import export
from tests.bots.conftest import start_server, stop_server
from tests.browser.axe import assert_accessible
from tests.browser.conftest import watch_errors
from tests.browser.test_outcomes import kind
from tests.browser.viewports import VIEWPORTS

pytestmark = [pytest.mark.browser, pytest.mark.slow]

EXTRA = """\
admission:
  browsers: [chrome]
  max_rtt_ms: 1000
  rtt_samples: 3
  exclude_studies: [earlier-study]
outcomes:
  screened_out: {code: CSCRN42, redirect_url: 'https://example.org/done?cc={code}&p={PROLIFIC_PID}'}
"""
FIREFOX = "Mozilla/5.0 (X11; Linux x86_64; rv:120.0) Gecko/20100101 Firefox/120.0"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # game time at wall speed: a game runs long enough to resize its window
    s = start_server(
        tmp_path_factory.mktemp("admission"), name="admission", limit=120.0, time_scale=1.0,
        extra=EXTRA,
    )  # fmt: skip
    yield s
    stop_server(s)


def context_of(browser, width: int, height: int, *, phone: bool = False, agent: str | None = None):
    options: dict = {"viewport": {"width": width, "height": height}}
    if phone:
        options.update(is_mobile=True, has_touch=True)
    if agent:
        options["user_agent"] = agent
    context = browser.new_context(**options)
    return context, watch_errors(context.new_page())


def instant_pings(tab) -> None:
    """The check's round trips answered by the browser itself: a fast link whatever the load."""
    tab.route("**/api/health", lambda route: route.fulfill(status=200, body='{"ok": true}'))


def held_pings(tab) -> list:
    """Like `instant_pings`, but the check waits on its first round trip until the returned
    list is given an item (so that the check page can be looked at before it posts)."""
    released: list = []
    held: list = []

    def ping(route):
        if released:
            route.fulfill(status=200, body='{"ok": true}')
        else:
            held.append(route)

    tab.route("**/api/health", ping)

    def release() -> None:
        released.append(True)
        for _ in range(100):
            if held:
                break
            tab.wait_for_timeout(50)
        held[0].fulfill(status=200, body='{"ok": true}')

    return [release]


def visitors(server) -> list[tuple]:
    return server.sql("select outcome, reason from visitor_outcomes order by id")


def exported_visitors(server, tmp_path) -> list[dict]:
    engine = make_engine(server.database_url)
    try:
        export(engine, tmp_path / "out")
    finally:
        engine.dispose()
    with open(tmp_path / "out" / "visitor_outcomes.csv", newline="") as f:
        return list(csv.DictReader(f))


def check_refusal(tab, server, tmp_path, rule: str, pid: str, reason: str) -> None:
    assert kind(tab) == "outcome"
    assert tab.get_attribute("[data-rule]", "data-rule") == rule
    assert tab.inner_text("[data-outcome-code]") == "CSCRN42"
    href = tab.get_attribute("[data-redirect]", "href")
    assert href == f"https://example.org/done?cc=CSCRN42&p={pid}"
    assert "Nothing about you was stored" in tab.inner_text("main")
    assert tab.evaluate("document.documentElement.scrollWidth <= innerWidth")
    assert_accessible(tab, f"screened out: {rule}")
    assert (("screened_out", reason)) in visitors(server)
    rows = exported_visitors(server, tmp_path)
    assert {"outcome": "screened_out", "rule": rule, "reason": reason, "study": "admission"} in [
        {k: r[k] for k in ("outcome", "rule", "reason", "study")} for r in rows
    ]
    stored = (
        "select count(*) from study_participants where study = 'admission' and prolific_pid = ?"
    )
    assert server.sql(stored, pid) == [(0,)]


def test_a_laptop_is_checked_then_consents(server, browser):
    context, tab = context_of(browser, *VIEWPORTS["desktop"])
    try:
        held: list = []
        released: list = []

        def ping(route):  # the check waits on its first round trip until it is released
            if released:
                route.fulfill(status=200, body='{"ok": true}')
            else:
                held.append(route)

        tab.route("**/api/health", ping)
        tab.goto(f"{server.url}/study?PROLIFIC_PID=laptop1&STUDY_ID=s&SESSION_ID=x")
        tab.wait_for_selector('[data-page-kind="admission"]')
        assert "Checking your device" in tab.inner_text("h1")
        assert "at least 1024 × 600 pixels" in tab.inner_text("main")
        assert_accessible(tab, "the device check")
        released.append(True)
        for _ in range(100):
            if held:
                break
            tab.wait_for_timeout(50)
        held[0].fulfill(status=200, body='{"ok": true}')
        tab.wait_for_selector('[data-page-kind="consent"]')
        tab.check('input[name="agree"]')
        tab.click("button[type=submit]")
        assert kind(tab) == "instructions"
        code = tab.url.split("/")[4]
        rows = server.sql(
            "select e.kind, e.width, e.height, e.value from interaction_events e join "
            "study_participants p on p.id = e.participant_id where p.code = ? and "
            "e.kind = 'admission'",
            code,
        )
        assert [r[:3] for r in rows] == [("admission", 1280, 720)]
        assert rows[0][3] is not None and rows[0][3] < 1000
        assert not tab.js_errors
    finally:
        context.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_a_touch_only_device_is_screened_out(server, browser, tmp_path, viewport):
    width, height = VIEWPORTS[viewport]
    context, tab = context_of(browser, width, height, phone=True)
    try:
        (release,) = held_pings(tab)
        pid = f"touch-{viewport}"
        tab.goto(f"{server.url}/study?PROLIFIC_PID={pid}")
        tab.wait_for_selector('[data-page-kind="admission"]')
        assert tab.evaluate("document.documentElement.scrollWidth <= innerWidth")
        assert_accessible(tab, f"the device check ({viewport}, touch)")
        release()
        tab.wait_for_selector('[data-page-kind="outcome"]')
        assert "touch screen only" in tab.inner_text("[data-rule-text]")
        touch = tab.evaluate("navigator.maxTouchPoints")
        reason = f"keyboard: touch-only device ({touch} touch points)"
        check_refusal(tab, server, tmp_path, "keyboard", pid, reason)
        assert not tab.js_errors
    finally:
        context.close()


def test_a_small_window_is_screened_out(server, browser, tmp_path):
    width, height = VIEWPORTS["phone"]  # a phone-sized window with a mouse
    context, tab = context_of(browser, width, height)
    try:
        instant_pings(tab)
        tab.goto(f"{server.url}/study?PROLIFIC_PID=small1")
        tab.wait_for_selector('[data-page-kind="outcome"]')
        text = tab.inner_text("[data-rule-text]")
        assert f"{width} × {height} pixels" in text and "1024 × 600" in text
        reason = f"viewport: {width}x{height} below 1024x600"
        check_refusal(tab, server, tmp_path, "viewport", "small1", reason)
        assert not tab.js_errors
    finally:
        context.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_another_browser_is_screened_out_by_the_server(server, browser, tmp_path, viewport):
    context, tab = context_of(browser, *VIEWPORTS[viewport], agent=FIREFOX)
    try:
        pid = f"fox-{viewport}"
        tab.goto(f"{server.url}/study?PROLIFIC_PID={pid}")
        assert kind(tab) == "outcome"  # at once: the server reads the browser itself
        assert "your browser is Firefox" in tab.inner_text("[data-rule-text]")
        check_refusal(tab, server, tmp_path, "browser", pid, "browser: Firefox")
    finally:
        context.close()


def test_a_slow_round_trip_is_screened_out(server, browser, tmp_path):
    context, tab = context_of(browser, *VIEWPORTS["desktop"])
    try:

        def slow(route):
            time.sleep(1.2)  # every round trip takes longer than the 1000 ms allowed
            route.fulfill(status=200, body='{"ok": true}')

        tab.route("**/api/health", slow)
        tab.goto(f"{server.url}/study?PROLIFIC_PID=slow1")
        tab.wait_for_selector('[data-page-kind="outcome"]', timeout=30_000)
        (reason,) = [r for _, r in visitors(server) if r.startswith("rtt: ")]
        assert int(reason.split()[1]) >= 1200 and reason.endswith("above 1000 ms")
        assert "too slow" in tab.inner_text("[data-rule-text]")
        check_refusal(tab, server, tmp_path, "rtt", "slow1", reason)
    finally:
        context.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_a_participant_of_an_excluded_study_is_screened_out(server, browser, tmp_path, viewport):
    pid = f"veteran-{viewport}"
    engine = make_engine(server.database_url)
    try:
        with engine.begin() as conn:
            conn.exec_driver_sql(
                "insert into study_participants (code, study, seed, order_row, condition_order,"
                " assignment, position, practice_started, practice_done, practice_probed,"
                " attention_failures, excluded, status, params, prolific_pid, completion_code,"
                " created_at, updated_at) values (?, 'earlier-study', 1, 0, '[]', '{}', 0, 0, 0,"
                " 0, 0, 0, 'completed', '{}', ?, 'C', '2026-01-01', '2026-01-01')",
                (f"old-{viewport}", pid),
            )
    finally:
        engine.dispose()
    context, tab = context_of(browser, *VIEWPORTS[viewport])
    try:
        tab.goto(f"{server.url}/study?PROLIFIC_PID={pid}")
        assert kind(tab) == "outcome"
        assert "earlier study" in tab.inner_text("[data-rule-text]")
        reason = "earlier_study: took part in earlier-study"
        check_refusal(tab, server, tmp_path, "earlier_study", pid, reason)
    finally:
        context.close()


def trial_status(server, code: str) -> str:
    rows = server.sql(
        "select t.status from trials t join study_trials st on st.trial_id = t.id join "
        "study_participants p on p.id = st.participant_id where p.code = ? order by t.id",
        code,
    )
    return rows[-1][0]


def wait_status(server, code: str, wanted: str) -> None:
    for _ in range(600):  # up to 30 s on a loaded machine
        if trial_status(server, code) == wanted:
            return
        time.sleep(0.05)
    raise AssertionError(f"trial of {code} is {trial_status(server, code)}, not {wanted}")


def test_a_game_window_made_too_small_pauses_the_game(server, browser):
    context, tab = context_of(browser, *VIEWPORTS["desktop"])
    try:
        instant_pings(tab)
        tab.goto(f"{server.url}/study?PROLIFIC_PID=resize1")
        tab.check('input[name="agree"]')
        tab.click("button[type=submit]")
        assert kind(tab) == "instructions"
        code = tab.url.split("/")[4]
        tab.click("button[type=submit]")
        tab.wait_for_selector("#link-state[data-state=open]")
        wait_status(server, code, "running")
        assert tab.locator("#too-small").is_hidden()
        tab.set_viewport_size({"width": 900, "height": 560})
        tab.wait_for_selector("#too-small", state="visible")
        assert "at least 1024 × 600 pixels" in tab.inner_text("#too-small")
        wait_status(server, code, "paused")  # the server paused it: no link to the game
        (reason,) = server.sql(
            "select t.status_reason from trials t join study_trials st on st.trial_id = t.id "
            "join study_participants p on p.id = st.participant_id where p.code = ?",
            code,
        )[-1:]
        assert reason == ("disconnected",)
        assert_accessible(tab, "the game paused: window too small")
        tab.set_viewport_size({"width": 1280, "height": 720})
        tab.wait_for_selector("#too-small", state="hidden")
        tab.wait_for_selector("#link-state[data-state=open]")
        wait_status(server, code, "running")
        assert not tab.js_errors
    finally:
        context.close()
