"""The whole study: one model with a section per concern; defaults reproduce Li & Zhang (2024)."""

from __future__ import annotations

from typing import Literal

from app.game.settings import GameSettings
from app.live.settings import LiveSettings
from app.participants.settings import ParticipantSettings
from app.study.protocol.autonomy import AutonomySettings
from app.study.protocol.base import _Model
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
from app.study.protocol.trust import TrustModelSettings

DEFAULT_PROTOCOL_NAME = "li-zhang-2024"


class Withdrawal(_Model):
    """A participant's withdraw link (on every study page): what happens to their data."""

    #: keep: flagged withdrawn, data kept; delete: answers, game logs and recruitment ids erased
    data: Literal["keep", "delete"] = "keep"
    confirm: str = (
        "Do you want to withdraw from this study? You can stop at any time without giving a reason."
    )
    goodbye: str = (
        "You have withdrawn from the study. Thank you for your time. You can close this page."
    )


SCHEMA_VERSION: Literal[1] = 1


class Protocol(_Model):
    """A whole study. Defaults reproduce Li & Zhang (2024)."""

    schema_version: Literal[1] = SCHEMA_VERSION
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
    live: LiveSettings = LiveSettings()
    limits: Limits = Limits()
    withdrawal: Withdrawal = Withdrawal()
    #: the synthetic participants of `sartrust simulate` / `sartrust bots` (docs/participants.md)
    participants: ParticipantSettings = ParticipantSettings()

    def autonomy_for(self, condition_id: str) -> AutonomySettings:
        """The autonomy settings of a condition: its own, or the protocol's."""
        return self.condition(condition_id).autonomy or self.autonomy

    def condition(self, condition_id: str) -> Condition:
        for c in self.main.conditions:
            if c.id == condition_id:
                return c
        raise KeyError(condition_id)


__all__ = ["DEFAULT_PROTOCOL_NAME", "SCHEMA_VERSION", "Protocol", "Withdrawal"]
