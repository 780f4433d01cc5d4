"""SPEC §5 questionnaires: ratings, the trust survey and probe, demographics, NASA-TLX and
attention checks (every text and anchor the participant reads)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from app.study.protocol.base import IDENT, _Model


class Item(_Model):
    """One 0–10 (or min–max) rating question."""

    id: str
    text: str = Field(min_length=1)
    low: str = Field("0 - Not at all", description="anchor of the lowest answer")
    high: str = Field("10 - Totally", description="anchor of the highest answer")
    min: int = 0
    max: int = 10
    required: bool = True

    @field_validator("id")
    @classmethod
    def _ident(cls, value: str) -> str:
        if not IDENT.match(value):
            raise ValueError(f"item id {value!r} must be lower-case letters, digits, _")
        return value

    @model_validator(mode="after")
    def _range(self) -> Item:
        if self.min >= self.max:
            raise ValueError(f"item {self.id}: min ({self.min}) must be below max ({self.max})")
        return self


def _unique(items: tuple[Item, ...], what: str) -> None:
    ids = [i.id for i in items]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{what} item ids must be unique, got {ids}")


AGREE_LOW = "0 - Not at all agree"
AGREE_HIGH = "10 - Totally agree"


class TrustSurvey(_Model):
    """After practice, once per robot ({robot} in the text is the robot's name)."""

    text: str = "To what degree do you accept {robot}'s decisions?"
    low: str = "0 - Not at all"
    high: str = "10 - Completely"
    min: int = 0
    max: int = 10


_FLUENCY = (
    Item(
        id="easy",
        text="It was easy to complete the tasks with this team.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="helpful",
        text="The robots were helpful in completing the tasks.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="trust",
        text="I trusted the robots' awareness of the situation.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="member",
        text="The robots acted like members of the team.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="improve",
        text="The robots' responses helped improve my trust in them.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
)


class Surveys(_Model):
    trust: TrustSurvey = TrustSurvey()
    fluency: tuple[Item, ...] = Field(_FLUENCY, min_length=1)
    preference_text: str = "Which team would you rather work with in the future?"

    @field_validator("fluency")
    @classmethod
    def _ids(cls, value: tuple[Item, ...]) -> tuple[Item, ...]:
        _unique(value, "fluency")
        return value


class ChoiceItem(_Model):
    id: str
    text: str
    choices: tuple[str, ...] = Field(min_length=2)
    required: bool = True


class Demographics(_Model):
    enabled: bool = False
    age: bool = Field(True, description="ask the age in years (18-120)")
    choices: tuple[ChoiceItem, ...] = (
        ChoiceItem(
            id="gender",
            text="Gender",
            choices=("Female", "Male", "Non-binary", "Prefer not to say"),
        ),
        ChoiceItem(
            id="gaming",
            text="How often do you play video games?",
            choices=("Never", "Rarely", "Monthly", "Weekly", "Daily"),
        ),
    )


class TrustProbe(_Model):
    """After every main-phase trial: trust in each robot (the filter's ground truth); with
    `in_practice` also after every practice trial, and grounding then fits each practice trial
    with the trust reported after it (SPEC §3)."""

    enabled: bool = False
    in_practice: bool = Field(False, description="ask it after every practice trial as well")
    text: str = "Right now, to what degree do you accept {robot}'s decisions?"
    min: int = 0
    max: int = 10


_TLX = (
    Item(
        id="mental",
        text="How mentally demanding was the task?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="physical",
        text="How physically demanding was the task?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="temporal",
        text="How hurried or rushed was the pace of the task?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="performance",
        text="How successful were you in accomplishing what you were asked to do?",
        low="0 - Perfect",
        high="10 - Failure",
    ),
    Item(
        id="effort",
        text="How hard did you have to work to accomplish your level of performance?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="frustration",
        text="How insecure, discouraged, irritated, stressed and annoyed were you?",
        low="0 - Very low",
        high="10 - Very high",
    ),
)


class NasaTlx(_Model):
    """Raw (unweighted) NASA-TLX after each condition, on the protocol's 0–10 scale."""

    enabled: bool = False
    items: tuple[Item, ...] = _TLX

    @field_validator("items")
    @classmethod
    def _ids(cls, value: tuple[Item, ...]) -> tuple[Item, ...]:
        _unique(value, "NASA-TLX")
        return value


class AttentionCheck(_Model):
    id: str
    text: str
    expected: int = Field(description="the only correct answer on the 0-10 scale")
    after: Literal["instructions", "practice", "condition"] = Field(
        "condition", description="shown after the instructions, practice or each condition"
    )


class AttentionChecks(_Model):
    enabled: bool = False
    items: tuple[AttentionCheck, ...] = (
        AttentionCheck(
            id="attention_1",
            text="To show that you are reading carefully, please answer 7 here.",
            expected=7,
        ),
    )
    max_failures: int = Field(
        0, ge=0, description="more failed checks than this: the participant is excluded"
    )
    on_exclusion: Literal["flag", "end"] = Field(
        "flag", description="flag: keep going, marked excluded; end: go to the debrief now"
    )


__all__ = [
    "AttentionCheck",
    "AttentionChecks",
    "ChoiceItem",
    "Demographics",
    "Item",
    "NasaTlx",
    "Surveys",
    "TrustProbe",
    "TrustSurvey",
]
