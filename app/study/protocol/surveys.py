"""SPEC §5 questionnaires: ratings, the trust survey and probe, demographics, NASA-TLX and
attention checks (every text and anchor the participant reads)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from app.i18n import N_
from app.i18n.text import Text
from app.study.protocol.base import IDENT, _Model


class Item(_Model):
    """One 0–10 (or min–max) rating question."""

    id: str
    text: Text = Field(min_length=1)
    low: Text = Field(N_("0 - Not at all"), description="anchor of the lowest answer")
    high: Text = Field(N_("10 - Totally"), description="anchor of the highest answer")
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


AGREE_LOW = N_("0 - Not at all agree")
AGREE_HIGH = N_("10 - Totally agree")


class TrustSurvey(_Model):
    """After practice, once per robot ({robot} in the text is the robot's name)."""

    text: Text = N_("To what degree do you accept {robot}'s decisions?")
    low: Text = N_("0 - Not at all")
    high: Text = N_("10 - Completely")
    min: int = 0
    max: int = 10


_FLUENCY = (
    Item(
        id="easy",
        text=N_("It was easy to complete the tasks with this team."),
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="helpful",
        text=N_("The robots were helpful in completing the tasks."),
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="trust",
        text=N_("I trusted the robots' awareness of the situation."),
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="member",
        text=N_("The robots acted like members of the team."),
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="improve",
        text=N_("The robots' responses helped improve my trust in them."),
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
)


class Surveys(_Model):
    trust: TrustSurvey = TrustSurvey()
    fluency: tuple[Item, ...] = Field(_FLUENCY, min_length=1)
    preference_text: Text = N_("Which team would you rather work with in the future?")

    @field_validator("fluency")
    @classmethod
    def _ids(cls, value: tuple[Item, ...]) -> tuple[Item, ...]:
        _unique(value, "fluency")
        return value


class ChoiceItem(_Model):
    """A question with fixed answers: the stored answer is the choice as the protocol writes it
    (for the defaults, the English words), whatever language the page is shown in."""

    id: str
    text: Text
    choices: tuple[str, ...] = Field(min_length=2)
    required: bool = True


class Demographics(_Model):
    enabled: bool = False
    age: bool = Field(True, description="ask the age in years (18-120)")
    choices: tuple[ChoiceItem, ...] = (
        ChoiceItem(
            id="gender",
            text=N_("Gender"),
            choices=(N_("Female"), N_("Male"), N_("Non-binary"), N_("Prefer not to say")),
        ),
        ChoiceItem(
            id="gaming",
            text=N_("How often do you play video games?"),
            choices=(N_("Never"), N_("Rarely"), N_("Monthly"), N_("Weekly"), N_("Daily")),
        ),
    )


class TrustProbe(_Model):
    """After every main-phase trial: trust in each robot (the filter's ground truth); with
    `in_practice` also after every practice trial, and grounding then fits each practice trial
    with the trust reported after it (SPEC §3)."""

    enabled: bool = False
    in_practice: bool = Field(False, description="ask it after every practice trial as well")
    text: Text = N_("Right now, to what degree do you accept {robot}'s decisions?")
    min: int = 0
    max: int = 10


_TLX = (
    Item(
        id="mental",
        text=N_("How mentally demanding was the task?"),
        low=N_("0 - Very low"),
        high=N_("10 - Very high"),
    ),
    Item(
        id="physical",
        text=N_("How physically demanding was the task?"),
        low=N_("0 - Very low"),
        high=N_("10 - Very high"),
    ),
    Item(
        id="temporal",
        text=N_("How hurried or rushed was the pace of the task?"),
        low=N_("0 - Very low"),
        high=N_("10 - Very high"),
    ),
    Item(
        id="performance",
        text=N_("How successful were you in accomplishing what you were asked to do?"),
        low=N_("0 - Perfect"),
        high=N_("10 - Failure"),
    ),
    Item(
        id="effort",
        text=N_("How hard did you have to work to accomplish your level of performance?"),
        low=N_("0 - Very low"),
        high=N_("10 - Very high"),
    ),
    Item(
        id="frustration",
        text=N_("How insecure, discouraged, irritated, stressed and annoyed were you?"),
        low=N_("0 - Very low"),
        high=N_("10 - Very high"),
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
    text: Text
    expected: int = Field(description="the only correct answer on the 0-10 scale")
    after: Literal["instructions", "practice", "condition"] = Field(
        "condition", description="shown after the instructions, practice or each condition"
    )


class InGameCheck(_Model):
    """The in-game attention check: "are you still there?" over the game at its game times."""

    enabled: bool = False
    at: tuple[float, ...] = Field(
        (90.0, 210.0), description="game seconds at which the question appears in each game"
    )
    respond_within: float = Field(15.0, gt=0, description="seconds to answer it")
    phases: tuple[Literal["practice", "main"], ...] = Field(
        ("main",), description="the phases whose games ask it"
    )
    counts: bool = Field(
        True, description="each missed question counts as a failed attention check "
        "(toward max_failures and on_exclusion)",
    )  # fmt: skip

    @field_validator("at")
    @classmethod
    def _times(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if any(t <= 0 for t in value):
            raise ValueError("at: game times must be positive")
        return tuple(sorted(value))


class AttentionChecks(_Model):
    enabled: bool = False
    items: tuple[AttentionCheck, ...] = (
        AttentionCheck(
            id="attention_1",
            text=N_("To show that you are reading carefully, please answer 7 here."),
            expected=7,
        ),
    )
    max_failures: int = Field(
        0, ge=0, description="more failed checks than this: the participant is excluded"
    )
    on_exclusion: Literal["flag", "end"] = Field(
        "flag", description="flag: keep going, marked excluded; end: go to the debrief now"
    )
    #: the in-game "are you still there?" question (its misses can feed the rule above)
    in_game: InGameCheck = InGameCheck()


__all__ = [
    "AttentionCheck",
    "AttentionChecks",
    "ChoiceItem",
    "Demographics",
    "InGameCheck",
    "Item",
    "NasaTlx",
    "Surveys",
    "TrustProbe",
    "TrustSurvey",
]
