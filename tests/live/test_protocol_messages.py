"""Every server message the protocol defines is one the server sends, and the docs list
exactly those: no message is documented that nobody ever receives."""

from __future__ import annotations

import re
import typing
from pathlib import Path

from app.live.rooms import messages as p

ROOT = Path(__file__).resolve().parents[2]


def _server_types() -> dict[str, type]:
    union = typing.get_args(p.ServerMessage)[0]
    return {cls.model_fields["type"].default: cls for cls in typing.get_args(union)}


def _app_sources() -> str:
    return "\n".join(
        f.read_text()
        for f in (ROOT / "app").rglob("*.py")
        if f != ROOT / "app" / "live" / "protocol.py"
    )


def test_every_server_message_type_is_sent_by_the_server():
    source = _app_sources()
    for kind, cls in _server_types().items():
        constructed = re.search(rf"\b{cls.__name__}\(", source) is not None
        # tick messages are encoded by hand for speed (their shape is TickMessage's)
        by_hand = re.search(rf'"type":\s*"{kind}"', source) is not None
        assert constructed or by_hand, f"{kind!r} ({cls.__name__}) is defined but never sent"


def test_the_docs_list_exactly_the_server_messages():
    text = (ROOT / "docs" / "protocol.md").read_text()
    section = text.split("## Server → client", 1)[1].split("\n## ", 1)[0]
    documented = set(re.findall(r"^\| `([a-z_]+)` \|", section, flags=re.M))
    assert documented == set(_server_types())
