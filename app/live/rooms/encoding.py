"""The text of the live server's messages: compact JSON, and tick messages built incrementally.

A tick carries the view's patch (only the keys whose value changed, from the engine). The
message log only grows (the engine appends; old entries never change), and it is by far the
view's largest part: :class:`TickEncoder` encodes only the new entries, splicing them onto the
cached JSON of the old ones. The text is exactly what json would give (tests rebuild the human
view from it).
"""

from __future__ import annotations

import json
from typing import Any

import orjson

_OPTS = orjson.OPT_NON_STR_KEYS  # int keys become strings, as with json

MESSAGES = "messages"
_ABSENT = object()

#: (number of log entries encoded, their JSON text, the last entry)
MessageCache = tuple[int, str, Any]


def dumps(obj: Any) -> str:
    """Compact JSON text (orjson: ~15x the stdlib's speed on a tick message; same values).

    What orjson cannot encode (an integer past 64 bits, logged by an earlier version that let
    one in) falls back to the stdlib, so no stored value can stop a trial's messages.
    """
    try:
        return orjson.dumps(obj, option=_OPTS).decode()
    except TypeError:
        return json.dumps(obj, separators=(",", ":"), default=str)


class TickEncoder:
    """Tick message text for one trial, reusing the encoded message log between ticks."""

    def __init__(self) -> None:
        #: saved and restored with the room's state when a failed tick runs again
        self.cache: MessageCache = (0, "[]", None)

    def messages_json(self, messages: list[Any]) -> str:
        n, text, last = self.cache
        if 0 < n <= len(messages) and messages[n - 1] == last:
            if n < len(messages):
                text = text[:-1] + "," + dumps(messages[n:])[1:]
        else:
            text = dumps(messages)
        self.cache = (len(messages), text, messages[-1] if messages else None)
        return text

    def tick_text(self, k: int, t: float, patch: dict[str, Any]) -> str:
        if MESSAGES not in patch:
            return dumps({"v": 1, "type": "tick", "tick": k, "time": t, "patch": patch})
        messages = patch.pop(MESSAGES, _ABSENT)
        body = dumps(patch)
        if messages is not _ABSENT:
            patch[MESSAGES] = messages
            mj = self.messages_json(messages) if isinstance(messages, list) else dumps(messages)
            body = body[:-1] + ("," if len(body) > 2 else "") + '"messages":' + mj + "}"
        return f'{{"v":1,"type":"tick","tick":{dumps(k)},"time":{dumps(t)},"patch":{body}}}'


__all__ = ["MESSAGES", "TickEncoder", "dumps"]
