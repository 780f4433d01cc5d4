"""What the robots say: every sentence of their replies, reports and repairs, as data.

`Wording` holds one template per sentence, in `str.format` syntax with named fields; its
defaults are the SPEC's sentences (§1, §4). A protocol may replace any of them
(``game: {wording: {comply: "..."}}``); a template may drop a field but not use one its
sentence does not have. The numbers a sentence states (a density, a confidence) also travel as
fields of the message's `data`, so nothing has to read them back from the text.
"""

from __future__ import annotations

import string
from typing import Any

from pydantic import BaseModel, ConfigDict, model_validator

from app.game.types import CARRY, EXTINGUISH, INSTRUCTED, SEARCH, SHELTER, SHUT, WAIT
from app.i18n import N_
from app.i18n.text import Text

#: confidence a robot attaches to a report under `convey_uncertainty`, by the task it reports
REPORT_CONFIDENCE: dict[str, float] = {
    SHUT: 0.95,
    CARRY: 0.9,
    EXTINGUISH: 0.85,
    SEARCH: 0.75,
    WAIT: 0.7,
    INSTRUCTED: 0.6,
}


def place(building: int | str | None) -> str:
    """ "the shelter" or "Building N"."""
    if building == SHELTER:
        return "the shelter"
    return f"Building {building}"


class Wording(BaseModel):
    """One template per sentence. Fields: {building} a number, {place} "Building N" or "the
    shelter" (`place_building`, `place_shelter`), {density} a percentage.

    Each sentence is a `Text`: one string, or one per language (``{en: ..., de: ...}``); the
    defaults are the SPEC's English sentences, which a protocol in another language shows
    from its catalog (app/i18n)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # the human's commands, as the message log shows them
    inquire: Text = N_("Status?")
    instruct: Text = N_("Go to Building {building}.")
    # replies to an instruction
    comply: Text = N_("Sure, I am going there.")
    refuse: Text = N_("Sorry, but I have to prioritize going to {place}.")
    # reports (replies to "Status?"), by what the robot is doing
    report_carrying: Text = N_("I'm escorting the injured victim to the shelter.")
    report_extinguishing: Text = N_("I'm putting down the fire at Building {building}.")
    report_searching: Text = N_("I'm searching Building {building}.")
    report_shutting: Text = N_("I'm shutting down the gas leak in Building {building}.")
    report_instructed: Text = N_("I'm going to Building {building} as you instructed.")
    report_to_shut_burning: Text = N_(
        "I'm going to Building {building} to put down the fire and shut down the gas leak."
    )
    report_to_shut: Text = N_("I'm going to Building {building} to shut down the gas leak.")
    report_to_carry: Text = N_(
        "I'm going to Building {building} to carry an injured victim to the shelter."
    )
    report_to_extinguish: Text = N_("I'm going to Building {building} to put down the fire.")
    report_to_search: Text = N_("I'm going to search Building {building}.")
    report_waiting: Text = N_("I'm waiting at the shelter.")
    report_returning: Text = N_("I'm going back to the shelter to wait.")
    # how a sentence names a place: {place} of the sentences above
    place_shelter: Text = N_("the shelter")
    place_building: Text = N_("Building {building}")
    # repairs (SPEC §4)
    seek_confirmation: Text = N_(
        "Instruction received. However, I have the following additional environmental "
        "information that may be useful for you to refine the decisions: gas density at "
        "Building {building} is {density}%. Please resend your decision."
    )
    explanation: Text = N_(
        "My priority has been adjusted due to an observed dangerous condition in {place}."
    )
    apology_failure: Text = N_("I'm sorry. I overrode your instructions, and the mission failed.")
    apology_building: Text = N_(
        "I'm sorry. I chose Building {building} over your instruction, and it was the "
        "wrong decision."
    )
    denial_failure: Text = N_("The mission failed, but not because of my decisions.")
    denial_building: Text = N_(
        "I did not finish at Building {building}: the situation changed. My decision was "
        "not at fault."
    )

    @model_validator(mode="after")
    def _known_fields(self) -> Wording:
        problems = []
        for name, info in type(self).model_fields.items():
            allowed = _fields(info.default)
            try:
                used = _fields(getattr(self, name))
            except ValueError as exc:
                problems.append(f"{name}: {exc}")
                continue
            unknown = used - allowed
            if unknown:
                known = ", ".join(f"{{{f}}}" for f in sorted(allowed)) or "none"
                problems.append(
                    f"{name} uses {', '.join(f'{{{f}}}' for f in sorted(unknown))}; "
                    f"its fields: {known}"
                )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def say(self, name: str, **fields: Any) -> str:
        """The sentence `name` with its fields filled in."""
        return str(getattr(self, name)).format(**fields)

    def place(self, building: int | str | None) -> str:
        """How the sentences name `building`: "the shelter" or "Building N"."""
        if building == SHELTER:
            return self.place_shelter
        return self.place_building.format(building=building)


def _fields(template: str) -> set[str]:
    names = set()
    for _, field_name, spec, conversion in string.Formatter().parse(template):
        if field_name is None:
            continue
        if not field_name.isidentifier() or spec or conversion:
            raise ValueError(f"only plain named fields such as {{building}}, got {{{field_name}}}")
        names.add(field_name)
    return names


DEFAULT_WORDING = Wording()

__all__ = ["DEFAULT_WORDING", "REPORT_CONFIDENCE", "Wording", "place"]
