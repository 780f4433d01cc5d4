"""A study's pages: their kinds, the page sequence a protocol and a condition order make, and
the one URL of each page (``/p/{code}/{position}/{slug}``). Pure."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import StrEnum

from app.study.protocol import Protocol


class PageKind(StrEnum):
    CONSENT = "consent"
    DEMOGRAPHICS = "demographics"
    INSTRUCTIONS = "instructions"
    ATTENTION = "attention"
    PRACTICE = "practice"
    TRUST_SURVEY = "trust_survey"
    CONDITION_INTRO = "condition"
    TRIAL = "trial"
    TRUST_PROBE = "trust_probe"
    FLUENCY = "fluency"
    NASA_TLX = "nasa_tlx"
    PREFERENCE = "preference"
    DEBRIEF = "debrief"


#: Pages that end when a trial ends (the server advances them), not by a form.
TRIAL_PAGES = (PageKind.PRACTICE, PageKind.TRIAL)


@dataclass(frozen=True, slots=True)
class Page:
    kind: PageKind
    condition: str | None = None  # condition id (main phase)
    block: int | None = None  # 0-based position of the condition in the participant's order
    trial: int | None = None  # 1-based trial of the condition
    item: str | None = None  # attention check id

    @property
    def slug(self) -> str:
        parts = [self.kind.value]
        if self.block is not None:
            parts.append(f"b{self.block + 1}")
        if self.trial is not None:
            parts.append(f"t{self.trial}")
        if self.item is not None:
            parts.append(self.item)
        return "-".join(parts)


def build_pages(protocol: Protocol, condition_order: Sequence[str]) -> list[Page]:
    """The participant's whole page sequence, in order."""
    checks = protocol.attention_checks
    attention: dict[str, list[Page]] = {"instructions": [], "practice": [], "condition": []}
    if checks.enabled:
        for check in checks.items:
            attention[check.after].append(Page(PageKind.ATTENTION, item=check.id))
    pages = [Page(PageKind.CONSENT)]
    if protocol.demographics.enabled:
        pages.append(Page(PageKind.DEMOGRAPHICS))
    pages.append(Page(PageKind.INSTRUCTIONS))
    pages += attention["instructions"]
    pages.append(Page(PageKind.PRACTICE))
    pages.append(Page(PageKind.TRUST_SURVEY))
    pages += attention["practice"]
    for block, cid in enumerate(condition_order):
        protocol.condition(cid)  # KeyError for an unknown condition
        pages.append(Page(PageKind.CONDITION_INTRO, condition=cid, block=block))
        for trial in range(1, protocol.main.trials_per_condition + 1):
            pages.append(Page(PageKind.TRIAL, condition=cid, block=block, trial=trial))
            if protocol.trust_probe.enabled:
                pages.append(Page(PageKind.TRUST_PROBE, condition=cid, block=block, trial=trial))
        pages.append(Page(PageKind.FLUENCY, condition=cid, block=block))
        if protocol.nasa_tlx.enabled:
            pages.append(Page(PageKind.NASA_TLX, condition=cid, block=block))
        pages += [replace(p, condition=cid, block=block) for p in attention["condition"]]
    pages.append(Page(PageKind.PREFERENCE))
    pages.append(Page(PageKind.DEBRIEF))
    return pages


def page_url(code: str, position: int, page: Page) -> str:
    return f"/p/{code}/{position}/{page.slug}"


__all__ = ["TRIAL_PAGES", "Page", "PageKind", "build_pages", "page_url"]
