"""Every page a participant or visitor can reach, in Debian's chromium at three laptop sizes.

Against real servers (`sartrust serve` subprocesses): the start page, a demo game (with the
shortcuts open and closed, the map's overlap rules checked on the real engine's data), every
step of a study that has every optional page switched on (consent to debrief, with real
trials), and the error and message pages. On each: a screenshot in the `shots` directory
(`SARTRUST_SHOTS=/dir` keeps them), axe-core with no serious or critical violation, nothing
cut or scrolling sideways, and on rating pages the end labels under the end buttons.
"""

from __future__ import annotations

import re

import pytest

from tests.admission import AGREE
from tests.bots.conftest import start_server, stop_server
from tests.browser.axe import assert_accessible
from tests.browser.conftest import checked_page
from tests.browser.harness import next_frames
from tests.browser.test_map_layout import check_layout
from tests.browser.test_outcomes import exported

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SIZES = [(1280, 720), (1366, 768), (1920, 1080)]

EVERYTHING_ON = """\
demographics: {enabled: true}
trust_probe: {enabled: true}
nasa_tlx: {enabled: true}
attention_checks:
  enabled: true
  items: [{id: attention_1, text: "To show that you are reading carefully, please answer 7 here.", expected: 7, after: instructions}]
completion: {code: TOUR1234, redirect_url: 'https://example.org/done?cc={code}'}
limits: {max_live_trials: 1, max_entries_per_minute: 3}
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    s = start_server(
        tmp_path_factory.mktemp("tour"), name="tour", limit=16.0, time_scale=8.0,
        extra=EVERYTHING_ON,
    )  # fmt: skip
    yield s
    stop_server(s)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    s = start_server(tmp_path_factory.mktemp("demo"), name="demo", limit=300.0, time_scale=1.0)
    yield s
    stop_server(s)


@pytest.fixture
def tab(browser):
    with checked_page(browser, viewport={"width": SIZES[0][0], "height": SIZES[0][1]}) as page:
        yield page


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def check_page(page, shots, name: str, *, sizes=SIZES, extra=None) -> None:
    """At each size: screenshot, axe, nothing sideways, scales aligned, `extra(page)`."""
    for width, height in sizes:
        page.set_viewport_size({"width": width, "height": height})
        next_frames(page)
        page.screenshot(path=str(shots / f"{slug(name)}-{width}x{height}.png"), full_page=True)
        assert page.evaluate("document.documentElement.scrollWidth <= innerWidth"), name
        check_scales(page, name)
        if extra:
            extra(page)
    assert_accessible(page, name)


def check_scales(page, name: str) -> None:
    """Every 0-10 scale: the low label starts under the first button, the high label ends
    under the last one."""
    for scale in page.evaluate(
        """() => [...document.querySelectorAll('fieldset.rating')].filter(f => f.querySelector('.scale')).map(f => {
             const buttons = f.querySelectorAll('.scale label');
             const ends = f.querySelectorAll('.anchors span');
             const r = (el) => el.getBoundingClientRect();
             return {first: r(buttons[0]), last: r(buttons[buttons.length - 1]),
                     low: r(ends[0]), high: r(ends[ends.length - 1]),
                     row: new Set([...buttons].map(b => Math.round(r(b).top))).size};
           })"""
    ):
        assert scale["row"] == 1, f"{name}: a scale wraps onto two rows"
        assert abs(scale["low"]["left"] - scale["first"]["left"]) <= 1.5, (name, scale)
        assert abs(scale["high"]["right"] - scale["last"]["right"]) <= 1.5, (name, scale)


def kind(page) -> str:
    # after a submit the next document may only have committed: wait until it shows its kind
    page.wait_for_load_state()
    page.locator("#play, [data-page-kind]").first.wait_for(timeout=15_000)
    if page.locator('[data-page-kind="admission"]').count():  # the device check posts itself
        page.wait_for_selector('#play, [data-page-kind]:not([data-page-kind="admission"])')
    if page.locator("#play").count():
        return "trial"
    card = page.locator("[data-page-kind]")
    return card.get_attribute("data-page-kind") if card.count() else "?"


def answer(page, k: str) -> None:
    """Fill the current study page as a careful participant would, then submit."""
    if k == "consent":
        page.check('input[name="agree"]')
    elif k == "demographics":
        if page.locator('input[name="age"]').count():
            page.fill('input[name="age"]', "34")
        for group in page.evaluate(
            "() => [...new Set([...document.querySelectorAll('.choice-list input[type=radio]')].map(i => i.name))]"
        ):
            page.locator(f'input[name="{group}"]').first.check()
    elif k == "attention":
        page.check('input[value="7"]')
    elif k in ("trust_survey", "trust_probe", "fluency", "nasa_tlx"):
        for group in page.evaluate(
            "() => [...new Set([...document.querySelectorAll('.scale input')].map(i => i.name))]"
        ):
            page.check(f'input[name="{group}"][value="5"]')
    elif k == "practice":
        if page.locator('button[value="done"]').count():
            page.click('button[value="done"]')
            return
    elif k == "preference":
        page.locator('input[name="preference"]').first.check()
    page.click("button[type=submit]")


def test_start_page_and_demo_game(demo, tab, shots):
    tab.goto(demo.url + "/")
    check_page(tab, shots, "home")
    tab.get_by_role("link", name="Play a demo game").click()
    tab.wait_for_selector("#link-state[data-state=open]")
    tab.wait_for_function("() => window.__mapLayout && window.__mapLayout.members.length === 3")

    def map_rules(page) -> None:
        for open_ in (False, True):
            page.evaluate(f"document.getElementById('shortcuts').open = {str(open_).lower()}")
            next_frames(page)
            check_layout(page.evaluate("window.__mapLayout"), real=True)
            fit = page.evaluate(
                "() => { const l = document.querySelector('.legend');"
                " return [l.scrollHeight - l.clientHeight, document.documentElement.scrollHeight - innerHeight]; }"
            )
            assert fit[0] <= 1 and fit[1] <= 1, fit

    check_page(tab, shots, "demo-game", extra=map_rules)
    # the same game, keyboard only: every control is reached with Tab and has a name
    name_of = "(e) => e.id || e.dataset.target || e.tagName"
    controls = tab.evaluate(
        f"""() => [...document.querySelectorAll('button, select, summary, a[href]')]
             .filter((e) => !e.disabled && e.offsetParent !== null && !e.closest('[hidden]'))
             .map({name_of})"""
    )
    assert {"cmd-robot", "btn-status", "cmd-building", "btn-go", "2", "SUMMARY"} <= set(controls)
    reached = set()
    for _ in range(3 * len(controls)):
        tab.keyboard.press("Tab")
        reached.add(tab.evaluate(f"({name_of})(document.activeElement)"))
    assert set(controls) <= reached, set(controls) - reached


def test_every_study_page(study, tab, shots, tmp_path):
    tab.goto(study.url + "/study?PROLIFIC_PID=tour1&STUDY_ID=s&SESSION_ID=x")
    seen: list[str] = []
    for _ in range(40):
        k = kind(tab)
        name = f"study-{len(seen):02d}-{k}"
        if k == "trial":
            tab.wait_for_selector("#link-state[data-state=open], #result:not([hidden])")
            check_page(tab, shots, name, sizes=SIZES[:1])
            tab.wait_for_selector("#result:not([hidden])", timeout=30_000)
            check_page(tab, shots, name + "-result", sizes=SIZES[:1])
            seen.append(k)
            tab.click("#result-next")
            tab.wait_for_load_state()
            continue
        seen.append(k)
        check_page(tab, shots, name)
        if k == "debrief":
            break
        answer(tab, k)
        tab.wait_for_load_state()
    assert seen[-1] == "debrief", seen
    for k in (
        "consent",
        "demographics",
        "instructions",
        "attention",
        "trial",
        "practice",
        "trust_survey",
        "condition",
        "trust_probe",
        "fluency",
        "nasa_tlx",
        "preference",
    ):
        assert k in seen, (k, seen)
    assert tab.inner_text(".completion-code") == "TOUR1234"
    # the completed outcome, as the page shows it, stored and exported (German: test_language)
    assert tab.locator('[data-outcome="completed"]').count() == 1
    stored = "select status, outcome, outcome_code from study_participants where prolific_pid = ?"
    assert study.sql(stored, "tour1") == [("completed", "completed", "TOUR1234")]
    assert exported(study, tmp_path, "tour1") == ("completed", "TOUR1234")
    key = tab.inner_text("[data-team-key]")
    assert "Team A" in key and "Team B" in key and "fixed level of autonomy" in key


def test_error_and_message_pages(study, demo, tab, shots):
    pages = {
        "not-found": demo.url + "/no/such/page",
        "unknown-game": demo.url + "/play/doesnotexist",
        "bad-seed": demo.url + "/play?seed=abc",
        "unknown-participant": study.url + "/p/abcdefghijkl",
    }
    for name, url in pages.items():
        tab.goto(url)
        assert kind(tab) == "message", name
        check_page(tab, shots, "error-" + name)


def test_study_busy_and_please_retry(study, tab, shots):
    """With one live study game allowed and three entries a minute: a second participant
    reaching a game meets "busy", the next newcomer "please try again"."""
    import httpx

    with httpx.Client(base_url=study.url, follow_redirects=True) as first:
        r = first.get("/study?PROLIFIC_PID=busy1")
        demographics = {"age": "40", "gender": "Female", "gaming": "Never"}
        for form in (AGREE, demographics, {}, {"attention_1": "7"}):
            r = first.post(str(r.url), data=form)
        assert "/practice" in r.url.path and 'id="play"' in r.text  # holds the one game slot
    tab.goto(study.url + "/study?PROLIFIC_PID=busy2")
    for k in ("consent", "demographics", "instructions", "attention"):
        assert kind(tab) == k
        answer(tab, k)
    assert kind(tab) == "message" and "busy" in tab.inner_text("h1")
    check_page(tab, shots, "message-study-busy")
    for n in range(3, 6):  # the server admits 3 consenting newcomers a minute, the tour's too
        tab.goto(study.url + f"/study?PROLIFIC_PID=busy{n}")
        answer(tab, "consent")
        if kind(tab) == "message":
            break
    assert "try again" in tab.inner_text("h1").lower()
    check_page(tab, shots, "message-please-retry")
