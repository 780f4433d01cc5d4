"""The whole study: one model with a section per concern; defaults reproduce Li & Zhang (2024)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import ModelWrapValidatorHandler, field_validator, model_validator

from app.game.settings import GameSettings
from app.i18n import LANGUAGES, N_, SOURCE_LANGUAGE
from app.i18n.text import Text, localize, validating_language
from app.live.settings import LiveSettings
from app.participants.settings import ParticipantSettings
from app.study.protocol.admission import Admission
from app.study.protocol.analysis import OBJECTIVE_MEASURES, AnalysisPlan
from app.study.protocol.autonomy import AutonomySettings
from app.study.protocol.base import _Model
from app.study.protocol.disconnect import OnDisconnect
from app.study.protocol.outcomes import Outcome, Outcomes
from app.study.protocol.procedure import (
    Completion,
    Condition,
    Limits,
    MainSettings,
    PracticeSettings,
    Texts,
)
from app.study.protocol.surveys import (
    AttentionChecks,
    Demographics,
    NasaTlx,
    Surveys,
    TrustProbe,
)
from app.study.protocol.time_limits import TimeLimits
from app.study.protocol.trust import TrustModelSettings

DEFAULT_PROTOCOL_NAME = "li-zhang-2024"


class Withdrawal(_Model):
    """A participant's withdraw link (on every study page): what happens to their data."""

    #: keep: flagged withdrawn, data kept; delete: answers, game logs and recruitment ids erased
    data: Literal["keep", "delete"] = "keep"
    confirm: Text = N_(
        "Do you want to withdraw from this study? You can stop at any time without giving a reason."
    )
    goodbye: Text = N_(
        "You have withdrawn from the study. Thank you for your time. You can close this page."
    )


SCHEMA_VERSION: Literal[1] = 1


class Protocol(_Model):
    """A whole study. Defaults reproduce Li & Zhang (2024)."""

    schema_version: Literal[1] = SCHEMA_VERSION
    #: the participants' language: pages, the game, the robots' sentences, error pages
    #: (one with a catalog, app/i18n/locale; docs/study.md "Languages")
    language: str = SOURCE_LANGUAGE
    name: str = DEFAULT_PROTOCOL_NAME
    description: str = (
        "Within-subject comparison of Baseline SA and Trust-preserved SA (6 trials each, order "
        "counterbalanced) after a free practice phase with robots at autonomy 0.9 and 0.1."
    )
    texts: Texts = Texts()
    game: GameSettings = GameSettings()
    trust: TrustModelSettings = TrustModelSettings()
    autonomy: AutonomySettings = AutonomySettings()
    practice: PracticeSettings = PracticeSettings()
    main: MainSettings = MainSettings()
    surveys: Surveys = Surveys()
    demographics: Demographics = Demographics()
    trust_probe: TrustProbe = TrustProbe()
    nasa_tlx: NasaTlx = NasaTlx()
    attention_checks: AttentionChecks = AttentionChecks()
    completion: Completion = Completion()
    outcomes: Outcomes = Outcomes()
    time_limits: TimeLimits = TimeLimits()
    #: who may take part, checked before consent (screened out otherwise)
    admission: Admission = Admission()
    #: what happens to a game whose participant stays disconnected, per phase
    on_disconnect: OnDisconnect = OnDisconnect()
    live: LiveSettings = LiveSettings()
    limits: Limits = Limits()
    withdrawal: Withdrawal = Withdrawal()
    #: the synthetic participants of `sartrust simulate` / `sartrust bots` (docs/participants.md)
    participants: ParticipantSettings = ParticipantSettings()
    #: the analysis plan: primary tests, multiplicity correction (docs/data.md)
    analysis: AnalysisPlan = AnalysisPlan()

    @model_validator(mode="wrap")
    @classmethod
    def _in_its_language(cls, data: Any, handler: ModelWrapValidatorHandler[Protocol]) -> Protocol:
        """Per-language text settings (``{en: ..., de: ...}``) take the entry of `language`."""
        language = data.get("language", SOURCE_LANGUAGE) if isinstance(data, dict) else None
        if not isinstance(language, str) or language not in LANGUAGES:
            language = SOURCE_LANGUAGE  # the field's own check reports a bad one
        with validating_language(language):
            protocol = handler(data)
        return localize(protocol, protocol.language)

    @field_validator("language")
    @classmethod
    def _known_language(cls, value: str) -> str:
        if value not in LANGUAGES:
            raise ValueError(
                f"no catalog for language {value!r} (there are: {', '.join(LANGUAGES)}; "
                'docs/study.md "Languages" says how to add one)'
            )
        return value

    @model_validator(mode="after")
    def _plan_measures(self) -> Protocol:
        known = self.measures()
        for p in self.analysis.primary:
            if p.measure not in known:
                raise ValueError(
                    f"analysis.primary: unknown measure {p.measure!r} (this protocol's: "
                    f"{', '.join(known)})"
                )
        return self

    def measures(self) -> tuple[str, ...]:
        """The measures its analysis reports: objective, fluency and TLX items, preference."""
        tlx = tuple(f"tlx_{i.id}" for i in self.nasa_tlx.items) if self.nasa_tlx.enabled else ()
        fluency = tuple(i.id for i in self.surveys.fluency)
        return (*OBJECTIVE_MEASURES, *fluency, *tlx, "preference")

    @model_validator(mode="after")
    def _one_completion(self) -> Protocol:
        done, old = self.outcomes.completed, self.completion
        for key in ("code", "redirect_url"):
            mine, theirs = getattr(done, key), getattr(old, key)
            if mine is not None and theirs is not None and mine != theirs:
                raise ValueError(
                    f"outcomes.completed.{key} ({mine!r}) and completion.{key} ({theirs!r}) "
                    "differ: give it in one place"
                )
        return self

    def outcome(self, name: str) -> Outcome:
        """The outcome `name`; `completed` with the `completion:` section's code and redirect."""
        found = self.outcomes.of(name)
        if name == "completed":
            found = found.model_copy(
                update={
                    "code": found.code or self.completion.code,
                    "redirect_url": found.redirect_url or self.completion.redirect_url,
                }
            )
        return found

    def autonomy_for(self, condition_id: str) -> AutonomySettings:
        """The autonomy settings of a condition: its own, or the protocol's."""
        return self.condition(condition_id).autonomy or self.autonomy

    def condition(self, condition_id: str) -> Condition:
        for c in self.main.conditions:
            if c.id == condition_id:
                return c
        raise KeyError(condition_id)


__all__ = ["DEFAULT_PROTOCOL_NAME", "SCHEMA_VERSION", "Protocol", "Withdrawal"]
