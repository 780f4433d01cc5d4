"""The languages the browser tests see a study in, and what a page says in each.

The tests of outcomes, disconnect policies, time limits and admission rules run each rule in
English and in German without running every test once per language and viewport: a test
over the viewports sees the desktop in English and the phone in German (`PAIRED`); a cheap
test without a viewport runs in both languages (`LANGUAGES`). Its study server is the one
of its language (`Servers`, the ``server`` fixture of tests/browser/conftest.py).

What a page says is asserted through the app's own catalogs (`said`), never as a guessed
translation; `speaks` checks a page's language (and that a German one has no English
sentence left)."""

from __future__ import annotations

import re
from collections.abc import Callable

from app.i18n import translate
from tests.bots.conftest import Server, stop_server

#: the two languages of a study's pages: the source language and a translated one
LANGUAGES = ("en", "de")

#: each viewport's language in the tests that run once per viewport (tests/browser/viewports.py)
PAIRED = {"desktop": "en", "phone": "de"}

#: words of an English sentence on the page; none may be left on a German one
ENGLISH = re.compile(
    r"\b(the|and|you|You|Your|Please|Continue|Building|Shelter|Step|Time left|Legend|"
    r"Victims|Robot replies|Withdraw|Practice|Thank you|required)\b"
)


def said(language: str, message: str, **fields: object) -> str:
    """`message` (a template's or the code's English text, ``%(name)s`` fields) as a page in
    `language` shows it: its catalog's translation, the fields filled in."""
    text = translate(language, message)
    return text % fields if fields else text


def speaks(page, language: str, where: str) -> str:
    """The page's visible text, checked to be in `language`: its ``<html lang>`` and, in
    German, no English word of `ENGLISH`."""
    assert page.get_attribute("html", "lang") == language, where
    text = page.inner_text("body")
    if language != "en":
        found = sorted(set(ENGLISH.findall(text)))
        assert not found, f"{where}: English words {found} in\n{text}"
    return text


class Servers:
    """A module's study servers, one per language: ``servers["de"]`` is started by
    ``start(language)`` the first time a test asks for it (a worker runs only the languages
    of its tests), and `close` stops them all."""

    def __init__(self, start: Callable[[str], Server]) -> None:
        self.start = start
        self.running: dict[str, Server] = {}

    def __getitem__(self, language: str) -> Server:
        if language not in self.running:
            self.running[language] = self.start(language)
        return self.running[language]

    def close(self) -> None:
        for server in self.running.values():
            stop_server(server)
        self.running.clear()
