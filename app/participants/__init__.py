"""Synthetic participants that behave like people (docs/participants.md): pure and seeded."""

from app.participants.participant import Experience, SyntheticParticipant
from app.participants.player import TrialPlayer
from app.participants.settings import DEFAULT_PARTICIPANTS, ParticipantSettings
from app.participants.traits import Traits, draw_traits
from app.participants.trust import LatentTrust

__all__ = [
    "DEFAULT_PARTICIPANTS",
    "Experience",
    "LatentTrust",
    "ParticipantSettings",
    "SyntheticParticipant",
    "Traits",
    "TrialPlayer",
    "draw_traits",
]
