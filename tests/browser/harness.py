"""A throwaway stand-in for the server, for developing and testing the page without it.

`open_page(page, feed)` renders `templates/play.html` with Jinja2, serves `static/` from disk
through Playwright's request routing and answers the page's websocket with `feed`: a
`FakeRoom` that any test can drive (send views, ticks, acks, drop the link). No network,
no server process. The real-server test is `test_play.py`.
"""

from __future__ import annotations

import json
import mimetypes
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
BASE = "http://sartrust.test"


def render_play(token: str = "tok", ws_url: str = "/ws/trial/tok", **extra: Any) -> str:
    """The page as the server renders it (its template environment: i18n, ``language`` "en"
    unless `extra` names another)."""
    from app.web.templating import templates

    template = templates.env.get_template("play.html")
    return template.render(trial_token=token, ws_url=ws_url, **{"language": "en", **extra})


def diff(old: dict, new: dict) -> dict:
    """The top-level keys of `new` whose values differ from `old` (a tick's patch)."""
    return {k: v for k, v in new.items() if old.get(k) != v}


class FakeRoom:
    """The page's websocket peer. Collects what the page sends; `send()` pushes a message."""

    def __init__(self) -> None:
        self.sockets: list[Any] = []
        self.received: list[dict] = []
        self.on_input = None  # callable(msg) -> None, e.g. to answer with an ack

    @property
    def ws(self):
        return self.sockets[-1]

    def attach(self, ws) -> None:
        self.sockets.append(ws)
        ws.on_message(self._message)

    def _message(self, text) -> None:
        msg = json.loads(text)
        self.received.append(msg)
        if msg.get("type") == "input" and self.on_input:
            self.on_input(msg)

    def send(self, msg: dict) -> None:
        self.ws.send(json.dumps({"v": 1, **msg}))

    def inputs(self) -> list[dict]:
        return [m for m in self.received if m.get("type") == "input"]


def open_page(page, room: FakeRoom, *, token: str = "tok", **extra: Any) -> None:
    html = render_play(token=token, ws_url=f"/ws/trial/{token}", **extra)

    def handle(route) -> None:
        path = route.request.url[len(BASE) :].split("?")[0]
        if path.startswith("/static/"):
            file = ROOT / path.lstrip("/")
            if file.is_file():
                ctype = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
                if file.suffix == ".js":
                    ctype = "text/javascript"
                route.fulfill(status=200, body=file.read_bytes(), headers={"content-type": ctype})
                return
            route.fulfill(status=404, body="not found")
            return
        route.fulfill(status=200, body=html, headers={"content-type": "text/html"})

    page.route(f"{BASE}/**", handle)
    page.route_web_socket(f"ws://sartrust.test/ws/trial/{token}", room.attach)
    page.goto(f"{BASE}/play")


def next_frames(page, n: int = 3) -> None:
    """Return once the page has drawn ``n`` more frames: what a resize or a new state changes
    (a ResizeObserver's callback, the map's next draw) has happened, however slow the machine
    (a fixed sleep is either too long or, under load, too short)."""
    page.evaluate(
        "(n) => new Promise((done) => { const step = () => (n-- > 0"
        " ? requestAnimationFrame(step) : done()); step(); })",
        n,
    )
