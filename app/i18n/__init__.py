"""Languages: every participant-facing text is looked up in a gettext message catalog.

The source language is English: the English texts in the code, the templates and the game's
JavaScript are the message ids. A catalog per further language lives in
``app/i18n/locale/<language>/LC_MESSAGES/messages.po`` (written with Babel's ``pybabel``,
docs/study.md "Languages"); it is compiled in memory the first time the language is used, so
no compiled ``.mo`` file is kept in the source tree or needs a build step.

A message id that a catalog does not translate is shown as it is: a text a protocol wrote
itself passes through unchanged, while the shipped English defaults are shown in the
protocol's language.

- :func:`N_` marks a text for extraction where it is defined (a default, a table of
  messages) and returns it unchanged; it is translated where it is shown.
- :class:`Message` is an English text made from a template and fields, translatable later.
- :func:`translate` / :func:`translate_plural` translate one text for a language.
- :data:`LANGUAGES` lists the languages there are catalogs for (and English).
"""

from __future__ import annotations

import gettext as _gettext
import io
from functools import cache
from importlib.resources import files
from pathlib import Path

#: the language of the message ids
SOURCE_LANGUAGE = "en"
DOMAIN = "messages"


def locale_dir() -> Path:
    """The folder of the catalogs (``app/i18n/locale``), in a checkout or an installed wheel."""
    return Path(str(files("app.i18n"))) / "locale"


def _catalog_languages() -> tuple[str, ...]:
    root = locale_dir()
    if not root.is_dir():
        return ()
    return tuple(
        sorted(d.name for d in root.iterdir() if (d / "LC_MESSAGES" / f"{DOMAIN}.po").is_file())
    )


#: every language a protocol may choose: English and each one with a catalog
LANGUAGES: tuple[str, ...] = (
    SOURCE_LANGUAGE,
    *(lang for lang in _catalog_languages() if lang != SOURCE_LANGUAGE),
)

#: each language's own name, as a language menu would show it
LANGUAGE_NAMES = {"en": "English", "de": "Deutsch"}


def N_(message: str) -> str:  # gettext's name for the marker
    """Mark `message` for the catalog; it is translated where it is shown."""
    return message


class Message(str):
    """An English text made from a template and its fields (``str.format`` syntax) that can
    still be shown in another language: as a string it is the English text; :func:`translate`
    translates the template, then fills in the fields (each translated too)."""

    template: str
    fields: dict[str, object]

    def __new__(cls, template: str, **fields: object) -> Message:
        obj = super().__new__(cls, template.format(**fields) if fields else template)
        obj.template = template
        obj.fields = fields
        return obj

    def __reduce__(self) -> tuple[object, ...]:
        return (_message, (self.template, self.fields))


def _message(template: str, fields: dict[str, object]) -> Message:
    return Message(template, **fields)


class UnknownLanguage(ValueError):
    """A language without a catalog."""


def po_path(language: str) -> Path:
    return locale_dir() / language / "LC_MESSAGES" / f"{DOMAIN}.po"


@cache
def translations(language: str) -> _gettext.NullTranslations:
    """The translations of `language`: its catalog compiled in memory (English: none)."""
    if language == SOURCE_LANGUAGE:
        return _gettext.NullTranslations()
    if language not in LANGUAGES:
        raise UnknownLanguage(
            f"no catalog for language {language!r} (there are: {', '.join(LANGUAGES)})"
        )
    from babel.messages.mofile import write_mo
    from babel.messages.pofile import read_po

    with po_path(language).open("rb") as f:
        catalog = read_po(f, locale=language, domain=DOMAIN)
    buf = io.BytesIO()
    write_mo(buf, catalog, use_fuzzy=False)  # a fuzzy entry is not a translation yet
    buf.seek(0)
    return _gettext.GNUTranslations(buf)


#: where the texts a page's script shows come from: the script itself, the game engine (a
#: rule's reason, a robot's sentence) and the trial's socket (its errors, with the limits they
#: name), by the catalogs' source references
CLIENT_SOURCES = (
    "static/js/",
    "app/game/",
    "app/web/client.py",
    "app/web/routes/ws.py",
    "app/web/limits.py",
    "app/live/",
)


@cache
def client_catalog(language: str) -> dict[str, str]:
    """The translations a page's script needs (English text -> text in `language`): every
    message of the catalog that comes from :data:`CLIENT_SOURCES` (English: none)."""
    if language == SOURCE_LANGUAGE:
        return {}
    from babel.messages.pofile import read_po

    with po_path(language).open("rb") as f:
        catalog = read_po(f, locale=language, domain=DOMAIN)
    out = {}
    for msg in catalog:
        if not msg.id or not isinstance(msg.id, str) or not msg.string or msg.fuzzy:
            continue
        if any(str(path).startswith(CLIENT_SOURCES) for path, _ in msg.locations):
            out[msg.id] = str(msg.string)
    return out


def translate(language: str, message: str) -> str:
    """`message` in `language` (as it is when the catalog has no translation of it)."""
    if not message:
        return message
    if isinstance(message, Message):
        fields = {
            k: translate(language, v) if isinstance(v, Message) else v
            for k, v in message.fields.items()
        }
        return translations(language).gettext(message.template).format(**fields)
    return translations(language).gettext(message)


def translate_plural(language: str, singular: str, plural: str, n: int) -> str:
    """The singular or plural of a message for count `n`, in `language`."""
    return translations(language).ngettext(singular, plural, n)


__all__ = [
    "CLIENT_SOURCES",
    "DOMAIN",
    "LANGUAGES",
    "LANGUAGE_NAMES",
    "N_",
    "SOURCE_LANGUAGE",
    "Message",
    "UnknownLanguage",
    "client_catalog",
    "locale_dir",
    "po_path",
    "translate",
    "translate_plural",
    "translations",
]
