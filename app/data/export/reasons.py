"""Why a participant has the status they have, in words and as columns, from every fact on
record: the status and flags, the attention-check count against the protocol's rule, an
experimenter's exclusion (``console_actions``: who, when, the reason typed), the end of the
participation (completed, withdrawn, dropped out).

Pure: :func:`explain` takes the facts and returns the reason; the row builder gathers them.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime


@dataclass(frozen=True, slots=True)
class AttentionRule:
    """The protocol's attention-check rule (None in StudyInfo: the protocol is not known)."""

    enabled: bool
    max_failures: int
    on_exclusion: str  # flag | end


@dataclass(frozen=True, slots=True)
class Exclusion:
    """An experimenter's exclusion from the console's log."""

    by: str
    at: datetime | None
    reason: str


@dataclass(frozen=True, slots=True)
class Reason:
    text: str  # status_reason
    excluded_by: str | None  # experimenter | attention_rule | None
    exclusion_reason: str | None  # the experimenter's words, or the rule


def _when(at: datetime | None) -> str:
    return f" on {at:%Y-%m-%d %H:%M} UTC" if at is not None else ""


def explain(
    *,
    status: str,
    excluded: bool,
    attention_failures: int,
    completed: bool,
    rule: AttentionRule | None,
    exclusion: Exclusion | None,
    dropout_minutes: float | None = None,
) -> Reason:
    """The reason of a participant's status. `completed`: they reached the debrief (for a
    withdrawn or excluded participant: before that happened)."""
    by: str | None = None
    why: str | None = None
    flagged = ""
    if exclusion is not None:
        by = "experimenter"
        why = exclusion.reason or "(no reason given)"
    elif excluded:
        over = rule is not None and rule.enabled and attention_failures > rule.max_failures
        if over:
            by = "attention_rule"
            assert rule is not None
            why = (
                f"{attention_failures} attention check(s) failed, more than the "
                f"{rule.max_failures} allowed"
            )
        elif rule is not None and not rule.enabled:
            why = "flagged excluded, but the protocol has no attention checks and no "
            why += "experimenter's exclusion is on record"
        else:
            by = "attention_rule" if attention_failures else None
            why = f"flagged excluded ({attention_failures} attention check(s) failed)"
    if by == "attention_rule" and status != "excluded":
        flagged = f"; flagged by the attention rule ({attention_failures} failed)"
    if status == "completed":
        return Reason("reached the debrief" + flagged, by, why)
    if status == "withdrawn":
        after = " after reaching the debrief" if completed else ""
        extra = f"; earlier excluded by {exclusion.by}: {why}" if exclusion is not None else ""
        return Reason(f"withdrew{after}{extra}" + flagged, by, why)
    if status == "dropped":
        horizon = f" {dropout_minutes:g} minutes" if dropout_minutes else " the dropout horizon"
        return Reason(f"timed out: no move for{horizon}", by, why)
    if status == "active":
        return Reason("has not reached the debrief" + flagged, by, why)
    if status == "excluded":
        if exclusion is not None:
            after = " (after reaching the debrief)" if completed else ""
            return Reason(f"excluded by {exclusion.by}{_when(exclusion.at)}: {why}{after}", by, why)
        if by == "attention_rule":
            return Reason(
                f"sent to the debrief by the attention rule ({attention_failures} failed)",
                by,
                why,
            )
        return Reason(f"excluded: {why}", by, why)
    return Reason(status, by, why)


__all__ = ["AttentionRule", "Exclusion", "Reason", "explain"]
