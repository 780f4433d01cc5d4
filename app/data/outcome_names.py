"""How a participation can end, by name: plain constants without the database models, so that
reading a protocol (app.study.protocol.outcomes) does not load SQLAlchemy."""

#: how a participation can end, as a participant's record holds it (`outcome`); the protocol's
#: `outcomes:` (app.study.protocol.outcomes) gives each its code, redirect and words
STORED_OUTCOMES: tuple[str, ...] = ("completed", "failed_attention", "timed_out", "withdrawn")
#: how a visit can end before consent (`visitor_outcomes`: nobody is stored)
VISITOR_OUTCOMES: tuple[str, ...] = ("screened_out", "study_full")

__all__ = ["STORED_OUTCOMES", "VISITOR_OUTCOMES"]
