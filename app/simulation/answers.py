"""A synthetic participant's answer to each study page (the form a browser would submit)."""

from __future__ import annotations

from app.participants import SyntheticParticipant
from app.study.flow import Flow, FlowState, Page, PageKind
from app.study.protocol import Protocol


def page_form(
    person: SyntheticParticipant,
    protocol: Protocol,
    flow: Flow,
    state: FlowState,
    page: Page,
) -> dict[str, str]:
    """The form `person` submits on `page` (not a trial being played)."""
    kind = page.kind
    if kind is PageKind.CONSENT:
        return {"agree": "yes"}
    if kind in (PageKind.INSTRUCTIONS, PageKind.CONDITION_INTRO):
        return {}
    if kind is PageKind.DEMOGRAPHICS:
        form = {"age": str(person.demographics()["age"])} if protocol.demographics.age else {}
        for item in protocol.demographics.choices:
            form[item.id] = item.choices[0]
        return form
    if kind is PageKind.ATTENTION:
        check = next(c for c in protocol.attention_checks.items if c.id == page.item)
        return {check.id: str(person.attention(check.expected))}
    if kind is PageKind.PRACTICE:
        if flow.practice_probe_pending(state):
            probe = protocol.trust_probe
            return _robots(person.trust_ratings(probe.min, probe.max))
        return {"choice": person.practice_choice(state.practice_done)}
    if kind is PageKind.TRUST_SURVEY:
        survey = protocol.surveys.trust
        return _robots(person.trust_ratings(survey.min, survey.max))
    if kind is PageKind.TRUST_PROBE:
        probe = protocol.trust_probe
        return _robots(person.trust_ratings(probe.min, probe.max))
    if kind is PageKind.FLUENCY:
        assert page.condition is not None
        answers = person.questionnaire(protocol.surveys.fluency, page.condition)
        return {k: str(v) for k, v in answers.items()}
    if kind is PageKind.NASA_TLX:
        assert page.condition is not None
        answers = person.workload(protocol.nasa_tlx.items, page.condition)
        return {k: str(v) for k, v in answers.items()}
    if kind is PageKind.PREFERENCE:
        choice = person.preference(list(flow.condition_order))
        return {"preference": flow.label(choice)}
    raise ValueError(f"no form on a {kind.value} page")


def _robots(ratings: dict[str, int]) -> dict[str, str]:
    return {robot.lower(): str(value) for robot, value in ratings.items()}


__all__ = ["page_form"]
