"""The replay viewer in Debian's chromium against a real server.

A synthetic participant's study is stored as the server stores it; the viewer replays one of
its games: scrubbed to a tick, the page shows that tick's logged state (its digest, the state
itself, the messages logged up to it); the keys jump and step; playing at 16× moves on; the
full map shows the gas leak the participant's view does not; a tampered log is shown as
"differs at tick N"; axe finds nothing serious.
"""

from __future__ import annotations

import pytest

from app.console.replay import state_digest
from tests.browser.axe import blocking, run_axe
from tests.browser.conftest import console_server, log_in
from tests.console.conftest import simulated_study
from tests.console.test_replay import logged_replay, run

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture
def server(tmp_path):
    # the command line (Playwright's loop may run in this process already)
    url = simulated_study(tmp_path, "replay", participants=1, seed=4)
    with console_server(tmp_path, name="replay-browser", db_url=url) as server:
        yield server, url


def open_replay(page, base: str, token: str) -> None:
    page.goto(f"{base}/console/trials/{token}/replay")
    page.wait_for_selector("[data-replay][data-loaded=true]", timeout=30_000)


def scrub(page, k: int) -> None:
    """Move the range input as a pointer drag does: set its value, fire its input event."""
    page.eval_on_selector(
        "[data-scrubber]",
        "(el, k) => { el.value = String(k); el.dispatchEvent(new Event('input', {bubbles: true})); }",
        k,
    )


def attr(page, name: str) -> str:
    return page.get_attribute("[data-replay]", name)


def test_a_replay_scrubbed_to_a_tick_shows_the_logged_state(open_page, server):
    srv, url = server
    tokens = [t for (t,) in run(url, "select token from trials order by id")]
    # the game with the most messages (and a trust-preserved one has repair from tick 0)
    counts = {
        t: run(url, "select count(*) from relational_events e join trials r on r.id = e.trial_id"
               " where r.token = :t", t=t)[0][0]
        for t in tokens
    }  # fmt: skip
    token = max(tokens, key=lambda t: counts[t])
    truth = logged_replay(url, token)
    messages = run(
        url,
        "select e.tick, e.text from relational_events e join trials r on r.id = e.trial_id"
        " where r.token = :t order by e.tick, e.position",
        t=token,
    )
    page = open_page(viewport={"width": 1440, "height": 1000})
    log_in(page, srv.url)

    # reached from the participant's page
    (code,) = run(url, "select code from study_participants")[0]
    page.goto(f"{srv.url}/console/participants/{code}")
    page.click(f"[data-trial-row='{token}'] [data-replay-link]")
    page.wait_for_selector("[data-replay][data-ready=true]", timeout=30_000)
    assert attr(page, "data-tick") == "0"
    page.wait_for_selector("[data-replay][data-loaded=true]", timeout=30_000)  # every piece
    assert attr(page, "data-digest") == state_digest(truth[0])
    check = page.text_content("[data-replay-check]")
    assert f"Every one of the {len(truth) - 1} ticks replays as logged" in check

    # scrubbed to a tick: that tick's state, digest and messages
    k = messages[len(messages) // 2][0] + 3
    scrub(page, k)
    assert attr(page, "data-tick") == str(k)
    assert attr(page, "data-digest") == state_digest(truth[k])
    assert page.evaluate("window.__replay.state()") == truth[k]
    up_to = [text for tick, text in messages if tick <= k]
    assert attr(page, "data-shown-messages") == str(len(up_to))
    lines = page.locator("[data-messages] > div")
    assert lines.count() == len(up_to)
    assert up_to[-1] in lines.nth(len(up_to) - 1).text_content()
    assert page.text_content("[data-replay-time]") == f"{truth[k]['time']:.1f} s"

    # keys: one tick back, ten seconds on, back to the start, the next command
    page.focus("[data-play]")
    page.keyboard.press("Tab")  # off the play button, onto the step button: arrows are ours
    page.keyboard.press("ArrowLeft")
    assert attr(page, "data-tick") == str(k - 1)
    page.keyboard.press("Shift+ArrowRight")
    assert attr(page, "data-tick") == str(min(k - 1 + 100, len(truth) - 1))
    page.keyboard.press("Home")
    page.keyboard.press("n")
    first_command = run(
        url,
        "select min(e.tick) from relational_events e join trials r on r.id = e.trial_id"
        " where r.token = :t and e.sender = 'H' and e.type in ('inquire', 'instruct')",
        t=token,
    )[0][0]
    assert attr(page, "data-tick") == str(first_command)
    assert page.evaluate("window.__replay.state()") == truth[first_command]

    # the participant's view has no gas tag before the leak is found; the full map shows it
    page.keyboard.press("Home")
    assert truth[0]["gas"] is None
    assert page.evaluate("window.__mapLayout.tags.length") == 0
    page.keyboard.press("v")
    assert attr(page, "data-view") == "full"
    page.wait_for_function("() => window.__mapLayout.tags.length === 1")
    building = truth[0]["gas_truth"]["building"]
    assert page.evaluate("window.__mapLayout.tags[0].building") == building
    assert page.is_checked("input[name=replay-view][value=full]")
    assert "the participant has not found it" in page.text_content("[data-gas-truth]")

    # playing at 16× moves on; Space pauses
    page.select_option("[data-speed]", "16")
    page.click("[data-play]")
    page.wait_for_function(
        "() => Number(document.querySelector('[data-replay]').dataset.tick) > 40"
    )
    page.focus("[data-scrubber]")
    page.keyboard.press("k")
    assert attr(page, "data-playing") == "false"
    paused = int(attr(page, "data-tick"))
    assert attr(page, "data-digest") == state_digest(truth[paused])

    violations = run_axe(page)
    assert blocking(violations) == [], violations
    assert page.js_errors == []

    # a tampered log: the page says where the replay differs, and goes there
    (event_id, tick) = run(
        url,
        "select e.id, e.tick from relational_events e join trials r on r.id = e.trial_id"
        " where r.token = :t order by e.tick, e.position limit 1",
        t=token,
    )[0]
    run(url, "update relational_events set text = 'forged' where id = :e", e=event_id)
    open_replay(page, srv.url, token)
    alert = page.locator("[data-replay-check][role=alert]")
    assert f"The replay differs at tick {tick}" in alert.text_content()
    assert attr(page, "data-differs-at") == str(tick)
    page.click(f"text=Go to tick {tick}")
    assert attr(page, "data-tick") == str(tick)
    assert blocking(run_axe(page)) == []
