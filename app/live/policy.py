"""Disconnect policies: what the server does with a game whose participant stays away.

A trial's policy (``trials.on_disconnect``, from the study protocol's ``on_disconnect`` for its
phase) has a grace period and an action. The manager's sweep calls :func:`apply_policy` once a
paused room has had no connection for longer than the grace (in the server's clock, which tests
replace with a manual one). Every action is logged: the status transition carries the reason,
and an action that lets the game go on enqueues control inputs, which are logged with their
tick like the participant's inputs, so a replay of the trial's logged inputs ends it the same
way:

- ``invalid`` (and no policy): the trial becomes invalid.
- ``robots``: the trial runs again without its participant; each robot gets ``set_autonomy
  1.0`` at the next tick, and the trial's controller stops deciding (a null controller).
- ``failure``: the trial runs one more tick, whose ``abandon`` input ends it as a failure.
- ``end``: the trial becomes invalid, and the study is told (its hook ends the participation
  with the policy's outcome; the participant's next request finds the same).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.data.models import TrialStatus
from app.game.inputs import Abandon, SetAutonomy

if TYPE_CHECKING:
    from app.live.rooms.room import TrialRoom

#: the status reason of each action (the study reads ``END_REASON`` from a trial's row)
REASONS = {
    "invalid": "disconnected beyond the grace: invalid",
    "robots": "disconnected beyond the grace: robots at full autonomy",
    "failure": "disconnected beyond the grace: counted as a failure",
    "end": "disconnected beyond the grace: participation ended",
}
END_REASON = REASONS["end"]
#: a robot's autonomy under the ``robots`` action
FULL_AUTONOMY = 1.0


def grace_of(room: TrialRoom, pause_limit: float) -> float:
    """Seconds the room may stay without a connection before its policy applies."""
    policy = room.on_disconnect or {}
    grace = policy.get("grace_seconds")
    return float(grace) if grace is not None else float(pause_limit)


def action_of(room: TrialRoom) -> str:
    return str((room.on_disconnect or {}).get("action") or "invalid")


def apply_policy(room: TrialRoom) -> str:
    """Apply the paused room's policy now; the action taken."""
    from app.live.rooms.controller import NullController

    action = action_of(room)
    if room.policy_applied is not None and action in ("robots", "failure"):
        # it went on without its participant once already (who came back and left again):
        # the robots keep their full autonomy; the game goes on
        room.transition(TrialStatus.RUNNING, REASONS[action])
        return action
    room.policy_applied = action
    if action == "robots":
        room.controller = NullController()
        room.transition(TrialStatus.RUNNING, REASONS[action])
        for robot in room.game.robots:
            room.enqueue_control(SetAutonomy(robot, FULL_AUTONOMY))
    elif action == "failure":
        room.transition(TrialStatus.RUNNING, REASONS[action])
        room.enqueue_control(Abandon())
    else:
        room.transition(TrialStatus.INVALID, REASONS.get(action, REASONS["invalid"]))
    return action


def policy_of(room: TrialRoom) -> dict[str, Any]:
    return dict(room.on_disconnect or {})


__all__ = ["END_REASON", "FULL_AUTONOMY", "REASONS", "action_of", "apply_policy", "grace_of"]
