"""One small helper for every status that has transitions: a table of the legal moves, checked.

A machine is a mapping from each status to the statuses it may move to (a final status maps to
nothing). :meth:`StateMachine.check` is called before anything is changed, so a refused move is
an :class:`IllegalTransition` with a sentence saying why, and nothing else happens. The machines:
a trial's (``app.data.models.TRIAL_MACHINE``), a participant's
(``app.data.study_models.PARTICIPANT_MACHINE``), a study's
(``app.data.console_models.STUDY_MACHINE``) and a console data job's
(``app.console.data_jobs.JOB_MACHINE``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass


class IllegalTransition(ValueError):
    """A status change its machine does not allow; nothing was changed."""


@dataclass(frozen=True)
class StateMachine:
    """The legal moves between the statuses of one kind of thing (`name`: "trial", ...)."""

    name: str
    #: each status and those it may move to (statuses are strings: a StrEnum's members too)
    moves: Mapping[str, frozenset[str]]

    def __post_init__(self) -> None:
        unknown = {new for targets in self.moves.values() for new in targets} - set(self.moves)
        if unknown:
            raise ValueError(f"{self.name}: moves to statuses it does not list: {sorted(unknown)}")

    @property
    def statuses(self) -> tuple[str, ...]:
        return tuple(self.moves)

    @property
    def final(self) -> frozenset[str]:
        """The statuses nothing moves on from."""
        return frozenset(s for s, targets in self.moves.items() if not targets)

    def allows(self, old: str, new: str) -> bool:
        return new in self.moves.get(old, frozenset())

    def check(self, old: str, new: str, what: str | None = None) -> None:
        """Nothing if ``old -> new`` is a legal move; else :class:`IllegalTransition` saying
        which moves ``old`` has (`what` names the thing, e.g. "trial 12")."""
        subject = what or self.name
        for status in (old, new):
            if status not in self.moves:
                raise IllegalTransition(
                    f"{subject}: {status!r} is not a {self.name} status; the statuses are "
                    f"{', '.join(self.moves)}"
                )
        if self.allows(old, new):
            return
        targets = [s for s in self.moves if s in self.moves[old]]
        can = f"from {old} it may move to {', '.join(targets)}" if targets else f"{old} is final"
        raise IllegalTransition(f"{subject}: {old} -> {new} is not allowed ({can})")


__all__ = ["IllegalTransition", "StateMachine"]
