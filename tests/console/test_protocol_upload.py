"""Uploading a protocol: the body limit fits the upload limit (a valid 70 KB protocol is
accepted), a hostile file is refused with file:line: reason in its own process and stores
nothing, and a body over the limit is 413 whether declared or chunked."""

from __future__ import annotations

from app.study.protocol.loader import PROTOCOL_DIR
from tests.study.test_protocol_files import alias_bomb

from .conftest import session_csrf

SHIPPED = (PROTOCOL_DIR / "li-zhang-2024.yaml").read_text()


def _create(client, text: str, filename: str = "p.yaml"):
    data = {"csrf_token": session_csrf(client)}
    files = {"protocol_file": (filename, text.encode(), "text/yaml")}
    return client.post("/console/studies", data=data, files=files, follow_redirects=False)


def test_a_valid_70_kb_protocol_is_accepted(logged_in, query):
    text = SHIPPED.replace("name: li-zhang-2024", "name: big-pilot")
    text += "".join(f"# note {i}: {'x' * 60}\n" for i in range(900))
    assert 70_000 <= len(text.encode()) <= 80_000
    made = _create(logged_in, text, "big.yaml")
    assert made.status_code == 303, made.text[-500:]
    assert query("select name from studies where name = 'big-pilot'") == [("big-pilot",)]


def test_hostile_protocols_are_refused_with_their_line_and_store_nothing(logged_in, query):
    for text, expected in (
        (alias_bomb(), "bomb.yaml:"),
        ("name: !!python/object/apply:os.system ['true']\n", "bomb.yaml:1: tag"),
        ("name: x\nd: !custom 1\n", "bomb.yaml:2: tag '!custom' is not allowed"),
        ("name: x\nd: " + "[" * 5000 + "]" * 5000 + "\n", "bomb.yaml:2: nested more than"),
    ):
        refused = _create(logged_in, text, "bomb.yaml")
        assert refused.status_code == 422
        assert expected in refused.text.replace("&#39;", "'")
    assert query("select count(*) from studies") == [(1,)]  # the default study only


def test_a_chunked_body_over_the_limit_is_413(logged_in):
    def body():  # no Content-Length: the middleware cuts it off as it streams
        for _ in range(40):
            yield b"a=" + b"x" * 8190

    for path in ("/login", "/console/studies"):
        answer = logged_in.post(
            path,
            content=body(),
            headers={"content-type": "application/x-www-form-urlencoded"},
            follow_redirects=False,
        )
        assert answer.status_code == 413, (path, answer.status_code)
