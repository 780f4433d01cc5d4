"""What happens to a game whose participant stays disconnected, per phase.

A game pauses while no connection of its participant is open (a closed tab, a lost network, a
game window made smaller than ``admission.min_viewport``). After ``grace_seconds`` (null: the
server's ``live.pause_limit``) the server applies the phase's action, logged as the trial's
status reason and, where the game goes on, as a control input of the trial, so that a replay
of the logged inputs ends the same way:

- ``invalid``: the game is marked invalid; the participant moves on to the next page when they
  come back (the paper's reading, and the default).
- ``robots``: the game goes on without them, both robots at full autonomy (control inputs
  ``set_autonomy 1.0``; the condition's strategy stops deciding), to its normal end.
- ``failure``: the game ends at once as a failure (a control input ``abandon``: outcome
  ``abandoned``, success false); it counts like any failed game.
- ``end``: the game is marked invalid and the participation ends with ``outcome`` (default
  ``timed_out``): the participant's page says so, with that outcome's code and words.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from app.study.protocol.base import _Model

DisconnectAction = Literal["invalid", "robots", "failure", "end"]


class DisconnectPolicy(_Model):
    grace_seconds: float | None = Field(
        None, gt=0, description="seconds (the server's clock) a game may stay without its "
        "participant before the action; null: live.pause_limit",
    )  # fmt: skip
    action: DisconnectAction = "invalid"
    outcome: Literal["timed_out", "failed_attention"] = Field(
        "timed_out", description="end: the participation's outcome"
    )

    def stored(self) -> dict[str, Any]:
        """The policy as a trial stores it (``trials.on_disconnect``)."""
        return self.model_dump(mode="json")


class OnDisconnect(_Model):
    practice: DisconnectPolicy = DisconnectPolicy()
    main: DisconnectPolicy = DisconnectPolicy()

    def of(self, phase: str) -> DisconnectPolicy:
        policy: DisconnectPolicy = getattr(self, phase)
        return policy


__all__ = ["DisconnectAction", "DisconnectPolicy", "OnDisconnect"]
