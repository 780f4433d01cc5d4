"""Studies as records: created from a protocol file, stored with it, opened, paused, closed.

A study's protocol is validated (`app.study.protocol.parse_protocol`, errors as file:line:
reason) and its YAML stored with the study, so a later edit of the file does not change a
running study. Its ``name`` (the protocol's) keys its participants, hence its own
counterbalancing; its ``slug`` makes its own link, ``/study/{slug}``. The default study (the one
``sartrust serve --protocol FILE`` runs, linked as ``/study``) is created on the first start and
reused, by name, afterwards.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from sqlalchemy.orm import Session

from app.data.base import utcnow
from app.data.console_models import STUDY_MACHINE, STUDY_STATUSES, Study, StudyStatus
from app.data.repositories import study_records as repo
from app.data.state_machine import IllegalTransition
from app.data.study_models import ParticipantStatus
from app.study.protocol import PROTOCOL_DIR, Protocol, ProtocolError, parse_protocol
from app.study.protocol.loader import MAX_PROTOCOL_BYTES
from app.study.protocol.model import DEFAULT_PROTOCOL_NAME

#: parsed protocols by (text, source): a study's page and service parse its stored text once
_PARSED: dict[tuple[str, str], Protocol] = {}
_MAX_PARSED = 64
_SLUG = re.compile(r"[^a-z0-9]+")


class StudyError(ValueError):
    """A study that cannot be created or changed as asked (the message says why)."""


@dataclass(frozen=True, slots=True)
class StudyRecord:
    id: int
    slug: str
    name: str
    status: str
    target_completers: int | None
    is_default: bool
    protocol_source: str
    protocol_text: str
    created_by: str | None
    created_at: datetime

    @property
    def link(self) -> str:
        return "/study" if self.is_default else f"/study/{self.slug}"

    @property
    def recruiting(self) -> bool:
        return self.status == StudyStatus.OPEN

    def protocol(self) -> Protocol:
        key = (self.protocol_text, self.protocol_source)
        found = _PARSED.get(key)
        if found is None:
            found = parse_protocol(*key)
            remember_protocol(*key, found)
        return found


def remember_protocol(text: str, source: str, protocol: Protocol) -> None:
    """``protocol`` is what ``text`` from ``source`` parses to (checked elsewhere, e.g. in
    its own process): a record of it need not parse it again."""
    if len(_PARSED) >= _MAX_PARSED:
        _PARSED.clear()
    _PARSED[(text, source)] = protocol


def _record(row: Study) -> StudyRecord:
    return StudyRecord(
        row.id, row.slug, row.name, row.status, row.target_completers, row.is_default,
        row.protocol_source, row.protocol_text, row.created_by, row.created_at,
    )  # fmt: skip


def slug_for(name: str) -> str:
    return _SLUG.sub("-", name.lower()).strip("-")[:64] or "study"


def read_protocol_file(path: str | Path | None) -> tuple[str, str]:
    """(text, file name) of a protocol file, resolved as `load_protocol` resolves it."""
    p = Path(path) if path is not None else Path(DEFAULT_PROTOCOL_NAME)
    if not p.exists() and p.suffix == "" and (PROTOCOL_DIR / f"{p}.yaml").exists():
        p = PROTOCOL_DIR / f"{p}.yaml"
    try:
        return p.read_text(encoding="utf-8"), str(p)
    except OSError as exc:
        raise ProtocolError(
            str(path), None, f"cannot read the file: {exc.strerror or exc}"
        ) from None
    except UnicodeDecodeError:
        raise ProtocolError(str(path), None, "the file is not UTF-8 text") from None


def shipped_protocols() -> list[str]:
    """The protocol files in `study_protocols/` (names to create a study from)."""
    return sorted(p.name for p in PROTOCOL_DIR.glob("*.yaml"))


def validate(text: str, source: str) -> Protocol:
    if len(text.encode("utf-8")) > MAX_PROTOCOL_BYTES:
        raise ProtocolError(source, None, f"larger than {MAX_PROTOCOL_BYTES // 1000} kB")
    return parse_protocol(text, source)


# -- reading ------------------------------------------------------------------------------
def all_studies(s: Session) -> list[StudyRecord]:
    return [_record(r) for r in repo.studies(s)]


def study_by_id(s: Session, study_id: int) -> StudyRecord | None:
    row = repo.study(s, study_id)
    return _record(row) if row is not None else None


def counts_by_status(s: Session, name: str) -> dict[str, int]:
    counts = {str(status): 0 for status in ParticipantStatus}
    for status, n in repo.participant_counts(s, name).items():
        counts[status] = counts.get(status, 0) + n
    return counts


# -- writing ------------------------------------------------------------------------------
def create_study(
    s: Session,
    *,
    text: str,
    source: str,
    created_by: str | None,
    target_completers: int | None = None,
    is_default: bool = False,
    protocol: Protocol | None = None,
) -> StudyRecord:
    """A new study from protocol `text` (validated; ProtocolError says file:line: reason).

    ``protocol``: what `text` parses to, checked already (``check_isolated``), so that this
    transaction — in the writer's thread — parses nothing."""
    if protocol is None:
        protocol = validate(text, source)
    else:
        remember_protocol(text, source, protocol)
    if target_completers is not None and target_completers < 1:
        raise StudyError("the target number of completers must be at least 1")
    if repo.study_by_name(s, protocol.name) is not None:
        raise StudyError(
            f"a study named {protocol.name!r} exists already: give the protocol a new `name` "
            "(counterbalancing counts the participants of that name)"
        )
    base = slug_for(protocol.name)
    slug, n = base, 1
    while repo.study_by_slug(s, slug) is not None:
        n += 1
        slug = f"{base[:60]}-{n}"
    row = repo.insert_study(
        s, slug=slug, name=protocol.name, protocol_text=text, protocol_source=source[:255],
        status=StudyStatus.OPEN, target_completers=target_completers, is_default=is_default,
        created_by=created_by, at=utcnow(),
    )  # fmt: skip
    return _record(row)


def ensure_default(
    s: Session, *, text: str, source: str, protocol: Protocol | None = None
) -> tuple[StudyRecord, bool]:
    """The default study for this protocol file: reused by name (its stored protocol stands),
    else created. Returns it and whether the file now differs from what the study stores.
    ``protocol``: `text` parsed already (see :func:`create_study`)."""
    if protocol is None:
        protocol = validate(text, source)
    row = repo.study_by_name(s, protocol.name)
    if row is None:
        repo.clear_default(s)
        record = create_study(
            s, text=text, source=source, created_by=None, is_default=True, protocol=protocol
        )
        return record, False
    if not row.is_default:
        repo.clear_default(s)
        repo.make_default(s, row.id)
    return _record(row), row.protocol_text != text


def log_action(
    s: Session,
    *,
    who: str,
    action: str,
    target_kind: str,
    target: str,
    study: str | None,
    reason: str,
    data: dict | None = None,
) -> None:
    repo.add_console_action(
        s, experimenter=who, action=action, target_kind=target_kind, target=target,
        study=study, reason=reason, data=data or {}, at=utcnow(),
    )  # fmt: skip


def set_status(s: Session, study_id: int, status: str, *, who: str, reason: str) -> StudyRecord:
    if status not in STUDY_STATUSES:
        raise StudyError(f"unknown study status {status!r}")
    row = repo.study(s, study_id)
    if row is None:
        raise StudyError("no such study")
    if row.status != status:
        try:
            STUDY_MACHINE.check(row.status, status, f"study {row.slug}")
        except IllegalTransition as exc:
            raise StudyError(str(exc)) from None
        log_action(
            s, who=who, action=f"study {status}", target_kind="study", target=row.slug,
            study=row.name, reason=reason, data={"from": row.status},
        )  # fmt: skip
        repo.set_study_status(s, row.id, status, at=utcnow())
    return _record(row)


def set_target(
    s: Session, study_id: int, target: int | None, *, who: str, reason: str
) -> StudyRecord:
    if target is not None and target < 1:
        raise StudyError("the target number of completers must be at least 1")
    row = repo.study(s, study_id)
    if row is None:
        raise StudyError("no such study")
    log_action(
        s, who=who, action="study target", target_kind="study", target=row.slug, study=row.name,
        reason=reason, data={"from": row.target_completers, "to": target},
    )  # fmt: skip
    repo.set_target_completers(s, row.id, target, at=utcnow())
    return _record(row)


def actions_of(s: Session, *, study: str | None = None, target: str | None = None) -> list[dict]:
    return [
        {
            "at": a.at,
            "who": a.experimenter,
            "action": a.action,
            "target_kind": a.target_kind,
            "target": a.target,
            "reason": a.reason,
            "data": a.data,
        }
        for a in repo.console_actions(s, study=study, target=target, limit=200)
    ]


__all__ = [
    "MAX_PROTOCOL_BYTES",
    "StudyError",
    "StudyRecord",
    "actions_of",
    "all_studies",
    "counts_by_status",
    "create_study",
    "ensure_default",
    "log_action",
    "read_protocol_file",
    "set_status",
    "set_target",
    "shipped_protocols",
    "slug_for",
    "study_by_id",
    "validate",
]
