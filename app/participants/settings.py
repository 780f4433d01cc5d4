"""The synthetic participant's parameters: every mechanism is one setting (docs/participants.md).

`ParticipantSettings` is the `participants` section of a study protocol. Defaults are the
values the simulated studies in docs/participants.md use; each group names the mechanism it
sets. Per-participant values (the individual differences) are drawn from the `*_mean` /
`*_sd` pairs by `app.participants.traits.draw_traits`.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from app.trust.statistics import STATISTIC_NAMES

#: BREM coefficients of the synthetic participant's commands (names = STATISTIC_NAMES). With
#: no recent events, at trust 0.5 in both robots the hazard is 0.09 commands/s in all (27 in 5
#: minutes; instruct exp(-1.2 - 2) = 0.041/s and inquire exp(-2.3 - 2) = 0.014/s per robot), at
#: trust 0.2 three times that, at 0.8 a third; the 2 s gap and the 40 cap bound it.
PARTICIPANT_THETA: dict[str, float] = {
    "baseline_inquire": -2.3,
    "baseline_instruct": -1.2,
    "inertia": 0.1,
    "reciprocity": -0.3,
    "command": 0.05,
    "trust": -4.0,
}


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CommandSettings(_Model):
    """How often and how fast the participant talks to the robots."""

    theta: dict[str, float] = Field(
        default_factory=lambda: dict(PARTICIPANT_THETA),
        description="BREM coefficients of the command hazard (SPEC §3); trust is the latent one",
    )
    rate_sd: float = Field(
        0.25, ge=0, le=2, description="sd of a participant's log-rate offset (talkativeness)"
    )
    min_gap: float = Field(
        2.0, gt=0, description="s: never two commands closer than this (typing a command)"
    )
    max_per_trial: int = Field(40, ge=1, description="at most this many commands in a trial")

    @field_validator("theta")
    @classmethod
    def _theta(cls, value: dict[str, float]) -> dict[str, float]:
        missing = set(STATISTIC_NAMES) - set(value)
        extra = set(value) - set(STATISTIC_NAMES)
        if missing or extra:
            raise ValueError(f"theta: missing {sorted(missing)}, unknown {sorted(extra)}")
        return {name: float(value[name]) for name in STATISTIC_NAMES}


class TrustSettings(_Model):
    """The latent trust per robot: start, set point, relaxation, and what moves it."""

    initial_mean: float = Field(0.4, ge=0, le=1, description="mean initial trust (low-middling)")
    initial_sd: float = Field(0.1, ge=0, le=0.5, description="sd of the initial trust")
    set_point_mean: float = Field(0.6, ge=0, le=1, description="mean personal set point")
    set_point_sd: float = Field(0.1, ge=0, le=0.5, description="sd of the personal set point")
    relax_time: float = Field(
        60.0, gt=0, description="s: time constant of the relaxation toward the set point"
    )
    sensitivity_sd: float = Field(
        0.3, ge=0, le=2, description="sd of log sensitivity (how strongly a person reacts)"
    )
    # steps: a positive step closes that share of the gap to 1, a negative one of the gap to 0
    success: float = Field(0.06, ge=0, le=1, description="a visible success of the robot")
    failure: float = Field(0.25, ge=0, le=1, description="the trial fails (both robots)")
    refusal: float = Field(0.12, ge=0, le=1, description="the robot refuses an instruction")
    explained: float = Field(
        0.4, ge=0, le=1, description="share of a refusal's drop left when it is explained"
    )
    seek_confirmation: float = Field(
        0.25, ge=0, le=1, description="share of a refusal's drop left when the robot asks back"
    )
    obeyed_wrong: float = Field(
        0.2, ge=0, le=1, description="the trial fails while the robot follows an instruction"
    )
    blame_window: float = Field(
        40.0, gt=0, description="s: an obeyed instruction this recent shares the blame"
    )
    comply: float = Field(0.02, ge=0, le=1, description="the robot accepts an instruction")
    report: float = Field(0.01, ge=0, le=1, description="a status report")
    apology: float = Field(0.05, ge=0, le=1, description="an apology message")
    denial: float = Field(0.02, ge=0, le=1, description="a denial message (negative step)")
    uncertainty: float = Field(
        0.01, ge=0, le=1, description="a report with its confidence (convey uncertainty)"
    )
    shown_state: float = Field(
        0.03, ge=0, le=1, description="the map starts showing the gas (show critical states)"
    )
    pointless_rate: float = Field(
        0.15, ge=0, le=1, description="per s while a robot heads for a building that needs nobody"
    )
    floor: float = Field(0.02, ge=0, lt=0.5, description="trust never leaves [floor, 1-floor]")


class ActionSettings(_Model):
    """Playing the game: the pace of a person's own actions."""

    reaction_time: float = Field(
        2.0, gt=0, description="s: mean pause after arriving or finishing a sub-task"
    )
    reaction_sd: float = Field(0.3, ge=0, le=2, description="sd of log reaction-time factor")
    command_cost: float = Field(
        1.0, ge=0, description="s: a command delays the participant's next action"
    )


class SurveySettings(_Model):
    """Answers to the questionnaires, from latent trust and experience."""

    noise: float = Field(0.8, ge=0, description="sd of a rating, in scale points (0-10 scale)")
    bias_sd: float = Field(0.8, ge=0, description="sd of a participant's rating offset, points")
    preference_temperature: float = Field(
        0.1, gt=0, description="softmax temperature of the preference over conditions (0-1 scale)"
    )
    attention_lapse: float = Field(0.0, ge=0, le=1, description="chance of failing a check")


class ParticipantSettings(_Model):
    """The synthetic participant (app.participants), one group per mechanism."""

    commands: CommandSettings = CommandSettings()
    trust: TrustSettings = TrustSettings()
    actions: ActionSettings = ActionSettings()
    surveys: SurveySettings = SurveySettings()
    practice_trials: tuple[int, int] = Field(
        (1, 2), description="a participant plays between these many practice trials"
    )

    @model_validator(mode="after")
    def _range(self) -> ParticipantSettings:
        lo, hi = self.practice_trials
        if not 1 <= lo <= hi:
            raise ValueError("practice_trials: need 1 <= low <= high")
        return self


DEFAULT_PARTICIPANTS = ParticipantSettings()

__all__ = [
    "DEFAULT_PARTICIPANTS",
    "PARTICIPANT_THETA",
    "ActionSettings",
    "CommandSettings",
    "ParticipantSettings",
    "SurveySettings",
    "TrustSettings",
]
