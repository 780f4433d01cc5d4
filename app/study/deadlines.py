"""When a participation times out: the dropout horizon, the session limit and the page limits
of the protocol (`main.dropout_after_minutes`, `time_limits:`). Pure: the time is passed in."""

from __future__ import annotations

from datetime import datetime, timedelta

from app.data.base import aware
from app.study.pages import TRIAL_PAGES, PageKind
from app.study.participant import ParticipantView
from app.study.protocol import Protocol


def _page_minutes(protocol: Protocol, p: ParticipantView) -> float | None:
    kind = p.page.kind
    if kind in TRIAL_PAGES and (kind is PageKind.TRIAL or p.flow.practice_playing(p.state)):
        return None  # a game has its own time limit
    if kind is PageKind.DEBRIEF:
        return None
    return protocol.time_limits.pages.minutes(kind.value)


def deadline(protocol: Protocol, p: ParticipantView) -> tuple[datetime, str] | None:
    """The soonest limit on the participant's current page: (when, which), or None."""
    found: list[tuple[datetime, str]] = []
    limits = protocol.time_limits
    if limits.session_minutes is not None and p.started_at is not None:
        found.append((aware(p.started_at) + timedelta(minutes=limits.session_minutes), "session"))
    page = _page_minutes(protocol, p)
    if page is not None and p.seen_at is not None:
        found.append((aware(p.seen_at) + timedelta(minutes=page), "page"))
    return min(found) if found else None


def expiry(protocol: Protocol, p: ParticipantView, now: datetime) -> str | None:
    """Why an active participant has timed out at `now` (the transition's reason), or None."""
    if p.status != "active" or p.page.kind is PageKind.DEBRIEF:
        return None
    horizon = protocol.main.dropout_after_minutes
    if p.seen_at is not None and aware(p.seen_at) + timedelta(minutes=horizon) <= now:
        return f"timed out: no move for {horizon:g} min"
    due = deadline(protocol, p)
    if due is not None and due[0] <= now:
        limits = protocol.time_limits
        if due[1] == "session":
            return f"timed out: session limit {limits.session_minutes:g} min"
        minutes = limits.pages.minutes(p.page.kind.value)
        return f"timed out: {p.page.kind.value} page limit {minutes:g} min"
    return None


def seconds_left(protocol: Protocol, p: ParticipantView, now: datetime) -> tuple[float, str] | None:
    """What the page's countdown shows: seconds until the soonest limit, and which."""
    due = deadline(protocol, p)
    if due is None:
        return None
    return max(0.0, (due[0] - now).total_seconds()), due[1]


__all__ = ["deadline", "expiry", "seconds_left"]
