"""The answers of a study page checked: ratings in their ranges, robot ratings, demographics.
Each returns the answers to store (item -> value) or raises :class:`AnswerError` naming every
field that is wrong."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

from app.constants import ROBOTS
from app.i18n import N_, Message
from app.study.flow_errors import AnswerError
from app.study.protocol import Item, Protocol

# whole value: fullmatch (a "$" would allow "7\n"); ASCII digits only (\d and int() also take
# other scripts' digits: "٣" would be 3)
_INT = re.compile(r"[+-]?[0-9]{1,6}")
#: the error of an answer left out (each error is English text the page shows translated)
REQUIRED = N_("required")


def _integer(raw: str | None, low: int, high: int) -> tuple[int | None, str | None]:
    if raw is None or str(raw).strip() == "":
        return None, REQUIRED
    text = str(raw).strip()
    if not _INT.fullmatch(text):
        return None, Message("must be a whole number from {low} to {high}", low=low, high=high)
    value = int(text)
    if not low <= value <= high:
        return None, Message("{value} is outside {low}-{high}", value=value, low=low, high=high)
    return value, None


def validate_ratings(items: Sequence[Item], form: Mapping[str, str]) -> dict[str, int | str]:
    """Every item answered with an integer in its range (or omitted when not required)."""
    answers: dict[str, int | str] = {}
    errors: dict[str, str] = {}
    for item in items:
        raw = form.get(item.id)
        if (raw is None or str(raw).strip() == "") and not item.required:
            continue
        value, error = _integer(raw, item.min, item.max)
        if error:
            errors[item.id] = error
        else:
            answers[item.id] = value  # type: ignore[assignment]  # an int when there is no error
    if errors:
        raise AnswerError(errors)
    return answers


def validate_robot_ratings(
    form: Mapping[str, str], low: int, high: int, robots: Sequence[str] = ROBOTS
) -> dict[str, int | str]:
    return validate_ratings([Item(id=r.lower(), text=r, min=low, max=high) for r in robots], form)


def validate_demographics(protocol: Protocol, form: Mapping[str, str]) -> dict[str, int | str]:
    demo = protocol.demographics
    answers: dict[str, int | str] = {}
    errors: dict[str, str] = {}
    if demo.age:
        value, error = _integer(form.get("age"), 18, 120)
        if error:
            errors["age"] = error
        else:
            answers["age"] = value  # type: ignore[assignment]  # an int when there is no error
    for item in demo.choices:
        raw = form.get(item.id, "")
        if raw == "" and not item.required:
            continue
        if raw not in item.choices:
            errors[item.id] = REQUIRED if raw == "" else N_("not one of the choices")
        else:
            answers[item.id] = raw
    if errors:
        raise AnswerError(errors)
    return answers


__all__ = ["validate_demographics", "validate_ratings", "validate_robot_ratings"]
