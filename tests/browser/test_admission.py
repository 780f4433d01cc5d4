"""Admission rules in a real browser, in English and in German (tests/browser/languages.py):
the device check runs before consent and admits a laptop (its report stored with the consent);
a phone (touch only), a small window, another browser, a slow round trip and a participant of
an excluded earlier study each meet their own page in the study's language with the
screened_out outcome (axe: no serious violation), counted in visitor_outcomes and exported in
the same codes; a game window made too small pauses the game behind a message, and goes on once
it fits."""

from __future__ import annotations

import time

import pytest

from app.data.db import make_engine
from tests.browser.axe import assert_accessible
from tests.browser.conftest import exported_rows, watch_errors
from tests.browser.languages import LANGUAGES, said, speaks, study_servers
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
#: the screened-out page's words for each rule (templates/study/screened_out.html)
TOUCH_ONLY = (
    "The game of this study is played with a keyboard and a mouse or trackpad, and your device "
    "seems to have a touch screen only. Please take part on a computer (a laptop or desktop) if "
    "you can, by opening the study link there."
)
TOO_SMALL = (
    "Your browser window is %(width)s × %(height)s pixels, and the game needs at least "
    "%(min_width)s × %(min_height)s. If you are on a computer, make the window larger (or "
    "maximise it) and open the study link again; on a phone or tablet the study cannot be done."
)
OTHER_BROWSER = (
    "This study works only in %(browsers)s, and your browser is %(browser)s. Please open the "
    "study link again in one of those browsers."
)
TOO_SLOW = (
    "Your connection to the study's server is too slow for the game (a round trip took "
    "%(rtt)s ms; the game needs at most %(limit)s ms). You can try again later or from another "
    "network."
)
EARLIER_STUDY = (
    "You took part in an earlier study of this research group that is too similar to this one, "
    "so you cannot take part in this one. Thank you for your interest."
)
#: the game's message over a window too small for it (templates/play.html)
FIT_THE_GAME = (
    "The game needs a browser window of at least %(width)s × %(height)s pixels. Please make the "
    "window larger (or maximise it): the game is paused until then and goes on by itself as soon "
    "as it fits."
)
FIREFOX = "Mozilla/5.0 (X11; Linux x86_64; rv:120.0) Gecko/20100101 Firefox/120.0"


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    # game time at wall speed: a game runs long enough to resize its window
    with study_servers(
        tmp_path_factory, "admission", limit=120.0, time_scale=1.0, extra=EXTRA
    ) as s:
        yield s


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
    function is called (so that the check page can be looked at before it posts)."""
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
    return exported_rows(server, tmp_path / "out", "visitor_outcomes")


def check_refusal(
    tab, server, tmp_path, rule: str, pid: str, reason: str, language: str, text: str
) -> None:
    """The screened-out page of `rule` (its words `text`, in `language`), the visitor stored
    with `reason` and exported in the codes of every language, no participant stored."""
    assert kind(tab) == "outcome"
    speaks(tab, language, f"screened out: {rule} ({language})")
    assert tab.inner_text("[data-rule-text]") == text
    assert tab.get_attribute("[data-rule]", "data-rule") == rule
    assert tab.inner_text("[data-outcome-code]") == "CSCRN42"
    href = tab.get_attribute("[data-redirect]", "href")
    assert href == f"https://example.org/done?cc=CSCRN42&p={pid}"
    assert said(language, "Nothing about you was stored.") in tab.inner_text("main")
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


@pytest.mark.parametrize("language", LANGUAGES)
def test_a_laptop_is_checked_then_consents(server, browser, language):
    context, tab = context_of(browser, *VIEWPORTS["desktop"])
    try:
        (release,) = held_pings(tab)  # the check waits on its first round trip until released
        tab.goto(f"{server.url}/study?PROLIFIC_PID=laptop1&STUDY_ID=s&SESSION_ID=x")
        tab.wait_for_selector('[data-page-kind="admission"]')
        assert tab.inner_text("h1") == said(language, "Checking your device")
        need = "Your browser window must be at least %(width)s × %(height)s pixels."
        assert said(language, need, width=1024, height=600) in speaks(tab, language, "check")
        assert_accessible(tab, f"the device check ({language})")
        release()
        tab.wait_for_selector('[data-page-kind="consent"]')
        speaks(tab, language, "consent after the check")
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
def test_a_touch_only_device_is_screened_out(server, browser, tmp_path, viewport, language):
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
        touch = tab.evaluate("navigator.maxTouchPoints")
        reason = f"keyboard: touch-only device ({touch} touch points)"
        text = said(language, TOUCH_ONLY)
        check_refusal(tab, server, tmp_path, "keyboard", pid, reason, language, text)
        assert not tab.js_errors
    finally:
        context.close()


@pytest.mark.parametrize("language", LANGUAGES)
def test_a_small_window_is_screened_out(server, browser, tmp_path, language):
    width, height = VIEWPORTS["phone"]  # a phone-sized window with a mouse
    context, tab = context_of(browser, width, height)
    try:
        instant_pings(tab)
        tab.goto(f"{server.url}/study?PROLIFIC_PID=small1")
        tab.wait_for_selector('[data-page-kind="outcome"]')
        sizes = {"width": width, "height": height, "min_width": 1024, "min_height": 600}
        text = said(language, TOO_SMALL, **sizes)
        reason = f"viewport: {width}x{height} below 1024x600"
        check_refusal(tab, server, tmp_path, "viewport", "small1", reason, language, text)
        assert not tab.js_errors
    finally:
        context.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_another_browser_is_screened_out_by_the_server(
    server, browser, tmp_path, viewport, language
):
    context, tab = context_of(browser, *VIEWPORTS[viewport], agent=FIREFOX)
    try:
        pid = f"fox-{viewport}"
        tab.goto(f"{server.url}/study?PROLIFIC_PID={pid}")
        assert kind(tab) == "outcome"  # at once: the server reads the browser itself
        text = said(language, OTHER_BROWSER, browsers="chrome", browser="Firefox")
        check_refusal(tab, server, tmp_path, "browser", pid, "browser: Firefox", language, text)
    finally:
        context.close()


@pytest.mark.parametrize("language", LANGUAGES)
def test_a_slow_round_trip_is_screened_out(server, browser, tmp_path, language):
    context, tab = context_of(browser, *VIEWPORTS["desktop"])
    try:

        def slow(route):
            time.sleep(1.2)  # every round trip takes longer than the 1000 ms allowed
            route.fulfill(status=200, body='{"ok": true}')

        tab.route("**/api/health", slow)
        tab.goto(f"{server.url}/study?PROLIFIC_PID=slow1")
        tab.wait_for_selector('[data-page-kind="outcome"]', timeout=30_000)
        (reason,) = [r for _, r in visitors(server) if r.startswith("rtt: ")]
        rtt = float(reason.split()[1])
        assert rtt >= 1200 and reason.endswith("above 1000 ms")
        text = said(language, TOO_SLOW, rtt=round(rtt), limit=1000)
        check_refusal(tab, server, tmp_path, "rtt", "slow1", reason, language, text)
    finally:
        context.close()


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_a_participant_of_an_excluded_study_is_screened_out(
    server, browser, tmp_path, viewport, language
):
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
        reason = "earlier_study: took part in earlier-study"
        text = said(language, EARLIER_STUDY)
        check_refusal(tab, server, tmp_path, "earlier_study", pid, reason, language, text)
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


# a long test (a game at wall speed), seen once: in German, the window rule's English pages are
# the small window's above
@pytest.mark.parametrize("language", ["de"])
def test_a_game_window_made_too_small_pauses_the_game(server, browser, language):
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
        fit = said(language, FIT_THE_GAME, width=1024, height=600)
        assert tab.inner_text("#too-small-text") == fit
        speaks(tab, language, "the game paused: window too small")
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
