"""The page's own behaviour, against a fake room (no server): rendering a view, applying tick
patches, the inputs each control sends, acks, disabled controls, repair messages, reconnects
and the result screen. `test_play.py` plays a whole trial against the real server."""

from __future__ import annotations

import copy
import itertools
import time

import pytest

from tests.browser.harness import FakeRoom, open_page

pytestmark = pytest.mark.browser


AT_SHELTER = "You must be at a building to do that (you are at the shelter)."


def actions(moves: dict | None = None, **reasons: str | None) -> dict:
    """The view's `actions` as the server sends them: every action ok unless a reason is given
    (`moves` maps a target to why the human cannot walk there)."""
    moves = moves or {}
    entry = lambda reason: {"ok": reason is None, "reason": reason}  # noqa: E731
    view = {
        "move": [{"target": t, **entry(moves.get(t))} for t in ("shelter", 1, 2, 3, 4)],
        **{kind: entry(reasons.get(kind)) for kind in ("search", "treat", "shut_gas")},
    }
    view["inquire"] = view["instruct"] = entry(None)
    return view


def make_view(**changes) -> dict:
    """A human view in the engine's schema (docs/engine.md "Human view")."""
    view = {
        "schema": 1,
        "tick": 0,
        "time": 0.0,
        "time_left": 300.0,
        "time_limit": 300.0,
        "map_size": 100.0,
        "building_size": 10.0,
        "robots": ["R1", "R2"],
        "shelter": {"x": 50.0, "y": 50.0},
        "buildings": [
            {"id": 1, "x": 15.0, "y": 15.0, "fire": True, "searched": False, "victims": None},
            {"id": 2, "x": 85.0, "y": 15.0, "fire": False, "searched": False, "victims": None},
            {
                "id": 3,
                "x": 15.0,
                "y": 85.0,
                "fire": False,
                "searched": True,
                "victims": [{"id": 1, "state": "injured"}, {"id": 2, "state": "uninjured"}],
            },
            {"id": 4, "x": 85.0, "y": 85.0, "fire": False, "searched": True, "victims": []},
        ],
        "delivered": 0,
        "gas": None,
        "positions": {
            "H": {"x": 50.0, "y": 50.0},
            "R1": {"x": 50.0, "y": 50.0},
            "R2": {"x": 50.0, "y": 50.0},
        },
        "human": {
            "x": 50.0,
            "y": 50.0,
            "location": "shelter",
            "action": "idle",
            "target": None,
            "progress": None,
            "remaining": None,
        },
        "actions": actions(
            {"shelter": "You are already at the shelter."},
            search=AT_SHELTER,
            treat=AT_SHELTER,
            shut_gas=AT_SHELTER,
        ),
        "commands": {"inquire": "Status?", "instruct": "Go to Building {building}."},
        "messages": [],
        "last_rejected": None,
        "outcome": None,
        "presence": None,
    }
    view.update(copy.deepcopy(changes))
    return view


def state(view: dict, *, time_scale: float = 1.0, last_seq: int = 0, status: str = "running"):
    return {
        "type": "state",
        "tick": view["tick"],
        "time": view["time"],
        "time_scale": time_scale,
        "tick_rate": 10,
        "view": view,
        "status": status,
        "last_seq": last_seq,
    }


def at_building(view: dict, b: int, **reasons: str | None) -> dict:
    """The human standing at building `b`; `reasons` say what it cannot do there."""
    building = next(x for x in view["buildings"] if x["id"] == b)
    pos = {"x": building["x"], "y": building["y"]}
    view["human"].update(location=b, **pos)
    view["positions"]["H"] = dict(pos)
    view["actions"] = actions({b: f"You are already at Building {b}."}, **reasons)
    return view


@pytest.fixture
def room(page):
    room = FakeRoom()
    open_page(page, room)
    page.wait_for_function("() => window.sartrust && window.sartrust.link.isOpen")
    return room


def wait_inputs(page, room: FakeRoom, n: int, within: float = 60.0) -> list[dict]:
    """The inputs the page has sent, once there are ``n`` (``within`` s bounds only a failing
    test: the socket's messages reach Python when they do)."""
    deadline = time.monotonic() + within
    while len(room.inputs()) < n and time.monotonic() < deadline:
        page.wait_for_timeout(20)
    return room.inputs()


def test_state_then_ticks_render_the_view(page, room, shots):
    room.send(state(make_view()))
    page.wait_for_selector("#link-state[data-state=open]")
    assert page.inner_text("#time-left") == "5:00"
    assert page.locator("#cmd-building option").count() == 4
    assert page.locator("#move-buttons button").count() == 5  # shelter + 4 buildings
    assert page.get_attribute("#move-buttons [data-target='1']", "data-status") == "fire"
    assert page.get_attribute("#move-buttons [data-target='3']", "data-status") == "victims"
    assert page.get_attribute("#move-buttons [data-target='4']", "data-status") == "resolved"
    # at the shelter: nothing to do there, and no walking to where you are
    assert page.is_disabled("#btn-search")
    assert page.is_disabled("#btn-treat")
    assert page.is_disabled("#move-buttons [data-target='shelter']")
    assert page.is_enabled("#move-buttons [data-target='2']")
    # accessible names: the key hints are not part of them
    for name in (
        "Status?",
        "Go!",
        "Search & assess",
        "Treat",
        "B2 — walk to Building 2, not searched",
    ):
        assert page.get_by_role("button", name=name, exact=True).count() == 1, name
    # a tick patches only what changed
    room.send({"type": "tick", "tick": 15, "time": 1.5, "patch": {"time_left": 298.5}})
    page.wait_for_function("() => document.getElementById('time-left').textContent === '4:59'")
    assert page.get_attribute("#play", "data-tick") == "15"
    page.screenshot(path=str(shots / "client-start.png"))


def test_commands_and_actions_send_engine_inputs_and_show_acks(page, room):
    room.send(state(make_view(), last_seq=4))
    page.wait_for_selector("#link-state[data-state=open]")
    page.click("#btn-status")
    page.wait_for_selector("#log .msg-pending")
    [msg] = wait_inputs(page, room, 1)
    assert msg == {"v": 1, "type": "input", "seq": 5, "input": {"kind": "inquire", "robot": "R1"}}
    assert "sending" in page.inner_text("#cmd-feedback")
    room.send({"type": "ack", "seq": 5, "tick": 3, "accepted": True, "reason": None})
    page.wait_for_selector("#log .msg-pending", state="detached")
    assert "✓" in page.inner_text("#cmd-feedback")

    page.select_option("#cmd-robot", "R2")
    page.select_option("#cmd-building", "4")
    page.click("#btn-go")
    page.keyboard.press("2")  # walk to building 2
    page.keyboard.press("s")  # search: not at a building, so explained here, not sent
    assert "must be at a building" in page.inner_text("#human-feedback")
    page.keyboard.press("Shift+Digit3")  # Go! the selected robot (R2) to building 3
    page.keyboard.press("r")  # switch to R1
    page.keyboard.press("q")  # Status? to R1
    sent = [m["input"] for m in wait_inputs(page, room, 5)[1:]]
    assert sent == [
        {"kind": "instruct", "robot": "R2", "building": 4},
        {"kind": "move", "target": 2},
        {"kind": "instruct", "robot": "R2", "building": 3},
        {"kind": "inquire", "robot": "R1"},
    ]
    assert [m["seq"] for m in room.inputs()] == [5, 6, 7, 8, 9]
    # the engine has the last word: a rejection's reason is shown
    reason = "The entrance of Building 2 is blocked by fire."
    room.send({"type": "ack", "seq": 7, "tick": 9, "accepted": False, "reason": reason})
    page.wait_for_function(
        "() => document.getElementById('human-feedback').textContent.includes('blocked by fire')"
    )
    assert page.get_attribute("#human-feedback", "data-kind") == "bad"


def test_human_panel_enables_only_what_the_server_says_can_apply(page, room):
    searched = "Building 3 has already been searched."
    no_gas = "You know of no gas leak in Building 3."
    view = at_building(make_view(), 3, search=searched, shut_gas=no_gas)
    room.send(state(view))
    page.wait_for_selector("#link-state[data-state=open]")
    assert page.is_disabled("#btn-search")  # already searched
    assert page.get_attribute("#btn-search", "title") == searched  # the engine's own words
    assert page.is_enabled("#btn-treat")  # an injured victim is there
    assert page.is_disabled("#btn-shut")  # no gas known here
    assert page.inner_text("#activity-text") == "Idle at Building 3"
    page.keyboard.press("x")  # explained at once, not sent
    assert page.inner_text("#human-feedback") == no_gas
    page.click("#btn-treat")
    assert wait_inputs(page, room, 1)[0]["input"] == {"kind": "treat"}
    human = dict(view["human"], action="treat", target=3, progress=0.25, remaining=6.0)
    busy = "You are busy (treat)."
    patch = {"human": human, "actions": actions(dict.fromkeys(("shelter", 1, 2, 3, 4), busy),
                                                search=busy, treat=busy, shut_gas=busy)}  # fmt: skip
    room.send({"type": "tick", "tick": 1, "time": 0.1, "patch": patch})
    page.wait_for_function(
        "() => document.getElementById('activity-text').textContent.startsWith('Treating')"
    )
    assert page.is_disabled("#btn-treat")
    assert page.is_disabled("#move-buttons [data-target='2']")  # busy
    assert page.get_attribute("#move-buttons [data-target='2']", "title") == busy
    # the gas, once known, is shown and can be shut down where it is
    view = at_building(make_view(), 2, search="Building 2 has already been searched.")
    view["gas"] = {"building": 2, "density": 0.41, "as_of": 12.0, "shut": False, "source": "search"}
    room.send(state(view))
    page.wait_for_function("() => !document.getElementById('btn-shut').disabled")
    assert "Gas leak in Building 2 at 41% (as of 0:12)" in page.inner_text("#map-summary")


def test_repair_messages_confidence_and_resend(page, room, shots):
    messages = [
        {"time": 10.0, "sender": "H", "receiver": "R2", "type": "instruct", "weight": 1.0,
         "text": "Go to Building 2.", "strategy": None, "data": {"building": 2}},
        {"time": 11.0, "sender": "R2", "receiver": "H", "type": "repair", "weight": 1.0,
         "text": "Instruction received. However, I have the following additional environmental "
         "information that may be useful for you to refine the decisions: gas density at "
         "Building 4 is 62%. Please resend your decision.",
         "strategy": "seek_confirmation", "data": {"gas_building": 4, "density": 0.62}},
        {"time": 14.0, "sender": "H", "receiver": "R1", "type": "inquire", "weight": 1.0,
         "text": "Status?", "strategy": None},
        {"time": 15.0, "sender": "R1", "receiver": "H", "type": "repair", "weight": 1.0,
         "text": "I'm going to search Building 2.",
         "strategy": "convey_uncertainty",
         "data": {"task": "search", "building": 2, "confidence": 0.75}},
        {"time": 16.0, "sender": "R1", "receiver": "H", "type": "refuse", "weight": 1.0,
         "text": "Sorry, but I have to prioritize going to Building 1.", "strategy": None,
         "data": {"building": 1}},
    ]  # fmt: skip
    room.send(state(make_view()))
    page.wait_for_selector("#link-state[data-state=open]")
    room.send({"type": "tick", "tick": 160, "time": 16.0, "patch": {"messages": messages}})
    page.wait_for_selector("#log .msg >> nth=4")
    assert page.locator("#log .msg-repair").count() == 2
    assert page.locator("#log .msg-refuse .tag-refuse").count() == 1
    conf = page.locator("#log .repair-convey_uncertainty")
    assert conf.locator("meter").get_attribute("value") == "75"
    assert conf.locator(".msg-text").inner_text() == "I'm going to search Building 2."
    # hovering a message points at its building on the map: the gas building here
    page.hover("#log .repair-seek_confirmation .msg-text")
    assert page.evaluate("window.sartrust.map.pointed") == 4
    page.screenshot(path=str(shots / "client-log.png"))
    page.hover("#log .msg-refuse .msg-text")
    assert page.evaluate("window.sartrust.map.pointed") == 1
    page.click("#log button[data-resend]")
    page.keyboard.press("y")  # the same, from the keyboard
    sent = [m["input"] for m in wait_inputs(page, room, 2)]
    assert sent == [{"kind": "instruct", "robot": "R2", "building": 2}] * 2


def test_reconnect_resends_unconfirmed_inputs_with_the_same_seq(page, room, shots):
    room.send(state(make_view()))
    page.wait_for_selector("#link-state[data-state=open]")
    page.keyboard.press("2")
    [first] = wait_inputs(page, room, 1)
    # what the page shows at each change of the link's state, as it changes (the reconnect
    # comes after the first backoff, which a busy machine may take longer than to look)
    page.evaluate(
        """() => { const el = document.getElementById('link-state'); window.linkShown = [];
        new MutationObserver(() => window.linkShown.push({
          state: el.dataset.state,
          covered: !document.getElementById('map-overlay').hidden,
          statusDisabled: document.getElementById('btn-status').disabled,
        })).observe(el, {attributes: true, attributeFilter: ['data-state']}); }"""
    )
    room.ws.close(code=4000, reason="test")
    page.wait_for_function("() => window.sartrust.link.isOpen")
    shown = page.evaluate("() => window.linkShown")
    assert {"state": "reconnecting", "covered": True, "statusDisabled": True} in shown, shown
    page.screenshot(path=str(shots / "client-reconnected.png"))
    assert len(room.sockets) == 2
    # the server had applied seq 1 before the drop; a resend of it is answered, not re-applied
    room.send(state(make_view(), last_seq=1))
    page.wait_for_selector("#link-state[data-state=open]")
    again = wait_inputs(page, room, 2)[1]
    assert again == first
    page.keyboard.press("3")
    assert wait_inputs(page, room, 3)[2]["seq"] == 2


def test_paused_and_result_screen(page, room, shots):
    view = make_view()
    room.send(state(view, status="paused"))
    page.wait_for_selector("#link-state[data-state=paused]")
    assert page.is_disabled("#btn-status")
    room.send({"type": "resumed", "tick": 0, "time": 0.0})
    page.wait_for_selector("#link-state[data-state=open]")
    messages = [
        {"time": 3.0, "sender": "H", "receiver": "R1", "type": "inquire", "weight": 1.0,
         "text": "Status?", "strategy": None},
        {"time": 9.0, "sender": "H", "receiver": "R2", "type": "instruct", "weight": 1.0,
         "text": "Go to Building 2.", "strategy": None, "data": {"building": 2}},
    ]  # fmt: skip
    outcome = {"result": "failure", "reason": "explosion", "tick": 1875, "time": 187.5}
    room.send(
        {"type": "tick", "tick": 1875, "time": 187.5,
         "patch": {"messages": messages, "outcome": outcome, "time_left": 112.5}}
    )  # fmt: skip
    room.send({"type": "ended", "tick": 1875, "time": 187.5, "status": "ended", "outcome": outcome})
    page.wait_for_selector("#result:not([hidden])")
    assert page.is_hidden("#result-words")
    # a robot's apology at the outcome comes with the last tick; the result screen shows it
    apology = {"time": 187.5, "sender": "R1", "receiver": "H", "type": "repair", "weight": 1.0,
               "text": "I'm sorry. I overrode your instructions, and the mission failed.",
               "strategy": "apology"}  # fmt: skip
    room.send(
        {"type": "tick", "tick": 1875, "time": 187.5, "patch": {"messages": [*messages, apology]}}
    )
    page.wait_for_selector("#result-words:not([hidden])")
    assert "I'm sorry" in page.inner_text("#result-words")
    page.wait_for_selector("#result:not([hidden])")
    assert page.inner_text("#result-title") == "Mission failed"
    assert "exploded" in page.inner_text("#result-reason")
    assert page.inner_text("#result-commands") == "2 (1 Status?, 1 Go!)"
    assert page.inner_text("#result-duration").startswith("3:08")
    assert page.get_attribute("#result", "data-result") == "failure"
    page.screenshot(path=str(shots / "client-result.png"))


def test_members_move_smoothly_between_ticks(page, room):
    view = make_view()
    # the page's clock (timers, frames, performance.now) moves only when the test moves it:
    # ticks 100 ms apart and the frames between them, however slow this machine is
    page.clock.pause_at(page.evaluate("Date.now()") + 1000)
    room.send(state(view, time_scale=1.0))
    page.wait_for_selector("#link-state[data-state=open]")
    page.evaluate(
        """() => {
          window.drawnX = [];
          const rec = () => {
            window.drawnX.push(window.sartrust.map.drawnPositions().H.x);
            requestAnimationFrame(rec);
          };
          requestAnimationFrame(rec);
        }"""
    )
    # ticks every 100 ms of the page's time; H walks 0.5 m per tick along x
    for k in range(1, 8):
        view["positions"]["H"] = {"x": 50.0 + 0.5 * k, "y": 50.0}
        room.send(
            {"type": "tick", "tick": k, "time": k / 10,
             "patch": {"positions": copy.deepcopy(view["positions"])}}
        )  # fmt: skip
        page.wait_for_function(f"() => window.sartrust.view.tick === {k}")
        page.clock.run_for(100)
    page.clock.run_for(200)
    xs = page.evaluate("window.drawnX")
    # drawn between the samples, not jumping from one to the next, never backwards
    between = [x for x in xs if abs(x * 2 - round(x * 2)) > 0.05]
    assert len(between) >= 5, xs
    assert all(50.0 <= x <= 53.5 for x in xs)
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(xs)), xs
    assert xs[-1] == 53.5


def test_a_tick_that_applied_an_input_is_kept_out_of_the_clock_estimate(page, room):
    """The server runs the tick of an input early (at its next slot, not the trial's own), so
    that tick's arrival would pull the estimated game clock ahead and the picture would jump,
    then stall until the next tick."""
    view = make_view()
    # the page's clock stands still: each tick then arrives "on time" however slowly this
    # machine sends them (a late one would rightly start the estimate afresh)
    page.clock.pause_at(page.evaluate("Date.now()") + 1000)
    room.send(state(view, time_scale=1.0))
    page.wait_for_selector("#link-state[data-state=open]")
    samples = "() => window.sartrust.map.clock.offsets.length"
    for k in (1, 2):
        room.send({"type": "tick", "tick": k, "time": k / 10, "patch": {}})
        page.wait_for_function(f"() => window.sartrust.view.tick === {k}")
    assert page.evaluate(samples) == 2
    room.send({"type": "ack", "seq": 1, "tick": 3, "accepted": True})
    room.send({"type": "tick", "tick": 3, "time": 0.3, "patch": {}})
    page.wait_for_function("() => window.sartrust.view.tick === 3")
    assert page.evaluate(samples) == 2  # no sample from the early tick
    assert page.evaluate("() => window.sartrust.map.clock.last") == 0.3  # drawn up to it
    room.send({"type": "tick", "tick": 4, "time": 0.4, "patch": {}})
    page.wait_for_function("() => window.sartrust.view.tick === 4")
    assert page.evaluate(samples) == 3  # the cadence goes on


def engine_views(seed: int, every: int = 20):
    """(tick, time, view) every `every` ticks of a trial the scripted human plays with the real
    engine, R1 deploying every repair that shows in the UI and R2 seeking confirmation."""
    from app.game.engine import Game
    from app.game.inputs import SetRepair
    from app.game.scenario import generate_scenario
    from app.game.scripted_human import ScriptedHuman
    from app.game.settings import GameSettings

    settings = GameSettings()
    game = Game(generate_scenario(seed, settings), settings, {"R1": 0.9, "R2": 0.9}, seed)
    human = ScriptedHuman(seed, trust=0.2)
    controls = [
        SetRepair("R1", frozenset({"convey_uncertainty", "show_critical_states", "explanation"})),
        SetRepair("R2", frozenset({"seek_confirmation"})),
    ]
    out = [(game.tick, game.time, copy.deepcopy(game.human_view()))]
    while game.outcome is None:
        game.step(controls + human.decide(game.human_view()))
        controls = []
        if game.tick % every == 0 or game.outcome is not None:
            out.append((game.tick, game.time, copy.deepcopy(game.human_view())))
    return out


def status_of(b: dict) -> str:
    if b["fire"]:
        return "fire"
    if not b["searched"]:
        return "unknown"
    if any(v["state"] in ("injured", "treated") for v in b["victims"] or []):
        return "victims"
    return "resolved"


def test_views_of_the_real_engine_render(page, room, shots):
    from tests.browser.harness import diff

    views = engine_views(seed=11)
    tick, time, view = views[0]
    room.send(state(view))
    page.wait_for_selector("#link-state[data-state=open]")
    shot_taken = False
    previous = view
    for i, (tick, time, view) in enumerate(views[1:], start=1):
        room.send({"type": "tick", "tick": tick, "time": time, "patch": diff(previous, view)})
        previous = view
        if i % 15 and view["outcome"] is None:
            continue
        page.wait_for_function(f"() => document.getElementById('play').dataset.tick === '{tick}'")
        statuses = page.eval_on_selector_all(
            "#move-buttons button[data-target]:not([data-target=shelter])",
            "els => els.map((e) => e.dataset.status)",
        )
        assert statuses == [status_of(b) for b in view["buildings"]], tick
        assert page.locator("#log .msg").count() == len(view["messages"])
        # the buttons say what the engine's view says the human can do, in its words
        for kind, button in (("search", "#btn-search"), ("treat", "#btn-treat")):
            can = view["actions"][kind]
            assert page.is_enabled(button) == can["ok"], (tick, kind)
            if view["outcome"] is None:
                assert page.get_attribute(button, "title") == (can["reason"] or ""), tick
        walks = page.eval_on_selector_all(
            "#move-buttons button", "els => els.map((e) => [e.dataset.target, !e.disabled])"
        )
        assert walks == [[str(m["target"]), m["ok"]] for m in view["actions"]["move"]], tick
        remaining = max(0, -int(-view["time_left"] // 1))
        assert page.inner_text("#time-left") == f"{remaining // 60}:{remaining % 60:02d}"
        if view["gas"] is not None:
            assert f"Gas leak in Building {view['gas']['building']}" in page.inner_text(
                "#map-summary"
            )
        if not shot_taken and view["gas"] and any(b["searched"] for b in view["buildings"]):
            page.screenshot(path=str(shots / "client-engine.png"))
            shot_taken = True
    assert view["outcome"] is not None
    page.wait_for_selector("#result:not([hidden])")
    expected = "Mission complete" if view["outcome"]["result"] == "success" else "Mission failed"
    assert page.inner_text("#result-title") == expected
    # R1 conveyed uncertainty: its reports carry a confidence meter
    confident = [m for m in view["messages"] if (m.get("data") or {}).get("confidence")]
    assert page.locator("#log meter").count() == len(confident)


def test_what_the_socket_says_is_shown_in_the_pages_language(page):
    """The server's refusals are English on the wire; a German page shows them in German."""
    from app.i18n import Message, translate

    room = FakeRoom()
    open_page(page, room, language="de")
    page.wait_for_function("() => window.sartrust && window.sartrust.link.isOpen")
    room.send(state(make_view()))
    page.wait_for_selector("#link-state[data-state=open]")

    def shown(box: str, text: str) -> None:
        german = translate("de", text)
        assert german != str(text)
        page.wait_for_function(
            "([box, text]) => document.getElementById(box).textContent.includes(text)",
            arg=[box, german],
        )

    page.click("#btn-status")
    [first] = wait_inputs(page, room, 1)
    reason = Message("not applied: the server could not apply this input ({error})", error="X")
    room.send({"type": "ack", "seq": first["seq"], "tick": 1, "accepted": False, "reason": reason})
    shown("cmd-feedback", reason)
    page.click("#btn-status")
    second = wait_inputs(page, room, 2)[1]
    paused = Message("the trial is {status}", status=Message("paused"))
    room.send({"type": "error", "seq": second["seq"], "code": "out_of_place", "message": paused})
    shown("cmd-feedback", paused)
    limit = Message("{amount} per {unit}", amount=20, unit=Message("minute"))
    flood = Message("too many messages (at most {limit}): this one was dropped", limit=limit)
    room.send({"type": "error", "seq": None, "code": "rate_limited", "message": flood})
    shown("human-feedback", flood)


def test_an_unknown_trial_is_final_no_reconnect(page, room):
    page.clock.pause_at(page.evaluate("Date.now()") + 1000)  # its timers run when we say
    room.send({"type": "error", "seq": None, "code": "unknown_trial", "message": "No such trial."})
    room.ws.close(code=4404, reason="unknown trial")
    page.wait_for_selector("#link-state[data-state=closed]")
    assert page.inner_text("#map-overlay-text") == "No such trial."
    page.clock.run_for(30_000)  # every backoff there would be
    page.evaluate("() => 1")  # a round trip: a socket opened meanwhile has reached the room
    assert len(room.sockets) == 1


def test_a_robot_is_answering_until_its_reply_arrives(page, room):
    ask = {"time": 2.0, "sender": "H", "receiver": "R2", "type": "inquire", "weight": 1.0,
           "text": "Status?", "strategy": None}  # fmt: skip
    reply = {"time": 3.0, "sender": "R2", "receiver": "H", "type": "report", "weight": 1.0,
             "text": "I'm waiting at the shelter.", "strategy": None, "data": {"task": "wait"}}  # fmt: skip
    room.send(state(make_view()))
    page.wait_for_selector("#link-state[data-state=open]")
    room.send({"type": "tick", "tick": 20, "time": 2.0, "patch": {"messages": [ask]}})
    page.wait_for_selector("#log .typing[data-robot=R2]")
    assert page.locator("#log .typing").count() == 1
    room.send({"type": "tick", "tick": 30, "time": 3.0, "patch": {"messages": [ask, reply]}})
    page.wait_for_selector("#log .typing", state="detached")
    assert page.locator("#log .msg").count() == 2


@pytest.mark.parametrize("size", [(390, 844), (1024, 700), (1920, 1080)])
def test_layout_fits_the_screen(browser, size, shots):
    width, height = size
    context = browser.new_context(viewport={"width": width, "height": height})
    page = context.new_page()
    try:
        room = FakeRoom()
        open_page(page, room)
        page.wait_for_function("() => window.sartrust && window.sartrust.link.isOpen")
        room.send(state(make_view()))
        page.wait_for_selector("#link-state[data-state=open]")
        page.keyboard.press("b")  # next building in the command panel
        assert page.input_value("#cmd-building") == "2"
        page.screenshot(path=str(shots / f"client-{width}.png"), full_page=True)
        overflow = page.evaluate("document.scrollingElement.scrollWidth - window.innerWidth")
        assert overflow <= 0, f"{overflow}px of horizontal scrolling at {width}px"
        box = page.locator("#map").bounding_box()
        assert box["width"] >= min(300, width - 40)
        assert box["x"] >= 0 and box["x"] + box["width"] <= width
    finally:
        context.close()
