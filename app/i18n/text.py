"""A protocol's participant-facing text in one language or several.

A text setting of the protocol (consent, instructions, a question, a robot's sentence, ...) is
either one string or a mapping from language to string (``{en: "...", de: "..."}``). The
protocol's ``language:`` picks the mapping's entry while the protocol is validated, so the
loaded protocol holds one string per setting; a mapping without an entry for that language,
or with a key that is no language there is a catalog for, is refused at its line.

Once validated, every text setting is looked up in the language's catalog (:func:`localize`):
the shipped English defaults (each a message id) become the protocol's language, and a text of
the protocol's own, already in its language, passes through unchanged. Values that are data
rather than words (a condition's label, a demographic choice, which is stored as the answer)
are plain strings, translated only where a page shows them.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, BeforeValidator

from app.i18n import LANGUAGES, SOURCE_LANGUAGE, translate

_LANGUAGE: ContextVar[str] = ContextVar("protocol_language", default=SOURCE_LANGUAGE)


@contextmanager
def validating_language(language: str) -> Iterator[None]:
    """Text settings validated inside pick `language`'s entry of a per-language mapping."""
    token = _LANGUAGE.set(language)
    try:
        yield
    finally:
        _LANGUAGE.reset(token)


def pick_language(value: Any) -> Any:
    """The entry of the protocol's language in a ``{language: text}`` mapping; any other value
    unchanged (a string is checked as a string by the field)."""
    if not isinstance(value, dict):
        return value
    language = _LANGUAGE.get()
    unknown = [str(k) for k in value if k not in LANGUAGES]
    if unknown:
        raise ValueError(
            f"{unknown[0]!r} is not a language with a catalog (there are: {', '.join(LANGUAGES)})"
        )
    if language not in value:
        raise ValueError(
            f"no text for the protocol's language {language!r} (this mapping has: "
            f"{', '.join(str(k) for k in value)})"
        )
    return value[language]


_PICK = BeforeValidator(pick_language)

#: a text setting: a string, or one string per language
Text = Annotated[str, _PICK]

M = TypeVar("M", bound=BaseModel)


def _text_fields(model: type[BaseModel]) -> list[str]:
    out = []
    for name, info in model.model_fields.items():
        if _PICK in info.metadata or _is_text_annotation(info.annotation):
            out.append(name)
    return out


def _is_text_annotation(annotation: Any) -> bool:
    if typing.get_origin(annotation) is Annotated:
        return _PICK in typing.get_args(annotation)[1:]
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return any(_is_text_annotation(a) for a in typing.get_args(annotation))
    return False


def _localize_value(value: Any, language: str) -> Any:
    if isinstance(value, BaseModel):
        return localize(value, language)
    if isinstance(value, tuple):
        return tuple(_localize_value(v, language) for v in value)
    return value


def localize(model: M, language: str) -> M:
    """`model` with every `Text` setting in it, at any depth, looked up in `language`'s
    catalog (English: unchanged)."""
    if language == SOURCE_LANGUAGE:
        return model
    update: dict[str, Any] = {}
    texts = set(_text_fields(type(model)))
    for name in type(model).model_fields:
        value = getattr(model, name)
        if name in texts and isinstance(value, str):
            new = translate(language, value)
        else:
            new = _localize_value(value, language)
        if new is not value:
            update[name] = new
    return model.model_copy(update=update) if update else model


__all__ = ["Text", "localize", "pick_language", "validating_language"]
