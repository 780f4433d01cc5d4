"""SPEC §5 procedure: practice, the conditions of the main phase, completion, limits, texts."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from app.autonomy.strategies import STRATEGY_NAMES, StrategyName
from app.i18n import N_
from app.i18n.text import Text
from app.study.protocol.autonomy import AutonomySettings
from app.study.protocol.base import IDENT, RedirectUrl, _Model

STRATEGIES = STRATEGY_NAMES

#: The debrief's words for what each strategy's robots did (a condition's `debrief` overrides).
STRATEGY_DEBRIEF = {
    "baseline": N_("its robots kept one fixed level of autonomy, whatever you did."),
    "trust_preserved": N_(
        "its robots inferred your trust in them from your messages and adjusted "
        "how closely they followed your instructions, explaining their choices when your trust "
        "dropped."
    ),
    "fixed_repair": N_(
        "its robots kept one fixed level of autonomy, and explained their choices "
        "when your trust seemed to drop."
    ),
}


class PracticeSettings(_Model):
    autonomies: tuple[float, float] = Field(
        (0.9, 0.1), description="fixed practice autonomies (the high and the low robot)"
    )
    randomise_robots: bool = Field(True, description="which robot gets which, per participant")
    min_trials: int = Field(1, ge=1)
    max_trials: int = Field(5, ge=1)

    @field_validator("autonomies")
    @classmethod
    def _levels(cls, value: tuple[float, float]) -> tuple[float, float]:
        for level in value:
            if not 0 <= level <= 1:
                raise ValueError(f"autonomy {level} is outside [0, 1]")
        return value

    @model_validator(mode="after")
    def _range(self) -> PracticeSettings:
        if self.min_trials > self.max_trials:
            raise ValueError(
                f"min_trials ({self.min_trials}) exceeds max_trials ({self.max_trials})"
            )
        return self


class Condition(_Model):
    id: str = Field(description="identifier in the data (never shown to the participant)")
    strategy: StrategyName
    label: str = Field(min_length=1, max_length=40, description="the neutral name participants see")
    autonomy: AutonomySettings | None = Field(
        None,
        description="this condition's own autonomy settings (e.g. no repair, for an ablation); "
        "null: the protocol's",
    )
    debrief: Text | None = Field(
        None,
        description="what the debrief tells participants this team did; null: a plain "
        "description of its strategy",
    )

    @property
    def debrief_text(self) -> str:
        return self.debrief or STRATEGY_DEBRIEF.get(self.strategy, "")

    @field_validator("id")
    @classmethod
    def _ident(cls, value: str) -> str:
        if not IDENT.match(value):
            raise ValueError(f"condition id {value!r} must be lower-case letters, digits, _")
        return value


class MainSettings(_Model):
    conditions: tuple[Condition, ...] = Field(
        (
            Condition(id="baseline", strategy="baseline", label=N_("Team A")),
            Condition(id="trust_preserved", strategy="trust_preserved", label=N_("Team B")),
        ),
        min_length=1,
    )
    trials_per_condition: int = Field(6, ge=1, le=50)
    scenario_seeds: tuple[int, ...] | None = Field(
        None,
        description="the main phase's scenarios, the same for every participant; "
        "null: drawn per participant",
    )
    dropout_after_minutes: float = Field(
        60.0, gt=0, description="a participant idle this long counts as a dropout"
    )
    label_order: Literal["counterbalanced", "fixed"] = Field(
        "counterbalanced",
        description="counterbalanced: the labels are rotated over the conditions per "
        "participant, crossed with the condition order (no label stands for a condition); "
        "fixed: each condition keeps its own label",
    )

    @model_validator(mode="after")
    def _check(self) -> MainSettings:
        ids = [c.id for c in self.conditions]
        labels = [c.label for c in self.conditions]
        if len(set(ids)) != len(ids):
            raise ValueError(f"condition ids must be unique, got {ids}")
        if len(set(labels)) != len(labels):
            raise ValueError(f"condition labels must be unique, got {labels}")
        if (
            self.scenario_seeds is not None
            and len(self.scenario_seeds) != self.trials_per_condition
        ):
            raise ValueError(
                f"scenario_seeds has {len(self.scenario_seeds)} seeds for "
                f"{self.trials_per_condition} trials per condition"
            )
        return self


class Completion(_Model):
    code: str | None = Field(
        None,
        description="one completion code for everybody (Prolific style); null: per participant",
    )
    redirect_url: RedirectUrl | None = Field(
        None,
        description="where the debrief sends the participant; {code} and {PROLIFIC_PID} are filled in",
    )
    debrief: Text = N_(
        "Thank you for taking part. In this study we compared two ways robots adapt how much they "
        "follow your instructions: one team kept a fixed level, the other inferred your trust "
        "from your messages and adjusted itself, explaining its choices when your trust dropped."
    )


class Limits(_Model):
    """Bounds on what anonymous visitors of the study link can make the server do."""

    max_live_trials: int = Field(
        200, ge=1, description="study trials pending/running/paused at once; beyond: 'full'"
    )
    max_entries_per_minute: int = Field(
        120, ge=1, description="new participants per minute; beyond: 'try again shortly'"
    )


class Texts(_Model):
    title: Text = N_("Search and rescue with robots")
    #: who a participant should write to when they cannot continue (named on refusal pages)
    contact: Text = N_("the researcher through the platform you were recruited on")
    consent: Text = N_(
        "You are invited to take part in a research study on how people work with robot "
        "teammates. You will play a short search-and-rescue game several times and answer a "
        "few questions; it takes about 45 minutes. Your messages to the robots and your "
        "answers are recorded under a pseudonymous code. You may stop at any time."
    )
    consent_agree: Text = N_("I have read the above and agree to take part.")
    instructions: Text = N_(
        "An earthquake hit the area. With two robots, R1 and R2, you must search every "
        "building, treat the injured victims (only you can) and have the robots carry them "
        "to the shelter, and shut down a gas leak before the building explodes. Fire blocks a "
        "building's entrance until a robot puts it out. Only the robots can sense the gas. "
        "Ask a robot what it is doing with Status?, or send it to a building with Go!; a robot "
        "may refuse an instruction when it believes something else is more urgent."
    )


__all__ = [
    "STRATEGIES",
    "Completion",
    "Condition",
    "Limits",
    "MainSettings",
    "PracticeSettings",
    "Texts",
]
