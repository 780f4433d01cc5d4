"""Writes ``types/wire.d.ts``: the TypeScript types of what the server and the browser client
exchange, generated from the server's pydantic models (their JSON schema), so the client's
JSDoc types (``tsc -p tsconfig.json``) are the server's own.

    .venv/bin/python scripts/js_types.py           # write types/wire.d.ts
    .venv/bin/python scripts/js_types.py --check   # exit 1 if the committed file is stale

What is generated: the websocket messages (``app/live/rooms/messages.py``, server -> client as
the server writes them, client -> server as it accepts them), the participant inputs (the
game's own input types, ``app/game/inputs.py``), the human view a state message carries (``app/game/view_schema.py``) and the values every page gets
(``app/web/client.py``). ``tests/client/test_wire_types.py`` fails when
the committed file differs from what this script writes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, TypeAdapter

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "types" / "wire.d.ts"
Mode = Literal["validation", "serialization"]


def _sources() -> list[tuple[str, TypeAdapter[Any], Mode]]:
    from app.game import inputs
    from app.game.view_schema import HumanView
    from app.live.rooms import messages as m
    from app.web.client import ServerValues

    server: list[tuple[str, Any]] = [
        ("StateMessage", m.StateMessage),
        ("TickMessage", m.TickMessage),
        ("AckMessage", m.AckMessage),
        ("ErrorMessage", m.ErrorMessage),
        ("ResumedMessage", m.ResumedMessage),
        ("EndedMessage", m.EndedMessage),
        ("PongMessage", m.PongMessage),
        ("ServerMessage", m.ServerMessage),
        ("ServerValues", ServerValues),
        ("HumanView", HumanView),
    ]
    client: list[tuple[str, Any]] = [
        ("InputMessage", m.InputMessage),
        ("PingMessage", m.PingMessage),
        ("ParticipantInput", Annotated[inputs.ParticipantInput, Field(discriminator="kind")]),
    ]
    return [(n, TypeAdapter(t), "serialization") for n, t in server] + [
        (n, TypeAdapter(t), "validation") for n, t in client
    ]


def _literal(value: Any) -> str:
    return json.dumps(value)


class _Writer:
    def __init__(self) -> None:
        self.defs: dict[str, tuple[dict[str, Any], Mode]] = {}

    def add_defs(self, defs: dict[str, Any], mode: Mode) -> None:
        for name, schema in defs.items():
            known = self.defs.get(name)
            if known is not None and known[0] != schema:
                raise ValueError(f"two different schemas named {name}")
            self.defs[name] = (schema, mode)

    def type(self, s: dict[str, Any] | bool, mode: Mode, indent: str = "") -> str:
        if s is True or s == {}:
            return "unknown"
        if s is False:
            return "never"
        assert isinstance(s, dict)
        if "$ref" in s:
            return str(s["$ref"]).rsplit("/", 1)[-1]
        if "const" in s:
            return _literal(s["const"])
        if "enum" in s:
            return " | ".join(_literal(v) for v in s["enum"])
        for key in ("anyOf", "oneOf"):
            if key in s:
                return " | ".join(self.type(x, mode, indent) for x in s[key])
        kind = s.get("type")
        if isinstance(kind, list):
            return " | ".join(self.type({**s, "type": k}, mode, indent) for k in kind)
        if kind in ("integer", "number"):
            return "number"
        if kind in ("string", "boolean", "null"):
            return str(kind)
        if kind == "array":
            if "prefixItems" in s:
                return "[" + ", ".join(self.type(x, mode, indent) for x in s["prefixItems"]) + "]"
            item = self.type(s.get("items", {}), mode, indent)
            return f"({item})[]" if " " in item else f"{item}[]"
        if kind == "object":
            return self.object(s, mode, indent)
        raise ValueError(f"no TypeScript type for the schema {s}")

    def object(self, s: dict[str, Any], mode: Mode, indent: str) -> str:
        props: dict[str, Any] = s.get("properties", {})
        # what the server writes always has every field (a default too); what it reads may lack one
        required = set(s.get("required", []))
        if mode == "serialization":
            required |= {k for k, v in props.items() if "default" in v}
        inner = indent + "  "
        lines = []
        for name, sub in props.items():
            opt = "" if name in required else "?"
            lines.append(f"{inner}{name}{opt}: {self.type(sub, mode, inner)};")
        extra = s.get("additionalProperties")
        if extra is not None and extra is not False:
            lines.append(f"{inner}[key: string]: {self.type(extra, mode, inner)};")
        if not lines:
            return "Record<string, never>" if extra is False else "Record<string, unknown>"
        return "{\n" + "\n".join(lines) + f"\n{indent}}}"


def _comment(schema: dict[str, Any]) -> str:
    text = schema.get("description")
    if not text:
        return ""
    lines = " ".join(str(text).split())
    return f"/** {lines} */\n"


def render() -> str:
    w = _Writer()
    named: list[tuple[str, dict[str, Any], Mode]] = []
    for name, adapter, mode in _sources():
        schema = adapter.json_schema(mode=mode, ref_template="#/$defs/{model}")
        w.add_defs(schema.pop("$defs", {}), mode)
        if schema.get("title") == name and "properties" in schema:
            w.add_defs({name: schema}, mode)
        else:
            named.append((name, schema, mode))
    out = [
        "// Generated by scripts/js_types.py from the server's pydantic models: do not edit.",
        "// The websocket messages (app/live/rooms/messages.py), the participant inputs",
        "// (app/game/inputs.py), the human view",
        "// (app/game/view_schema.py) and the page's server values (app/web/client.py);",
        "// tests/client/test_wire_types.py fails when this file is stale.",
        "",
    ]
    for name in sorted(w.defs):
        schema, mode = w.defs[name]
        body = w.type({k: v for k, v in schema.items() if k != "title"}, mode)
        # type aliases, not interfaces: an object type then fits a {[key: string]: unknown}
        out.append(f"{_comment(schema)}export type {name} = {body};")
        out.append("")
    for name, schema, mode in named:
        out.append(f"{_comment(schema)}export type {name} = {w.type(schema, mode)};")
        out.append("")
    return "\n".join(out)


def main(argv: list[str]) -> int:
    text = render()
    if "--check" in argv:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT.relative_to(ROOT)} is stale: run .venv/bin/python scripts/js_types.py")
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
