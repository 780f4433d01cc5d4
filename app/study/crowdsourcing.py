"""A crowdsourcing site's side of a study: the entry link's parameters (PROLIFIC_PID, STUDY_ID,
SESSION_ID), the code and the redirect back of each outcome. Pure."""

from __future__ import annotations

import re
import string
import urllib.parse
from collections.abc import Iterable, Mapping

from app.i18n import N_
from app.study.flow_errors import AnswerError
from app.study.protocol import Protocol

ENTRY_PARAMS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
_PARAM = re.compile(r"[A-Za-z0-9_.\-]{1,64}")  # whole value: fullmatch


def entry_params(query: Mapping[str, str] | Iterable[tuple[str, str]]) -> dict[str, str]:
    """The crowdsourcing parameters of an entry link (others are ignored).

    Each may be absent; one that is present must be a single non-empty id of 1-64 letters,
    digits, '.', '_' or '-'. An empty value (``PROLIFIC_PID=``, a recruitment site that did not
    fill in its placeholder), a repeated one or a malformed one is refused: `AnswerError`
    naming each.
    """
    pairs = list(query.items()) if isinstance(query, Mapping) else list(query)
    out: dict[str, str] = {}
    errors: dict[str, str] = {}
    for name in ENTRY_PARAMS:
        values = [value for key, value in pairs if key == name]
        if not values:
            continue
        if len(values) > 1:
            errors[name] = N_("is given more than once")
        elif values[0] == "":
            errors[name] = N_("is empty")
        elif not _PARAM.fullmatch(values[0]):
            errors[name] = N_("must be 1-64 letters, digits, '.', '_' or '-'")
        else:
            out[name] = values[0]
    if errors:
        raise AnswerError(errors)
    return out


_CODE_ALPHABET = string.ascii_uppercase + string.digits


def completion_code(protocol: Protocol, random_bytes: bytes) -> str:
    """The protocol's fixed code, or one made from `random_bytes` (8 characters)."""
    if protocol.completion.code:
        return protocol.completion.code
    if len(random_bytes) < 8:
        raise ValueError("need 8 random bytes")
    return "".join(_CODE_ALPHABET[b % len(_CODE_ALPHABET)] for b in random_bytes[:8])


def completion_url(protocol: Protocol, code: str, params: Mapping[str, str]) -> str | None:
    """Where the debrief of a completer sends them (the `completed` outcome's redirect)."""
    return outcome_url(protocol, "completed", code, params)


def outcome_code(protocol: Protocol, outcome: str, own_code: str | None) -> str | None:
    """The code a participation that ended with `outcome` shows: the outcome's own code;
    for `completed` without one, `own_code` (the code drawn for the participant on entry)."""
    code = protocol.outcome(outcome).code
    if code is None and outcome == "completed":
        return own_code
    return code


def outcome_url(
    protocol: Protocol, outcome: str, code: str | None, params: Mapping[str, str]
) -> str | None:
    """The outcome's redirect with ``{code}`` and the entry link's parameters filled in."""
    template = protocol.outcome(outcome).redirect_url
    if template is None:
        return None
    values = {"code": urllib.parse.quote(code or "", safe="")}
    for name in ENTRY_PARAMS:
        values[name] = urllib.parse.quote(params.get(name, ""), safe="")
    return string.Formatter().vformat(template, (), _Missing(values))


class _Missing(dict):
    def __missing__(self, key: str) -> str:
        return ""


__all__ = [
    "ENTRY_PARAMS",
    "completion_code",
    "completion_url",
    "entry_params",
    "outcome_code",
    "outcome_url",
]
